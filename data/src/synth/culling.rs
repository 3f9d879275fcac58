//! Culling structures of the renderer: the per-tile primary-ray candidates and the shadow-caster
//! grid, with the bounding-sphere test they share.

use super::geometry::{cell_index, v3, Ray, Vec3};
use super::scene::Scene;

/// True when the ray (direction squared length `dd`) certainly misses the sphere of centre `c`
/// and squared radius `r2` (never for `r2 = ∞`).
pub(crate) fn misses_sphere(ray: &Ray, dd: f32, c: Vec3, r2: f32) -> bool {
    let oc = c - ray.o;
    let along = oc.dot(ray.d);
    let oc2 = oc.dot(oc);
    (along < 0.0 && oc2 > r2) || oc2 - along * along / dd > r2
}

/// An object as a primary-ray candidate of a screen tile: its bounding sphere and nearest
/// camera depth next to its index. A tile's candidates are sorted by `near`, then packed into
/// [`CandidateBlock`]s, which the per-pixel loop reads.
#[derive(Clone, Copy, Debug)]
pub struct Candidate {
    /// Smallest camera depth any point of the object can have.
    pub near: f32,
    /// Centre of the bounding sphere.
    pub c: Vec3,
    /// Squared radius of the bounding sphere; `∞` for unbounded shapes (always tested).
    pub r2: f32,
    /// Index into [`Scene::objects`].
    pub index: u32,
}

/// Four [`Candidate`]s lane by lane, so their bounding spheres are tested side by side.
#[derive(Clone, Copy, Debug)]
pub struct CandidateBlock {
    /// [`Candidate::near`] per lane; `∞` in unused lanes.
    pub near: [f32; 4],
    /// Bounding-sphere centres, x per lane.
    pub cx: [f32; 4],
    /// Bounding-sphere centres, y per lane.
    pub cy: [f32; 4],
    /// Bounding-sphere centres, z per lane.
    pub cz: [f32; 4],
    /// Squared radii per lane.
    pub r2: [f32; 4],
    /// Object indices per lane.
    pub index: [u32; 4],
}

impl CandidateBlock {
    /// `cands` (in their order) in blocks of four; the last block's unused lanes have
    /// `near = ∞`, so a loop that stops at `near ≥ limit` stops there.
    pub fn pack(cands: &[Candidate]) -> Vec<CandidateBlock> {
        cands
            .chunks(4)
            .map(|c| {
                let lane = |f: &dyn Fn(&Candidate) -> f32, unused: f32| {
                    std::array::from_fn(|i| c.get(i).map_or(unused, f))
                };
                CandidateBlock {
                    near: lane(&|c| c.near, f32::INFINITY),
                    cx: lane(&|c| c.c.x, 0.0),
                    cy: lane(&|c| c.c.y, 0.0),
                    cz: lane(&|c| c.c.z, 0.0),
                    r2: lane(&|c| c.r2, 0.0),
                    index: std::array::from_fn(|i| c.get(i).map_or(0, |c| c.index)),
                }
            })
            .collect()
    }

    /// Bit `i` set when lane `i`'s nearest camera depth is below `limit`.
    #[inline]
    pub fn nearer_than(&self, limit: f32) -> u32 {
        (0..4).fold(0, |m, i| m | (((self.near[i] < limit) as u32) << i))
    }

    /// Bit `i` set when the ray (direction squared length `dd`) certainly misses lane `i`'s
    /// bounding sphere (`misses_sphere` per lane).
    #[inline]
    pub fn misses(&self, ray: &Ray, dd: f32) -> u32 {
        (0..4).fold(0, |m, i| {
            let c = v3(self.cx[i], self.cy[i], self.cz[i]);
            m | ((misses_sphere(ray, dd, c, self.r2[i]) as u32) << i)
        })
    }
}

/// A shadow caster of a [`ShadowGrid`] cell: bounding sphere and object index.
#[derive(Clone, Copy, Debug)]
pub struct Caster {
    /// Centre of the bounding sphere.
    pub c: Vec3,
    /// Squared radius of the bounding sphere.
    pub r2: f32,
    /// Index into [`Scene::objects`].
    pub index: u32,
}

/// Shadow casters binned on a grid in the plane perpendicular to the sun: a ray towards the sun
/// can only be blocked by objects whose bounding sphere covers its cell.
#[derive(Clone, Debug)]
pub struct ShadowGrid {
    u: Vec3,
    v: Vec3,
    u0: f32,
    v0: f32,
    cell: f32,
    nu: usize,
    /// `nu` and the number of cells along `v` as `f32`.
    nu_f: f32,
    nv_f: f32,
    cells: Vec<Vec<Caster>>,
    empty: Vec<Caster>,
}

