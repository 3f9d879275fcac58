//! NYU-like indoor rooms: floor, walls and ceiling planes, furniture boxes, tables, shelves,
//! chairs, lamps and wall decorations, seen from a hand-held height with random heading and tilt.

use fathom_tensor::Rng;

use super::camera::{Camera, NYU};
use super::geometry::{aabox, v3, yaw_box, Shape, Vec3};
use super::lighting::Light;
use super::scene::{Material, Object, Scene};
use super::texture::Texture;
use super::{chance, color, int, tex_seed, uf};
use crate::sample::Sample;

/// Depth cap (NYU's 10 m).
pub const MAX_DEPTH: f32 = 10.0;

fn floor_texture(rng: &mut Rng) -> Texture {
    match rng.below(3) {
        0 => Texture::Wood {
            a: color(rng, (0.3, 0.6), (0.5, 0.8)) * 0.9,
            b: v3(0.25, 0.15, 0.08),
            scale: uf(rng, 0.05, 0.12),
            seed: tex_seed(rng),
        },
        1 => Texture::Tiles {
            a: color(rng, (0.0, 0.3), (0.5, 0.9)),
            grout: v3(0.3, 0.3, 0.3),
            size: uf(rng, 0.3, 0.8),
            seed: tex_seed(rng),
        },
        _ => Texture::Noise {
            a: color(rng, (0.2, 0.6), (0.2, 0.5)),
            b: color(rng, (0.2, 0.6), (0.4, 0.7)),
            scale: uf(rng, 0.05, 0.3),
            seed: tex_seed(rng),
        },
    }
}

fn wall_texture(rng: &mut Rng) -> Texture {
    let base = color(rng, (0.0, 0.35), (0.55, 0.95));
    match rng.below(3) {
        0 => Texture::Stripes {
            a: base,
            b: base * 0.8,
            axis: if chance(rng, 0.5) {
                v3(1.0, 0.0, 0.0)
            } else {
                v3(0.0, 0.0, 1.0)
            },
            period: uf(rng, 0.1, 0.5),
            duty: 0.5,
        },
        1 => Texture::Gradient {
            a: base * 0.75,
            b: base,
            axis: v3(0.0, 1.0, 0.0),
            lo: 0.0,
            hi: 3.0,
        },
        _ => Texture::Noise {
            a: base * 0.85,
            b: base,
            scale: uf(rng, 0.2, 1.0),
            seed: tex_seed(rng),
        },
    }
}

fn furniture_texture(rng: &mut Rng) -> Texture {
    match rng.below(4) {
        0 => Texture::Wood {
            a: color(rng, (0.3, 0.7), (0.4, 0.8)),
            b: v3(0.2, 0.1, 0.05),
            scale: uf(rng, 0.03, 0.1),
            seed: tex_seed(rng),
        },
        1 => Texture::Checker {
            a: color(rng, (0.2, 0.8), (0.3, 0.9)),
            b: color(rng, (0.2, 0.8), (0.2, 0.7)),
            size: uf(rng, 0.05, 0.3),
        },
        2 => Texture::Noise {
            a: color(rng, (0.2, 0.9), (0.2, 0.6)),
            b: color(rng, (0.2, 0.9), (0.4, 0.9)),
            scale: uf(rng, 0.02, 0.2),
            seed: tex_seed(rng),
        },
        _ => Texture::Solid(color(rng, (0.1, 0.9), (0.2, 0.9))),
    }
}

fn push(objects: &mut Vec<Object>, shape: Shape, tex: Texture) {
    objects.push(Object {
        shape,
        material: Material::opaque(tex),
    });
}

