//! Procedural textures: hashed value noise, fractal noise and the pattern textures built on it.
//!
//! Every texture is a pure function of the world-space hit point (and normal), so renders do not
//! depend on thread scheduling.

use super::geometry::{floor_f32, floor_i32, rem_euclid_f32, v3, Vec3};

/// Multipliers of the lattice hash, one per axis.
pub(crate) const HASH_X: u32 = 0x8da6_b343;
pub(crate) const HASH_Y: u32 = 0xd816_3841;
pub(crate) const HASH_Z: u32 = 0xcb1a_b31f;

/// The finaliser of the lattice hash (a variant of the "lowbias32" mixer).
fn mix(mut h: u32) -> u32 {
    h ^= h >> 16;
    h = h.wrapping_mul(0x7feb_352d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846c_a68b);
    h ^= h >> 16;
    h
}

/// A 32-bit integer hash of a lattice point and a seed.
fn hash3(x: i32, y: i32, z: i32, seed: u32) -> u32 {
    mix(seed
        ^ (x as u32).wrapping_mul(HASH_X)
        ^ (y as u32).wrapping_mul(HASH_Y)
        ^ (z as u32).wrapping_mul(HASH_Z))
}

/// A hash in `[0, 1)` from its top 24 bits.
fn unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
}

fn lattice(x: i32, y: i32, z: i32, seed: u32) -> f32 {
    unit(hash3(x, y, z, seed))
}

fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// 3-D value noise in `[0, 1]`: hashed lattice values, smoothstep-interpolated.
///
/// The eight corner hashes are formed side by side (`(i + 1)·K = i·K + K` in wrapping
/// arithmetic, so each is `hash3` of its corner): bit for bit the corner-by-corner value (tested
/// against it).
pub fn value_noise(p: Vec3, seed: u32) -> f32 {
    let ([ix, iy, iz], [tx, ty, tz]) = lattice_cell(p);
    let hx = (ix as u32).wrapping_mul(HASH_X);
    let hy = (iy as u32).wrapping_mul(HASH_Y);
    let hz = (iz as u32).wrapping_mul(HASH_Z);
    // l[k]: the corners (0, dy, dz) and (1, dy, dz) with dy = k & 1, dz = k >> 1, along x.
    let l = x_lerped_corners(seed, [hx, hy, hz], tx);
    let y0 = l[0] + (l[1] - l[0]) * ty;
    let y1 = l[2] + (l[3] - l[2]) * ty;
    y0 + (y1 - y0) * tz
}

/// The lattice cell of `p` (the floor of each coordinate, `|p| < 2³¹`) and the smoothstepped
/// position inside it, per axis.
#[inline(always)]
fn lattice_cell(p: Vec3) -> ([i32; 3], [f32; 3]) {
    let i = [floor_i32(p.x), floor_i32(p.y), floor_i32(p.z)];
    let t = [
        smooth(p.x - i[0] as f32),
        smooth(p.y - i[1] as f32),
        smooth(p.z - i[2] as f32),
    ];
    (i, t)
}

/// The hash inputs of the four `(dy, dz)` corner pairs, without the x term.
fn yz_inputs(seed: u32, hy: u32, hz: u32) -> [u32; 4] {
    let (hy1, hz1) = (hy.wrapping_add(HASH_Y), hz.wrapping_add(HASH_Z));
    [
        seed ^ hy ^ hz,
        seed ^ hy1 ^ hz,
        seed ^ hy ^ hz1,
        seed ^ hy1 ^ hz1,
    ]
}

/// The four x-interpolated corner pairs of [`value_noise`].
fn x_lerped_corners(seed: u32, [hx, hy, hz]: [u32; 3], tx: f32) -> [f32; 4] {
    let hx1 = hx.wrapping_add(HASH_X);
    yz_inputs(seed, hy, hz).map(|yz| {
        let (v0, v1) = (unit(mix(yz ^ hx)), unit(mix(yz ^ hx1)));
        v0 + (v1 - v0) * tx
    })
}

/// Fractal (fBm) value noise in about `[0, 1]`: `octaves` octaves, each at twice the frequency and
/// half the amplitude of the previous one.
pub fn fbm(p: Vec3, octaves: u32, seed: u32) -> f32 {
    let mut sum = 0.0;
    let mut amp = 0.5;
    let mut norm = 0.0;
    let mut q = p;
    for o in 0..octaves {
        sum += amp * value_noise(q, seed.wrapping_add(o * 1013));
        norm += amp;
        amp *= 0.5;
        q = q * 2.03 + v3(1.7, 9.2, 3.1);
    }
    sum / norm
}

