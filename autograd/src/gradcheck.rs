//! A numerical gradient checker in f64, for built-in ops and for users' own.
//!
//! For a function `f` of some tensors, the checker draws a random weighting `w` of the output and
//! compares the analytic gradient of `L = Σ w·f(x)` (one backward pass: the full vector-Jacobian
//! product) with central differences `(L(x+ε) − L(x−ε)) / 2ε` for every input element. Defaults
//! are PyTorch `gradcheck`'s: ε = 1e-6, atol = 1e-5, rtol = 1e-3.

use std::fmt;

use fathom_tensor::{Error, Result, Rng, Tensor};

use crate::Var;

/// Settings of [`gradcheck`].
#[derive(Clone, Debug)]
pub struct GradcheckOptions {
    /// Finite-difference step.
    pub eps: f64,
    /// Absolute tolerance.
    pub atol: f64,
    /// Relative tolerance (relative to the numerical gradient).
    pub rtol: f64,
    /// Seed of the output weighting.
    pub seed: u64,
}

impl Default for GradcheckOptions {
    fn default() -> Self {
        GradcheckOptions {
            eps: 1e-6,
            atol: 1e-5,
            rtol: 1e-3,
            seed: 0,
        }
    }
}

/// One element whose analytic and numerical gradients disagree.
#[derive(Clone, Debug)]
pub struct Mismatch {
    /// Which input.
    pub input: usize,
    /// Flat index within that input.
    pub index: usize,
    /// Gradient from the backward pass.
    pub analytic: f64,
    /// Gradient from central differences.
    pub numeric: f64,
}

/// The outcome of [`gradcheck`].
#[derive(Clone, Debug)]
pub struct GradcheckReport {
    /// Elements checked.
    pub checked: usize,
    /// Elements out of tolerance (the first few are kept).
    pub mismatches: Vec<Mismatch>,
    /// Number of elements out of tolerance.
    pub failed: usize,
    /// Largest |analytic − numeric| seen.
    pub max_abs_err: f64,
}

impl GradcheckReport {
    /// True when every element is within tolerance.
    pub fn passed(&self) -> bool {
        self.failed == 0
    }
}

impl fmt::Display for GradcheckReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "gradcheck: {} of {} elements out of tolerance, max |err| {:e}",
            self.failed, self.checked, self.max_abs_err
        )?;
        for m in &self.mismatches {
            write!(
                f,
                "\n  input {} [{}]: analytic {:e}, numeric {:e}",
                m.input, m.index, m.analytic, m.numeric
            )?;
        }
        Ok(())
    }
}

/// Checks the gradients of `f` at `inputs` (each becomes a parameter) against central differences.
pub fn gradcheck(
    f: impl Fn(&[Var<f64>]) -> Result<Var<f64>>,
    inputs: &[Tensor<f64>],
    opts: &GradcheckOptions,
) -> Result<GradcheckReport> {
    let params: Vec<Var<f64>> = inputs.iter().map(|t| Var::param(t.clone())).collect();
    let y = f(&params)?;
    let mut rng = Rng::seed(opts.seed);
    let w = Tensor::rand_uniform(y.shape(), -1.0, 1.0, &mut rng);
    let grads = y.backward_with(w.clone())?;
    let loss = |xs: &[Tensor<f64>]| -> Result<f64> {
        let vars: Vec<Var<f64>> = xs.iter().map(|t| Var::constant(t.clone())).collect();
        let out = f(&vars)?;
        if out.shape() != w.shape() {
            return Err(Error::invalid(
                "gradcheck",
                format!(
                    "output shape changed from {:?} to {:?}",
                    w.shape(),
                    out.shape()
                ),
            ));
        }
        Ok(out
            .value()
            .data()
            .iter()
            .zip(w.data())
            .map(|(a, b)| a * b)
            .sum())
    };
    let mut report = GradcheckReport {
        checked: 0,
        mismatches: vec![],
        failed: 0,
        max_abs_err: 0.0,
    };
    let mut xs: Vec<Tensor<f64>> = inputs.to_vec();
    for i in 0..xs.len() {
        let analytic = grads
            .get(&params[i])
            .cloned()
            .unwrap_or_else(|| Tensor::zeros(inputs[i].shape()));
        for k in 0..xs[i].numel() {
            let orig = xs[i].data()[k];
            xs[i].data_mut()[k] = orig + opts.eps;
            let up = loss(&xs)?;
            xs[i].data_mut()[k] = orig - opts.eps;
            let down = loss(&xs)?;
            xs[i].data_mut()[k] = orig;
            let numeric = (up - down) / (2.0 * opts.eps);
            let a = analytic.data()[k];
            let err = (a - numeric).abs();
            report.checked += 1;
            report.max_abs_err = report.max_abs_err.max(err);
            if err > opts.atol + opts.rtol * numeric.abs() || !a.is_finite() {
                report.failed += 1;
                if report.mismatches.len() < 8 {
                    report.mismatches.push(Mismatch {
                        input: i,
                        index: k,
                        analytic: a,
                        numeric,
                    });
                }
            }
        }
    }
    Ok(report)
}
