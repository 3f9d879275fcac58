//! AirSim-like aerial views: a rolling height-field terrain with a road grid, houses (box bodies
//! with gable roofs made of a box turned 45° about its ridge) and trees, seen obliquely from a
//! drone 10–60 m above the ground.

use fathom_tensor::Rng;

use super::camera::{Camera, AIRSIM};
use super::geometry::{v3, Shape, Vec3};
use super::lighting::Light;
use super::scene::{Material, Object, Scene};
use super::terrain::{Terrain, Wave};
use super::texture::Texture;
use super::{chance, color, int, tex_seed, uf};
use crate::sample::Sample;

/// Depth cap, metres.
pub const MAX_DEPTH: f32 = 200.0;

fn push(objects: &mut Vec<Object>, shape: Shape, tex: Texture) {
    objects.push(Object {
        shape,
        material: Material::opaque(tex),
    });
}

/// A box centred at `c` with the given half extents, rotated by `yaw` about the vertical and
/// then `tilt` about its own z axis.
fn tilted_box(c: Vec3, half: Vec3, yaw: f32, tilt: f32) -> Shape {
    let (sy, cy) = yaw.sin_cos();
    let (st, ct) = tilt.sin_cos();
    let ex = v3(cy, 0.0, -sy);
    let ey = v3(0.0, 1.0, 0.0);
    let ez = v3(sy, 0.0, cy);
    Shape::Box {
        c,
        axes: [ex * ct + ey * st, ey * ct - ex * st, ez],
        half,
    }
}

