//! fastai's learning-rate finder: an exponential sweep with smoothed losses, a divergence stop,
//! and the valley / minimum / steep / slide suggestions; the weights and optimizer state are restored after.

use fathom_tensor::{Float, Result};

use super::Optimizer;
use crate::param::Param;

/// Settings of [`lr_find`] (fastai's defaults).
#[derive(Clone, Copy, Debug)]
pub struct LrFindOptions {
    /// First learning rate (1e-7).
    pub start_lr: f64,
    /// Last learning rate (10).
    pub end_lr: f64,
    /// Number of steps (100).
    pub num_it: usize,
    /// Stop when the smoothed loss exceeds 4× the best (true).
    pub stop_div: bool,
    /// Smoothing factor of the loss average (0.98).
    pub beta: f64,
}

impl Default for LrFindOptions {
    fn default() -> Self {
        LrFindOptions {
            start_lr: 1e-7,
            end_lr: 10.0,
            num_it: 100,
            stop_div: true,
            beta: 0.98,
        }
    }
}

/// The sweep and fastai's three suggestions.
#[derive(Clone, Debug)]
pub struct LrFindResult {
    /// Learning rate of each step taken.
    pub lrs: Vec<f64>,
    /// Smoothed loss of each step.
    pub losses: Vec<f64>,
    /// fastai's `valley` suggestion (its default).
    pub valley: f64,
    /// fastai's `minimum`: the lr of the lowest loss, divided by 10.
    pub minimum: f64,
    /// fastai's `steep`: the lr of the steepest descent.
    pub steep: f64,
    /// fastai's `slide`: the interval slide rule (see [`slide`]).
    pub slide: f64,
}

/// Runs fastai's sweep: at step `i` the rate is `start·(end/start)^(i/num_it)`; `step(lr)` must run
/// one training step at that rate and return its loss. Every parameter in `params` and the
/// optimizer state are restored afterwards.
pub fn lr_find<T: Float, O: Optimizer<T>>(
    params: &[Param<T>],
    opt: &mut O,
    opts: &LrFindOptions,
    mut step: impl FnMut(&mut O, f64) -> Result<f64>,
) -> Result<LrFindResult> {
    let saved: Vec<_> = params.iter().map(|p| p.value()).collect();
    let saved_state = opt.state();
    let saved_lrs: Vec<f64> = opt.groups().iter().map(|g| g.lr).collect();
    let (mut lrs, mut losses) = (vec![], vec![]);
    let (mut avg, mut best) = (0.0f64, f64::INFINITY);
    for i in 0..opts.num_it {
        let lr = opts.start_lr * (opts.end_lr / opts.start_lr).powf(i as f64 / opts.num_it as f64);
        opt.set_lr(lr);
        let loss = step(opt, lr)?;
        avg = opts.beta * avg + (1.0 - opts.beta) * loss;
        let smooth = avg / (1.0 - opts.beta.powi(i as i32 + 1));
        lrs.push(lr);
        losses.push(smooth);
        if smooth < best {
            best = smooth;
        }
        if !smooth.is_finite() || (opts.stop_div && smooth > 4.0 * best) {
            break;
        }
    }
    for (p, v) in params.iter().zip(saved) {
        p.set(v)?;
    }
    opt.load_state(&saved_state)?;
    opt.groups_mut()
        .iter_mut()
        .zip(saved_lrs)
        .for_each(|(g, lr)| g.lr = lr);
    let (valley, minimum, steep) = suggestions(&lrs, &losses, opts.num_it);
    let (l, y) = trimmed(&lrs, &losses, opts.num_it);
    let slide = slide(l, y, SlideOptions::default());
    Ok(LrFindResult {
        lrs,
        losses,
        valley,
        minimum,
        steep,
        slide,
    })
}

