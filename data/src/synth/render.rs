//! The ray-caster: one primary ray per pixel (rows in parallel), Lambertian shading with optional
//! shadow rays, see-through shading for transparent objects, and the per-pixel outputs.

use rayon::prelude::*;

use super::culling::ShadowGrid;
use super::geometry::{Ray, Vec3};
use super::scene::{HitId, Material, PrimaryHit, Scene};
use super::texture4::color4;
use super::tiles::ScreenTiles;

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

impl Px {
    /// A pixel whose ray hit nothing: the sky along `ray`.
    fn sky(scene: &Scene, ray: &Ray) -> Px {
        Px {
            color: scene.sky(ray.d),
            depth: 0.0,
            range: 0.0,
            id: HitId::None,
            behind: 0.0,
        }
    }
}

/// `color` seen through the scene's fog (if any) from `range` metres away.
fn fogged(scene: &Scene, color: Vec3, range: f32) -> Vec3 {
    match scene.fog {
        Some(fog) => color.lerp(scene.sky_horizon, 1.0 - (-range / fog).exp()),
        None => color,
    }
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

/// Renders `scene` at `height × width`.
pub fn render_frame(scene: &Scene, height: usize, width: usize) -> Frame {
    let grid = scene.light.shadows.then(|| ShadowGrid::new(scene, 64));
    let grid = grid.as_ref();
    let tiles = ScreenTiles::new(scene, height, width);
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
                // Lanes past the row's end repeat its first ray and find nothing.
                let mut rays = [cam.ray(row as f32, col0 as f32); 4];
                let mut hits: [Option<PrimaryHit>; 4] = [None; 4];
                for k in 0..lanes {
                    let col = col0 + k;
                    if k > 0 {
                        rays[k] = cam.ray(row as f32, col as f32);
                    }
                    hits[k] = scene.trace_primary(&rays[k], scene.far, tiles.at(row, col));
                }
                let points: [Vec3; 4] =
                    std::array::from_fn(|k| hits[k].map_or(Vec3::default(), |h| rays[k].at(h.t)));
                let normals = hit_normals(scene, &points, &hits);
                let albedo = albedos(scene, &points, &hits, &normals);
                for k in 0..lanes {
                    let p = shade_pixel(
                        scene,
                        grid,
                        &rays[k],
                        hits[k],
                        (points[k], normals[k]),
                        albedo[k],
                    );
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

/// The normals of four primary hits at `points`: the objects' own, the terrain's found for the
/// four pixels at once ([`Terrain::normals4`](super::terrain::Terrain::normals4)); zero where
/// nothing was hit.
fn hit_normals(scene: &Scene, points: &[Vec3; 4], hits: &[Option<PrimaryHit>; 4]) -> [Vec3; 4] {
    let mut normals = [Vec3::default(); 4];
    let (mut xs, mut zs) = ([0.0f32; 4], [0.0f32; 4]);
    let mut on_terrain = 0u32;
    for k in 0..4 {
        if let Some(h) = hits[k] {
            match h.normal {
                Some(n) => normals[k] = n,
                None => {
                    (xs[k], zs[k]) = (points[k].x, points[k].z);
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

/// The texture colours of four primary hits at `points` on opaque surfaces (zero elsewhere):
/// four at a time ([`color4`]) when they all lie on the same surface, else one by one.
fn albedos(
    scene: &Scene,
    points: &[Vec3; 4],
    hits: &[Option<PrimaryHit>; 4],
    normals: &[Vec3; 4],
) -> [Vec3; 4] {
    let materials: [Option<&Material>; 4] = std::array::from_fn(|k| {
        hits[k]
            .and_then(|h| scene.material(h.id))
            .filter(|m| !m.transparent)
    });
    let mut out = [Vec3::default(); 4];
    let mut ids = (0..4)
        .filter(|&k| materials[k].is_some())
        .filter_map(|k| hits[k].map(|h| (k, h.id)));
    let Some((lead, first)) = ids.next() else {
        return out;
    };
    if ids.all(|(_, id)| id == first) {
        // Lanes without an opaque hit repeat the first one (their colours are not used).
        let pick = |k: usize| if materials[k].is_some() { k } else { lead };
        let colors = color4(
            &materials[lead].expect("the lead lane has a material").tex,
            std::array::from_fn(|k| points[pick(k)]),
            std::array::from_fn(|k| normals[pick(k)]),
        );
        for k in 0..4 {
            if materials[k].is_some() {
                out[k] = colors[k];
            }
        }
        return out;
    }
    for k in 0..4 {
        if let Some(m) = materials[k] {
            out[k] = m.tex.color(points[k], normals[k]);
        }
    }
    out
}

/// Colour and outputs of one pixel whose primary ray found `hit` (at point `p` with unit normal
/// `n` and, on an opaque surface, texture colour `albedo`).
fn shade_pixel(
    scene: &Scene,
    grid: Option<&ShadowGrid>,
    ray: &Ray,
    hit: Option<PrimaryHit>,
    (p, n): (Vec3, Vec3),
    albedo: Vec3,
) -> Px {
    let Some(PrimaryHit { t, id, .. }) = hit else {
        return Px::sky(scene, ray);
    };
    let range = t * ray.d.length();
    let transparent = scene.material(id).is_some_and(|m| m.transparent);
    let (color, behind) = if transparent {
        see_through(scene, grid, ray, p, n, id)
    } else {
        (lit(scene, grid, p, n, albedo), 0.0)
    };
    Px {
        color: fogged(scene, color, range),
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
    use crate::synth::{self, SceneKind};
    use fathom_tensor::Rng;

    /// One pixel the plain way: the nearest hit over every object and the terrain, its own
    /// normal and texture, then shading and fog.
    fn reference_pixel(scene: &Scene, grid: Option<&ShadowGrid>, ray: &Ray) -> Px {
        let Some((hit, id)) = scene.trace(ray, scene.far, None, false) else {
            return Px::sky(scene, ray);
        };
        let (p, range) = (ray.at(hit.t), hit.t * ray.d.length());
        let (color, behind) = if scene.material(id).is_some_and(|m| m.transparent) {
            see_through(scene, grid, ray, p, hit.n, id)
        } else {
            (surface(scene, grid, p, hit.n, id), 0.0)
        };
        Px {
            color: fogged(scene, color, range),
            depth: hit.t,
            range,
            id,
            behind,
        }
    }

    /// The renderer (screen tiles, four pixels at a time, batched normals and textures) gives
    /// the plain per-pixel render bit for bit, for every kind and for widths that leave 0–3
    /// pixels of a row for the last group.
    #[test]
    fn four_pixel_render_is_the_pixel_by_pixel_render() {
        let bits = |c: Vec3| [c.x, c.y, c.z].map(f32::to_bits);
        for (k, &kind) in SceneKind::ALL.iter().enumerate() {
            for (seed, w) in [1usize, 2, 3, 5, 7, 13].into_iter().enumerate() {
                let h = 9;
                let scene = synth::scene(kind, &mut Rng::seed(10 * k as u64 + seed as u64), h, w);
                let frame = render_frame(&scene, h, w);
                let grid = scene.light.shadows.then(|| ShadowGrid::new(&scene, 64));
                for row in 0..h {
                    for col in 0..w {
                        let ray = scene.camera.ray(row as f32, col as f32);
                        let want = reference_pixel(&scene, grid.as_ref(), &ray);
                        let i = row * w + col;
                        let at = format!("kind {k}, width {w}, pixel ({row}, {col})");
                        assert_eq!(bits(frame.color[i]), bits(want.color), "{at}: colour");
                        assert_eq!(
                            frame.depth[i].to_bits(),
                            want.depth.to_bits(),
                            "{at}: depth"
                        );
                        assert_eq!(
                            frame.range[i].to_bits(),
                            want.range.to_bits(),
                            "{at}: range"
                        );
                        assert_eq!(frame.id[i], want.id, "{at}: id");
                        assert_eq!(
                            frame.behind[i].to_bits(),
                            want.behind.to_bits(),
                            "{at}: behind"
                        );
                    }
                }
            }
        }
    }
}
