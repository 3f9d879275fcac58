//! Screen tiles: every object's screen bounds, and per 8×8-pixel tile the objects a primary ray
//! there may hit, nearest first, packed four to a [`CandidateBlock`].

use super::culling::{Candidate, CandidateBlock};
use super::geometry::{Vec3, T_MIN};
use super::scene::Scene;

/// Side of the square screen tiles objects are binned into, pixels.
pub const TILE: usize = 8;

/// The primary-ray candidates of every screen tile.
#[derive(Clone, Debug)]
pub struct ScreenTiles {
    /// Tiles per row.
    tx_n: usize,
    /// Per tile (row-major), its candidates nearest first.
    blocks: Vec<Vec<CandidateBlock>>,
}

impl ScreenTiles {
    /// Bins the objects of `scene` into the tiles of a `height × width` image by their screen
    /// bounds ([`screen_bounds`]); each tile lists its candidates nearest first (by the
    /// smallest camera depth any point of the object can have).
    pub fn new(scene: &Scene, height: usize, width: usize) -> ScreenTiles {
        let bounds = screen_bounds(scene, height, width);
        // Sorting once and binning in that order leaves every tile's list sorted.
        let (ty_n, tx_n) = (height.div_ceil(TILE), width.div_ceil(TILE));
        let mut binned: Vec<(Candidate, (i32, i32, i32, i32))> = bounds
            .iter()
            .zip(&scene.objects)
            .enumerate()
            .filter_map(|(i, (b, o))| {
                let cand = match o.shape.bound() {
                    Some((c, r)) => Candidate {
                        near: (scene.camera.to_camera(c).z - r).max(0.0),
                        c,
                        r2: r * r,
                        index: i as u32,
                    },
                    None => Candidate {
                        near: 0.0,
                        c: Vec3::default(),
                        r2: f32::INFINITY,
                        index: i as u32,
                    },
                };
                b.map(|b| (cand, b))
            })
            .collect();
        binned.sort_by(|(a, _), (b, _)| a.near.total_cmp(&b.near).then(a.index.cmp(&b.index)));
        let mut tiles: Vec<Vec<Candidate>> = vec![Vec::new(); ty_n * tx_n];
        for &(cand, (r0, r1, c0, c1)) in &binned {
            for ty in r0 as usize / TILE..=r1 as usize / TILE {
                for tx in c0 as usize / TILE..=c1 as usize / TILE {
                    tiles[ty * tx_n + tx].push(cand);
                }
            }
        }
        ScreenTiles {
            tx_n,
            blocks: tiles.iter().map(|t| CandidateBlock::pack(t)).collect(),
        }
    }

    /// The candidates of the tile holding pixel `(row, col)`.
    pub fn at(&self, row: usize, col: usize) -> &[CandidateBlock] {
        &self.blocks[(row / TILE) * self.tx_n + col / TILE]
    }
}

