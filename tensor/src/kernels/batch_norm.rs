//! Batch normalisation over `n × c × hw` (NCHW with `hw = h · w`; `hw = 1` for `N × C` inputs):
//! per-channel batch statistics, the normalising transform, the fused training-mode backward and
//! the running-statistics update, with PyTorch's semantics.
//!
//! Statistics and reductions accumulate in `f64` (PyTorch's CPU `acc_type` for `f32` is `double`)
//! and run in parallel over channels; the elementwise passes run in parallel over planes.

use rayon::prelude::*;

use super::pool::check_len;
use crate::{ensure, Float, Result};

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

/// Visits every element of channel `ch` in memory order (sample by sample).
fn channel_fold<T: Float>(
    x: &[T],
    n: usize,
    c: usize,
    hw: usize,
    ch: usize,
    mut f: impl FnMut(usize, T),
) {
    for ni in 0..n {
        let base = (ni * c + ch) * hw;
        for (k, &v) in x[base..base + hw].iter().enumerate() {
            f(base + k, v);
        }
    }
}

/// Runs `f(channel, plane)` over every `(n, c)` plane of `out` in parallel (whole samples at a time
/// when planes are small, so that `N × C` inputs do not spawn one task per element).
fn for_each_plane<T: Float>(
    out: &mut [T],
    c: usize,
    hw: usize,
    f: impl Fn(usize, usize, &mut [T]) + Sync,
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
/// accumulated in `f64`, parallel over channels.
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
            let mut sum = 0.0f64;
            channel_fold(x, n, c, hw, ch, |_, v| sum += v.to_f64());
            let mean = sum / count;
            let mut ss = 0.0f64;
            channel_fold(x, n, c, hw, ch, |_, v| {
                let d = v.to_f64() - mean;
                ss += d * d;
            });
            (T::from_f64(mean), T::from_f64(ss / count))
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
    const OP: &str = "batch_norm";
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
    let mut y = vec![T::ZERO; x.len()];
    for_each_plane(&mut y, c, hw, |ch, off, o| {
        let (a, b) = coef[ch];
        let len = o.len();
        for (v, &xv) in o.iter_mut().zip(&x[off..off + len]) {
            *v = xv * a + b;
        }
    });
    Ok(y)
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
    const OP: &str = "batch_norm_backward";
    check_shape(OP, x.len(), n, c, hw)?;
    check_len(OP, "grad_output", dy.len(), x.len())?;
    check_len(OP, "mean", mean.len(), c)?;
    check_len(OP, "var", var.len(), c)?;
    check_param(OP, "weight", gamma, c)?;
    ensure!(
        eps >= 0.0 && eps.is_finite(),
        OP,
        "eps must be finite and non-negative, got {eps}"
    );
    let m = (n * hw) as f64;
    // Per channel: (invstd, Σ dy, Σ (x - mean) · dy).
    let sums: Vec<(f64, f64, f64)> = (0..c)
        .into_par_iter()
        .map(|ch| {
            let mu = mean[ch].to_f64();
            let (mut sdy, mut dot) = (0.0f64, 0.0f64);
            channel_fold(x, n, c, hw, ch, |i, v| {
                let g = dy[i].to_f64();
                sdy += g;
                dot += (v.to_f64() - mu) * g;
            });
            let invstd = 1.0 / (var[ch].to_f64() + eps).sqrt();
            (invstd, sdy, dot)
        })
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
    let mut dx = vec![T::ZERO; x.len()];
    for_each_plane(&mut dx, c, hw, |ch, off, o| {
        let (mdy, proj, scale, mu) = coef[ch];
        let len = o.len();
        for ((d, &xv), &g) in o
            .iter_mut()
            .zip(&x[off..off + len])
            .zip(&dy[off..off + len])
        {
            *d = (g - mdy - (xv - mu) * proj) * scale;
        }
    });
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
