//! Batch-norm kernels: statistics and transform against direct formulas, the fused training-mode
//! backward against central differences and an independent chain-rule derivation, the running-stats
//! update against hand-computed values, and error messages.

use fathom_tensor::kernels::batch_norm::*;
use fathom_tensor::Rng;
use fathom_testkit::{assert_close, config, max_abs};
use proptest::prelude::*;

/// Naive per-channel mean and biased variance (two passes, f64).
fn naive_stats(x: &[f64], n: usize, c: usize, hw: usize) -> (Vec<f64>, Vec<f64>) {
    let m = (n * hw) as f64;
    let mut mean = vec![0.0; c];
    let mut var = vec![0.0; c];
    for ch in 0..c {
        let vals: Vec<f64> = (0..n)
            .flat_map(|ni| (0..hw).map(move |k| (ni, k)))
            .map(|(ni, k)| x[(ni * c + ch) * hw + k])
            .collect();
        mean[ch] = vals.iter().sum::<f64>() / m;
        var[ch] = vals
            .iter()
            .map(|v| (v - mean[ch]) * (v - mean[ch]))
            .sum::<f64>()
            / m;
    }
    (mean, var)
}

/// Training-mode forward with batch statistics, the function whose derivative the backward returns.
fn train_forward(
    x: &[f64],
    n: usize,
    c: usize,
    hw: usize,
    gamma: &[f64],
    beta: &[f64],
    eps: f64,
) -> Vec<f64> {
    let (mean, var) = channel_mean_var(x, n, c, hw).unwrap();
    batch_norm_forward(x, n, c, hw, &mean, &var, Some(gamma), Some(beta), eps).unwrap()
}