/// Image-space bounds `(row0, row1, col0, col1)` (inclusive) of every object; unbounded objects
/// cover the whole image, objects entirely behind the near plane cover nothing.
///
/// A primary ray's parameter is camera depth and starts at `T_MIN`, so only the part of an
/// object's enclosing box in front of the plane `z = T_MIN / 2` can be hit: the box is clipped
/// to that plane (its corners in front plus the points where its edges cross the plane) and the
/// clipped corners are projected. Objects beside the camera then cover a band at the image
/// edge instead of the whole image.
pub fn screen_bounds(scene: &Scene, h: usize, w: usize) -> Vec<Option<(i32, i32, i32, i32)>> {
    let cam = &scene.camera;
    let near = T_MIN * 0.5;
    scene
        .objects
        .iter()
        .map(|o| {
            let Some(corners) = o.shape.corners() else {
                return Some((0, h as i32 - 1, 0, w as i32 - 1));
            };
            let q = corners.map(|p| cam.to_camera(p));
            let (mut r0, mut r1, mut c0, mut c1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
            let mut add = |p: Vec3| {
                let z = p.z.max(near);
                let row = cam.fy * p.y / z + cam.cy;
                let col = cam.fx * p.x / z + cam.cx;
                r0 = r0.min(row);
                r1 = r1.max(row);
                c0 = c0.min(col);
                c1 = c1.max(col);
            };
            for (k, &a) in q.iter().enumerate() {
                if a.z >= near {
                    add(a);
                }
                // The three edges from corner k to the corners differing in one bit.
                for bit in [1, 2, 4] {
                    let b = q[k | bit];
                    if k & bit == 0 && (a.z < near) != (b.z < near) {
                        add(a + (b - a) * ((near - a.z) / (b.z - a.z)));
                    }
                }
            }
            if r0 > r1 {
                return None; // nothing in front of the near plane
            }
            // One pixel of margin, clamped to the image in f32 (points next to the near plane
            // project far outside it).
            let (last_r, last_c) = ((h as f32 - 1.0).max(0.0), (w as f32 - 1.0).max(0.0));
            let (r0, r1) = ((r0.floor() - 1.0).max(0.0), (r1.ceil() + 1.0).min(last_r));
            let (c0, c1) = ((c0.floor() - 1.0).max(0.0), (c1.ceil() + 1.0).min(last_c));
            (r0 <= r1 && c0 <= c1).then_some((r0 as i32, r1 as i32, c0 as i32, c1 as i32))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::camera::{Camera, NYU};
    use crate::synth::geometry::{v3, Shape};
    use crate::synth::scene::{Material, Object};
    use crate::synth::texture::Texture;
    use crate::synth::{self, underwater, SceneKind};
    use fathom_tensor::Rng;

    /// For every object and pixel of `scene` at `h × w`: a pixel whose primary ray hits the
    /// object lies inside the object's screen bounds. Returns how many such pixels there are.
    fn check_bounds(scene: &Scene, h: usize, w: usize, what: &str) -> usize {
        let bounds = screen_bounds(scene, h, w);
        let mut checked = 0;
        for (o, b) in scene.objects.iter().zip(&bounds) {
            for row in 0..h {
                for col in 0..w {
                    let ray = scene.camera.ray(row as f32, col as f32);
                    if o.shape.intersect(&ray, f32::INFINITY).is_none() {
                        continue;
                    }
                    checked += 1;
                    let (r, c) = (row as i32, col as i32);
                    assert!(
                        b.is_some_and(|(r0, r1, c0, c1)| r0 <= r && r <= r1 && c0 <= c && c <= c1),
                        "{what}: pixel ({row}, {col}) sees {:?} outside its bounds {b:?}",
                        o.shape
                    );
                }
            }
        }
        checked
    }

    /// Every pixel whose primary ray hits an object lies inside that object's screen bounds
    /// (the culling may only drop objects a pixel cannot see), over scenes of every kind.
    #[test]
    fn screen_bounds_hold_every_pixel_that_sees_the_object() {
        let (h, w) = (36, 48);
        let mut checked = 0;
        for (k, &kind) in SceneKind::ALL.iter().enumerate() {
            for seed in 0..3 {
                let scene = synth::scene(kind, &mut Rng::seed(100 * k as u64 + seed), h, w);
                checked += check_bounds(&scene, h, w, &format!("kind {k} seed {seed}"));
            }
        }
        assert!(checked > 10_000, "only {checked} object pixels checked");
    }

    /// The same for objects crowded around the camera: beside it, behind it and cut by its
    /// near plane, where the bounds come from the clipped box.
    #[test]
    fn screen_bounds_hold_for_objects_cut_by_the_near_plane() {
        let (h, w) = (30, 40);
        let mut rng = Rng::seed(7);
        let mut u = |lo: f64, hi: f64| rng.uniform(lo, hi) as f32;
        let camera = Camera::from_ypr(&NYU.scaled(h, w), v3(0.0, 0.0, 0.0), 0.3, -0.2, 0.1);
        let mut checked = 0;
        for trial in 0..40 {
            let c = v3(u(-2.5, 2.5), u(-2.0, 2.0), u(-2.5, 2.5));
            let (yaw, tilt) = (u(0.0, 6.3), u(0.0, 1.6));
            let (sy, cy) = yaw.sin_cos();
            let (st, ct) = tilt.sin_cos();
            let (ex, ey, ez) = (v3(cy, 0.0, -sy), v3(0.0, 1.0, 0.0), v3(sy, 0.0, cy));
            let shape = match trial % 4 {
                0 | 1 => Shape::Box {
                    c,
                    axes: [ex * ct + ey * st, ey * ct - ex * st, ez],
                    half: v3(u(0.2, 2.0), u(0.2, 2.0), u(0.2, 2.0)),
                },
                2 => Shape::Ellipsoid {
                    c,
                    r: v3(u(0.2, 2.0), u(0.2, 2.0), u(0.2, 2.0)),
                },
                _ => Shape::Cylinder {
                    base: c,
                    r: u(0.1, 1.5),
                    h: u(0.2, 3.0),
                },
            };
            let scene = Scene {
                camera,
                objects: vec![Object {
                    shape,
                    material: Material::opaque(Texture::Solid(v3(0.5, 0.5, 0.5))),
                }],
                ..underwater::scene(&mut Rng::seed(1), h, w)
            };
            checked += check_bounds(&scene, h, w, &format!("trial {trial}"));
        }
        assert!(checked > 2_000, "only {checked} object pixels checked");
    }
}
