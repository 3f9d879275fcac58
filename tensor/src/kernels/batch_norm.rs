//! Batch normalisation over `n × c × hw` (NCHW with `hw = h · w`; `hw = 1` for `N × C` inputs):
//! per-channel batch statistics, the normalising transform, the fused training-mode backward and
//! the running-statistics update, with PyTorch's semantics.
//!
//! Statistics and reductions accumulate in `f64` (PyTorch's CPU `acc_type` for `f32` is `double`)
//! and run in parallel over channels; the elementwise passes run in parallel over planes.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use super::conv::Activation;
use super::pool::check_len;
use super::simd::dispatch;
use crate::ops::written_vec;
use crate::{ensure, Float, Result};

/// Independent `f64` partial sums per reduction: they break the add-latency chain and let the
/// compiler use vector registers (one sum per lane, added together at the end in a fixed order,
/// so results do not depend on the thread count or the instruction set).
const LANES: usize = 8;

/// `Σ x` of a plane in `f64`.
#[inline(always)]
fn plane_sum<T: Float>(x: &[T]) -> f64 {
    let mut acc = [0.0f64; LANES];
    let mut chunks = x.chunks_exact(LANES);
    for c in &mut chunks {
        for l in 0..LANES {
            acc[l] += c[l].to_f64();
        }
    }
    for (l, &v) in chunks.remainder().iter().enumerate() {
        acc[l] += v.to_f64();
    }
    acc.iter().sum()
}

/// `Σ (x - mu)²` of a plane in `f64`.
#[inline(always)]
fn plane_sq_dev<T: Float>(x: &[T], mu: f64) -> f64 {
    let mut acc = [0.0f64; LANES];
    let mut chunks = x.chunks_exact(LANES);
    for c in &mut chunks {
        for l in 0..LANES {
            let d = c[l].to_f64() - mu;
            acc[l] += d * d;
        }
    }
    for (l, &v) in chunks.remainder().iter().enumerate() {
        let d = v.to_f64() - mu;
        acc[l] += d * d;
    }
    acc.iter().sum()
}

/// An activation fused into the batch-norm kernels, as a type, so that each loop is compiled
/// once per activation with no branch on the kind inside it (which would keep it scalar).
trait Act: Copy {
    /// The activation of `v`.
    fn apply<T: Float>(v: T) -> T;
    /// `dy` where the activation's derivative is 1, read off its output `y`; 0 elsewhere.
    fn grad<T: Float>(y: T, dy: T) -> T;
}

#[derive(Clone, Copy)]
struct Identity;
impl Act for Identity {
    #[inline(always)]
    fn apply<T: Float>(v: T) -> T {
        v
    }
    #[inline(always)]
    fn grad<T: Float>(_: T, dy: T) -> T {
        dy
    }
}

/// ReLU passes the gradient where `y > 0`.
#[derive(Clone, Copy)]
struct Relu;
impl Act for Relu {
    #[inline(always)]
    fn apply<T: Float>(v: T) -> T {
        if v < T::ZERO {
            T::ZERO
        } else {
            v
        }
    }
    #[inline(always)]
    fn grad<T: Float>(y: T, dy: T) -> T {
        if y > T::ZERO {
            dy
        } else {
            T::ZERO
        }
    }
}

/// ReLU6 passes it where `0 < y < 6`: exactly where its input lies strictly inside (0, 6), as
/// PyTorch's `hardtanh_backward` masks it.
#[derive(Clone, Copy)]
struct Relu6;
impl Act for Relu6 {
    #[inline(always)]
    fn apply<T: Float>(v: T) -> T {
        let six = T::from_f64(6.0);
        if v < T::ZERO {
            T::ZERO
        } else if v > six {
            six
        } else {
            v
        }
    }
    #[inline(always)]
    fn grad<T: Float>(y: T, dy: T) -> T {
        // `&`, not `&&`: a short-circuit condition compiles to a branch here (5× slower).
        if (y > T::ZERO) & (y < T::from_f64(6.0)) {
            dy
        } else {
            T::ZERO
        }
    }
}

