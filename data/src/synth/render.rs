//! The ray-caster: one primary ray per pixel (rows in parallel), Lambertian shading with optional
//! shadow rays, see-through shading for transparent objects, and the per-pixel outputs.

use rayon::prelude::*;

use super::culling::{Candidate, CandidateBlock, ShadowGrid};
use super::geometry::{Ray, Vec3, T_MIN};
use super::scene::{HitId, PrimaryHit, Scene};
use super::texture4::color4;

/// The raw output of rendering one scene, row-major `height × width`.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Image height.
    pub height: usize,
    /// Image width.
    pub width: usize,
    /// Linear RGB per pixel, before any kind-specific post-processing.
    pub color: Vec<Vec3>,
    /// Depth along the optical axis (metres) of the first surface, `0` where nothing was hit.
    /// Not capped: compare with [`Scene::max_depth`] for validity.
    pub depth: Vec<f32>,
    /// Distance along the ray (metres) to the first surface, `0` where nothing was hit.
    pub range: Vec<f32>,
    /// What each pixel's primary ray hit.
    pub id: Vec<HitId>,
    /// For pixels on a transparent object: depth of the surface seen through it (`0` if none).
    pub behind: Vec<f32>,
}

#[derive(Clone, Copy)]
struct Px {
    color: Vec3,
    depth: f32,
    range: f32,
    id: HitId,
    behind: f32,
}

/// Image-space bounds `(row0, row1, col0, col1)` (inclusive) of every object; unbounded objects
/// cover the whole image, objects entirely behind the near plane cover nothing.
///
/// A primary ray's parameter is camera depth and starts at `T_MIN`, so only the part of an
/// object's enclosing box in front of the plane `z = T_MIN / 2` can be hit: the box is clipped
/// to that plane (its corners in front plus the points where its edges cross the plane) and the
/// clipped corners are projected. Objects beside the camera then cover a band at the image
/// edge instead of the whole image.
fn screen_bounds(scene: &Scene, h: usize, w: usize) -> Vec<Option<(i32, i32, i32, i32)>> {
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
            let (r0, r1) = (
                (r0.floor() as i32 - 1).max(0),
                (r1.ceil() as i32 + 1).min(h as i32 - 1),
            );
            let (c0, c1) = (
                (c0.floor() as i32 - 1).max(0),
                (c1.ceil() as i32 + 1).min(w as i32 - 1),
            );
            (r0 <= r1 && c0 <= c1).then_some((r0, r1, c0, c1))
        })
        .collect()
}

/// Shaded colour of the first surface along `ray` (no transparency), or the sky.
fn shade_opaque(
    scene: &Scene,
    grid: Option<&ShadowGrid>,
    ray: &Ray,
    t_max: f32,
) -> (Vec3, Option<(f32, HitId)>) {
    match scene.trace(ray, t_max, None, true) {
        Some((hit, id)) => {
            let p = ray.at(hit.t);
            let color = surface(scene, grid, p, hit.n, id);
            (color, Some((hit.t, id)))
        }
        None => (scene.sky(ray.d), None),
    }
}

/// Lit colour of the surface `id` at `p` with normal `n`.
fn surface(scene: &Scene, grid: Option<&ShadowGrid>, p: Vec3, n: Vec3, id: HitId) -> Vec3 {
    let Some(m) = scene.material(id) else {
        return Vec3::default();
    };
    lit(scene, grid, p, n, m.tex.color(p, n))
}

/// Colour of a surface of colour `albedo` at `p` with normal `n` under the scene's light, in
/// the shadow of the casters in `grid` (if any).
fn lit(scene: &Scene, grid: Option<&ShadowGrid>, p: Vec3, n: Vec3, albedo: Vec3) -> Vec3 {
    let light = &scene.light;
    let mut lit = 1.0;
    if let Some(grid) = grid {
        if n.dot(light.sun_dir) > 0.0 {
            let shadow = Ray {
                o: p + n * 2e-3,
                d: light.sun_dir,
            };
            if scene.occluded_towards_sun(grid, &shadow) {
                lit = 0.0;
            }
        }
    }
    light.lambert(albedo, n, lit)
}

/// Side of the square screen tiles objects are binned into, pixels.
const TILE: usize = 8;

