//! The synthetic scene generator: fathom's embedded default data.
//!
//! A small deterministic ray-caster renders five kinds of procedurally laid-out scenes that mimic
//! the depth datasets fathom targets (NYU indoor rooms, KITTI road scenes with a simulated 64-beam
//! LiDAR, AirSim-like aerial views, FLSea-like seabeds with the underwater image formation model,
//! TransCG-like tabletops with transparent objects). Every sample has exact per-pixel depth along
//! the optical axis and the intrinsics of its output size.
//!
//! `render(kind, seed, index, h, w)` is a pure function: the same arguments give the same bytes on
//! every machine and thread count, and each `(kind, seed, index)` has its own ChaCha8 stream.

pub mod camera;
pub mod culling;
pub mod geometry;
pub mod heightfield;
pub mod lanes;
pub mod lighting;
pub mod render;
pub mod scene;
pub mod terrain;
pub mod texture;
pub mod texture4;
pub mod tiles;

pub mod aerial;
pub mod driving;
pub mod indoor;
pub mod transparent;
pub mod underwater;

use fathom_tensor::{Error, Result, Rng, Tensor};

use crate::dataset::Dataset;
use crate::sample::{Intrinsics, Sample};

use self::geometry::{v3, Vec3};
use self::render::Frame;
use self::scene::Scene;

/// The five scene families.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SceneKind {
    /// NYU-like rooms, 0.5–10 m.
    Indoor,
    /// KITTI-like road scenes up to 80 m, with simulated LiDAR `sparse` depth.
    Driving,
    /// AirSim-like oblique aerial views of a neighbourhood, up to 200 m.
    Aerial,
    /// FLSea-like seabeds with underwater colour, up to 12 m, with sparse feature priors.
    Underwater,
    /// TransCG-like tabletops with transparent objects, `raw_depth` and `object_mask`.
    Transparent,
}

impl SceneKind {
    /// Every kind, in a fixed order.
    pub const ALL: [SceneKind; 5] = [
        SceneKind::Indoor,
        SceneKind::Driving,
        SceneKind::Aerial,
        SceneKind::Underwater,
        SceneKind::Transparent,
    ];

    /// Parses `indoor`, `driving`, `aerial`, `underwater`, `transparent` (as [`SceneKind::name`]).
    pub fn parse(s: &str) -> Option<SceneKind> {
        SceneKind::ALL.into_iter().find(|k| k.name() == s)
    }

    /// Lower-case name, also the prefix of sample names.
    pub fn name(self) -> &'static str {
        match self {
            SceneKind::Indoor => "indoor",
            SceneKind::Driving => "driving",
            SceneKind::Aerial => "aerial",
            SceneKind::Underwater => "underwater",
            SceneKind::Transparent => "transparent",
        }
    }

    /// The ground-truth depth cap of the kind, metres (deeper pixels are invalid).
    pub fn max_depth(self) -> f32 {
        match self {
            SceneKind::Indoor => indoor::MAX_DEPTH,
            SceneKind::Driving => driving::MAX_DEPTH,
            SceneKind::Aerial => aerial::MAX_DEPTH,
            SceneKind::Underwater => underwater::MAX_DEPTH,
            SceneKind::Transparent => transparent::MAX_DEPTH,
        }
    }

    fn id(self) -> u64 {
        match self {
            SceneKind::Indoor => 1,
            SceneKind::Driving => 2,
            SceneKind::Aerial => 3,
            SceneKind::Underwater => 4,
            SceneKind::Transparent => 5,
        }
    }
}

/// The generator seed of sample `(kind, seed, index)`: distinct inputs give unrelated streams.
pub fn stream_seed(kind: SceneKind, seed: u64, index: u64) -> u64 {
    use fathom_tensor::rng::splitmix64 as mix64;
    mix64(mix64(mix64(seed) ^ kind.id().wrapping_mul(0xa076_1d64_78bd_642f)) ^ index)
}

/// Renders sample `index` of kind `kind` from `seed` at `height × width` (each at least 1).
/// The name is `<kind>_<index:06>`; intrinsics are always set.
pub fn render(kind: SceneKind, seed: u64, index: u64, height: usize, width: usize) -> Sample {
    let (h, w) = (height.max(1), width.max(1));
    let mut rng = Rng::seed(stream_seed(kind, seed, index));
    let name = format!("{}_{index:06}", kind.name());
    match kind {
        SceneKind::Indoor => indoor::sample(&mut rng, name, h, w),
        SceneKind::Driving => driving::sample(&mut rng, name, h, w),
        SceneKind::Aerial => aerial::sample(&mut rng, name, h, w),
        SceneKind::Underwater => underwater::sample(&mut rng, name, h, w),
        SceneKind::Transparent => transparent::sample(&mut rng, name, h, w),
    }
}

/// The scene of kind `kind` that `rng` lays out for an `height × width` image (what
/// [`render`] renders, before the kind's post-processing).
pub fn scene(kind: SceneKind, rng: &mut Rng, height: usize, width: usize) -> Scene {
    match kind {
        SceneKind::Indoor => indoor::scene(rng, height, width),
        SceneKind::Driving => driving::scene(rng, height, width),
        SceneKind::Aerial => aerial::scene(rng, height, width),
        SceneKind::Underwater => underwater::scene(rng, height, width),
        SceneKind::Transparent => transparent::scene(rng, height, width),
    }
}

/// Renders an arbitrary scene into a sample: RGB clamped to `[0, 1]`, depth valid where a surface
/// was hit at depth `≤ scene.max_depth`. Useful for custom and analytic test scenes.
pub fn render_scene(name: impl Into<String>, scene: &Scene, height: usize, width: usize) -> Sample {
    let frame = render::render_frame(scene, height.max(1), width.max(1));
    frame_sample(name.into(), &frame, scene)
}

