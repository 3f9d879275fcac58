//! A scene: camera, objects with materials, an optional height-field terrain, light and sky.

use super::camera::Camera;
use super::culling::{misses_sphere, CandidateBlock, ShadowGrid};
use super::geometry::{Hit, Ray, Shape, Vec3};
use super::lighting::Light;
use super::terrain::Terrain;
use super::texture::Texture;

/// How a surface looks.
#[derive(Clone, Copy, Debug)]
pub struct Material {
    /// Colour texture.
    pub tex: Texture,
    /// Transparent (glass-like): the renderer looks through it (TransCG objects).
    pub transparent: bool,
}

impl Material {
    /// An opaque material with texture `tex`.
    pub fn opaque(tex: Texture) -> Material {
        Material {
            tex,
            transparent: false,
        }
    }
}

/// A shape with a material.
#[derive(Clone, Copy, Debug)]
pub struct Object {
    /// Geometry.
    pub shape: Shape,
    /// Appearance.
    pub material: Material,
}

/// Everything the renderer needs.
#[derive(Clone, Debug)]
pub struct Scene {
    /// The camera.
    pub camera: Camera,
    /// Bounded and unbounded objects.
    pub objects: Vec<Object>,
    /// Optional terrain.
    pub terrain: Option<Terrain>,
    /// Lighting.
    pub light: Light,
    /// Sky colour at the horizon.
    pub sky_horizon: Vec3,
    /// Sky colour at the zenith.
    pub sky_zenith: Vec3,
    /// Distance (metres) over which colours fade towards the horizon colour, if any.
    pub fog: Option<f32>,
    /// Depths above this are invalid in the ground truth (the dataset's cap).
    pub max_depth: f32,
    /// Rays stop at this depth (geometry beyond is sky).
    pub far: f32,
}

/// The nearest hit of a primary ray ([`Scene::trace_primary`]).
#[derive(Clone, Copy, Debug)]
pub struct PrimaryHit {
    /// Ray parameter (camera depth) of the hit.
    pub t: f32,
    /// What was hit.
    pub id: HitId,
    /// Unit normal facing the ray for an object; `None` for the terrain, whose normal the
    /// caller finds ([`Terrain::normals4`]).
    pub normal: Option<Vec3>,
}

/// Identifies what a ray hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HitId {
    /// Nothing (sky / open water).
    None,
    /// The terrain.
    Terrain,
    /// Object `i` of [`Scene::objects`].
    Object(u32),
}

impl Scene {
    /// The material of what `id` names (`None` for the sky).
    pub fn material(&self, id: HitId) -> Option<&Material> {
        match id {
            HitId::None => None,
            HitId::Terrain => self.terrain.as_ref().map(|t| &t.material),
            HitId::Object(i) => self.objects.get(i as usize).map(|o| &o.material),
        }
    }

    /// Nearest hit over all objects (skipping transparent ones if asked) and the terrain. With
    /// `candidates`, only those object indices are tested (plus the terrain).
    pub fn trace(
        &self,
        ray: &Ray,
        t_max: f32,
        candidates: Option<&[u32]>,
        skip_transparent: bool,
    ) -> Option<(Hit, HitId)> {
        let mut best: Option<(Hit, HitId)> = None;
        let mut limit = t_max;
        let test = |i: u32, best: &mut Option<(Hit, HitId)>, limit: &mut f32| {
            let o = &self.objects[i as usize];
            if skip_transparent && o.material.transparent {
                return;
            }
            if let Some(h) = o.shape.intersect(ray, *limit) {
                *limit = h.t;
                *best = Some((h, HitId::Object(i)));
            }
        };
        match candidates {
            Some(list) => {
                let dd = ray.d.dot(ray.d);
                for &i in list {
                    if let Some((c, r)) = self.objects[i as usize].shape.bound() {
                        if misses_sphere(ray, dd, c, r * r) {
                            continue;
                        }
                    }
                    test(i, &mut best, &mut limit);
                }
            }
            None => {
                let dd = ray.d.dot(ray.d);
                for (i, o) in self.objects.iter().enumerate() {
                    if let Some((c, r)) = o.shape.bound() {
                        if misses_sphere(ray, dd, c, r * r) {
                            continue;
                        }
                    }
                    test(i as u32, &mut best, &mut limit);
                }
            }
        }
        if let Some(terrain) = &self.terrain {
            if let Some(h) = terrain.intersect(ray, limit) {
                best = Some((h, HitId::Terrain));
            }
        }
        best
    }

