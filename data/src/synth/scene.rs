//! A scene: camera, objects with materials, an optional height-field terrain, light and sky.

use super::camera::Camera;
use super::geometry::{fast_cos, fast_sin, floor_f32, v3, Hit, Ray, Shape, Vec3, T_MIN};
use super::lanes::fast_sin4;
use super::lighting::Light;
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

/// One sinusoidal component of a terrain: `amp · sin(freq · (dir · (x, z)) + phase)`.
#[derive(Clone, Copy, Debug)]
pub struct Wave {
    /// Unit direction in the ground plane (x, z).
    pub dir: (f32, f32),
    /// Angular frequency, radians per metre.
    pub freq: f32,
    /// Amplitude, metres.
    pub amp: f32,
    /// Phase, radians.
    pub phase: f32,
}

/// A height-field terrain `y = base + Σ waves` (plus small bumps), ray-marched.
#[derive(Clone, Debug)]
pub struct Terrain {
    /// Mean height, metres.
    pub base: f32,
    /// Sinusoidal components.
    pub waves: Vec<Wave>,
    /// Ground texture.
    pub material: Material,
    /// Heights baked on a grid (see [`Terrain::bake`]); where present, the surface is the
    /// bilinear interpolation of the grid. The bake also caches the waves' parameters: bake
    /// again after changing `waves`.
    pub grid: Option<HeightGrid>,
    /// Most march steps through the terrain's height slab (fewer when the ray crosses the slab
    /// over less than a few wavelengths).
    pub steps: u32,
}

impl Terrain {
    /// Largest deviation from `base`.
    pub fn amplitude(&self) -> f32 {
        self.waves.iter().map(|w| w.amp.abs()).sum()
    }

    /// Bakes the heights on a grid of spacing `cell` metres over the square of half side `half`
    /// around `(x, z)`. Inside it the surface becomes the bilinear interpolation of the grid
    /// (much cheaper to ray-march than the sum of sines); outside it stays analytic.
    pub fn bake(&mut self, x: f32, z: f32, half: f32, cell: f32) {
        let cell = cell.max(1e-3);
        let n = ((2.0 * half / cell).ceil() as usize + 1).clamp(2, 2048);
        let (x0, z0) = (x - half, z - half);
        let lanes: Vec<WaveLanes> = self.waves.chunks(4).map(WaveLanes::new).collect();
        let mut h = Vec::with_capacity(n * n);
        for j in 0..n as u32 {
            for i in 0..n as u32 {
                let (px, pz) = (x0 + i as f32 * cell, z0 + j as f32 * cell);
                h.push(self.analytic_height_lanes(&lanes, px, pz));
            }
        }
        self.grid = Some(HeightGrid {
            x0,
            z0,
            inv_cell: 1.0 / cell,
            n,
            last: (n - 1) as f32,
            h,
            amplitude: self.amplitude(),
            min_wavelength: self.min_wavelength(),
            wave_lanes: lanes,
        });
    }

    /// Height at ground point `(x, z)` (baked grid where present).
    pub fn height(&self, x: f32, z: f32) -> f32 {
        self.height_on(self.grid.as_ref(), x, z)
    }

    /// [`Terrain::height`] with the grid looked up once by the caller, inlined into the march.
    #[inline(always)]
    fn height_on(&self, grid: Option<&HeightGrid>, x: f32, z: f32) -> f32 {
        if let Some(g) = grid {
            if let Some((k, fu, fv)) = g.locate(x, z) {
                let (h00, h10, h01, h11) = (g.h[k], g.h[k + 1], g.h[k + g.n], g.h[k + g.n + 1]);
                let a = h00 + (h10 - h00) * fu;
                let b = h01 + (h11 - h01) * fu;
                return a + (b - a) * fv;
            }
        }
        self.analytic_height(x, z)
    }

    /// [`Terrain::analytic_height`] four waves at a time (the same bits).
    fn analytic_height_lanes(&self, lanes: &[WaveLanes], x: f32, z: f32) -> f32 {
        let mut h = self.base;
        for l in lanes {
            let arg: [f32; 4] =
                std::array::from_fn(|i| l.freq[i] * (l.dx[i] * x + l.dz[i] * z) + l.phase[i]);
            let sin = fast_sin4(arg);
            for (amp, sin) in l.amp.iter().zip(sin).take(l.len) {
                h += amp * sin;
            }
        }
        h
    }

