//! KITTI-like road scenes: a straight road with lane markings, sidewalks, box buildings, box cars,
//! trees and poles, seen from a car-mounted camera; `sparse` depth comes from a simulated
//! Velodyne HDL-64E.

use fathom_tensor::Rng;
use rayon::prelude::*;

use super::camera::{Camera, KITTI};
use super::geometry::{aabox, v3, yaw_box, Ray, Shape};
use super::lighting::Light;
use super::scene::{Material, Object, Scene};
use super::texture::Texture;
use super::{chance, color, int, map_tensor, tex_seed, uf};
use crate::sample::Sample;

/// Depth cap (KITTI's 80 m evaluation cap).
pub const MAX_DEPTH: f32 = 80.0;

/// A spinning multi-beam LiDAR.
#[derive(Clone, Copy, Debug)]
pub struct Lidar {
    /// Number of beams.
    pub beams: usize,
    /// Elevation of the top beam, degrees.
    pub top_deg: f32,
    /// Elevation of the bottom beam, degrees.
    pub bottom_deg: f32,
    /// Azimuth step between firings, degrees.
    pub azimuth_step_deg: f32,
    /// Mounting height above the road, metres.
    pub height: f32,
    /// Distance behind the camera along the heading, metres.
    pub behind: f32,
    /// Maximum range, metres.
    pub max_range: f32,
}

/// The HDL-64E of KITTI: 64 beams from +2° to −24.8°, mounted 1.73 m high, 0.27 m behind the
/// camera. The azimuth step is 0.17° (10 Hz spin); [`lidar_for`] widens it for smaller images.
pub const HDL64E: Lidar = Lidar {
    beams: 64,
    top_deg: 2.0,
    bottom_deg: -24.8,
    azimuth_step_deg: 0.17,
    height: 1.73,
    behind: 0.27,
    max_range: 120.0,
};

/// The HDL-64E with its azimuth step scaled so that an image of focal length `fx` pixels gets
/// about as many returns per pixel as KITTI at full resolution (fx ≈ 721.5, about 5 % of the
/// pixels). In a smaller image the 64 scan lines are closer together in pixels by the factor
/// `s = 721.5 / fx`, so the azimuth step grows by `s²` to keep the density per pixel — up to
/// 1° so that tiny images still get scan lines.
pub fn lidar_for(fx: f32) -> Lidar {
    let s = (KITTI.fx as f32 / fx.max(1.0)).max(1.0);
    Lidar {
        azimuth_step_deg: (HDL64E.azimuth_step_deg * s * s).min(1.0),
        ..HDL64E
    }
}

fn push(objects: &mut Vec<Object>, shape: Shape, tex: Texture) {
    objects.push(Object {
        shape,
        material: Material::opaque(tex),
    });
}

fn facade(rng: &mut Rng) -> Texture {
    let wall = color(rng, (0.05, 0.4), (0.35, 0.85));
    let glass = v3(0.12, 0.15, 0.2) * uf(rng, 0.6, 1.4);
    match rng.below(3) {
        0 => Texture::Tiles {
            a: glass,
            grout: wall,
            size: uf(rng, 1.5, 3.5),
            seed: tex_seed(rng),
        },
        1 => Texture::Stripes {
            a: wall,
            b: glass,
            axis: v3(0.0, 1.0, 0.0),
            period: uf(rng, 2.8, 3.5),
            duty: uf(rng, 0.3, 0.5),
        },
        _ => Texture::Noise {
            a: wall * 0.7,
            b: wall,
            scale: uf(rng, 0.5, 3.0),
            seed: tex_seed(rng),
        },
    }
}