/// Renders `scene` at `height × width`.
pub fn render_frame(scene: &Scene, height: usize, width: usize) -> Frame {
    let bounds = screen_bounds(scene, height, width);
    let grid = scene.light.shadows.then(|| ShadowGrid::new(scene, 64));
    let grid = grid.as_ref();
    // Bin objects into screen tiles by their projected bounds; each tile lists its candidates
    // nearest first (by the smallest camera depth any point of the object can have). Sorting
    // once and binning in that order leaves every tile's list sorted.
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
    let tiles: Vec<Vec<CandidateBlock>> = tiles.iter().map(|t| CandidateBlock::pack(t)).collect();
    let cam = &scene.camera;
    let n = height * width;
    let mut frame = Frame {
        height,
        width,
        color: vec![Vec3::default(); n],
        depth: vec![0.0; n],
        range: vec![0.0; n],
        id: vec![HitId::None; n],
        behind: vec![0.0; n],
    };
    // Each row's pixels are written straight into the frame's planes.
    let w = width.max(1);
    frame
        .color
        .par_chunks_mut(w)
        .zip(frame.depth.par_chunks_mut(w))
        .zip(frame.range.par_chunks_mut(w))
        .zip(frame.id.par_chunks_mut(w))
        .zip(frame.behind.par_chunks_mut(w))
        .enumerate()
        .for_each(|(row, ((((color, depth), range), id), behind))| {
            // Four pixels at a time: trace them, find their terrain normals together, shade.
            for col0 in (0..color.len()).step_by(4) {
                let lanes = (color.len() - col0).min(4);
                let mut rays = [cam.ray(row as f32, col0 as f32); 4];
                let mut hits: [Option<PrimaryHit>; 4] = [None; 4];
                for k in 0..lanes {
                    let col = col0 + k;
                    rays[k] = cam.ray(row as f32, col as f32);
                    let cands = &tiles[(row / TILE) * tx_n + col / TILE];
                    hits[k] = scene.trace_primary(&rays[k], scene.far, cands);
                }
                let normals = terrain_normals(scene, &rays, &hits);
                let albedo = albedos(scene, &rays, &hits, &normals);
                for k in 0..lanes {
                    let p = shade_pixel(scene, grid, &rays[k], hits[k], normals[k], albedo[k]);
                    let col = col0 + k;
                    color[col] = p.color;
                    depth[col] = p.depth;
                    range[col] = p.range;
                    id[col] = p.id;
                    behind[col] = p.behind;
                }
            }
        });
    frame
}

/// The normals of four primary hits: the objects' own, the terrain's found for the four
/// pixels at once ([`Terrain::normals4`](super::terrain::Terrain::normals4)); zero where
/// nothing was hit.
fn terrain_normals(scene: &Scene, rays: &[Ray; 4], hits: &[Option<PrimaryHit>; 4]) -> [Vec3; 4] {
    let mut normals = [Vec3::default(); 4];
    let (mut xs, mut zs) = ([0.0f32; 4], [0.0f32; 4]);
    let mut on_terrain = 0u32;
    for k in 0..4 {
        if let Some(h) = hits[k] {
            match h.normal {
                Some(n) => normals[k] = n,
                None => {
                    let p = rays[k].at(h.t);
                    (xs[k], zs[k]) = (p.x, p.z);
                    on_terrain |= 1 << k;
                }
            }
        }
    }
    if let (Some(terrain), true) = (&scene.terrain, on_terrain != 0) {
        let n = terrain.normals4(xs, zs);
        for k in 0..4 {
            if on_terrain >> k & 1 == 1 {
                normals[k] = n[k];
            }
        }
    }
    normals
}