    /// Height of the sum of sines at `(x, z)`.
    pub fn analytic_height(&self, x: f32, z: f32) -> f32 {
        let mut h = self.base;
        for w in &self.waves {
            h += w.amp * fast_sin(w.freq * (w.dir.0 * x + w.dir.1 * z) + w.phase);
        }
        h
    }

    /// Unit upward normal at `(x, z)`: the analytic gradient of the sum of sines, four waves
    /// at a time where the terrain is baked (the same bits as [`Terrain::normal_one_by_one`]).
    pub fn normal(&self, x: f32, z: f32) -> Vec3 {
        let Some(g) = &self.grid else {
            return self.normal_one_by_one(x, z);
        };
        let (mut gx, mut gz) = (0.0f32, 0.0f32);
        for l in &g.wave_lanes {
            let arg: [f32; 4] = std::array::from_fn(|i| {
                l.freq[i] * (l.dx[i] * x + l.dz[i] * z) + l.phase[i] + std::f32::consts::FRAC_PI_2
            });
            let cos = fast_sin4(arg);
            for (((cos, amp_freq), dx), dz) in cos
                .iter()
                .zip(&l.amp_freq)
                .zip(&l.dx)
                .zip(&l.dz)
                .take(l.len)
            {
                let c = amp_freq * cos;
                gx += c * dx;
                gz += c * dz;
            }
        }
        v3(-gx, 1.0, -gz).normalize()
    }

    /// [`Terrain::normal`] one wave at a time.
    pub fn normal_one_by_one(&self, x: f32, z: f32) -> Vec3 {
        let (mut gx, mut gz) = (0.0, 0.0);
        for w in &self.waves {
            let c = w.amp * w.freq * fast_cos(w.freq * (w.dir.0 * x + w.dir.1 * z) + w.phase);
            gx += c * w.dir.0;
            gz += c * w.dir.1;
        }
        v3(-gx, 1.0, -gz).normalize()
    }

    /// Shortest wavelength of the components, metres.
    pub fn min_wavelength(&self) -> f32 {
        self.waves
            .iter()
            .map(|w| std::f32::consts::TAU / w.freq.abs().max(1e-6))
            .fold(f32::INFINITY, f32::min)
    }

    /// [`Terrain::amplitude`] and [`Terrain::min_wavelength`], cached in the baked grid.
    fn slab(&self) -> (f32, f32) {
        match &self.grid {
            Some(g) => (g.amplitude, g.min_wavelength),
            None => (self.amplitude(), self.min_wavelength()),
        }
    }

    /// Where a descending ray passes below the lowest point of the terrain (`None` for a ray that
    /// does not descend): the ray has met the surface by then.
    pub fn floor_exit(&self, ray: &Ray) -> Option<f32> {
        if ray.d.y >= -1e-9 {
            return None;
        }
        let (amp, _) = self.slab();
        let t = (self.base - amp - ray.o.y) / ray.d.y;
        (t > 0.0).then_some(t)
    }