/// Builds a random room scene for an `height × width` image.
pub fn scene(rng: &mut Rng, height: usize, width: usize) -> Scene {
    let k = NYU.scaled(height, width);
    let room_w = uf(rng, 3.0, 7.0);
    let room_d = uf(rng, 3.5, 8.5);
    let room_h = uf(rng, 2.4, 3.2);
    let (hx, d) = (room_w * 0.5, room_d);
    let mut objects = Vec::new();
    let wall = wall_texture(rng);
    let accent = if chance(rng, 0.4) {
        wall_texture(rng)
    } else {
        wall
    };
    let planes = [
        (v3(0.0, 1.0, 0.0), 0.0, floor_texture(rng)),
        (
            v3(0.0, 1.0, 0.0),
            room_h,
            Texture::Solid(color(rng, (0.0, 0.1), (0.75, 0.95))),
        ),
        (v3(1.0, 0.0, 0.0), -hx, wall),
        (v3(1.0, 0.0, 0.0), hx, accent),
        (v3(0.0, 0.0, 1.0), 0.0, wall),
        (v3(0.0, 0.0, 1.0), d, wall),
    ];
    for (n, dist, tex) in planes {
        push(&mut objects, Shape::Plane { n, dist }, tex);
    }
    // Camera near the z = 0 wall (sometimes mid-room), looking into the room.
    let cam_pos = v3(
        uf(rng, -hx + 0.4, hx - 0.4),
        uf(rng, 1.0, 1.8),
        uf(rng, 0.2, (0.45 * d).max(0.3)),
    );
    let yaw = uf(rng, -0.7, 0.7);
    let pitch = uf(rng, -0.5, 0.1);
    let roll = uf(rng, -0.05, 0.05);
    let camera = Camera::from_ypr(&k, cam_pos, yaw, pitch, roll);

    // Furniture on the floor, never on top of the camera.
    let n_items = int(rng, 4, 11);
    for _ in 0..n_items {
        let kind = rng.below(6);
        let mut pos = v3(0.0, 0.0, 0.0);
        for _ in 0..8 {
            pos = v3(uf(rng, -hx + 0.3, hx - 0.3), 0.0, uf(rng, 0.3, d - 0.3));
            let dx = pos.x - cam_pos.x;
            let dz = pos.z - cam_pos.z;
            if dx * dx + dz * dz > 1.0 {
                break;
            }
        }
        let yaw = if chance(rng, 0.6) {
            0.0
        } else {
            uf(rng, -1.5, 1.5)
        };
        let tex = furniture_texture(rng);
        match kind {
            0 | 1 => {
                // Cabinet, sofa, bed, box.
                let size = v3(uf(rng, 0.4, 2.0), uf(rng, 0.3, 1.2), uf(rng, 0.4, 1.6));
                push(&mut objects, yaw_box(pos, size, yaw), tex);
            }
            2 => {
                // Table: top and four legs.
                let (tw, td, th) = (uf(rng, 0.7, 1.6), uf(rng, 0.5, 1.0), uf(rng, 0.65, 0.8));
                let (s, c) = yaw.sin_cos();
                push(
                    &mut objects,
                    yaw_box(pos + v3(0.0, th - 0.04, 0.0), v3(tw, 0.04, td), yaw),
                    tex,
                );
                for (sx, sz) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                    let lx = sx * (tw * 0.5 - 0.05);
                    let lz = sz * (td * 0.5 - 0.05);
                    let foot = pos + v3(lx * c + lz * s, 0.0, -lx * s + lz * c);
                    push(
                        &mut objects,
                        yaw_box(foot, v3(0.05, th - 0.04, 0.05), yaw),
                        tex,
                    );
                }
            }
            3 => {
                // Shelf against the far or a side wall, with horizontal shelf stripes.
                let (sw, sh, sd) = (uf(rng, 0.6, 1.4), uf(rng, 1.2, 2.2), uf(rng, 0.25, 0.45));
                let foot = match rng.below(3) {
                    0 => v3(pos.x, 0.0, d - sd * 0.5),
                    1 => v3(-hx + sd * 0.5, 0.0, pos.z),
                    _ => v3(hx - sd * 0.5, 0.0, pos.z),
                };
                let yaw = if foot.z > d - sd {
                    0.0
                } else {
                    std::f32::consts::FRAC_PI_2
                };
                let shelf = Texture::Stripes {
                    a: color(rng, (0.1, 0.8), (0.2, 0.8)),
                    b: v3(0.1, 0.08, 0.06),
                    axis: v3(0.0, 1.0, 0.0),
                    period: uf(rng, 0.3, 0.45),
                    duty: 0.12,
                };
                push(&mut objects, yaw_box(foot, v3(sw, sh, sd), yaw), shelf);
            }
            4 => {
                // Chair: seat and back.
                let sz = uf(rng, 0.4, 0.55);
                let (s, c) = yaw.sin_cos();
                push(&mut objects, yaw_box(pos, v3(sz, 0.45, sz), yaw), tex);
                let back = pos + v3(-(sz * 0.45) * s, 0.45, -(sz * 0.45) * c);
                push(&mut objects, yaw_box(back, v3(sz, 0.45, 0.05), yaw), tex);
            }
            _ => {
                // Floor lamp: pole and shade ball.
                let lh = uf(rng, 1.2, 1.8);
                let metal = Texture::Solid(color(rng, (0.0, 0.2), (0.2, 0.7)));
                push(
                    &mut objects,
                    Shape::Cylinder {
                        base: pos,
                        r: 0.02,
                        h: lh,
                    },
                    metal,
                );
                push(
                    &mut objects,
                    Shape::Cylinder {
                        base: pos,
                        r: 0.15,
                        h: 0.03,
                    },
                    metal,
                );
                push(
                    &mut objects,
                    Shape::Sphere {
                        c: pos + v3(0.0, lh, 0.0),
                        r: uf(rng, 0.12, 0.25),
                    },
                    Texture::Solid(color(rng, (0.1, 0.4), (0.8, 1.0))),
                );
            }
        }
    }
    // Pictures, windows and doors: thin boxes on the walls.
    for _ in 0..int(rng, 1, 4) {
        let (w, h) = (uf(rng, 0.4, 1.5), uf(rng, 0.4, 1.4));
        let y = uf(rng, 0.3, (room_h - h - 0.1).max(0.4));
        let tex = if chance(rng, 0.5) {
            Texture::Noise {
                a: color(rng, (0.3, 1.0), (0.1, 0.5)),
                b: color(rng, (0.3, 1.0), (0.5, 1.0)),
                scale: uf(rng, 0.05, 0.3),
                seed: tex_seed(rng),
            }
        } else {
            Texture::Solid(color(rng, (0.0, 0.5), (0.3, 1.0)))
        };
        let shape = match rng.below(3) {
            0 => {
                let x = uf(rng, -hx + w * 0.5, (hx - w * 0.5).max(-hx + w * 0.5 + 0.01));
                aabox(
                    v3(x - w * 0.5, y, d - 0.04),
                    v3(x + w * 0.5, y + h, d + 0.01),
                )
            }
            1 => {
                let z = uf(rng, w * 0.5, (d - w * 0.5).max(w * 0.5 + 0.01));
                aabox(
                    v3(-hx - 0.01, y, z - w * 0.5),
                    v3(-hx + 0.04, y + h, z + w * 0.5),
                )
            }
            _ => {
                let z = uf(rng, w * 0.5, (d - w * 0.5).max(w * 0.5 + 0.01));
                aabox(
                    v3(hx - 0.04, y, z - w * 0.5),
                    v3(hx + 0.01, y + h, z + w * 0.5),
                )
            }
        };
        push(&mut objects, shape, tex);
    }

    let warm: Vec3 = v3(1.0, 0.93, 0.8);
    Scene {
        camera,
        objects,
        terrain: None,
        light: Light::sun_at(
            uf(rng, 0.5, 1.3),
            uf(rng, 0.0, std::f32::consts::TAU),
            warm * uf(rng, 0.35, 0.7),
            v3(0.55, 0.55, 0.58) * uf(rng, 0.7, 1.1),
            true,
        ),
        sky_horizon: v3(0.0, 0.0, 0.0),
        sky_zenith: v3(0.0, 0.0, 0.0),
        fog: None,
        max_depth: MAX_DEPTH,
        far: 30.0,
    }
}

/// Renders one indoor sample.
pub fn sample(rng: &mut Rng, name: String, height: usize, width: usize) -> Sample {
    let scene = scene(rng, height, width);
    super::render_scene(name, &scene, height, width)
}