/// The intrinsics a scene camera uses.
fn camera_intrinsics(scene: &Scene) -> Intrinsics {
    let c = &scene.camera;
    Intrinsics {
        fx: c.fx as f64,
        fy: c.fy as f64,
        cx: c.cx as f64,
        cy: c.cy as f64,
    }
}

/// Planar `3×H×W` RGB from per-pixel colours, clamped to `[0, 1]`.
pub(crate) fn rgb_tensor(color: &[Vec3], h: usize, w: usize) -> Tensor<f32> {
    let n = h * w;
    let mut out = vec![0.0f32; 3 * n];
    for (i, c) in color.iter().enumerate().take(n) {
        out[i] = c.x.clamp(0.0, 1.0);
        out[n + i] = c.y.clamp(0.0, 1.0);
        out[2 * n + i] = c.z.clamp(0.0, 1.0);
    }
    map_tensor(out, 3, h, w)
}

/// A `c×H×W` tensor from a vector of that length (the lengths are the renderer's own, so the
/// shape always matches; an empty tensor is returned rather than panicking if not).
pub(crate) fn map_tensor(v: Vec<f32>, c: usize, h: usize, w: usize) -> Tensor<f32> {
    Tensor::from_vec(v, &[c, h, w]).unwrap_or_else(|_| Tensor::zeros(&[c, h, w]))
}

/// Ground-truth depth and mask (`1×H×W` each) from a frame and a cap.
pub(crate) fn depth_mask(frame: &Frame, max_depth: f32) -> (Vec<f32>, Vec<f32>) {
    let mut depth = Vec::with_capacity(frame.depth.len());
    let mut mask = Vec::with_capacity(frame.depth.len());
    for &d in &frame.depth {
        if d > 0.0 && d <= max_depth {
            depth.push(d);
            mask.push(1.0);
        } else {
            depth.push(0.0);
            mask.push(0.0);
        }
    }
    (depth, mask)
}

/// RGB, depth, mask and intrinsics of a rendered frame.
pub(crate) fn frame_sample(name: String, frame: &Frame, scene: &Scene) -> Sample {
    let (h, w) = (frame.height, frame.width);
    let (depth, mask) = depth_mask(frame, scene.max_depth);
    let mut s = Sample::new(
        name,
        rgb_tensor(&frame.color, h, w),
        map_tensor(depth, 1, h, w),
        map_tensor(mask, 1, h, w),
    );
    s.intrinsics = Some(camera_intrinsics(scene));
    s
}

/// Uniform `f32` in `[lo, hi)`.
pub(crate) fn uf(rng: &mut Rng, lo: f32, hi: f32) -> f32 {
    rng.uniform(lo as f64, hi as f64) as f32
}

/// True with probability `p`.
pub(crate) fn chance(rng: &mut Rng, p: f64) -> bool {
    rng.next_f64() < p
}

/// A uniform integer in `lo..=hi`.
pub(crate) fn int(rng: &mut Rng, lo: u32, hi: u32) -> u32 {
    lo + rng.below((hi - lo + 1) as u64) as u32
}

/// A random colour: hue uniform, saturation and value in the given ranges.
pub(crate) fn color(rng: &mut Rng, sat: (f32, f32), val: (f32, f32)) -> Vec3 {
    let h = uf(rng, 0.0, 6.0);
    let s = uf(rng, sat.0, sat.1);
    let v = uf(rng, val.0, val.1);
    let f = h - h.floor();
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    match h as u32 {
        0 => v3(v, t, p),
        1 => v3(q, v, p),
        2 => v3(p, v, t),
        3 => v3(p, q, v),
        4 => v3(t, p, v),
        _ => v3(v, p, q),
    }
}

/// Removes the bounded objects that come closer than `clearance` metres to the camera position
/// (a drone inside a tree crown, a rock touching the lens).
pub(crate) fn clear_camera(objects: &mut Vec<scene::Object>, pos: Vec3, clearance: f32) {
    objects.retain(|o| match o.shape.bound() {
        Some((c, r)) => (c - pos).length() > r + clearance,
        None => true,
    });
}

/// A random 32-bit texture seed.
pub(crate) fn tex_seed(rng: &mut Rng) -> u32 {
    rng.next_u64() as u32
}

/// A synthetic dataset: `len` samples of one kind, rendered on [`Dataset::get`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SynthDataset {
    /// Scene kind.
    pub kind: SceneKind,
    /// Base seed; sample `i` uses the stream of `(kind, seed, i)`.
    pub seed: u64,
    /// Number of samples.
    pub len: usize,
    /// Output height, pixels.
    pub height: usize,
    /// Output width, pixels.
    pub width: usize,
}

impl SynthDataset {
    /// A dataset of `len` samples of `kind` at `height × width`.
    pub fn new(kind: SceneKind, seed: u64, len: usize, height: usize, width: usize) -> Self {
        SynthDataset {
            kind,
            seed,
            len,
            height,
            width,
        }
    }
}

impl Dataset for SynthDataset {
    fn len(&self) -> usize {
        self.len
    }

    fn get(&self, index: usize) -> Result<Sample> {
        if index >= self.len {
            return Err(Error::invalid(
                "SynthDataset::get",
                format!("index {index} out of range for {} samples", self.len),
            ));
        }
        if self.height == 0 || self.width == 0 {
            return Err(Error::invalid(
                "SynthDataset::get",
                format!("empty image size {}×{}", self.height, self.width),
            ));
        }
        Ok(render(
            self.kind,
            self.seed,
            index as u64,
            self.height,
            self.width,
        ))
    }

    fn describe(&self, index: usize) -> String {
        format!("synth:{}_{index:06}", self.kind.name())
    }
}