/// Runs `$body` with `$a` bound to the [`Act`] type of the activation `$act`.
macro_rules! with_act {
    ($act:expr, $a:ident => $body:expr) => {
        match $act {
            Activation::None => {
                type $a = Identity;
                $body
            }
            Activation::Relu => {
                type $a = Relu;
                $body
            }
            Activation::Relu6 => {
                type $a = Relu6;
                $body
            }
            other => unreachable!("{other:?}: every entry point accepts the ReLU family only"),
        }
    };
}

/// The slice of the activation's output `y` over `r` that the masks read; without an activation
/// `y` is never read (and may be empty), so `dy`'s slice stands in for it.
#[inline]
fn act_output<'a, T>(
    act: Activation,
    y: &'a [T],
    dy: &'a [T],
    r: std::ops::Range<usize>,
) -> &'a [T] {
    if act == Activation::None {
        &dy[r]
    } else {
        &y[r]
    }
}

/// `(Σ g, Σ (x - mu) · g)` of a plane in `f64`, where `g = dy · A'(y)` is `dy` masked by the
/// derivative of `A` read off the activation's output `y` (see [`act_output`]).
#[inline(always)]
fn plane_grad_sums<T: Float, A: Act>(x: &[T], y: &[T], dy: &[T], mu: f64) -> (f64, f64) {
    let (mut sdy, mut dot) = ([0.0f64; LANES], [0.0f64; LANES]);
    let n = x.len();
    let (x, y, dy) = (&x[..n], &y[..n], &dy[..n]);
    let full = n - n % LANES;
    let mut i = 0;
    while i < full {
        // Fixed-size blocks so that the masks, conversions and sums become vector instructions.
        let xs: &[T; LANES] = x[i..i + LANES].try_into().unwrap();
        let ys: &[T; LANES] = y[i..i + LANES].try_into().unwrap();
        let ds: &[T; LANES] = dy[i..i + LANES].try_into().unwrap();
        let mut gt = [T::ZERO; LANES];
        for l in 0..LANES {
            gt[l] = A::grad(ys[l], ds[l]);
        }
        // Without this barrier LLVM merges the masking select into the sums below and turns it
        // into a branch on the data, mispredicted half the time after a ReLU (3× slower). Here
        // the mask stays a vector blend and costs one store and load per block.
        let gt = std::hint::black_box(gt);
        let mut g = [0.0f64; LANES];
        let mut d = [0.0f64; LANES];
        for l in 0..LANES {
            g[l] = gt[l].to_f64();
            d[l] = xs[l].to_f64() - mu;
        }
        for l in 0..LANES {
            sdy[l] += g[l];
            dot[l] += d[l] * g[l];
        }
        i += LANES;
    }
    for (l, j) in (full..n).enumerate() {
        let g = A::grad(y[j], dy[j]).to_f64();
        sdy[l] += g;
        dot[l] += (x[j].to_f64() - mu) * g;
    }
    (sdy.iter().sum(), dot.iter().sum())
}

fn check_shape(op: &'static str, len: usize, n: usize, c: usize, hw: usize) -> Result<()> {
    ensure!(c > 0, op, "channels must be positive, got {c}");
    ensure!(
        n * hw > 0,
        op,
        "need at least one value per channel, got n = {n}, hw = {hw}"
    );
    check_len(op, "input", len, n * c * hw)
}

fn check_param<T>(op: &'static str, what: &str, v: Option<&[T]>, c: usize) -> Result<()> {
    if let Some(v) = v {
        check_len(op, what, v.len(), c)?;
    }
    Ok(())
}

