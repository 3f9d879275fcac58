//! Initialisers, with PyTorch's formulas: fans, gains and bounds as in `torch.nn.init`.

use fathom_tensor::{Float, Rng, Tensor};

/// `(fan_in, fan_out)` of a weight shape as PyTorch computes them: for `[out, in, k…]`,
/// fan_in = in·Πk and fan_out = out·Πk.
pub fn fans(shape: &[usize]) -> (usize, usize) {
    let receptive: usize = shape.iter().skip(2).product();
    let fan_in = shape.get(1).copied().unwrap_or(1) * receptive;
    let fan_out = shape.first().copied().unwrap_or(1) * receptive;
    (fan_in, fan_out)
}

/// Which fan a Kaiming initialiser preserves.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FanMode {
    /// Preserve the variance of the forward pass.
    FanIn,
    /// Preserve the variance of the backward pass.
    FanOut,
}

/// The gain of `torch.nn.init.calculate_gain` for ReLU (`√2`) and leaky ReLU (`√(2/(1+a²))`).
pub fn leaky_relu_gain(a: f64) -> f64 {
    (2.0 / (1.0 + a * a)).sqrt()
}

/// `U(lo, hi)` of `shape`.
pub fn uniform<T: Float>(shape: &[usize], lo: f64, hi: f64, rng: &mut Rng) -> Tensor<T> {
    Tensor::rand_uniform(shape, lo, hi, rng)
}

/// `N(mean, std²)` of `shape` (pix2pix/CycleGAN use `normal(0, 0.02)`).
pub fn normal<T: Float>(shape: &[usize], mean: f64, std: f64, rng: &mut Rng) -> Tensor<T> {
    Tensor::randn(shape, mean, std, rng)
}

/// `kaiming_uniform_(a, mode, nonlinearity='leaky_relu')`: bound = gain·√(3/fan).
pub fn kaiming_uniform<T: Float>(
    shape: &[usize],
    a: f64,
    mode: FanMode,
    rng: &mut Rng,
) -> Tensor<T> {
    let (fi, fo) = fans(shape);
    let fan = if mode == FanMode::FanIn { fi } else { fo } as f64;
    let bound = leaky_relu_gain(a) * (3.0 / fan).sqrt();
    uniform(shape, -bound, bound, rng)
}

/// `kaiming_normal_(a, mode)`: std = gain/√fan.
pub fn kaiming_normal<T: Float>(
    shape: &[usize],
    a: f64,
    mode: FanMode,
    rng: &mut Rng,
) -> Tensor<T> {
    let (fi, fo) = fans(shape);
    let fan = if mode == FanMode::FanIn { fi } else { fo } as f64;
    normal(shape, 0.0, leaky_relu_gain(a) / fan.sqrt(), rng)
}

/// `xavier_uniform_(gain)`: bound = gain·√(6/(fan_in+fan_out)).
pub fn xavier_uniform<T: Float>(shape: &[usize], gain: f64, rng: &mut Rng) -> Tensor<T> {
    let (fi, fo) = fans(shape);
    let bound = gain * (6.0 / (fi + fo) as f64).sqrt();
    uniform(shape, -bound, bound, rng)
}

/// `xavier_normal_(gain)`: std = gain·√(2/(fan_in+fan_out)).
pub fn xavier_normal<T: Float>(shape: &[usize], gain: f64, rng: &mut Rng) -> Tensor<T> {
    let (fi, fo) = fans(shape);
    normal(shape, 0.0, gain * (2.0 / (fi + fo) as f64).sqrt(), rng)
}

/// PyTorch's default weight init of `Linear` and `Conv*d`: `kaiming_uniform_(a=√5)`, i.e.
/// `U(−1/√fan_in, 1/√fan_in)`.
pub fn torch_default_weight<T: Float>(shape: &[usize], rng: &mut Rng) -> Tensor<T> {
    kaiming_uniform(shape, 5f64.sqrt(), FanMode::FanIn, rng)
}

/// PyTorch's default bias init of `Linear` and `Conv*d`: `U(−1/√fan_in, 1/√fan_in)` with the
/// weight's fan_in.
pub fn torch_default_bias<T: Float>(n: usize, fan_in: usize, rng: &mut Rng) -> Tensor<T> {
    let bound = if fan_in > 0 {
        1.0 / (fan_in as f64).sqrt()
    } else {
        0.0
    };
    uniform(&[n], -bound, bound, rng)
}

/// ICNR (Aitken et al. 2017; fastai's `icnr_init`) for a convolution feeding `pixel_shuffle(r)`:
/// weight `[C·r², C_in, kh, kw]` where each group of r² consecutive output channels (the r²
/// sub-pixels of one output channel) shares one kernel drawn with `kaiming_normal` (fan_in), so
/// the upsampled output starts free of checkerboard artefacts. Same structure and distribution as
/// fastai's.
pub fn icnr<T: Float>(shape: &[usize], r: usize, rng: &mut Rng) -> Tensor<T> {
    assert!(
        shape.len() == 4 && r > 0 && shape[0] % (r * r) == 0,
        "icnr: shape {shape:?} must be [C·r², C_in, kh, kw] for r = {r}"
    );
    let base_shape = [shape[0] / (r * r), shape[1], shape[2], shape[3]];
    let base: Tensor<T> = kaiming_normal(&base_shape, 0.0, FanMode::FanIn, rng);
    let k: usize = base_shape[1..].iter().product();
    let mut out = Vec::with_capacity(shape.iter().product());
    for c in 0..base_shape[0] {
        for _ in 0..r * r {
            out.extend_from_slice(&base.data()[c * k..(c + 1) * k]);
        }
    }
    Tensor::from_vec(out, shape).expect("sizes match")
}
