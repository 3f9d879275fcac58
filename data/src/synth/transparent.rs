//! TransCG-like tabletops: a table and a wall, opaque objects and transparent ones (spheres,
//! glasses, boxes) seen from above at arm's length. `depth` is the complete ground truth
//! (transparent surfaces included); `raw_depth` is what a RealSense D435 reports: on transparent
//! objects either nothing or the depth of what is behind, elsewhere the truth with small noise.

use fathom_tensor::Rng;

use super::camera::{Camera, TRANSCG};
use super::geometry::{v3, yaw_box, Shape};
use super::lighting::Light;
use super::render::render_frame;
use super::scene::{HitId, Material, Object, Scene};
use super::texture::Texture;
use super::{chance, color, int, map_tensor, tex_seed, uf};
use crate::sample::Sample;

/// Depth cap, metres (the D435's useful range at table scale).
pub const MAX_DEPTH: f32 = 2.0;

/// Relative standard deviation of the simulated sensor noise on opaque surfaces.
pub const RAW_NOISE: f32 = 0.004;

/// Builds a random tabletop scene for an `height × width` image.
pub fn scene(rng: &mut Rng, height: usize, width: usize) -> Scene {
    let k = TRANSCG.scaled(height, width);
    let mut objects = Vec::new();
    let table = match rng.below(3) {
        0 => Texture::Wood {
            a: color(rng, (0.3, 0.6), (0.5, 0.85)),
            b: v3(0.25, 0.15, 0.08),
            scale: uf(rng, 0.01, 0.03),
            seed: tex_seed(rng),
        },
        1 => Texture::Checker {
            a: color(rng, (0.0, 0.6), (0.4, 0.9)),
            b: color(rng, (0.0, 0.6), (0.2, 0.7)),
            size: uf(rng, 0.03, 0.1),
        },
        _ => Texture::Noise {
            a: color(rng, (0.1, 0.7), (0.2, 0.6)),
            b: color(rng, (0.1, 0.7), (0.5, 0.9)),
            scale: uf(rng, 0.01, 0.06),
            seed: tex_seed(rng),
        },
    };
    objects.push(Object {
        shape: Shape::Plane {
            n: v3(0.0, 1.0, 0.0),
            dist: 0.0,
        },
        material: Material::opaque(table),
    });
    let wall_z = uf(rng, 0.35, 0.8);
    objects.push(Object {
        shape: Shape::Plane {
            n: v3(0.0, 0.0, 1.0),
            dist: wall_z,
        },
        material: Material::opaque(Texture::Noise {
            a: color(rng, (0.0, 0.3), (0.4, 0.8)),
            b: color(rng, (0.0, 0.3), (0.6, 0.95)),
            scale: uf(rng, 0.05, 0.3),
            seed: tex_seed(rng),
        }),
    });
    let spot = |rng: &mut Rng| {
        v3(
            uf(rng, -0.25, 0.25),
            0.0,
            uf(rng, -0.2, (wall_z - 0.08).min(0.25)),
        )
    };
    for _ in 0..int(rng, 1, 4) {
        let p = spot(rng);
        let tex = Texture::Solid(color(rng, (0.3, 1.0), (0.2, 0.9)));
        let shape = match rng.below(3) {
            0 => yaw_box(
                p,
                v3(
                    uf(rng, 0.04, 0.15),
                    uf(rng, 0.03, 0.15),
                    uf(rng, 0.04, 0.12),
                ),
                uf(rng, -1.5, 1.5),
            ),
            1 => Shape::Cylinder {
                base: p,
                r: uf(rng, 0.02, 0.05),
                h: uf(rng, 0.05, 0.2),
            },
            _ => {
                let r = uf(rng, 0.02, 0.06);
                Shape::Sphere {
                    c: p + v3(0.0, r, 0.0),
                    r,
                }
            }
        };
        objects.push(Object {
            shape,
            material: Material::opaque(tex),
        });
    }
    for _ in 0..int(rng, 2, 5) {
        let p = spot(rng);
        let tint = v3(uf(rng, 0.8, 1.0), uf(rng, 0.85, 1.0), uf(rng, 0.85, 1.0));
        let shape = match rng.below(3) {
            0 => {
                let r = uf(rng, 0.025, 0.07);
                Shape::Sphere {
                    c: p + v3(0.0, r, 0.0),
                    r,
                }
            }
            1 => Shape::Cylinder {
                base: p,
                r: uf(rng, 0.025, 0.05),
                h: uf(rng, 0.08, 0.22),
            },
            _ => yaw_box(
                p,
                v3(uf(rng, 0.04, 0.1), uf(rng, 0.04, 0.12), uf(rng, 0.04, 0.1)),
                uf(rng, -1.5, 1.5),
            ),
        };
        objects.push(Object {
            shape,
            material: Material {
                tex: Texture::Solid(tint),
                transparent: true,
            },
        });
    }
    let dist = uf(rng, 0.45, 0.9);
    let elev = uf(rng, 0.5, 1.2);
    let az = uf(rng, -0.5, 0.5);
    let target = v3(uf(rng, -0.05, 0.05), 0.03, uf(rng, -0.05, 0.1));
    let pos = target
        + v3(
            az.sin() * elev.cos() * -dist,
            elev.sin() * dist,
            az.cos() * elev.cos() * -dist,
        );
    let camera = Camera::look_at(&k, pos, target, uf(rng, -0.05, 0.05));
    Scene {
        camera,
        objects,
        terrain: None,
        light: Light::sun_at(
            uf(rng, 0.8, 1.4),
            uf(rng, 0.0, std::f32::consts::TAU),
            v3(1.0, 0.97, 0.92) * uf(rng, 0.5, 0.8),
            v3(0.55, 0.55, 0.58) * uf(rng, 0.7, 1.0),
            true,
        ),
        sky_horizon: v3(0.0, 0.0, 0.0),
        sky_zenith: v3(0.0, 0.0, 0.0),
        fog: None,
        max_depth: MAX_DEPTH,
        far: 6.0,
    }
}

/// Renders one tabletop sample with `raw_depth` and `object_mask`.
pub fn sample(rng: &mut Rng, name: String, height: usize, width: usize) -> Sample {
    let scene = scene(rng, height, width);
    let frame = render_frame(&scene, height, width);
    let mut s = super::frame_sample(name, &frame, &scene);
    // Per transparent object: the sensor misses it (0) or sees through it (background depth).
    let see_through: Vec<bool> = scene.objects.iter().map(|_| chance(rng, 0.4)).collect();
    let n = height * width;
    let depth = s.depth.data();
    let mut raw = vec![0.0f32; n];
    let mut object = vec![0.0f32; n];
    for i in 0..n {
        let transparent = scene.material(frame.id[i]).is_some_and(|m| m.transparent);
        if transparent {
            object[i] = 1.0;
            let through = matches!(frame.id[i], HitId::Object(o) if see_through[o as usize]);
            let b = frame.behind[i];
            if through && b > 0.0 && b <= MAX_DEPTH && !chance(rng, 0.15) {
                raw[i] = quantise(b * (1.0 + RAW_NOISE * rng.normal() as f32));
            }
        } else if depth[i] > 0.0 {
            raw[i] = quantise(depth[i] * (1.0 + RAW_NOISE * rng.normal() as f32));
        }
    }
    s.raw_depth = Some(map_tensor(raw, 1, height, width));
    s.object_mask = Some(map_tensor(object, 1, height, width));
    s
}

/// Rounds to the D435's 1 mm depth unit.
fn quantise(d: f32) -> f32 {
    (d * 1000.0).round() / 1000.0
}