/// The part of a sweep fastai's suggestions read: `[num_it/10 .. len − 5]`, cut at the first
/// non-finite loss.
pub fn trimmed<'a>(lrs: &'a [f64], losses: &'a [f64], num_it: usize) -> (&'a [f64], &'a [f64]) {
    let lo = (num_it / 10).min(lrs.len().saturating_sub(1));
    let hi = lrs.len().saturating_sub(5).max(lo + 1).min(lrs.len());
    let (l, y) = (&lrs[lo..hi], &losses[lo..hi]);
    let end = y.iter().position(|v| !v.is_finite()).unwrap_or(y.len());
    (&l[..end], &y[..end])
}

/// The settings of fastai's `slide` suggestion (its defaults in `Default`).
#[derive(Clone, Copy, Debug)]
pub struct SlideOptions {
    /// Width of the sliding interval, in sweep steps (15).
    pub lr_diff: usize,
    /// Largest difference of the loss slopes at the interval's ends that stops the slide (0.005).
    pub thresh: f64,
    /// Factor applied to the suggestion (1).
    pub adjust_value: f64,
}

impl Default for SlideOptions {
    fn default() -> Self {
        SlideOptions {
            lr_diff: 15,
            thresh: 0.005,
            adjust_value: 1.0,
        }
    }
}

/// fastai's `slide` (an interval slide rule) on a trimmed sweep: with `g` the loss's gradient
/// over the steps (`np.gradient`: central differences, one-sided at the ends), an interval of
/// `lr_diff` steps slides left from the end while `|g[right] − g[left]| > thresh`; the
/// suggestion is the lr at the interval's left end where it stops, times `adjust_value`. NaN
/// for a sweep shorter than `lr_diff + 1` steps (fastai raises there).
pub fn slide(lrs: &[f64], losses: &[f64], o: SlideOptions) -> f64 {
    let n = losses.len().min(lrs.len());
    if n <= o.lr_diff || n < 2 {
        return f64::NAN;
    }
    let y = losses;
    let g: Vec<f64> = (0..n)
        .map(|i| match i {
            0 => y[1] - y[0],
            i if i == n - 1 => y[n - 1] - y[n - 2],
            i => (y[i + 1] - y[i - 1]) / 2.0,
        })
        .collect();
    let mut r = n - 1;
    let mut l = r as isize - o.lr_diff as isize;
    let mut local = lrs[l as usize];
    while l >= 0 && (g[r] - g[l as usize]).abs() > o.thresh {
        local = lrs[l as usize];
        r -= 1;
        l -= 1;
    }
    local * o.adjust_value
}

/// fastai's suggestions over the trimmed sweep `[num_it/10 .. len−5]`.
pub fn suggestions(lrs: &[f64], losses: &[f64], num_it: usize) -> (f64, f64, f64) {
    let (l, y) = trimmed(lrs, losses, num_it);
    if l.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let argmin = (0..y.len()).fold(0, |b, i| if y[i] < y[b] { i } else { b });
    let minimum = l[argmin] / 10.0;
    let steep = if l.len() > 1 {
        let g: Vec<f64> = (0..l.len() - 1)
            .map(|i| (y[i + 1] - y[i]) / (l[i + 1].ln() - l[i].ln()))
            .collect();
        l[(0..g.len()).fold(0, |b, i| if g[i] < g[b] { i } else { b })]
    } else {
        l[0]
    };
    // valley: the longest decreasing subsequence of the losses; fastai suggests the point
    // ⌊len/3⌋ + ⌊len/6⌋ into it.
    // Signed arithmetic as in fastai's Python: a wholly decreasing curve gives max_start = −1.
    let n = y.len();
    let mut lds = vec![1isize; n];
    let (mut max_start, mut max_end) = (0isize, 0usize);
    for i in 1..n {
        for j in 0..i {
            if y[i] < y[j] && lds[i] < lds[j] + 1 {
                lds[i] = lds[j] + 1;
            }
            if lds[max_end] < lds[i] {
                max_end = i;
                max_start = max_end as isize - lds[max_end];
            }
        }
    }
    let sections = (max_end as isize - max_start) as f64 / 3.0;
    let mut idx = max_start + sections as isize + (sections / 2.0) as isize;
    if idx < 0 {
        idx += n as isize; // Python's negative index
    }
    let idx = (idx as usize).min(n - 1);
    (l[idx], minimum, steep)
}