    /// Nearest hit of a primary camera ray (whose parameter is depth along the optical axis) over
    /// the candidate `blocks`, sorted by increasing
    /// [`Candidate::near`](super::culling::Candidate::near): the loop stops at the first object
    /// that cannot beat the best hit so far. A descending ray meets the terrain before it leaves
    /// the terrain's height slab through the bottom, so that exit bounds the loop from the start.
    /// (Casting the terrain first, to bound the objects by its hit, measured slower: its cast is
    /// cheapest when an object hit has already shortened the ray. Bounding the objects by a
    /// point found under the ground from the previous pixel's terrain hit did not help either:
    /// the objects tested lie in front of the ground.) A terrain hit comes without its normal,
    /// which the caller finds for four pixels at once ([`Terrain::normals4`]).
    pub fn trace_primary(
        &self,
        ray: &Ray,
        t_max: f32,
        blocks: &[CandidateBlock],
    ) -> Option<PrimaryHit> {
        let mut best: Option<PrimaryHit> = None;
        let mut limit = t_max;
        if let Some(terrain) = &self.terrain {
            if let Some(t) = terrain.floor_exit(ray) {
                limit = limit.min(t * (1.0 + 1e-4) + 1e-3);
            }
        }
        let dd = ray.d.dot(ray.d);
        'blocks: for block in blocks {
            // Lanes that may beat `limit` and whose sphere the ray may meet, in near order.
            let near = block.nearer_than(limit);
            let mut todo = near & !block.misses(ray, dd);
            while todo != 0 {
                let lane = todo.trailing_zeros() as usize;
                todo &= todo - 1;
                if block.near[lane] >= limit {
                    break 'blocks; // a hit shortened the ray past this and every later one
                }
                let index = block.index[lane];
                if let Some(h) = self.objects[index as usize].shape.intersect(ray, limit) {
                    limit = h.t;
                    best = Some(PrimaryHit {
                        t: h.t,
                        id: HitId::Object(index),
                        normal: Some(h.n),
                    });
                }
            }
            if near != 0b1111 {
                break; // sorted by near: every later candidate is at least as far
            }
        }
        if let Some(terrain) = &self.terrain {
            if let Some(t) = terrain.hit_t(ray, limit) {
                best = Some(PrimaryHit {
                    t,
                    id: HitId::Terrain,
                    normal: None,
                });
            }
        }
        best
    }

    /// True when a bounded opaque object blocks the ray before `t_max` (shadow rays; planes and
    /// the terrain do not cast shadows).
    pub fn occluded(&self, ray: &Ray, t_max: f32) -> bool {
        let dd = ray.d.dot(ray.d);
        for o in &self.objects {
            if self.blocks(o, ray, dd, t_max) {
                return true;
            }
        }
        false
    }

    /// Like [`Scene::occluded`] for a ray towards the sun, testing only the casters in the cell of
    /// `grid` the ray starts in.
    pub fn occluded_towards_sun(&self, grid: &ShadowGrid, ray: &Ray) -> bool {
        let dd = ray.d.dot(ray.d);
        grid.cell(ray.o).iter().any(|cast| {
            !misses_sphere(ray, dd, cast.c, cast.r2)
                && self.objects[cast.index as usize]
                    .shape
                    .intersect(ray, 1e4)
                    .is_some()
        })
    }

    fn blocks(&self, o: &Object, ray: &Ray, dd: f32, t_max: f32) -> bool {
        {
            if o.material.transparent {
                return false;
            }
            let Some((c, r)) = o.shape.bound() else {
                return false;
            };
            if misses_sphere(ray, dd, c, r * r) {
                return false;
            }
            o.shape.intersect(ray, t_max).is_some()
        }
    }

    /// Sky colour along direction `d`.
    pub fn sky(&self, d: Vec3) -> Vec3 {
        let e = (d.y / d.length()).clamp(0.0, 1.0);
        self.sky_horizon.lerp(self.sky_zenith, e.sqrt())
    }
}