/// Runs `f(channel, plane)` over every `(n, c)` plane of `out` in parallel (whole samples at a time
/// when planes are small, so that `N × C` inputs do not spawn one task per element).
fn for_each_plane<U: Send>(
    out: &mut [U],
    c: usize,
    hw: usize,
    f: impl Fn(usize, usize, &mut [U]) + Sync,
) {
    if hw >= 512 {
        out.par_chunks_mut(hw)
            .enumerate()
            .for_each(|(p, o)| f(p % c, p * hw, o));
    } else {
        out.par_chunks_mut(c * hw).enumerate().for_each(|(ni, o)| {
            for (ch, plane) in o.chunks_mut(hw).enumerate() {
                f(ch, (ni * c + ch) * hw, plane);
            }
        });
    }
}

/// Per-channel batch mean and *biased* variance (divisor `n · hw`), as PyTorch's training-mode
/// `batch_norm` collects them: a two-pass computation (mean, then the mean of squared deviations)
/// accumulated in `f64` (eight partial sums per plane), parallel over channels.
pub fn channel_mean_var<T: Float>(
    x: &[T],
    n: usize,
    c: usize,
    hw: usize,
) -> Result<(Vec<T>, Vec<T>)> {
    const OP: &str = "batch_norm_stats";
    check_shape(OP, x.len(), n, c, hw)?;
    let count = (n * hw) as f64;
    let stats: Vec<(T, T)> = (0..c)
        .into_par_iter()
        .map(|ch| {
            dispatch(
                #[inline(always)]
                || {
                    let plane = |ni: usize| &x[(ni * c + ch) * hw..(ni * c + ch + 1) * hw];
                    let sum: f64 = (0..n).map(|ni| plane_sum(plane(ni))).sum();
                    let mean = sum / count;
                    let ss: f64 = (0..n).map(|ni| plane_sq_dev(plane(ni), mean)).sum();
                    (T::from_f64(mean), T::from_f64(ss / count))
                },
            )
        })
        .collect();
    Ok(stats.into_iter().unzip())
}

/// The batch-norm transform `y = (x - mean) / sqrt(var + eps) · γ + β` per channel, evaluated as
/// PyTorch's CPU kernel does: `α = γ / sqrt(var + eps)`, `y = x · α + (β - mean · α)`. `gamma` and
/// `beta` default to 1 and 0. Pass the batch statistics for training mode or the running statistics
/// for evaluation mode.
#[allow(clippy::too_many_arguments)]
pub fn batch_norm_forward<T: Float>(
    x: &[T],
    n: usize,
    c: usize,
    hw: usize,
    mean: &[T],
    var: &[T],
    gamma: Option<&[T]>,
    beta: Option<&[T]>,
    eps: f64,
) -> Result<Vec<T>> {
    batch_norm_forward_act(x, n, c, hw, mean, var, gamma, beta, eps, Activation::None)
}

/// [`batch_norm_forward`] followed by `act`, in the same pass over the data (PyTorch's
/// `BatchNorm2d` then `ReLU`/`ReLU6`, with the same values).
#[allow(clippy::too_many_arguments)]
pub fn batch_norm_forward_act<T: Float>(
    x: &[T],
    n: usize,
    c: usize,
    hw: usize,
    mean: &[T],
    var: &[T],
    gamma: Option<&[T]>,
    beta: Option<&[T]>,
    eps: f64,
    act: Activation,
) -> Result<Vec<T>> {
    const OP: &str = "batch_norm";
    check_fusable(OP, act)?;
    check_shape(OP, x.len(), n, c, hw)?;
    check_len(OP, "mean", mean.len(), c)?;
    check_len(OP, "var", var.len(), c)?;
    check_param(OP, "weight", gamma, c)?;
    check_param(OP, "bias", beta, c)?;
    ensure!(
        eps >= 0.0 && eps.is_finite(),
        OP,
        "eps must be finite and non-negative, got {eps}"
    );
    let eps_t = T::from_f64(eps);
    let coef: Vec<(T, T)> = (0..c)
        .map(|ch| {
            let invstd = T::ONE / (var[ch] + eps_t).sqrt();
            let alpha = gamma.map_or(invstd, |g| invstd * g[ch]);
            let shift = beta.map_or(T::ZERO, |b| b[ch]) - mean[ch] * alpha;
            (alpha, shift)
        })
        .collect();
    let fill = |y: &mut [MaybeUninit<T>]| {
        for_each_plane(y, c, hw, |ch, off, o| {
            let (a, b) = coef[ch];
            let len = o.len();
            let xs = &x[off..off + len];
            with_act!(act, A => dispatch(
                #[inline(always)]
                || {
                    for (v, &xv) in o.iter_mut().zip(xs) {
                        v.write(A::apply(xv * a + b));
                    }
                },
            ))
        })
    };
    // SAFETY: the planes of `for_each_plane` cover the output, and each is written in full (zipped
    // with the input plane of the same length).
    Ok(unsafe { written_vec(x.len(), fill) })
}