    /// Nearest hit with `t < t_max`: march through the slab `base ± amplitude` in steps of at
    /// most half the shortest wavelength (at most `steps` steps), then refine the
    /// crossing by bisection and a final linear interpolation. (Two Illinois regula-falsi steps
    /// instead of three bisections save a lookup but land up to 3.5 cm off the surface, against
    /// 7 mm: see `terrain_hits_lie_on_the_surface`.)
    pub fn intersect(&self, ray: &Ray, t_max: f32) -> Option<Hit> {
        let (amp, min_wavelength) = self.slab();
        let (lo, hi) = (self.base - amp, self.base + amp);
        let grid = self.grid.as_ref();
        let f = |t: f32| {
            let p = ray.at(t);
            p.y - self.height_on(grid, p.x, p.z)
        };
        // Parameter range inside the slab.
        let (mut t0, mut t1) = if ray.d.y.abs() < 1e-9 {
            if ray.o.y < lo || ray.o.y > hi {
                return None;
            }
            (T_MIN, t_max)
        } else {
            let ta = (hi - ray.o.y) / ray.d.y;
            let tb = (lo - ray.o.y) / ray.d.y;
            (ta.min(tb), ta.max(tb))
        };
        t0 = t0.max(T_MIN);
        t1 = t1.min(t_max);
        if t0 >= t1 {
            return None;
        }
        let mut a = t0;
        let mut fa = f(a);
        if fa < 0.0 {
            return None; // starts below ground
        }
        let horiz = (ray.d.x * ray.d.x + ray.d.z * ray.d.z).sqrt() * (t1 - t0);
        let wanted = -floor_f32(-(horiz / (min_wavelength / 2.0))); // ⌈·⌉ without libm's ceilf
        let steps = (wanted.min(self.steps as f32) as u32).max(4);
        let dt = (t1 - t0) / steps as f32;
        for i in 1..=steps {
            let b = t0 + dt * i as f32;
            let fb = f(b);
            if fb <= 0.0 {
                let (mut l, mut r, mut fl, mut fr) = (a, b, fa, fb);
                for _ in 0..3 {
                    let m = 0.5 * (l + r);
                    let fm = f(m);
                    if fm > 0.0 {
                        l = m;
                        fl = fm;
                    } else {
                        r = m;
                        fr = fm;
                    }
                }
                let t = l + (r - l) * (fl / (fl - fr).max(1e-12));
                let p = ray.at(t);
                return Some(Hit {
                    t,
                    n: self.normal(p.x, p.z),
                });
            }
            a = b;
            fa = fb;
        }
        None
    }
}

/// Terrain heights sampled on a square grid.
#[derive(Clone, Debug)]
pub struct HeightGrid {
    x0: f32,
    z0: f32,
    inv_cell: f32,
    n: usize,
    /// `n − 1` as `f32` (the bound of the cell coordinates; `usize → f32` is not free).
    last: f32,
    h: Vec<f32>,
    /// [`Terrain::amplitude`] when baked (the march needs it per ray).
    amplitude: f32,
    /// [`Terrain::min_wavelength`] when baked.
    min_wavelength: f32,
    /// The waves in groups of four, for [`Terrain::normal`].
    wave_lanes: Vec<WaveLanes>,
}

/// Up to four [`Wave`]s laid out lane by lane (unused lanes are zero).
#[derive(Clone, Debug)]
struct WaveLanes {
    freq: [f32; 4],
    dx: [f32; 4],
    dz: [f32; 4],
    phase: [f32; 4],
    amp: [f32; 4],
    /// `amp · freq`, the gradient's factor.
    amp_freq: [f32; 4],
    /// Lanes in use.
    len: usize,
}

impl WaveLanes {
    fn new(waves: &[Wave]) -> WaveLanes {
        let lane = |f: &dyn Fn(&Wave) -> f32| std::array::from_fn(|i| waves.get(i).map_or(0.0, f));
        WaveLanes {
            freq: lane(&|w| w.freq),
            dx: lane(&|w| w.dir.0),
            dz: lane(&|w| w.dir.1),
            phase: lane(&|w| w.phase),
            amp: lane(&|w| w.amp),
            amp_freq: lane(&|w| w.amp * w.freq),
            len: waves.len().min(4),
        }
    }
}

impl HeightGrid {
    /// The cell containing ground point `(x, z)`: index of its lower corner in `h` and the
    /// position inside it, `None` off the grid.
    #[inline(always)]
    fn locate(&self, x: f32, z: f32) -> Option<(usize, f32, f32)> {
        let u = (x - self.x0) * self.inv_cell;
        let v = (z - self.z0) * self.inv_cell;
        if u >= 0.0 && v >= 0.0 && u < self.last && v < self.last {
            let (i, j) = (cell_index(u), cell_index(v));
            Some((j as usize * self.n + i as usize, u - i as f32, v - j as f32))
        } else {
            None
        }
    }
}

