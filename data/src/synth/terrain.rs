//! Height-field terrain: a sum of sines, baked onto a grid whose bilinear surface is ray-cast
//! exactly ([`HeightField`]); marched where a ray leaves the grid.

use super::geometry::{fast_cos, fast_sin, floor_f32, v3, Hit, Ray, Vec3, T_MIN};
use super::heightfield::{Cast, HeightField};
use super::lanes::fast_sin4;
use super::scene::Material;

/// One sinusoidal component of a terrain: `amp · sin(freq · (dir · (x, z)) + phase)`.
#[derive(Clone, Copy, Debug)]
pub struct Wave {
    /// Unit direction in the ground plane (x, z).
    pub dir: (f32, f32),
    /// Angular frequency, radians per metre.
    pub freq: f32,
    /// Amplitude, metres.
    pub amp: f32,
    /// Phase, radians.
    pub phase: f32,
}

/// A height-field terrain `y = base + Σ waves`: cast exactly where baked on a grid, ray-marched
/// elsewhere.
#[derive(Clone, Debug)]
pub struct Terrain {
    /// Mean height, metres.
    pub base: f32,
    /// Sinusoidal components.
    pub waves: Vec<Wave>,
    /// Ground texture.
    pub material: Material,
    /// Heights baked on a grid (see [`Terrain::bake`]); where present, the surface is the
    /// bilinear interpolation of the grid, ray-cast exactly. The bake also caches the waves'
    /// parameters: bake again after changing `waves`.
    pub grid: Option<HeightGrid>,
    /// Most march steps through the terrain's height slab off the baked grid (fewer when the ray
    /// crosses the slab over less than a few wavelengths).
    pub steps: u32,
}

impl Terrain {
    /// Largest deviation from `base`.
    pub fn amplitude(&self) -> f32 {
        self.waves.iter().map(|w| w.amp.abs()).sum()
    }

    /// Bakes the heights on a grid of spacing `cell` metres over the square of half side `half`
    /// around `(x, z)`. Inside it the surface becomes the bilinear interpolation of the grid
    /// (cast exactly and much faster than marching the sum of sines); outside it stays analytic.
    pub fn bake(&mut self, x: f32, z: f32, half: f32, cell: f32) {
        let cell = cell.max(1e-3);
        let n = ((2.0 * half / cell).ceil() as usize + 1).clamp(2, 2048);
        let (x0, z0) = (x - half, z - half);
        let lanes: Vec<WaveLanes> = self.waves.chunks(4).map(WaveLanes::new).collect();
        let mut h = Vec::with_capacity(n * n);
        for j in 0..n as u32 {
            for i in 0..n as u32 {
                let (px, pz) = (x0 + i as f32 * cell, z0 + j as f32 * cell);
                h.push(self.analytic_height_lanes(&lanes, px, pz));
            }
        }
        self.grid = Some(HeightGrid {
            field: HeightField::new(x0, z0, cell, n, h),
            amplitude: self.amplitude(),
            min_wavelength: self.min_wavelength(),
            wave_lanes: lanes,
        });
    }

    /// Height at ground point `(x, z)` (baked grid where present).
    pub fn height(&self, x: f32, z: f32) -> f32 {
        self.height_on(self.grid.as_ref(), x, z)
    }

    /// [`Terrain::height`] with the grid looked up once by the caller, inlined into the march
    /// and the bake.
    #[inline(always)]
    fn height_on(&self, grid: Option<&HeightGrid>, x: f32, z: f32) -> f32 {
        if let Some(h) = grid.and_then(|g| g.field.height(x, z)) {
            return h;
        }
        self.analytic_height(x, z)
    }

    /// [`Terrain::analytic_height`] four waves at a time (the same bits).
    fn analytic_height_lanes(&self, lanes: &[WaveLanes], x: f32, z: f32) -> f32 {
        let mut h = self.base;
        for l in lanes {
            let sin = fast_sin4(l.phases(x, z));
            for (amp, sin) in l.amp.iter().zip(sin).take(l.len) {
                h += amp * sin;
            }
        }
        h
    }

    /// Height of the sum of sines at `(x, z)`.
    pub fn analytic_height(&self, x: f32, z: f32) -> f32 {
        let mut h = self.base;
        for w in &self.waves {
            h += w.amp * fast_sin(w.freq * (w.dir.0 * x + w.dir.1 * z) + w.phase);
        }
        h
    }

    /// Unit upward normal at `(x, z)`: the analytic gradient of the sum of sines (the same bits
    /// as [`Terrain::normal_one_by_one`]; where the terrain is baked, one lane of
    /// [`Terrain::normals4`]).
    pub fn normal(&self, x: f32, z: f32) -> Vec3 {
        match self.grid {
            Some(_) => self.normals4([x; 4], [z; 4])[0],
            None => self.normal_one_by_one(x, z),
        }
    }

