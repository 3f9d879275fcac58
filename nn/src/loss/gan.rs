//! cGAN losses (pix2pix / CycleGAN `GANLoss`) and the CycleGAN L1 cycle and identity losses.

use fathom_autograd::{BackwardCtx, Op, Var};
use fathom_tensor::ops::elementwise::sigmoid;
use fathom_tensor::{Float, Result, Tensor};

use super::check_same;

struct BceWithLogits<T: Float> {
    targets: Tensor<T>,
}

impl<T: Float> Op<T> for BceWithLogits<T> {
    fn name(&self) -> &'static str {
        "bce_with_logits"
    }
    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let x = ctx.input(0);
        let n = T::from_usize(x.numel().max(1));
        let gs = g.item()? / n;
        let d: Vec<T> = x
            .data()
            .iter()
            .zip(self.targets.data())
            .map(|(&x, &y)| gs * (sigmoid(x) - y))
            .collect();
        Ok(vec![Some(Tensor::from_vec(d, x.shape())?)])
    }
}

/// Binary cross-entropy on logits, averaged over all elements (`F.binary_cross_entropy_with_logits`,
/// reduction mean), in the stable form `max(x, 0) − x·y + ln(1 + e^{−|x|})`; the derivative is the
/// exact `σ(x) − y` (also at `x = 0`). `targets` broadcasts to the logits' shape.
pub fn bce_with_logits<T: Float>(logits: &Var<T>, targets: &Tensor<T>) -> Result<Var<T>> {
    let y = targets.broadcast_to(logits.shape())?;
    let x = logits.value();
    let sum = x.data().iter().zip(y.data()).fold(0.0f64, |acc, (&x, &y)| {
        let (x, y) = (x.to_f64(), y.to_f64());
        acc + x.max(0.0) - x * y + (-x.abs()).exp().ln_1p()
    });
    let v = Tensor::scalar(T::from_f64(sum / x.numel().max(1) as f64));
    Ok(Var::from_op(BceWithLogits { targets: y }, &[logits], v))
}

/// Which adversarial loss (CycleGAN's `--gan_mode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GanMode {
    /// pix2pix's default: BCE-with-logits against 1 (real) or 0 (fake).
    Vanilla,
    /// CycleGAN's default: least squares, `mean (x − label)²`.
    Lsgan,
}

/// `GANLoss(prediction, target_is_real)`: the label (1 real, 0 fake) is expanded to the shape of
/// the discriminator's raw output (logits, no sigmoid) and the loss averaged over all elements.
pub fn gan_loss<T: Float>(pred: &Var<T>, target_is_real: bool, mode: GanMode) -> Result<Var<T>> {
    let label = if target_is_real { T::ONE } else { T::ZERO };
    match mode {
        GanMode::Vanilla => bce_with_logits(pred, &Tensor::scalar(label)),
        GanMode::Lsgan => Ok(pred.add_scalar(-label).square().mean_all()),
    }
}

fn weighted_l1<T: Float>(op: &'static str, a: &Var<T>, b: &Var<T>, weight: f64) -> Result<Var<T>> {
    check_same(op, a.shape(), b.shape())?;
    Ok(a.sub(b)?.abs().mean_all().mul_scalar(T::from_f64(weight)))
}

/// CycleGAN cycle-consistency loss `λ·mean|F(G(x)) − x|` (λ = 10 in CycleGAN).
pub fn cycle_loss<T: Float>(
    reconstructed: &Var<T>,
    original: &Var<T>,
    weight: f64,
) -> Result<Var<T>> {
    weighted_l1("cycle_loss", reconstructed, original, weight)
}

/// CycleGAN identity loss `w·mean|G(y) − y|` (CycleGAN: w = λ_idt·λ = 0.5·10).
pub fn identity_loss<T: Float>(mapped: &Var<T>, original: &Var<T>, weight: f64) -> Result<Var<T>> {
    weighted_l1("identity_loss", mapped, original, weight)
}