/// The textbook chain rule through x̂, var and mean, written independently of the fused formula.
fn chain_rule_backward(
    x: &[f64],
    dy: &[f64],
    n: usize,
    c: usize,
    hw: usize,
    gamma: &[f64],
    eps: f64,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (mean, var) = naive_stats(x, n, c, hw);
    let m = (n * hw) as f64;
    let mut dx = vec![0.0; x.len()];
    let (mut dg, mut db) = (vec![0.0; c], vec![0.0; c]);
    for ch in 0..c {
        let idx: Vec<usize> = (0..n)
            .flat_map(|ni| (0..hw).map(move |k| (ni * c + ch) * hw + k))
            .collect();
        let inv = 1.0 / (var[ch] + eps).sqrt();
        let mut dvar = 0.0;
        let mut dmean = 0.0;
        let mut sum_centered = 0.0;
        for &i in &idx {
            let xhat = (x[i] - mean[ch]) * inv;
            dg[ch] += dy[i] * xhat;
            db[ch] += dy[i];
            let dxhat = dy[i] * gamma[ch];
            dvar += dxhat * (x[i] - mean[ch]) * -0.5 * inv * inv * inv;
            dmean += -dxhat * inv;
            sum_centered += -2.0 * (x[i] - mean[ch]);
        }
        dmean += dvar * sum_centered / m;
        for &i in &idx {
            dx[i] = dy[i] * gamma[ch] * inv + dvar * 2.0 * (x[i] - mean[ch]) / m + dmean / m;
        }
    }
    (dx, dg, db)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

proptest! {
    #![proptest_config(config(128))]

    #[test]
    fn stats_and_forward_match_direct_formula(
        (n, c, hw) in (1usize..=4, 1usize..=4, 1usize..=12),
        seed in any::<u64>(),
        affine in any::<bool>(),
    ) {
        let mut rng = Rng::seed(seed);
        let x: Vec<f64> = rng.normal_vec(n * c * hw, 0.5, 2.0);
        let gamma: Vec<f64> = rng.uniform_vec(c, 0.5, 1.5);
        let beta: Vec<f64> = rng.uniform_vec(c, -1.0, 1.0);
        let eps = 1e-5;
        let (mean, var) = channel_mean_var(&x, n, c, hw).unwrap();
        let (nm, nv) = naive_stats(&x, n, c, hw);
        assert_close(&mean, &nm, 1e-13, 1e-13, "mean");
        assert_close(&var, &nv, 1e-12, 1e-13, "var");
        let (g, b) = if affine { (Some(&gamma[..]), Some(&beta[..])) } else { (None, None) };
        let y = batch_norm_forward(&x, n, c, hw, &mean, &var, g, b, eps).unwrap();
        let want: Vec<f64> = (0..x.len())
            .map(|i| {
                let ch = (i / hw) % c;
                let xhat = (x[i] - nm[ch]) / (nv[ch] + eps).sqrt();
                if affine { xhat * gamma[ch] + beta[ch] } else { xhat }
            })
            .collect();
        assert_close(&y, &want, 1e-12, 1e-12, "batch_norm_forward f64");
        // f32 against the f64 result.
        let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
        let gf: Vec<f32> = gamma.iter().map(|&v| v as f32).collect();
        let bf: Vec<f32> = beta.iter().map(|&v| v as f32).collect();
        let (mf, vf) = channel_mean_var(&xf, n, c, hw).unwrap();
        let (gf, bf) = if affine { (Some(&gf[..]), Some(&bf[..])) } else { (None, None) };
        let yf = batch_norm_forward(&xf, n, c, hw, &mf, &vf, gf, bf, eps).unwrap();
        let yf64: Vec<f64> = yf.iter().map(|&v| v as f64).collect();
        assert_close(&yf64, &want, 1e-4, 1e-4, "batch_norm_forward f32");
    }

    #[test]
    fn backward_training_matches_finite_differences_and_chain_rule(
        (n, c, hw) in (1usize..=3, 1usize..=3, 1usize..=6),
        seed in any::<u64>(),
    ) {
        prop_assume!(n * hw >= 2);
        let mut rng = Rng::seed(seed);
        let x: Vec<f64> = rng.normal_vec(n * c * hw, 0.0, 1.5);
        let dy: Vec<f64> = rng.normal_vec(n * c * hw, 0.0, 1.0);
        let gamma: Vec<f64> = rng.uniform_vec(c, 0.5, 1.5);
        let beta: Vec<f64> = rng.uniform_vec(c, -1.0, 1.0);
        let eps = 1e-3;
        let (mean, var) = channel_mean_var(&x, n, c, hw).unwrap();
        let (dx, dg, db) = batch_norm_backward_training(&x, &dy, n, c, hw, &mean, &var, Some(&gamma), eps).unwrap();

        let (cx, cg, cb) = chain_rule_backward(&x, &dy, n, c, hw, &gamma, eps);
        assert_close(&dx, &cx, 1e-9, 1e-10, "dx vs chain rule");
        assert_close(&dg, &cg, 1e-10, 1e-10, "dgamma vs chain rule");
        assert_close(&db, &cb, 1e-12, 1e-12, "dbeta vs chain rule");

        let loss = |x: &[f64], g: &[f64], b: &[f64]| dot(&dy, &train_forward(x, n, c, hw, g, b, eps));
        let h = 1e-5;
        let tol = 1e-6 * (1.0 + max_abs(&dx));
        let mut xp = x.clone();
        for i in 0..x.len() {
            xp[i] = x[i] + h;
            let lp = loss(&xp, &gamma, &beta);
            xp[i] = x[i] - h;
            let lm = loss(&xp, &gamma, &beta);
            xp[i] = x[i];
            let fd = (lp - lm) / (2.0 * h);
            prop_assert!((fd - dx[i]).abs() < tol, "dx[{}]: fd {} vs {}", i, fd, dx[i]);
        }
        let mut gp = gamma.clone();
        let mut bp = beta.clone();
        for ch in 0..c {
            gp[ch] = gamma[ch] + h;
            let lp = loss(&x, &gp, &beta);
            gp[ch] = gamma[ch] - h;
            let lm = loss(&x, &gp, &beta);
            gp[ch] = gamma[ch];
            prop_assert!(((lp - lm) / (2.0 * h) - dg[ch]).abs() < 1e-6 * (1.0 + dg[ch].abs()));
            bp[ch] = beta[ch] + h;
            let lp = loss(&x, &gamma, &bp);
            bp[ch] = beta[ch] - h;
            let lm = loss(&x, &gamma, &bp);
            bp[ch] = beta[ch];
            prop_assert!(((lp - lm) / (2.0 * h) - db[ch]).abs() < 1e-6 * (1.0 + db[ch].abs()));
        }

        // gamma = None means gamma = 1.
        let ones = vec![1.0; c];
        let (dx1, _, _) = batch_norm_backward_training(&x, &dy, n, c, hw, &mean, &var, None, eps).unwrap();
        let (dx2, _, _) = batch_norm_backward_training(&x, &dy, n, c, hw, &mean, &var, Some(&ones), eps).unwrap();
        prop_assert_eq!(dx1, dx2);

        // f32 against f64.
        let f = |v: &[f64]| v.iter().map(|&a| a as f32).collect::<Vec<f32>>();
        let (mf, vf) = channel_mean_var(&f(&x), n, c, hw).unwrap();
        let (dxf, dgf, dbf) = batch_norm_backward_training(&f(&x), &f(&dy), n, c, hw, &mf, &vf, Some(&f(&gamma)), eps).unwrap();
        let back = |v: &[f32]| v.iter().map(|&a| a as f64).collect::<Vec<f64>>();
        assert_close(&back(&dxf), &dx, 1e-3, 1e-4 * (1.0 + max_abs(&dx)), "dx f32");
        assert_close(&back(&dgf), &dg, 1e-3, 1e-4 * (1.0 + max_abs(&dg)), "dgamma f32");
        assert_close(&back(&dbf), &db, 1e-4, 1e-4 * (1.0 + max_abs(&db)), "dbeta f32");
    }
}

#[test]
fn stats_are_sound_for_large_offsets_in_f32() {
    // Values 1e4 + small noise: a naive E[x²] - E[x]² in f32 would lose every digit of the variance.
    let mut rng = Rng::seed(11);
    let (n, c, hw) = (4, 2, 1000);
    let x64: Vec<f64> = rng
        .normal_vec::<f64>(n * c * hw, 1e4, 0.01)
        .iter()
        .map(|&v| v as f32 as f64)
        .collect();
    let x32: Vec<f32> = x64.iter().map(|&v| v as f32).collect();
    let (_, v32) = channel_mean_var(&x32, n, c, hw).unwrap();
    let (_, v64) = naive_stats(&x64, n, c, hw);
    for ch in 0..c {
        assert!(
            ((v32[ch] as f64) - v64[ch]).abs() < 1e-3 * v64[ch],
            "channel {ch}: {} vs {}",
            v32[ch],
            v64[ch]
        );
    }
}

#[test]
fn n_by_c_inputs_and_eval_mode() {
    // N × C (hw = 1): channel 0 = [1, 3], channel 1 = [2, 6].
    let x = [1.0f64, 2.0, 3.0, 6.0];
    let (mean, var) = channel_mean_var(&x, 2, 2, 1).unwrap();
    assert_eq!(mean, vec![2.0, 4.0]);
    assert_eq!(var, vec![1.0, 4.0]);
    let y = batch_norm_forward(
        &x,
        2,
        2,
        1,
        &mean,
        &var,
        Some(&[2.0, 1.0]),
        Some(&[0.5, 0.0]),
        0.0,
    )
    .unwrap();
    assert_close(&y, &[-1.5, -1.0, 2.5, 1.0], 1e-15, 1e-15, "N×C forward");
    // Eval mode with running statistics: a plain affine map.
    let y = batch_norm_forward(&x, 2, 2, 1, &[0.0, 0.0], &[3.0, 3.0], None, None, 1.0).unwrap();
    assert_close(&y, &[0.5, 1.0, 1.5, 3.0], 1e-15, 1e-15, "eval forward");
}

#[test]
fn running_stats_use_unbiased_variance() {
    let mut rm = vec![0.0f64, 1.0];
    let mut rv = vec![1.0f64, 1.0];
    // count = 4: unbiased = biased · 4/3.
    update_running_stats(&mut rm, &mut rv, &[2.0, 3.0], &[3.0, 0.75], 4, 0.1).unwrap();
    assert_close(&rm, &[0.2, 1.2], 1e-15, 1e-15, "running_mean");
    assert_close(
        &rv,
        &[0.9 + 0.1 * 4.0, 0.9 + 0.1 * 1.0],
        1e-15,
        1e-15,
        "running_var",
    );
    // momentum 1 replaces, momentum 0 keeps.
    let mut rm = vec![5.0f32];
    let mut rv = vec![5.0f32];
    update_running_stats(&mut rm, &mut rv, &[1.0], &[1.0], 2, 1.0).unwrap();
    assert_eq!((rm[0], rv[0]), (1.0, 2.0));
    update_running_stats(&mut rm, &mut rv, &[9.0], &[9.0], 2, 0.0).unwrap();
    assert_eq!((rm[0], rv[0]), (1.0, 2.0));
}

#[test]
fn batch_norm_errors() {
    let e = channel_mean_var(&[0.0f32; 5], 1, 2, 3)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("batch_norm_stats") && e.contains("input") && e.contains('6'),
        "{e}"
    );
    let x = [0.0f32; 6];
    let e = batch_norm_forward(&x, 1, 2, 3, &[0.0; 1], &[1.0; 2], None, None, 1e-5)
        .unwrap_err()
        .to_string();
    assert!(e.contains("batch_norm") && e.contains("mean"), "{e}");
    let e = batch_norm_forward(
        &x,
        1,
        2,
        3,
        &[0.0; 2],
        &[1.0; 2],
        Some(&[1.0; 3]),
        None,
        1e-5,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("weight"), "{e}");
    let e = batch_norm_forward(
        &x,
        1,
        2,
        3,
        &[0.0; 2],
        &[1.0; 2],
        None,
        Some(&[1.0; 1]),
        1e-5,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("bias"), "{e}");
    let e = batch_norm_forward(&x, 1, 2, 3, &[0.0; 2], &[1.0; 2], None, None, -1.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("eps"), "{e}");
    let e = batch_norm_backward_training(&x, &[0.0; 5], 1, 2, 3, &[0.0; 2], &[1.0; 2], None, 1e-5)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("batch_norm_backward") && e.contains("grad_output"),
        "{e}"
    );
    let e = update_running_stats(
        &mut [0.0f32; 2],
        &mut [0.0; 2],
        &[0.0; 2],
        &[0.0; 2],
        1,
        0.1,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("more than 1 value per channel"), "{e}");
    let e = update_running_stats(
        &mut [0.0f32; 2],
        &mut [0.0; 1],
        &[0.0; 2],
        &[0.0; 2],
        4,
        0.1,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("running_var"), "{e}");
}