/// Builds a random road scene for an `height × width` image.
pub fn scene(rng: &mut Rng, height: usize, width: usize) -> Scene {
    let k = KITTI.scaled(height, width);
    let lane = 3.5;
    let lanes = int(rng, 2, 4) as f32;
    let edge = lanes * lane * 0.5 + 0.3;
    let mut objects = Vec::new();
    push(
        &mut objects,
        Shape::Plane {
            n: v3(0.0, 1.0, 0.0),
            dist: 0.0,
        },
        Texture::Road {
            asphalt: v3(0.3, 0.3, 0.32) * uf(rng, 0.7, 1.2),
            edge,
            lane,
            phase: uf(rng, 0.0, 9.0),
            seed: tex_seed(rng),
        },
    );
    let z_end = 170.0;
    let pavement = Texture::Tiles {
        a: color(rng, (0.0, 0.2), (0.45, 0.7)),
        grout: v3(0.3, 0.3, 0.3),
        size: uf(rng, 0.4, 0.9),
        seed: tex_seed(rng),
    };
    for side in [-1.0f32, 1.0] {
        let walk = uf(rng, 1.5, 4.5);
        let (x0, x1) = (edge, edge + walk);
        let (lo, hi) = if side < 0.0 { (-x1, -x0) } else { (x0, x1) };
        // In 10 m pieces, so that each has tight screen bounds.
        let mut z = -10.0;
        while z < z_end {
            push(
                &mut objects,
                aabox(v3(lo, 0.0, z), v3(hi, 0.15, z + 10.0)),
                pavement,
            );
            z += 10.0;
        }
        // Buildings.
        let mut z = uf(rng, -12.0, 2.0);
        while z < z_end - 5.0 {
            let len = uf(rng, 6.0, 25.0);
            if chance(rng, 0.8) {
                let setback = uf(rng, 0.0, 6.0);
                let depth = uf(rng, 8.0, 15.0);
                let hgt = uf(rng, 4.0, 25.0);
                let xa = x1 + setback;
                let (lo, hi) = if side < 0.0 {
                    (-(xa + depth), -xa)
                } else {
                    (xa, xa + depth)
                };
                push(
                    &mut objects,
                    aabox(v3(lo, 0.0, z), v3(hi, hgt, z + len)),
                    facade(rng),
                );
            }
            z += len
                + if chance(rng, 0.3) {
                    uf(rng, 2.0, 10.0)
                } else {
                    0.3
                };
        }
        // Trees and poles on the sidewalk.
        let n_trees = int(rng, 0, 7);
        for _ in 0..n_trees {
            let base = v3(side * (x0 + walk * 0.5), 0.15, uf(rng, 3.0, 70.0));
            let trunk = uf(rng, 1.8, 3.2);
            push(
                &mut objects,
                Shape::Cylinder {
                    base,
                    r: uf(rng, 0.1, 0.2),
                    h: trunk,
                },
                Texture::Noise {
                    a: v3(0.2, 0.13, 0.08),
                    b: v3(0.35, 0.25, 0.15),
                    scale: 0.1,
                    seed: tex_seed(rng),
                },
            );
            let r = uf(rng, 1.0, 2.5);
            push(
                &mut objects,
                Shape::Ellipsoid {
                    c: base + v3(0.0, trunk + r * 0.7, 0.0),
                    r: v3(r, r * uf(rng, 0.8, 1.3), r),
                },
                Texture::Noise {
                    a: v3(0.08, 0.2, 0.05),
                    b: v3(0.25, 0.45, 0.12),
                    scale: uf(rng, 0.2, 0.5),
                    seed: tex_seed(rng),
                },
            );
        }
        for _ in 0..int(rng, 0, 3) {
            push(
                &mut objects,
                Shape::Cylinder {
                    base: v3(side * (x0 + 0.3), 0.15, uf(rng, 3.0, 60.0)),
                    r: 0.08,
                    h: uf(rng, 3.0, 7.0),
                },
                Texture::Solid(v3(0.45, 0.45, 0.47)),
            );
        }
    }
    // Cars: parked at the kerb or driving in a lane.
    let cam_lane = rng.below(lanes as u64) as f32;
    let cam_x = -edge + 0.3 + lane * (cam_lane + 0.5) + uf(rng, -0.4, 0.4);
    for _ in 0..int(rng, 2, 10) {
        let parked = chance(rng, 0.5);
        let x = if parked {
            if chance(rng, 0.5) {
                -edge + 1.2
            } else {
                edge - 1.2
            }
        } else {
            -edge + 0.3 + lane * (rng.below(lanes as u64) as f32 + 0.5) + uf(rng, -0.3, 0.3)
        };
        let z = uf(rng, 4.0, 75.0);
        if (x - cam_x).abs() < 1.5 && z < 7.0 {
            continue;
        }
        let (cw, ch, cl) = (uf(rng, 1.6, 2.0), uf(rng, 0.6, 0.9), uf(rng, 3.6, 4.8));
        let yaw = uf(rng, -0.08, 0.08);
        let paint = Texture::Solid(color(rng, (0.0, 0.9), (0.15, 0.9)));
        push(
            &mut objects,
            yaw_box(v3(x, 0.25, z), v3(cw, ch, cl), yaw),
            paint,
        );
        push(
            &mut objects,
            yaw_box(
                v3(x, 0.25 + ch, z - cl * 0.05),
                v3(cw * 0.9, uf(rng, 0.45, 0.65), cl * uf(rng, 0.45, 0.6)),
                yaw,
            ),
            Texture::Solid(v3(0.1, 0.12, 0.15)),
        );
        push(
            &mut objects,
            yaw_box(v3(x, 0.0, z), v3(cw * 0.95, 0.25, cl * 0.8), yaw),
            Texture::Solid(v3(0.05, 0.05, 0.05)),
        );
    }
    let cam_pos = v3(cam_x, uf(rng, 1.55, 1.75), 0.0);
    let camera = Camera::from_ypr(
        &k,
        cam_pos,
        uf(rng, -0.15, 0.15),
        uf(rng, -0.06, 0.03),
        uf(rng, -0.02, 0.02),
    );
    Scene {
        camera,
        objects,
        terrain: None,
        light: Light::sun_at(
            uf(rng, 0.3, 1.2),
            uf(rng, 0.0, std::f32::consts::TAU),
            v3(1.0, 0.95, 0.85) * uf(rng, 0.6, 0.9),
            v3(0.5, 0.55, 0.65) * uf(rng, 0.5, 0.8),
            true,
        ),
        sky_horizon: v3(0.75, 0.8, 0.85),
        sky_zenith: v3(0.35, 0.55, 0.85) * uf(rng, 0.8, 1.1),
        fog: Some(uf(rng, 200.0, 600.0)),
        max_depth: MAX_DEPTH,
        far: 200.0,
    }
}

