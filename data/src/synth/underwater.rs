//! FLSea-like seabeds: a height-field floor of sand and weed with rocks (ellipsoids), coloured by
//! the revised underwater image formation model (Akkaynak and Treibitz, 2018),
//!
//! `I_c = J_c · exp(−β_D,c · r) + B∞_c · (1 − exp(−β_B,c · r))`,
//!
//! with the range `r` along each pixel's ray, red attenuated most, and a blue-green veiling light.
//! `sparse` holds UwDepth-style priors: a few hundred feature points with noisy depth.

use fathom_tensor::Rng;

use super::camera::{Camera, FLSEA};
use super::geometry::{v3, Shape, Vec3};
use super::lanes::exp4;
use super::lighting::Light;
use super::render::{render_frame, Frame};
use super::scene::{Material, Object, Scene};
use super::terrain::{Terrain, Wave};
use super::texture::Texture;
use super::{color, int, map_tensor, tex_seed, uf};
use crate::sample::Sample;

/// Depth cap, metres.
pub const MAX_DEPTH: f32 = 12.0;

/// Rays stop at this depth, metres (beyond it the water is practically the veiling light).
const FAR: f32 = 25.0;

/// Water optics of one scene.
#[derive(Clone, Copy, Debug)]
pub struct Water {
    /// Direct-signal attenuation β_D per metre (RGB).
    pub beta_d: Vec3,
    /// Backscatter coefficient β_B per metre (RGB).
    pub beta_b: Vec3,
    /// Veiling light B∞ (RGB).
    pub veil: Vec3,
}

impl Water {
    /// Random coastal-water optics: β_D ≈ [0.3–0.6, 0.06–0.15, 0.04–0.10], β_B a bit lower,
    /// blue-green veiling light.
    pub fn random(rng: &mut Rng) -> Water {
        let beta_d = v3(uf(rng, 0.3, 0.6), uf(rng, 0.06, 0.15), uf(rng, 0.04, 0.1));
        let beta_b = v3(
            beta_d.x * uf(rng, 0.6, 1.0),
            beta_d.y * uf(rng, 0.8, 1.6),
            beta_d.z * uf(rng, 0.8, 1.6),
        );
        let veil = v3(uf(rng, 0.02, 0.1), uf(rng, 0.25, 0.45), uf(rng, 0.3, 0.55));
        Water {
            beta_d,
            beta_b,
            veil,
        }
    }

    /// The observed colour of a surface of colour `j` at range `r` metres (`r = ∞`: veil).
    pub fn apply(&self, j: Vec3, r: f32) -> Vec3 {
        if !r.is_finite() {
            return self.veil;
        }
        let lanes = |b: Vec3| [-b.x * r, -b.y * r, -b.z * r, 0.0];
        let direct = exp4(lanes(self.beta_d));
        let back = exp4(lanes(self.beta_b));
        let ch = |j: f32, d: f32, b: f32, veil: f32| j * d + veil * (1.0 - b);
        v3(
            ch(j.x, direct[0], back[0], self.veil.x),
            ch(j.y, direct[1], back[1], self.veil.y),
            ch(j.z, direct[2], back[2], self.veil.z),
        )
    }
}

fn push(objects: &mut Vec<Object>, shape: Shape, tex: Texture) {
    objects.push(Object {
        shape,
        material: Material::opaque(tex),
    });
}