    /// [`Terrain::normal`] at four ground points `(x[k], z[k])`, the points side by side in the
    /// lanes (the same operations per point, so the same bits): one `fast_sin4` per wave for
    /// four points instead of one per four waves per point, and no sum across lanes.
    pub fn normals4(&self, x: [f32; 4], z: [f32; 4]) -> [Vec3; 4] {
        let Some(g) = &self.grid else {
            return std::array::from_fn(|k| self.normal_one_by_one(x[k], z[k]));
        };
        let (mut gx, mut gz) = ([0.0f32; 4], [0.0f32; 4]);
        for l in &g.wave_lanes {
            for w in 0..l.len {
                let phase: [f32; 4] = std::array::from_fn(|k| {
                    l.freq[w] * (l.dx[w] * x[k] + l.dz[w] * z[k])
                        + l.phase[w]
                        + std::f32::consts::FRAC_PI_2
                });
                let cos = fast_sin4(phase);
                for k in 0..4 {
                    let c = l.amp_freq[w] * cos[k];
                    gx[k] += c * l.dx[w];
                    gz[k] += c * l.dz[w];
                }
            }
        }
        std::array::from_fn(|k| v3(-gx[k], 1.0, -gz[k]).normalize())
    }

    /// [`Terrain::normal`] one wave at a time.
    pub fn normal_one_by_one(&self, x: f32, z: f32) -> Vec3 {
        let (mut gx, mut gz) = (0.0, 0.0);
        for w in &self.waves {
            let c = w.amp * w.freq * fast_cos(w.freq * (w.dir.0 * x + w.dir.1 * z) + w.phase);
            gx += c * w.dir.0;
            gz += c * w.dir.1;
        }
        v3(-gx, 1.0, -gz).normalize()
    }

    /// Shortest wavelength of the components, metres.
    pub fn min_wavelength(&self) -> f32 {
        self.waves
            .iter()
            .map(|w| std::f32::consts::TAU / w.freq.abs().max(1e-6))
            .fold(f32::INFINITY, f32::min)
    }

    /// [`Terrain::amplitude`] and [`Terrain::min_wavelength`], cached in the baked grid.
    fn slab(&self) -> (f32, f32) {
        match &self.grid {
            Some(g) => (g.amplitude, g.min_wavelength),
            None => (self.amplitude(), self.min_wavelength()),
        }
    }

    /// Where a descending ray passes below the lowest point of the terrain (`None` for a ray that
    /// does not descend): the ray has met the surface by then. Below the baked grid, its lowest
    /// height bounds the surface; elsewhere `base − amplitude` does.
    pub fn floor_exit(&self, ray: &Ray) -> Option<f32> {
        if ray.d.y >= -1e-9 {
            return None;
        }
        if let Some(g) = &self.grid {
            let t = (g.field.range().0 - ray.o.y) / ray.d.y;
            let p = ray.at(t);
            if t > 0.0 && g.field.contains(p.x, p.z) {
                return Some(t);
            }
        }
        let (amp, _) = self.slab();
        let t = (self.base - amp - ray.o.y) / ray.d.y;
        (t > 0.0).then_some(t)
    }

    /// Nearest hit with `t ≤ t_max`: on the baked grid the exact first crossing of the bilinear
    /// surface ([`HeightField::cast`]); a ray whose path through the height slab leaves the grid
    /// is marched along its whole length ([`Terrain::intersect_marched`]).
    pub fn intersect(&self, ray: &Ray, t_max: f32) -> Option<Hit> {
        let t = self.hit_t(ray, t_max)?;
        let p = ray.at(t);
        Some(Hit {
            t,
            n: self.normal(p.x, p.z),
        })
    }

    /// The ray parameter of [`Terrain::intersect`]'s hit, without the normal (for callers that
    /// find the normals of several hits at once, [`Terrain::normals4`]).
    pub fn hit_t(&self, ray: &Ray, t_max: f32) -> Option<f32> {
        if let Some(g) = &self.grid {
            let slab = (self.base - g.amplitude, self.base + g.amplitude);
            match g.field.cast(ray, t_max, slab) {
                Cast::Hit(t) => return Some(t),
                Cast::Miss => return None,
                Cast::OffGrid => {}
            }
        }
        self.march_t(ray, t_max)
    }

    /// Nearest hit with `t ≤ t_max` by marching: through the slab `base ± amplitude` in steps of
    /// at most half the shortest wavelength (at most `steps` steps), then refining the crossing
    /// by bisection and a final linear interpolation. (Two Illinois regula-falsi steps instead
    /// of three bisections save a lookup but land up to 3.5 cm off the surface, against 7 mm.)
    pub fn intersect_marched(&self, ray: &Ray, t_max: f32) -> Option<Hit> {
        let t = self.march_t(ray, t_max)?;
        let p = ray.at(t);
        Some(Hit {
            t,
            n: self.normal(p.x, p.z),
        })
    }