/// Simulates `lidar` mounted on the car that carries the scene camera and projects its returns
/// into the image: `1×H×W` metres, nearest return per pixel, `0` elsewhere. Returns deeper than
/// `max_depth` are dropped.
pub fn lidar_scan(
    scene: &Scene,
    lidar: &Lidar,
    height: usize,
    width: usize,
    max_depth: f32,
) -> Vec<f32> {
    let cam = &scene.camera;
    let heading = v3(cam.fwd.x, 0.0, cam.fwd.z).normalize();
    let yaw = heading.x.atan2(heading.z);
    let origin = v3(cam.pos.x, lidar.height, cam.pos.z) - heading * lidar.behind;
    // Only azimuths that can land in the image (half field of view plus a margin).
    let half_fov = ((width as f32 * 0.5 + 2.0) / cam.fx).atan() + 0.05;
    let steps = (2.0 * half_fov.to_degrees() / lidar.azimuth_step_deg).ceil() as i32;
    let bottom_row_elev = -(((height as f32 - cam.cy) / cam.fy).atan()) - 0.1;
    let beams = lidar.beams.max(2);
    let returns: Vec<Vec<(usize, f32)>> = (0..beams)
        .into_par_iter()
        .map(|b| {
            let el_deg =
                lidar.top_deg + (lidar.bottom_deg - lidar.top_deg) * b as f32 / (beams - 1) as f32;
            let el = el_deg.to_radians();
            let mut out = Vec::new();
            if el + cam.fwd.y.asin() < bottom_row_elev - 0.1 {
                return out;
            }
            // Objects whose bounding sphere spans this beam's elevation (planes always).
            let cands: Vec<u32> = scene
                .objects
                .iter()
                .enumerate()
                .filter(|(_, o)| match o.shape.bound() {
                    None => true,
                    Some((c, r)) => {
                        let q = c - origin;
                        let dist = q.length();
                        if dist <= r {
                            return true;
                        }
                        let horiz = (q.x * q.x + q.z * q.z).sqrt();
                        let centre = q.y.atan2(horiz);
                        (centre - el).abs() <= (r / dist).asin() + 1e-3
                    }
                })
                .map(|(i, _)| i as u32)
                .collect();
            for s in 0..=steps {
                let az = yaw - half_fov + (s as f32 * lidar.azimuth_step_deg).to_radians();
                let d = v3(az.sin() * el.cos(), el.sin(), az.cos() * el.cos());
                let ray = Ray { o: origin, d };
                let Some((hit, _)) = scene.trace(&ray, lidar.max_range, Some(&cands), false) else {
                    continue;
                };
                let p = ray.at(hit.t);
                let Some((row, col, z)) = cam.project(p) else {
                    continue;
                };
                let (r, c) = (row.round(), col.round());
                if z > max_depth || r < 0.0 || c < 0.0 {
                    continue;
                }
                let (r, c) = (r as usize, c as usize);
                if r < height && c < width {
                    out.push((r * width + c, z));
                }
            }
            out
        })
        .collect();
    let mut sparse = vec![0.0f32; height * width];
    for beam in returns {
        for (i, z) in beam {
            if sparse[i] == 0.0 || z < sparse[i] {
                sparse[i] = z;
            }
        }
    }
    sparse
}

/// Renders one driving sample with simulated LiDAR `sparse` depth.
pub fn sample(rng: &mut Rng, name: String, height: usize, width: usize) -> Sample {
    let scene = scene(rng, height, width);
    let mut s = super::render_scene(name, &scene, height, width);
    let lidar = lidar_for(scene.camera.fx);
    let sparse = lidar_scan(&scene, &lidar, height, width, MAX_DEPTH);
    s.sparse = Some(map_tensor(sparse, 1, height, width));
    s
}