/// Builds a random aerial scene for an `height × width` image.
pub fn scene(rng: &mut Rng, height: usize, width: usize) -> Scene {
    let k = AIRSIM.scaled(height, width);
    let mut waves = Vec::new();
    for _ in 0..4 {
        let a = uf(rng, 0.0, std::f32::consts::TAU);
        waves.push(Wave {
            dir: (a.cos(), a.sin()),
            freq: std::f32::consts::TAU / uf(rng, 60.0, 400.0),
            amp: uf(rng, 0.2, 1.5),
            phase: uf(rng, 0.0, std::f32::consts::TAU),
        });
    }
    let spacing = uf(rng, 40.0, 70.0);
    let road_w = uf(rng, 5.0, 9.0);
    let terrain = Terrain {
        base: 0.0,
        waves,
        material: Material::opaque(Texture::Roads {
            a: v3(0.2, 0.3, 0.12) * uf(rng, 0.7, 1.2),
            b: v3(0.4, 0.45, 0.25) * uf(rng, 0.7, 1.2),
            road: v3(0.35, 0.35, 0.37) * uf(rng, 0.7, 1.2),
            spacing,
            width: road_w,
            seed: tex_seed(rng),
        }),
        steps: 16,
        grid: None,
    };
    // Camera above a random point, looking obliquely down.
    let origin = v3(uf(rng, -500.0, 500.0), 0.0, uf(rng, -500.0, 500.0));
    let alt = uf(rng, 10.0, 60.0);
    let pos = v3(origin.x, terrain.height(origin.x, origin.z) + alt, origin.z);
    let mut terrain = terrain;
    let cell = terrain.min_wavelength() / 8.0;
    terrain.bake(origin.x, origin.z, 450.0, cell);
    let yaw = uf(rng, 0.0, std::f32::consts::TAU);
    let pitch = -uf(rng, 20.0f32.to_radians(), 60.0f32.to_radians());
    let camera = Camera::from_ypr(&k, pos, yaw, pitch, uf(rng, -0.05, 0.05));

    // Houses and trees in the blocks near the camera, kept only if in front of it.
    let mut objects = Vec::new();
    let reach = 180.0;
    let visible = |c: Vec3, r: f32| {
        let q = camera.to_camera(c);
        q.z > -r
            && q.z < MAX_DEPTH + r
            && (q.x.abs() - r) < q.z.max(0.0) * (width as f32 / camera.fx) * 0.6 + r
            && (q.y.abs() - r) < q.z.max(0.0) * (height as f32 / camera.fy) * 0.6 + r
    };
    let bx0 = ((pos.x - reach) / spacing).floor() as i32;
    let bz0 = ((pos.z - reach) / spacing).floor() as i32;
    let nb = (2.0 * reach / spacing).ceil() as i32;
    let density = uf(rng, 0.4, 1.0);
    for bi in bx0..=bx0 + nb {
        for bj in bz0..=bz0 + nb {
            let (x0, z0) = (bi as f32 * spacing + road_w, bj as f32 * spacing + road_w);
            let inner = spacing - road_w;
            let centre = v3(x0 + inner * 0.5, terrain.height(x0, z0), z0 + inner * 0.5);
            if !visible(centre, inner) {
                continue;
            }
            // Up to four houses per block, one per quadrant.
            for q in 0..4 {
                if !chance(rng, density as f64) {
                    continue;
                }
                let (qx, qz) = ((q & 1) as f32, (q >> 1) as f32);
                let cell = inner * 0.5;
                let (hw, hd) = (uf(rng, 3.0, cell * 0.35), uf(rng, 3.0, cell * 0.35));
                let cx = x0 + cell * (qx + 0.5) + uf(rng, -1.0, 1.0);
                let cz = z0 + cell * (qz + 0.5) + uf(rng, -1.0, 1.0);
                let ground = terrain.height(cx, cz) - 0.5;
                let hh = uf(rng, 3.0, 8.0);
                let yaw = if chance(rng, 0.7) {
                    0.0
                } else {
                    uf(rng, -0.5, 0.5)
                };
                let wall = Texture::Noise {
                    a: color(rng, (0.0, 0.3), (0.5, 0.9)) * 0.8,
                    b: color(rng, (0.0, 0.3), (0.6, 0.95)),
                    scale: 1.0,
                    seed: tex_seed(rng),
                };
                push(
                    &mut objects,
                    tilted_box(
                        v3(cx, ground + hh * 0.5, cz),
                        v3(hw, hh * 0.5, hd),
                        yaw,
                        0.0,
                    ),
                    wall,
                );
                let roof = Texture::Stripes {
                    a: color(rng, (0.3, 0.8), (0.25, 0.6)),
                    b: v3(0.15, 0.1, 0.08),
                    axis: v3(0.0, 1.0, 0.0),
                    period: 0.4,
                    duty: 0.15,
                };
                let half = (hw + 0.4) / std::f32::consts::SQRT_2;
                push(
                    &mut objects,
                    tilted_box(
                        v3(cx, ground + hh, cz),
                        v3(half, half, hd + 0.4),
                        yaw,
                        std::f32::consts::FRAC_PI_4,
                    ),
                    roof,
                );
            }
            // Trees along the block.
            for _ in 0..int(rng, 0, 5) {
                let tx = x0 + uf(rng, 1.0, inner - 1.0);
                let tz = z0 + uf(rng, 1.0, inner - 1.0);
                let g = terrain.height(tx, tz);
                let r = uf(rng, 1.5, 4.0);
                let trunk = uf(rng, 1.0, 3.0);
                push(
                    &mut objects,
                    Shape::Cylinder {
                        base: v3(tx, g - 0.3, tz),
                        r: 0.3,
                        h: trunk + 0.3,
                    },
                    Texture::Solid(v3(0.3, 0.2, 0.1)),
                );
                push(
                    &mut objects,
                    Shape::Ellipsoid {
                        c: v3(tx, g + trunk + r * 0.8, tz),
                        r: v3(r, r * uf(rng, 0.8, 1.4), r),
                    },
                    Texture::Noise {
                        a: v3(0.05, 0.18, 0.04),
                        b: v3(0.2, 0.4, 0.1),
                        scale: uf(rng, 0.5, 1.2),
                        seed: tex_seed(rng),
                    },
                );
            }
        }
    }
    super::clear_camera(&mut objects, pos, 4.0);
    Scene {
        camera,
        objects,
        terrain: Some(terrain),
        light: Light::sun_at(
            uf(rng, 0.4, 1.3),
            uf(rng, 0.0, std::f32::consts::TAU),
            v3(1.0, 0.95, 0.85) * uf(rng, 0.6, 0.9),
            v3(0.5, 0.55, 0.65) * uf(rng, 0.5, 0.8),
            true,
        ),
        sky_horizon: v3(0.78, 0.82, 0.88),
        sky_zenith: v3(0.35, 0.55, 0.85) * uf(rng, 0.8, 1.1),
        fog: Some(uf(rng, 300.0, 900.0)),
        max_depth: MAX_DEPTH,
        far: 400.0,
    }
}

/// Renders one aerial sample.
pub fn sample(rng: &mut Rng, name: String, height: usize, width: usize) -> Sample {
    let scene = scene(rng, height, width);
    super::render_scene(name, &scene, height, width)
}