/// Fused training-mode batch-norm backward (PyTorch's `batch_norm_backward` with
/// `train = true`): gradients of `L = Σ dy · y` where `y` uses the *batch* statistics of `x`, so the
/// mean and variance are differentiated too. With `m = n · hw`, `invstd = 1 / sqrt(var + eps)`,
/// `x̂ = (x - mean) · invstd`, per channel:
/// `dβ = Σ dy`, `dγ = Σ dy · x̂`, `dx = γ · invstd · (dy - Σdy / m - x̂ · Σ(dy · x̂) / m)`.
///
/// `mean` and `var` are the batch mean and biased variance the forward used (from
/// [`channel_mean_var`]); `gamma` defaults to 1. Reductions accumulate in `f64`. Returns
/// `(dx, dgamma, dbeta)`.
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn batch_norm_backward_training<T: Float>(
    x: &[T],
    dy: &[T],
    n: usize,
    c: usize,
    hw: usize,
    mean: &[T],
    var: &[T],
    gamma: Option<&[T]>,
    eps: f64,
) -> Result<(Vec<T>, Vec<T>, Vec<T>)> {
    batch_norm_act_backward_training(
        x,
        &[],
        dy,
        n,
        c,
        hw,
        mean,
        var,
        gamma,
        eps,
        Activation::None,
    )
}

/// Batch norm fuses the ReLU family only (its backward reads the mask off the output).
fn check_fusable(op: &'static str, act: Activation) -> Result<()> {
    ensure!(
        act.fusable(),
        op,
        "cannot fuse {act:?}: batch norm fuses no activation, ReLU or ReLU6 (apply it as its own op)"
    );
    Ok(())
}

/// The operand checks of the backward kernels (`y` is only needed with an activation).
#[allow(clippy::too_many_arguments)]
fn check_backward<T: Float>(
    op: &'static str,
    x: &[T],
    y: &[T],
    dy: &[T],
    (n, c, hw): (usize, usize, usize),
    mean: &[T],
    var: &[T],
    gamma: Option<&[T]>,
    eps: f64,
    act: Activation,
) -> Result<()> {
    check_fusable(op, act)?;
    check_shape(op, x.len(), n, c, hw)?;
    check_len(op, "grad_output", dy.len(), x.len())?;
    if act != Activation::None {
        check_len(op, "output", y.len(), x.len())?;
    }
    check_len(op, "mean", mean.len(), c)?;
    check_len(op, "var", var.len(), c)?;
    check_param(op, "weight", gamma, c)?;
    ensure!(
        eps >= 0.0 && eps.is_finite(),
        op,
        "eps must be finite and non-negative, got {eps}"
    );
    Ok(())
}