impl ShadowGrid {
    /// Bins the bounded opaque objects of `scene` on a grid of at most `res × res` cells
    /// (`res` is clamped to 1..=2048).
    pub fn new(scene: &Scene, res: usize) -> ShadowGrid {
        let s = scene.light.sun_dir.normalize();
        let helper = if s.y.abs() < 0.9 {
            v3(0.0, 1.0, 0.0)
        } else {
            v3(1.0, 0.0, 0.0)
        };
        let u = s.cross(helper).normalize();
        let v = s.cross(u);
        let casters: Vec<(Caster, f32, f32, f32)> = scene
            .objects
            .iter()
            .enumerate()
            .filter(|(_, o)| !o.material.transparent)
            .filter_map(|(i, o)| {
                o.shape.bound().map(|(c, r)| {
                    let cast = Caster {
                        c,
                        r2: r * r,
                        index: i as u32,
                    };
                    (cast, c.dot(u), c.dot(v), r)
                })
            })
            .collect();
        let (mut u0, mut u1, mut v0, mut v1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
        for &(_, cu, cv, r) in &casters {
            u0 = u0.min(cu - r);
            u1 = u1.max(cu + r);
            v0 = v0.min(cv - r);
            v1 = v1.max(cv + r);
        }
        let res = res.clamp(1, 2048);
        let cell = ((u1 - u0).max(v1 - v0) / res as f32).max(1e-3);
        let (nu, nv) = if casters.is_empty() {
            (1, 1)
        } else {
            (
                (((u1 - u0) / cell).ceil() as usize).clamp(1, res),
                (((v1 - v0) / cell).ceil() as usize).clamp(1, res),
            )
        };
        let mut cells = vec![Vec::new(); nu * nv];
        for &(cast, cu, cv, r) in &casters {
            let a0 = (((cu - r - u0) / cell).floor() as isize).clamp(0, nu as isize - 1) as usize;
            let a1 = (((cu + r - u0) / cell).floor() as isize).clamp(0, nu as isize - 1) as usize;
            let b0 = (((cv - r - v0) / cell).floor() as isize).clamp(0, nv as isize - 1) as usize;
            let b1 = (((cv + r - v0) / cell).floor() as isize).clamp(0, nv as isize - 1) as usize;
            for b in b0..=b1 {
                for a in a0..=a1 {
                    cells[b * nu + a].push(cast);
                }
            }
        }
        ShadowGrid {
            u,
            v,
            u0,
            v0,
            cell,
            nu,
            nu_f: nu as f32,
            nv_f: nv as f32,
            cells,
            empty: Vec::new(),
        }
    }

    /// Casters whose shadow column contains point `p`.
    pub fn cell(&self, p: Vec3) -> &[Caster] {
        // Cell coordinates before flooring: `a < 0` exactly when `⌊a⌋ < 0`, `a ≥ nu` exactly
        // when `⌊a⌋ ≥ nu`, and for `a ≥ 0` truncation is the floor (no libm `floorf` call).
        let a = (p.dot(self.u) - self.u0) / self.cell;
        let b = (p.dot(self.v) - self.v0) / self.cell;
        if !(a >= 0.0 && b >= 0.0 && a < self.nu_f && b < self.nv_f) {
            return &self.empty;
        }
        &self.cells[cell_index(b) as usize * self.nu + cell_index(a) as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// A lane the block test rejects is really missed: the ray's half-line stays outside
        /// its sphere (checked in f64), and unbounded lanes are never rejected.
        #[test]
        fn a_rejected_lane_is_missed(
            lanes in prop::array::uniform4((-20.0f32..20.0, -20.0f32..20.0, -20.0f32..20.0, prop_oneof![0.01f32..30.0, Just(f32::INFINITY)])),
            o in prop::array::uniform3(-20.0f32..20.0),
            d in prop::array::uniform3(-1.0f32..1.0),
        ) {
            let block = CandidateBlock {
                near: [0.0; 4],
                cx: lanes.map(|l| l.0),
                cy: lanes.map(|l| l.1),
                cz: lanes.map(|l| l.2),
                r2: lanes.map(|l| l.3 * l.3),
                index: [0, 1, 2, 3],
            };
            let ray = Ray { o: v3(o[0], o[1], o[2]), d: v3(d[0], d[1], d[2] + 1.5) };
            let dd = ray.d.dot(ray.d);
            let m = block.misses(&ray, dd);
            for (i, l) in lanes.iter().enumerate() {
                if m >> i & 1 == 0 {
                    continue;
                }
                prop_assert!(l.3.is_finite(), "lane {i}: an unbounded lane was rejected");
                let (oc, dv) = (
                    [l.0 as f64 - o[0] as f64, l.1 as f64 - o[1] as f64, l.2 as f64 - o[2] as f64],
                    [ray.d.x as f64, ray.d.y as f64, ray.d.z as f64],
                );
                let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
                let t = (dot(oc, dv) / dot(dv, dv)).max(0.0);
                let gap = [oc[0] - t * dv[0], oc[1] - t * dv[1], oc[2] - t * dv[2]];
                let r2 = l.3 as f64 * l.3 as f64;
                prop_assert!(dot(gap, gap) >= r2 * (1.0 - 1e-4), "lane {i}: the ray enters the sphere");
            }
        }
    }
}