/// `⌊c⌋` of a cell coordinate already checked to lie in `[0, 2048)`, as one truncating
/// instruction (a saturating `c as usize` costs a branchy sequence on x86-64, ~25 instructions,
/// in the renderer's hottest loop).
#[inline(always)]
fn cell_index(c: f32) -> i32 {
    debug_assert!((0.0..2048.0).contains(&c));
    // SAFETY: `c` is finite, non-negative and below 2048 (checked by every caller), so it is
    // representable in `i32` after truncation.
    unsafe { c.to_int_unchecked::<i32>() }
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
    /// the candidate `blocks`, sorted by increasing [`Candidate::near`]: the loop stops at the
    /// first object that cannot beat the best hit so far. A descending ray meets the terrain
    /// before it leaves the terrain's height slab through the bottom, so that exit bounds the
    /// loop from the start. (Marching the terrain first, to bound the objects by its hit,
    /// measured slower: its march is cheapest when an object hit has already shortened the ray.
    /// Bounding the objects by a point found under the ground from the previous pixel's terrain
    /// hit did not help either: the objects tested lie in front of the ground.)
    pub fn trace_primary(
        &self,
        ray: &Ray,
        t_max: f32,
        blocks: &[CandidateBlock],
    ) -> Option<(Hit, HitId)> {
        let mut best: Option<(Hit, HitId)> = None;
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
                    best = Some((h, HitId::Object(index)));
                }
            }
            if near != 0b1111 {
                break; // sorted by near: every later candidate is at least as far
            }
        }
        if let Some(terrain) = &self.terrain {
            if let Some(h) = terrain.intersect(ray, limit) {
                best = Some((h, HitId::Terrain));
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

/// True when the ray (direction squared length `dd`) certainly misses the sphere of centre `c`
/// and squared radius `r2` (never for `r2 = ∞`).
fn misses_sphere(ray: &Ray, dd: f32, c: Vec3, r2: f32) -> bool {
    let oc = c - ray.o;
    let along = oc.dot(ray.d);
    let oc2 = oc.dot(oc);
    (along < 0.0 && oc2 > r2) || oc2 - along * along / dd > r2
}

/// An object as a primary-ray candidate of a screen tile: its bounding sphere and nearest
/// camera depth copied next to its index, so the per-pixel loop reads 24 contiguous bytes per
/// candidate instead of the whole object.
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
    /// bounding sphere: [`misses_sphere`] on four lanes (the same arithmetic, so the same
    /// answers; tested against it).
    #[inline]
    pub fn misses(&self, ray: &Ray, dd: f32) -> u32 {
        #[cfg(target_arch = "x86_64")]
        {
            self.misses_sse2(ray, dd)
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            self.misses_one_by_one(ray, dd)
        }
    }

    /// [`CandidateBlock::misses`] one lane at a time.
    pub fn misses_one_by_one(&self, ray: &Ray, dd: f32) -> u32 {
        (0..4).fold(0, |m, i| {
            let c = v3(self.cx[i], self.cy[i], self.cz[i]);
            m | ((misses_sphere(ray, dd, c, self.r2[i]) as u32) << i)
        })
    }

    #[cfg(target_arch = "x86_64")]
    #[inline]
    #[allow(unused_unsafe)] // the SSE2 intrinsics are safe to call in newer Rust, unsafe in 1.85
    fn misses_sse2(&self, ray: &Ray, dd: f32) -> u32 {
        use std::arch::x86_64::*;
        // SAFETY: SSE2 is part of the x86-64 baseline; the loads read this block's arrays.
        unsafe {
            let ld = |a: &[f32; 4]| _mm_loadu_ps(a.as_ptr());
            let ox = _mm_sub_ps(ld(&self.cx), _mm_set1_ps(ray.o.x));
            let oy = _mm_sub_ps(ld(&self.cy), _mm_set1_ps(ray.o.y));
            let oz = _mm_sub_ps(ld(&self.cz), _mm_set1_ps(ray.o.z));
            let along = _mm_add_ps(
                _mm_add_ps(
                    _mm_mul_ps(ox, _mm_set1_ps(ray.d.x)),
                    _mm_mul_ps(oy, _mm_set1_ps(ray.d.y)),
                ),
                _mm_mul_ps(oz, _mm_set1_ps(ray.d.z)),
            );
            let oc2 = _mm_add_ps(
                _mm_add_ps(_mm_mul_ps(ox, ox), _mm_mul_ps(oy, oy)),
                _mm_mul_ps(oz, oz),
            );
            let r2 = ld(&self.r2);
            let behind = _mm_and_ps(_mm_cmplt_ps(along, _mm_setzero_ps()), _mm_cmpgt_ps(oc2, r2));
            let off_axis = _mm_cmpgt_ps(
                _mm_sub_ps(oc2, _mm_div_ps(_mm_mul_ps(along, along), _mm_set1_ps(dd))),
                r2,
            );
            _mm_movemask_ps(_mm_or_ps(behind, off_axis)) as u32
        }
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

    /// A rough baked terrain like the underwater kind's, seeded.
    fn rough_terrain(seed: u64) -> Terrain {
        let mut rng = fathom_tensor::Rng::seed(seed);
        let mut u = |lo: f64, hi: f64| rng.uniform(lo, hi) as f32;
        let waves = (0..5)
            .map(|i| {
                let a = u(0.0, std::f64::consts::TAU);
                let (wl, amp) = if i < 2 {
                    (u(6.0, 20.0), u(0.1, 0.5))
                } else {
                    (u(1.0, 5.0), u(0.02, 0.12))
                };
                Wave {
                    dir: (a.cos(), a.sin()),
                    freq: std::f32::consts::TAU / wl,
                    amp,
                    phase: u(0.0, std::f64::consts::TAU),
                }
            })
            .collect();
        let mut t = Terrain {
            base: 0.0,
            waves,
            material: Material::opaque(Texture::Solid(Vec3::default())),
            grid: None,
            steps: 12,
        };
        let cell = t.min_wavelength() / 4.0;
        t.bake(0.0, 0.0, 30.0, cell);
        t
    }

    /// Where the march reports a hit, the ray point lies on the surface: its height above the
    /// interpolated terrain is under 1 cm (7 mm measured), over 2,000 rays from 0.8–3 m up at
    /// 15–70° down on rough seabeds (the bracket can be 2 m long).
    #[test]
    fn terrain_hits_lie_on_the_surface() {
        let (mut hits, mut worst) = (0, 0.0f32);
        for seed in 0..20u64 {
            let t = rough_terrain(seed);
            for k in 0..100 {
                let (yaw, pitch) = (k as f32 * 0.61, -(15.0 + 0.55 * k as f32).to_radians());
                let o = v3(0.0, t.height(0.0, 0.0) + 0.8 + 0.022 * k as f32, 0.0);
                let d = v3(
                    yaw.sin() * pitch.cos(),
                    pitch.sin(),
                    yaw.cos() * pitch.cos(),
                );
                let ray = Ray { o, d };
                if let Some(h) = t.intersect(&ray, 25.0) {
                    let p = ray.at(h.t);
                    worst = worst.max((p.y - t.height(p.x, p.z)).abs());
                    hits += 1;
                }
            }
        }
        assert!(hits > 1900, "only {hits} of 2000 rays hit");
        assert!(worst < 1e-2, "a hit lies {worst} m off the surface");
    }

    proptest! {
        /// The four-lane sphere test answers as [`misses_sphere`] does, lane by lane, for rays
        /// near, through and behind the spheres, unbounded lanes included.
        #[test]
        fn block_sphere_test_is_the_lane_by_lane_test(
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
            prop_assert_eq!(block.misses(&ray, dd), block.misses_one_by_one(&ray, dd));
        }

        /// The four-waves-at-a-time normal of a baked terrain is the one-by-one normal, bit for
        /// bit, for terrains of 1 to 9 waves (so with partly used lane groups).
        #[test]
        fn lane_normal_is_the_one_by_one_normal(
            waves in prop::collection::vec((0.0f32..6.3, 0.01f32..8.0, 0.0f32..3.0, 0.0f32..6.3), 1..10),
            x in -500.0f32..500.0, z in -500.0f32..500.0
        ) {
            let mut t = Terrain {
                base: 0.0,
                waves: waves
                    .iter()
                    .map(|&(a, freq, amp, phase)| Wave { dir: (a.cos(), a.sin()), freq, amp, phase })
                    .collect(),
                material: Material::opaque(Texture::Solid(Vec3::default())),
                grid: None,
                steps: 12,
            };
            t.bake(0.0, 0.0, 10.0, 1.0);
            let (a, b) = (t.normal(x, z), t.normal_one_by_one(x, z));
            prop_assert_eq!([a.x, a.y, a.z].map(f32::to_bits), [b.x, b.y, b.z].map(f32::to_bits));
        }
    }
}