/// Per channel `(Σ g, Σ (x - mean) · g)` with `g = dy · act'(y)`, in `f64`, parallel over
/// channels (see [`plane_grad_sums`]).
fn channel_grad_sums<T: Float>(
    x: &[T],
    y: &[T],
    dy: &[T],
    (n, c, hw): (usize, usize, usize),
    mean: &[T],
    act: Activation,
) -> Vec<(f64, f64)> {
    (0..c)
        .into_par_iter()
        .map(|ch| {
            let mu = mean[ch].to_f64();
            let (mut sdy, mut dot) = (0.0f64, 0.0f64);
            for ni in 0..n {
                let r = (ni * c + ch) * hw..(ni * c + ch + 1) * hw;
                let ys = act_output(act, y, dy, r.clone());
                let (xs, dys) = (&x[r.clone()], &dy[r]);
                let (s, d) = with_act!(act, A => dispatch(
                    #[inline(always)]
                    || plane_grad_sums::<T, A>(xs, ys, dys, mu),
                ));
                sdy += s;
                dot += d;
            }
            (sdy, dot)
        })
        .collect()
}

/// The backward of [`batch_norm_forward_act`] in training mode: `dy` (the gradient at the
/// activation's output `y`) is masked by the activation's derivative, read off `y`, and then goes
/// through [`batch_norm_backward_training`]. `y` may be empty for [`Activation::None`].
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn batch_norm_act_backward_training<T: Float>(
    x: &[T],
    y: &[T],
    dy: &[T],
    n: usize,
    c: usize,
    hw: usize,
    mean: &[T],
    var: &[T],
    gamma: Option<&[T]>,
    eps: f64,
    act: Activation,
) -> Result<(Vec<T>, Vec<T>, Vec<T>)> {
    const OP: &str = "batch_norm_backward";
    check_backward(OP, x, y, dy, (n, c, hw), mean, var, gamma, eps, act)?;
    let m = (n * hw) as f64;
    // Per channel: (invstd, Σ dy, Σ (x - mean) · dy).
    let sums: Vec<(f64, f64, f64)> = channel_grad_sums(x, y, dy, (n, c, hw), mean, act)
        .into_iter()
        .zip(var)
        .map(|((sdy, dot), v)| (1.0 / (v.to_f64() + eps).sqrt(), sdy, dot))
        .collect();
    let dgamma: Vec<T> = sums
        .iter()
        .map(|&(is, _, dot)| T::from_f64(dot * is))
        .collect();
    let dbeta: Vec<T> = sums.iter().map(|&(_, sdy, _)| T::from_f64(sdy)).collect();
    // dx = (dy - mean_dy - (x - mean) · proj) · (invstd · γ), proj = dot · invstd² / m.
    let coef: Vec<(T, T, T, T)> = (0..c)
        .map(|ch| {
            let (is, sdy, dot) = sums[ch];
            let g = gamma.map_or(1.0, |g| g[ch].to_f64());
            (
                T::from_f64(sdy / m),
                T::from_f64(dot * is * is / m),
                T::from_f64(is * g),
                mean[ch],
            )
        })
        .collect();
    let fill = |dx: &mut [MaybeUninit<T>]| {
        for_each_plane(dx, c, hw, |ch, off, o| {
            let (mdy, proj, scale, mu) = coef[ch];
            let len = o.len();
            let (xs, dys) = (&x[off..off + len], &dy[off..off + len]);
            let ys = act_output(act, y, dy, off..off + len);
            with_act!(act, A => dispatch(
                #[inline(always)]
                || {
                    for (((d, &xv), &yv), &g) in o.iter_mut().zip(xs).zip(ys).zip(dys) {
                        d.write((A::grad(yv, g) - mdy - (xv - mu) * proj) * scale);
                    }
                },
            ))
        })
    };
    // SAFETY: every plane is written in full (zipped with input planes of its length; `ys` is a
    // plane of `y`, or of `dy` when there is no activation).
    let dx = unsafe { written_vec(x.len(), fill) };
    Ok((dx, dgamma, dbeta))
}