/// The `Roads` colour at ground point `p` from its coarse noise `grain` and, off the roads, its
/// fine noise `fine()` (shared by [`Texture::color`] and the four-point version).
pub(crate) fn roads_color(
    p: Vec3,
    (a, b, road): (Vec3, Vec3, Vec3),
    (spacing, width): (f32, f32),
    grain: f32,
    fine: impl FnOnce() -> f32,
) -> Vec3 {
    let u = rem_euclid_f32(p.x, spacing);
    let v = rem_euclid_f32(p.z, spacing);
    if u < width || v < width {
        road * (0.85 + 0.3 * grain)
    } else {
        a.lerp(b, grain) * (0.8 + 0.4 * fine())
    }
}

/// The two world coordinates spanning the plane most orthogonal to normal `n`.
fn plane_coords(p: Vec3, n: Vec3) -> (f32, f32) {
    let (ax, ay, az) = (n.x.abs(), n.y.abs(), n.z.abs());
    if ay >= ax && ay >= az {
        (p.x, p.z)
    } else if ax >= az {
        (p.z, p.y)
    } else {
        (p.x, p.y)
    }
}

/// A surface texture: colour as a function of the world position (and normal) of a hit.
#[derive(Clone, Copy, Debug)]
pub enum Texture {
    /// One colour.
    Solid(Vec3),
    /// Fractal noise blending two colours; `scale` is the feature size in metres.
    Noise {
        /// Colour at noise 0.
        a: Vec3,
        /// Colour at noise 1.
        b: Vec3,
        /// Feature size, metres.
        scale: f32,
        /// Noise seed.
        seed: u32,
    },
    /// Parallel stripes across direction `axis` with the given period (metres) and duty cycle.
    Stripes {
        /// Base colour.
        a: Vec3,
        /// Stripe colour.
        b: Vec3,
        /// Direction across the stripes (unit).
        axis: Vec3,
        /// Period, metres.
        period: f32,
        /// Fraction of the period in colour `b`.
        duty: f32,
    },
    /// Square tiles of side `size` with grout lines; every tile's shade varies slightly.
    Tiles {
        /// Tile colour.
        a: Vec3,
        /// Grout colour.
        grout: Vec3,
        /// Tile side, metres.
        size: f32,
        /// Seed for the per-tile shade.
        seed: u32,
    },
    /// A two-colour checkerboard with squares of side `size`.
    Checker {
        /// First colour.
        a: Vec3,
        /// Second colour.
        b: Vec3,
        /// Square side, metres.
        size: f32,
    },
    /// Wood: noisy growth rings around an axis parallel to z, planks along x.
    Wood {
        /// Light wood colour.
        a: Vec3,
        /// Dark ring colour.
        b: Vec3,
        /// Ring spacing, metres.
        scale: f32,
        /// Noise seed.
        seed: u32,
    },
    /// A linear gradient from `a` at `lo` to `b` at `hi` along `axis`.
    Gradient {
        /// Colour at `lo`.
        a: Vec3,
        /// Colour at `hi`.
        b: Vec3,
        /// Unit direction of the gradient.
        axis: Vec3,
        /// Start position along `axis`.
        lo: f32,
        /// End position along `axis`.
        hi: f32,
    },
    /// Asphalt with lane markings: dashed white lines at `x = lanes[i]` (world x), solid edge
    /// lines at `x = ±edge`.
    Road {
        /// Asphalt colour.
        asphalt: Vec3,
        /// Half width of the road (solid edge lines), metres.
        edge: f32,
        /// Lane width, metres: dashed lines every `lane` metres from the centre.
        lane: f32,
        /// Dash phase along z, metres.
        phase: f32,
        /// Noise seed.
        seed: u32,
    },
    /// Ground with a grid of roads every `spacing` metres along x and z (aerial scenes).
    Roads {
        /// Ground colour at noise 0.
        a: Vec3,
        /// Ground colour at noise 1.
        b: Vec3,
        /// Road colour.
        road: Vec3,
        /// Block size, metres.
        spacing: f32,
        /// Road width, metres.
        width: f32,
        /// Noise seed.
        seed: u32,
    },
}