/// Builds a random seabed scene for an `height × width` image (without the water colour).
pub fn scene(rng: &mut Rng, height: usize, width: usize) -> Scene {
    let k = FLSEA.scaled(height, width);
    let mut waves = Vec::new();
    for i in 0..5 {
        let a = uf(rng, 0.0, std::f32::consts::TAU);
        let wl = if i < 2 {
            uf(rng, 6.0, 20.0)
        } else {
            uf(rng, 1.0, 5.0)
        };
        waves.push(Wave {
            dir: (a.cos(), a.sin()),
            freq: std::f32::consts::TAU / wl,
            amp: if i < 2 {
                uf(rng, 0.1, 0.5)
            } else {
                uf(rng, 0.02, 0.12)
            },
            phase: uf(rng, 0.0, std::f32::consts::TAU),
        });
    }
    let sand = color(rng, (0.2, 0.5), (0.55, 0.9));
    let terrain = Terrain {
        base: 0.0,
        waves,
        material: Material::opaque(Texture::Noise {
            a: sand * 0.55,
            b: sand,
            scale: uf(rng, 0.15, 0.6),
            seed: tex_seed(rng),
        }),
        steps: 12,
        grid: None,
    };
    let alt = uf(rng, 0.8, 3.0);
    let (x, z) = (uf(rng, -50.0, 50.0), uf(rng, -50.0, 50.0));
    let pos = v3(x, terrain.height(x, z) + alt, z);
    let mut terrain = terrain;
    let cell = terrain.min_wavelength() / 4.0;
    terrain.bake(x, z, FAR + 2.0, cell);
    let yaw = uf(rng, 0.0, std::f32::consts::TAU);
    let pitch = -uf(rng, 0.25, 1.2);
    let camera = Camera::from_ypr(&k, pos, yaw, pitch, uf(rng, -0.08, 0.08));
    // Rocks scattered in front of the camera.
    let mut objects = Vec::new();
    let fwd = v3(yaw.sin(), 0.0, yaw.cos());
    let side = v3(fwd.z, 0.0, -fwd.x);
    for _ in 0..int(rng, 6, 30) {
        let ahead = uf(rng, 0.5, 10.0);
        let across = uf(rng, -1.0, 1.0) * (1.0 + ahead * 0.8);
        let p = pos + fwd * ahead + side * across;
        let r = uf(rng, 0.15, 1.0);
        let rr = v3(
            r * uf(rng, 0.7, 1.4),
            r * uf(rng, 0.4, 0.9),
            r * uf(rng, 0.7, 1.4),
        );
        let g = terrain.height(p.x, p.z);
        let tex = Texture::Noise {
            a: color(rng, (0.0, 0.4), (0.1, 0.35)),
            b: color(rng, (0.0, 0.6), (0.35, 0.75)),
            scale: uf(rng, 0.05, 0.3),
            seed: tex_seed(rng),
        };
        push(
            &mut objects,
            Shape::Ellipsoid {
                c: v3(p.x, g + rr.y * uf(rng, 0.0, 0.5), p.z),
                r: rr,
            },
            tex,
        );
    }
    super::clear_camera(&mut objects, pos, 0.6);
    Scene {
        camera,
        objects,
        terrain: Some(terrain),
        light: Light::sun_at(
            uf(rng, 1.0, 1.5),
            uf(rng, 0.0, std::f32::consts::TAU),
            v3(0.9, 0.95, 1.0) * uf(rng, 0.6, 1.0),
            v3(0.5, 0.55, 0.6) * uf(rng, 0.4, 0.7),
            true,
        ),
        sky_horizon: v3(0.0, 0.0, 0.0),
        sky_zenith: v3(0.0, 0.0, 0.0),
        fog: None,
        max_depth: MAX_DEPTH,
        far: FAR,
    }
}

/// Applies `water` to every pixel of `frame` (open water gets the veiling light).
pub fn apply_water(frame: &mut Frame, water: &Water) {
    for (c, &r) in frame.color.iter_mut().zip(&frame.range) {
        *c = water.apply(*c, if r > 0.0 { r } else { f32::INFINITY });
    }
}

/// UwDepth-style sparse priors: `count` points among the valid pixels, preferring textured ones
/// (the most contrasted of `4 · count` uniform candidates), each with depth × (1 + 2 % noise).
pub fn feature_priors(
    rng: &mut Rng,
    rgb: &[f32],
    depth: &[f32],
    height: usize,
    width: usize,
    count: usize,
) -> Vec<f32> {
    let n = height * width;
    let mut sparse = vec![0.0f32; n];
    let valid: Vec<usize> = (0..n).filter(|&i| depth[i] > 0.0).collect();
    if valid.is_empty() || count == 0 {
        return sparse;
    }
    let lum = |i: usize| 0.3 * rgb[i] + 0.59 * rgb[n + i] + 0.11 * rgb[2 * n + i];
    let contrast = |i: usize| {
        let (r, c) = (i / width, i % width);
        let (r0, r1) = (r.saturating_sub(1), (r + 1).min(height - 1));
        let (c0, c1) = (c.saturating_sub(1), (c + 1).min(width - 1));
        (lum(r1 * width + c) - lum(r0 * width + c)).abs()
            + (lum(r * width + c1) - lum(r * width + c0)).abs()
    };
    let mut cands: Vec<(f32, usize)> = (0..4 * count)
        .map(|_| {
            let i = valid[rng.below(valid.len() as u64) as usize];
            (contrast(i), i)
        })
        .collect();
    cands.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    for &(_, i) in cands.iter().take(count) {
        let noise = 1.0 + 0.02 * rng.normal() as f32;
        sparse[i] = depth[i] * noise.clamp(0.9, 1.1);
    }
    sparse
}

/// Renders one underwater sample with feature-point `sparse` priors.
pub fn sample(rng: &mut Rng, name: String, height: usize, width: usize) -> Sample {
    let scene = scene(rng, height, width);
    let water = Water::random(rng);
    let mut frame = render_frame(&scene, height, width);
    apply_water(&mut frame, &water);
    let mut s = super::frame_sample(name, &frame, &scene);
    let count = int(rng, 100, 400) as usize;
    let sparse = feature_priors(rng, s.rgb.data(), s.depth.data(), height, width, count);
    s.sparse = Some(map_tensor(sparse, 1, height, width));
    s
}