    /// The ray parameter of [`Terrain::intersect_marched`]'s hit.
    fn march_t(&self, ray: &Ray, t_max: f32) -> Option<f32> {
        let (amp, min_wavelength) = self.slab();
        let (lo, hi) = (self.base - amp, self.base + amp);
        let grid = self.grid.as_ref();
        let f = |t: f32| {
            let p = ray.at(t);
            p.y - self.height_on(grid, p.x, p.z)
        };
        // Parameter range inside the slab.
        let (mut t0, mut t1) = if ray.d.y.abs() < 1e-9 {
            if ray.o.y < lo || ray.o.y > hi {
                return None;
            }
            (T_MIN, t_max)
        } else {
            let ta = (hi - ray.o.y) / ray.d.y;
            let tb = (lo - ray.o.y) / ray.d.y;
            (ta.min(tb), ta.max(tb))
        };
        t0 = t0.max(T_MIN);
        t1 = t1.min(t_max);
        if t0 >= t1 {
            return None;
        }
        let mut a = t0;
        let mut fa = f(a);
        if fa < 0.0 {
            return None; // starts below ground
        }
        let horiz = (ray.d.x * ray.d.x + ray.d.z * ray.d.z).sqrt() * (t1 - t0);
        let wanted = -floor_f32(-(horiz / (min_wavelength / 2.0))); // ⌈·⌉ without libm's ceilf
        let steps = (wanted.min(self.steps as f32) as u32).max(4);
        let dt = (t1 - t0) / steps as f32;
        for i in 1..=steps {
            let b = t0 + dt * i as f32;
            let fb = f(b);
            if fb <= 0.0 {
                let (mut l, mut r, mut fl, mut fr) = (a, b, fa, fb);
                for _ in 0..3 {
                    let m = 0.5 * (l + r);
                    let fm = f(m);
                    if fm > 0.0 {
                        l = m;
                        fl = fm;
                    } else {
                        r = m;
                        fr = fm;
                    }
                }
                return Some(l + (r - l) * (fl / (fl - fr).max(1e-12)));
            }
            a = b;
            fa = fb;
        }
        None
    }
}

/// Terrain heights sampled on a square grid, with the waves' parameters the normals and the
/// march need.
#[derive(Clone, Debug)]
pub struct HeightGrid {
    /// The heights.
    field: HeightField,
    /// [`Terrain::amplitude`] when baked (the cast's slab and the march need it per ray).
    amplitude: f32,
    /// [`Terrain::min_wavelength`] when baked.
    min_wavelength: f32,
    /// The waves in groups of four, for [`Terrain::normal`].
    wave_lanes: Vec<WaveLanes>,
}

/// Up to four [`Wave`]s laid out lane by lane (unused lanes are zero).
#[derive(Clone, Debug)]
struct WaveLanes {
    freq: [f32; 4],
    dx: [f32; 4],
    dz: [f32; 4],
    phase: [f32; 4],
    amp: [f32; 4],
    /// `amp · freq`, the gradient's factor.
    amp_freq: [f32; 4],
    /// Lanes in use.
    len: usize,
}

impl WaveLanes {
    fn new(waves: &[Wave]) -> WaveLanes {
        let lane = |f: &dyn Fn(&Wave) -> f32| std::array::from_fn(|i| waves.get(i).map_or(0.0, f));
        WaveLanes {
            freq: lane(&|w| w.freq),
            dx: lane(&|w| w.dir.0),
            dz: lane(&|w| w.dir.1),
            phase: lane(&|w| w.phase),
            amp: lane(&|w| w.amp),
            amp_freq: lane(&|w| w.amp * w.freq),
            len: waves.len().min(4),
        }
    }

