//! stub
use fathom_tensor::Rng;
use crate::sample::Sample;
/// Depth cap.
pub const MAX_DEPTH: f32 = 10.0;
/// Renders.
pub fn sample(rng: &mut Rng, name: String, height: usize, width: usize) -> Sample { super::indoor::sample(rng, name, height, width) }