impl Texture {
    /// Colour (linear RGB in `[0, 1]`) at world point `p` on a surface with unit normal `n`.
    pub fn color(&self, p: Vec3, n: Vec3) -> Vec3 {
        match *self {
            Texture::Solid(c) => c,
            Texture::Noise { a, b, scale, seed } => a.lerp(b, fbm(p * (1.0 / scale), 2, seed)),
            Texture::Stripes {
                a,
                b,
                axis,
                period,
                duty,
            } => {
                let s = rem_euclid_f32(p.dot(axis) / period, 1.0);
                if s < duty {
                    b
                } else {
                    a
                }
            }
            Texture::Tiles {
                a,
                grout,
                size,
                seed,
            } => {
                // Tile coordinates in the plane facing the dominant normal axis.
                let q = p * (1.0 / size);
                let (u, v) = plane_coords(q, n);
                let (iu, iv) = (floor_f32(u), floor_f32(v));
                let (fu, fv) = (u - iu, v - iv);
                let g = 0.04;
                if fu < g || fv < g {
                    grout
                } else {
                    let shade = 0.85 + 0.3 * lattice(iu as i32, iv as i32, 0, seed);
                    a * shade
                }
            }
            Texture::Checker { a, b, size } => {
                let (u, v) = plane_coords(p * (1.0 / size), n);
                let s = (floor_f32(u) as i64 + floor_f32(v) as i64) & 1;
                if s == 0 {
                    a
                } else {
                    b
                }
            }
            Texture::Wood { a, b, scale, seed } => {
                let n = fbm(v3(p.x * 0.3, p.y, p.z) * (4.0 / scale), 2, seed);
                let r = (p.y * p.y + p.z * p.z).sqrt() / scale + 2.5 * n;
                let ring = 0.5 + 0.5 * (r * std::f32::consts::TAU).sin();
                let plank = lattice(floor_i32(p.z / (4.0 * scale)), 0, 7, seed);
                a.lerp(b, ring * ring * 0.8) * (0.85 + 0.3 * plank)
            }
            Texture::Gradient { a, b, axis, lo, hi } => {
                let t = ((p.dot(axis) - lo) / (hi - lo)).clamp(0.0, 1.0);
                a.lerp(b, t)
            }
            Texture::Roads {
                a,
                b,
                road,
                spacing,
                width,
                seed,
            } => {
                let grain = fbm(p * 0.08, 2, seed);
                roads_color(p, (a, b, road), (spacing, width), grain, || {
                    value_noise(p * 0.9, seed ^ 77)
                })
            }
            Texture::Road {
                asphalt,
                edge,
                lane,
                phase,
                seed,
            } => {
                let grain = fbm(p * 3.0, 2, seed);
                let base = asphalt * (0.75 + 0.5 * grain);
                let white = v3(0.85, 0.85, 0.8);
                let half_line = 0.075;
                let ax = p.x.abs();
                if ax > edge {
                    return v3(0.32, 0.36, 0.22) * (0.6 + 0.8 * grain);
                }
                if (ax - (edge - 0.3)).abs() < half_line {
                    return white;
                }
                let k = (p.x / lane).round();
                let off = (p.x - k * lane).abs();
                if k != 0.0 && (k * lane).abs() < edge - 1.0 && off < half_line {
                    let dash = rem_euclid_f32((p.z + phase) / 9.0, 1.0);
                    if dash < 0.35 {
                        return white;
                    }
                }
                if k == 0.0 && off < half_line && (edge / lane) as i32 % 2 == 0 {
                    let dash = rem_euclid_f32((p.z + phase) / 9.0, 1.0);
                    if dash < 0.35 {
                        return v3(0.85, 0.75, 0.3);
                    }
                }
                base
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The plain value noise: each corner hashed on its own by [`hash3`], interpolated along x,
    /// then y, then z.
    fn value_noise_reference(p: Vec3, seed: u32) -> f32 {
        let (ix, iy, iz) = (p.x.floor() as i32, p.y.floor() as i32, p.z.floor() as i32);
        let (tx, ty, tz) = (
            smooth(p.x - ix as f32),
            smooth(p.y - iy as f32),
            smooth(p.z - iz as f32),
        );
        let mut acc = [0.0f32; 4];
        for (k, a) in acc.iter_mut().enumerate() {
            let (dy, dz) = ((k & 1) as i32, (k >> 1) as i32);
            let v0 = lattice(ix, iy + dy, iz + dz, seed);
            let v1 = lattice(ix + 1, iy + dy, iz + dz, seed);
            *a = v0 + (v1 - v0) * tx;
        }
        let y0 = acc[0] + (acc[1] - acc[0]) * ty;
        let y1 = acc[2] + (acc[3] - acc[2]) * ty;
        y0 + (y1 - y0) * tz
    }

    proptest! {
        /// The side-by-side corner hashing gives the reference's value bit for bit.
        #[test]
        fn value_noise_matches_the_corner_by_corner_reference(
            x in -2.0e4f32..2.0e4, y in -2.0e4f32..2.0e4, z in -2.0e4f32..2.0e4, seed in any::<u32>()
        ) {
            let p = v3(x, y, z);
            prop_assert_eq!(value_noise(p, seed).to_bits(), value_noise_reference(p, seed).to_bits());
        }
    }
}