/// The texture colours of four primary hits on opaque surfaces (zero elsewhere): four at a
/// time ([`color4`]) when they all lie on the same surface, else one by one.
fn albedos(
    scene: &Scene,
    rays: &[Ray; 4],
    hits: &[Option<PrimaryHit>; 4],
    normals: &[Vec3; 4],
) -> [Vec3; 4] {
    let mut points = [Vec3::default(); 4];
    let mut opaque = 0u32;
    let (mut same, mut first) = (true, None);
    for k in 0..4 {
        let Some(h) = hits[k] else { continue };
        if scene.material(h.id).is_some_and(|m| !m.transparent) {
            points[k] = rays[k].at(h.t);
            opaque |= 1 << k;
            same &= first.is_none_or(|f| f == h.id);
            first = first.or(Some(h.id));
        }
    }
    let mut out = [Vec3::default(); 4];
    let Some(id) = first else {
        return out;
    };
    if same {
        let Some(m) = scene.material(id) else {
            return out;
        };
        // Lanes without a hit repeat the first hit (their colours are not used).
        let lead = opaque.trailing_zeros() as usize;
        let (mut p, mut n) = ([points[lead]; 4], [normals[lead]; 4]);
        for k in 0..4 {
            if opaque >> k & 1 == 1 {
                (p[k], n[k]) = (points[k], normals[k]);
            }
        }
        let colors = color4(&m.tex, p, n);
        for k in 0..4 {
            if opaque >> k & 1 == 1 {
                out[k] = colors[k];
            }
        }
        return out;
    }
    for k in 0..4 {
        if let (true, Some(h)) = (opaque >> k & 1 == 1, hits[k]) {
            if let Some(m) = scene.material(h.id) {
                out[k] = m.tex.color(points[k], normals[k]);
            }
        }
    }
    out
}

/// Colour and outputs of one pixel whose primary ray found `hit` (with unit normal `n` and, on
/// an opaque surface, texture colour `albedo`).
fn shade_pixel(
    scene: &Scene,
    grid: Option<&ShadowGrid>,
    ray: &Ray,
    hit: Option<PrimaryHit>,
    n: Vec3,
    albedo: Vec3,
) -> Px {
    let dlen = ray.d.length();
    let Some(PrimaryHit { t, id, .. }) = hit else {
        return Px {
            color: scene.sky(ray.d),
            depth: 0.0,
            range: 0.0,
            id: HitId::None,
            behind: 0.0,
        };
    };
    let p = ray.at(t);
    let range = t * dlen;
    let transparent = scene.material(id).is_some_and(|m| m.transparent);
    let mut behind = 0.0;
    let mut color = if transparent {
        let (c, b) = see_through(scene, grid, ray, p, n, id);
        behind = b;
        c
    } else {
        lit(scene, grid, p, n, albedo)
    };
    if let Some(fog) = scene.fog {
        let k = 1.0 - (-range / fog).exp();
        color = color.lerp(scene.sky_horizon, k);
    }
    Px {
        color,
        depth: t,
        range,
        id,
        behind,
    }
}

/// Glass-like look of a transparent surface at `p`: the scene behind, seen along a ray bent
/// towards the silhouette (a cheap stand-in for refraction), tinted, plus Fresnel reflection of
/// the ambient light and a sun highlight. Returns the colour and the depth of what is behind.
fn see_through(
    scene: &Scene,
    grid: Option<&ShadowGrid>,
    ray: &Ray,
    p: Vec3,
    n: Vec3,
    id: HitId,
) -> (Vec3, f32) {
    let d = ray.d.normalize();
    let cos = -n.dot(d);
    let tangential = n + d * cos;
    let bent = (d - tangential * 0.6).normalize();
    let (bg, hit) = shade_opaque(
        scene,
        grid,
        &Ray {
            o: p + d * 1e-3,
            d: bent,
        },
        scene.far,
    );
    let behind = match hit {
        Some((t, _)) => {
            let q = p + bent * t;
            (q - scene.camera.pos).dot(scene.camera.fwd)
        }
        None => 0.0,
    };
    let tint = scene
        .material(id)
        .map(|m| m.tex.color(p, n))
        .unwrap_or_default();
    let fresnel = 0.04 + 0.96 * (1.0 - cos.clamp(0.0, 1.0)).powi(5);
    let spec = scene.light.specular(d, n, 60.0);
    let color = bg.hadamard(tint) * (1.0 - fresnel)
        + scene.light.ambient * (fresnel * 1.2)
        + scene.light.sun * (spec * 0.9);
    (color, behind)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::camera::{Camera, NYU};
    use crate::synth::geometry::{v3, Shape};
    use crate::synth::scene::{Material, Object};
    use crate::synth::texture::Texture;
    use crate::synth::{aerial, driving, indoor, transparent, underwater};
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
        let kinds: [fn(&mut Rng, usize, usize) -> Scene; 5] = [
            indoor::scene,
            driving::scene,
            aerial::scene,
            underwater::scene,
            transparent::scene,
        ];
        let mut checked = 0;
        for (k, make) in kinds.iter().enumerate() {
            for seed in 0..3 {
                let scene = make(&mut Rng::seed(100 * k as u64 + seed), h, w);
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
