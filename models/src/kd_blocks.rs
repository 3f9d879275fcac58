//! Small builders shared by the models of the underwater knowledge-distillation paper
//! (GuideDepth, DDRNet-23-slim, UwDepth, the KD student): PyTorch-named convolutions and batch
//! norms, a `Sequential` of `Conv · BN · activation`, and input-shape checks.

use fathom_autograd::Var;
use fathom_nn::init::{self, FanMode};
use fathom_nn::layers::{BatchNorm2d, Conv2d};
use fathom_nn::{named_parameters, Module};
use fathom_tensor::ops::nn::Conv2dOptions;
use fathom_tensor::{Error, Result, Rng};

/// `nn.Conv2d(c_in, c_out, k, stride, padding, bias)` with PyTorch's default initialisation.
pub fn conv(
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    padding: usize,
    bias: bool,
    rng: &mut Rng,
) -> Conv2d {
    Conv2d::new(
        c_in,
        c_out,
        k,
        Conv2dOptions::new().stride(stride).padding(padding),
        bias,
        rng,
    )
}

/// `nn.BatchNorm2d(c)` (eps 1e-5, momentum 0.1, the defaults of every model here).
pub fn bn(c: usize) -> BatchNorm2d {
    BatchNorm2d::new(c)
}

/// Re-initialises every 4-D weight (the convolutions) of `m` whose name starts with `prefix`
/// with `kaiming_normal_(mode='fan_out', nonlinearity='relu')`, as DDRNet and torchvision's
/// MobileNetV2 do. Biases, batch norms and linear layers are left as they are.
pub fn kaiming_fan_out_convs(m: &dyn Module<f32>, prefix: &str, rng: &mut Rng) {
    for (name, p) in named_parameters(m) {
        let shape = p.shape();
        if name.starts_with(prefix) && name.ends_with("weight") && shape.len() == 4 {
            p.set(init::kaiming_normal(&shape, 0.0, FanMode::FanOut, rng))
                .expect("same shape");
        }
    }
}

/// Checks that `x` is N×`c`×H×W and returns (N, H, W); the error names `model`.
pub fn check_input(model: &'static str, x: &Var<f32>, c: usize) -> Result<(usize, usize, usize)> {
    let s = x.shape();
    if s.len() != 4 || s[1] != c {
        return Err(Error::invalid(
            model,
            format!("input must be N×{c}×H×W, got {s:?}"),
        ));
    }
    Ok((s[0], s[2], s[3]))
}

/// Checks that `shape` is an `N×channels×H×W` batch (`what`: the channels' meaning, for the
/// message) with H and W positive multiples of `multiple`, naming `model` and the size at fault.
pub fn check_size(
    model: &'static str,
    shape: &[usize],
    channels: usize,
    what: &str,
    multiple: usize,
) -> Result<()> {
    if shape.len() != 4 || shape[1] != channels {
        return Err(Error::invalid(
            model,
            format!("input must be N×{channels}×H×W ({what}), got {shape:?}"),
        ));
    }
    let (h, w) = (shape[2], shape[3]);
    if h == 0 || w == 0 || h % multiple != 0 || w % multiple != 0 {
        return Err(Error::invalid(
            model,
            format!("input height and width must be positive multiples of {multiple}, got {h}×{w}"),
        ));
    }
    Ok(())
}

/// A plain-text table of parameter counts grouped by the first `depth` components of the names
/// (e.g. depth 1: `feature_extractor`, `up_1`, …), in visiting order, with the total, as the
/// paper's "# Params" column counts them (`sum(p.numel() for p in model.parameters())`).
pub fn parameter_table(m: &dyn Module<f32>, depth: usize) -> String {
    let mut rows: Vec<(String, usize)> = vec![];
    for (name, p) in named_parameters(m) {
        let group = name
            .split('.')
            .take(depth.max(1))
            .collect::<Vec<_>>()
            .join(".");
        match rows.last_mut() {
            Some((g, n)) if *g == group => *n += p.numel(),
            _ => rows.push((group, p.numel())),
        }
    }
    let total: usize = rows.iter().map(|r| r.1).sum();
    let width = rows.iter().map(|r| r.0.len()).max().unwrap_or(0).max(5);
    let mut out = String::new();
    for (g, n) in &rows {
        out.push_str(&format!("{g:<width$}  {n:>12}\n"));
    }
    out.push_str(&format!(
        "{:<width$}  {total:>12}  ({:.2} M)\n",
        "total",
        total as f64 / 1e6
    ));
    out
}