    /// Per lane, the wave's phase `freq · (dir · (x, z)) + phase` at `(x, z)`.
    fn phases(&self, x: f32, z: f32) -> [f32; 4] {
        std::array::from_fn(|i| self.freq[i] * (self.dx[i] * x + self.dz[i] * z) + self.phase[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::texture::Texture;
    use proptest::prelude::*;

    /// A rough baked terrain like the underwater kind's, seeded.
    fn rough_terrain(seed: u64) -> Terrain {
        let mut rng = fathom_tensor::Rng::seed(seed);
        let mut u = |lo: f64, hi: f64| rng.uniform(lo, hi) as f32;
        let waves = (0..5)
            .map(|i| {
                let a = u(0.0, std::f64::consts::TAU);
                let (wl, amp) = if i < 2 {
                    (u(6.0, 20.0), u(0.1, 0.5))
                } else {
                    (u(1.0, 5.0), u(0.02, 0.12))
                };
                Wave {
                    dir: (a.cos(), a.sin()),
                    freq: std::f32::consts::TAU / wl,
                    amp,
                    phase: u(0.0, std::f64::consts::TAU),
                }
            })
            .collect();
        let mut t = Terrain {
            base: 0.0,
            waves,
            material: Material::opaque(Texture::Solid(Vec3::default())),
            grid: None,
            steps: 12,
        };
        let cell = t.min_wavelength() / 4.0;
        t.bake(0.0, 0.0, 30.0, cell);
        t
    }

    /// Where the terrain reports a hit, the ray point lies on the surface, over 2,000 rays from
    /// 0.8–3 m up at 15–70° down on rough seabeds: within 1 mm on the baked grid (the exact
    /// cast), within 1 cm for the march (7 mm measured; its bracket can be 2 m long).
    #[test]
    fn terrain_hits_lie_on_the_surface() {
        let (mut hits, mut worst_cast, mut worst_march) = (0, 0.0f32, 0.0f32);
        for seed in 0..20u64 {
            let t = rough_terrain(seed);
            for k in 0..100 {
                let (yaw, pitch) = (k as f32 * 0.61, -(15.0 + 0.55 * k as f32).to_radians());
                let o = v3(0.0, t.height(0.0, 0.0) + 0.8 + 0.022 * k as f32, 0.0);
                let d = v3(
                    yaw.sin() * pitch.cos(),
                    pitch.sin(),
                    yaw.cos() * pitch.cos(),
                );
                let ray = Ray { o, d };
                let off = |h: Hit| {
                    let p = ray.at(h.t);
                    (p.y - t.height(p.x, p.z)).abs()
                };
                if let Some(h) = t.intersect(&ray, 25.0) {
                    worst_cast = worst_cast.max(off(h));
                    hits += 1;
                }
                if let Some(h) = t.intersect_marched(&ray, 25.0) {
                    worst_march = worst_march.max(off(h));
                }
            }
        }
        assert!(hits > 1900, "only {hits} of 2000 rays hit");
        assert!(
            worst_cast < 1e-3,
            "a cast hit lies {worst_cast} m off the surface"
        );
        assert!(
            worst_march < 1e-2,
            "a marched hit lies {worst_march} m off the surface"
        );
    }

    /// An unbaked terrain at `base` of the waves `(direction angle, freq, amp, phase)`.
    fn terrain_of(base: f32, waves: &[(f32, f32, f32, f32)]) -> Terrain {
        Terrain {
            base,
            waves: waves
                .iter()
                .map(|&(a, freq, amp, phase)| Wave {
                    dir: (a.cos(), a.sin()),
                    freq,
                    amp,
                    phase,
                })
                .collect(),
            material: Material::opaque(Texture::Solid(Vec3::default())),
            grid: None,
            steps: 12,
        }
    }

    proptest! {
        /// The four-waves-at-a-time heights of the bake are the one-by-one sums, bit for bit,
        /// for terrains of 1 to 9 waves.
        #[test]
        fn lane_heights_are_the_one_by_one_heights(
            waves in prop::collection::vec((0.0f32..6.3, 0.01f32..8.0, 0.0f32..3.0, 0.0f32..6.3), 1..10),
            x in -500.0f32..500.0, z in -500.0f32..500.0
        ) {
            let t = terrain_of(0.5, &waves);
            let lanes: Vec<WaveLanes> = t.waves.chunks(4).map(WaveLanes::new).collect();
            prop_assert_eq!(t.analytic_height_lanes(&lanes, x, z).to_bits(), t.analytic_height(x, z).to_bits());
        }

        /// The four-waves-at-a-time normal of a baked terrain is the one-by-one normal, bit for
        /// bit, for terrains of 1 to 9 waves (so with partly used lane groups).
        #[test]
        fn lane_normal_is_the_one_by_one_normal(
            waves in prop::collection::vec((0.0f32..6.3, 0.01f32..8.0, 0.0f32..3.0, 0.0f32..6.3), 1..10),
            x in -500.0f32..500.0, z in -500.0f32..500.0
        ) {
            let mut t = terrain_of(0.0, &waves);
            t.bake(0.0, 0.0, 10.0, 1.0);
            let (a, b) = (t.normal(x, z), t.normal_one_by_one(x, z));
            prop_assert_eq!([a.x, a.y, a.z].map(f32::to_bits), [b.x, b.y, b.z].map(f32::to_bits));
            // Four points side by side give each point's normal.
            let (xs, zs) = ([x, z, -x, 0.5 * x], [z, x, 0.3 * z, -z]);
            let four = t.normals4(xs, zs);
            for k in 0..4 {
                let (a, b) = (four[k], t.normal(xs[k], zs[k]));
                prop_assert_eq!([a.x, a.y, a.z].map(f32::to_bits), [b.x, b.y, b.z].map(f32::to_bits));
            }
        }
    }
}
