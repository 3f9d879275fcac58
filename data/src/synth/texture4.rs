//! Textures at four points at once (four pixels of a row that see the same surface): the same
//! operations per point as the one-point [`value_noise`](super::texture::value_noise),
//! [`fbm`](super::texture::fbm) and [`Texture::color`], so the same bits (tested against them).

use super::geometry::{v3, Vec3};
use super::texture::value_noise;
use super::texture::{roads_color, Texture};

/// [`Texture::color`] at four points with their unit normals. The noise-based textures of large
/// surfaces (`Noise`, `Roads`) are evaluated four points at a time, the rest point by point.
pub fn color4(tex: &Texture, p: [Vec3; 4], n: [Vec3; 4]) -> [Vec3; 4] {
    match *tex {
        Texture::Noise { a, b, scale, seed } => {
            let t = fbm4(p.map(|p| p * (1.0 / scale)), 2, seed);
            std::array::from_fn(|k| a.lerp(b, t[k]))
        }
        Texture::Roads {
            a,
            b,
            road,
            spacing,
            width,
            seed,
        } => {
            let grain = fbm4(p.map(|p| p * 0.08), 2, seed);
            let fine = value_noise4(p.map(|p| p * 0.9), seed ^ 77);
            std::array::from_fn(|k| {
                roads_color(p[k], (a, b, road), (spacing, width), grain[k], || fine[k])
            })
        }
        _ => std::array::from_fn(|k| tex.color(p[k], n[k])),
    }
}

/// [`fbm`](super::texture::fbm) at four points.
pub fn fbm4(p: [Vec3; 4], octaves: u32, seed: u32) -> [f32; 4] {
    let mut sum = [0.0f32; 4];
    let mut amp = 0.5;
    let mut norm = 0.0;
    let mut q = p;
    for o in 0..octaves {
        let v = value_noise4(q, seed.wrapping_add(o * 1013));
        for k in 0..4 {
            sum[k] += amp * v[k];
        }
        norm += amp;
        amp *= 0.5;
        q = q.map(|q| q * 2.03 + v3(1.7, 9.2, 3.1));
    }
    sum.map(|s| s / norm)
}

/// [`value_noise`](super::texture::value_noise) at four points.
pub fn value_noise4(p: [Vec3; 4], seed: u32) -> [f32; 4] {
    p.map(|p| value_noise(p, seed))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::texture::{fbm, value_noise};
    use proptest::prelude::*;

    fn bits(c: Vec3) -> [u32; 3] {
        [c.x, c.y, c.z].map(f32::to_bits)
    }

    fn point() -> impl Strategy<Value = Vec3> {
        prop::array::uniform3(-2.0e4f32..2.0e4).prop_map(|[x, y, z]| v3(x, y, z))
    }

    proptest! {
        /// Four points at once give each point's value noise and fBm, bit for bit.
        #[test]
        fn four_points_give_each_points_noise(p in prop::array::uniform4(point()), seed in any::<u32>()) {
            let (v, f) = (value_noise4(p, seed), fbm4(p, 2, seed));
            for k in 0..4 {
                prop_assert_eq!(v[k].to_bits(), value_noise(p[k], seed).to_bits());
                prop_assert_eq!(f[k].to_bits(), fbm(p[k], 2, seed).to_bits());
            }
        }

        /// `color4` gives each point's `Texture::color` for the batched textures (roads and
        /// ground points both) and the point-by-point ones.
        #[test]
        fn four_points_give_each_points_colour(
            p in prop::array::uniform4(prop::array::uniform3(-300.0f32..300.0).prop_map(|[x, y, z]| v3(x, 0.01 * y, z))),
            seed in any::<u32>(), which in 0usize..3
        ) {
            let tex = match which {
                0 => Texture::Noise { a: v3(0.1, 0.2, 0.3), b: v3(0.8, 0.6, 0.4), scale: 0.37, seed },
                1 => Texture::Roads {
                    a: v3(0.2, 0.3, 0.12), b: v3(0.4, 0.45, 0.25), road: v3(0.35, 0.35, 0.37),
                    spacing: 47.0, width: 7.0, seed,
                },
                _ => Texture::Checker { a: v3(1.0, 0.0, 0.0), b: v3(0.0, 0.0, 1.0), size: 0.7 },
            };
            let n = [v3(0.0, 1.0, 0.0); 4];
            let four = color4(&tex, p, n);
            for k in 0..4 {
                prop_assert_eq!(bits(four[k]), bits(tex.color(p[k], n[k])));
            }
        }
    }
}