/// The backward of [`batch_norm_forward_act`] in evaluation mode, where `mean` and `var` are
/// constants (the running statistics): with `g = dy · act'(y)` and `invstd = 1 / sqrt(var + eps)`,
/// per channel `dx = g · γ · invstd`, `dγ = Σ g · (x - mean) · invstd`, `dβ = Σ g`. `gamma`
/// defaults to 1; `y` may be empty for [`Activation::None`]. Returns `(dx, dgamma, dbeta)`.
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn batch_norm_act_backward_eval<T: Float>(
    x: &[T],
    y: &[T],
    dy: &[T],
    n: usize,
    c: usize,
    hw: usize,
    mean: &[T],
    var: &[T],
    gamma: Option<&[T]>,
    eps: f64,
    act: Activation,
) -> Result<(Vec<T>, Vec<T>, Vec<T>)> {
    const OP: &str = "batch_norm_eval_backward";
    check_backward(OP, x, y, dy, (n, c, hw), mean, var, gamma, eps, act)?;
    let invstd: Vec<f64> = var
        .iter()
        .map(|v| 1.0 / (v.to_f64() + eps).sqrt())
        .collect();
    let sums = channel_grad_sums(x, y, dy, (n, c, hw), mean, act);
    let dgamma = (0..c)
        .map(|ch| T::from_f64(sums[ch].1 * invstd[ch]))
        .collect();
    let dbeta = sums.iter().map(|&(s, _)| T::from_f64(s)).collect();
    let scale: Vec<T> = (0..c)
        .map(|ch| T::from_f64(invstd[ch] * gamma.map_or(1.0, |g| g[ch].to_f64())))
        .collect();
    let fill = |dx: &mut [MaybeUninit<T>]| {
        for_each_plane(dx, c, hw, |ch, off, o| {
            let len = o.len();
            let dys = &dy[off..off + len];
            let ys = act_output(act, y, dy, off..off + len);
            let k = scale[ch];
            with_act!(act, A => dispatch(
                #[inline(always)]
                || {
                    for ((d, &yv), &g) in o.iter_mut().zip(ys).zip(dys) {
                        d.write(A::grad(yv, g) * k);
                    }
                },
            ))
        })
    };
    // SAFETY: as in the training backward, every plane is written in full.
    let dx = unsafe { written_vec(x.len(), fill) };
    Ok((dx, dgamma, dbeta))
}

/// PyTorch's running-statistics update in training mode:
/// `running_mean = (1 - m) · running_mean + m · mean` and
/// `running_var = (1 - m) · running_var + m · var · count / (count - 1)` (the *unbiased* batch
/// variance), where `count = n · hw` is the number of values per channel and `m` the momentum.
/// Fails when `count < 2` (PyTorch refuses training-mode batch norm with one value per channel).
pub fn update_running_stats<T: Float>(
    running_mean: &mut [T],
    running_var: &mut [T],
    mean: &[T],
    biased_var: &[T],
    count: usize,
    momentum: f64,
) -> Result<()> {
    const OP: &str = "batch_norm_update_stats";
    let c = running_mean.len();
    check_len(OP, "running_var", running_var.len(), c)?;
    check_len(OP, "mean", mean.len(), c)?;
    check_len(OP, "var", biased_var.len(), c)?;
    ensure!(
        count >= 2,
        OP,
        "expected more than 1 value per channel when training, got count = {count}"
    );
    ensure!(
        momentum.is_finite(),
        OP,
        "momentum must be finite, got {momentum}"
    );
    let bessel = count as f64 / (count - 1) as f64;
    for ch in 0..c {
        let rm = running_mean[ch].to_f64();
        let rv = running_var[ch].to_f64();
        running_mean[ch] = T::from_f64((1.0 - momentum) * rm + momentum * mean[ch].to_f64());
        running_var[ch] =
            T::from_f64((1.0 - momentum) * rv + momentum * biased_var[ch].to_f64() * bessel);
    }
    Ok(())
}
