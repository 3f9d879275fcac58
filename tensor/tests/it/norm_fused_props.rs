//! The batch-norm kernels with a fused activation against batch norm followed by the activation
//! (bit for bit, in f32 and f64), and the evaluation-mode backward against central differences.

use fathom_tensor::kernels::batch_norm::*;
use fathom_tensor::kernels::conv::Activation;
use fathom_tensor::{Float, Rng};
use fathom_testkit::{assert_close, config, max_abs};
use proptest::prelude::*;

const ACTS: [Activation; 3] = [Activation::None, Activation::Relu, Activation::Relu6];

/// The activation's derivative at its input `z`, as PyTorch's `threshold_backward` /
/// `hardtanh_backward` take it (1 strictly inside the linear range, 0 elsewhere).
fn act_deriv<T: Float>(act: Activation, z: T) -> T {
    let six = T::from_f64(6.0);
    let pass = match act {
        Activation::None => true,
        Activation::Relu => z > T::ZERO,
        Activation::Relu6 => z > T::ZERO && z < six,
        other => panic!("batch norm fuses the ReLU family only, not {other:?}"),
    };
    if pass {
        T::ONE
    } else {
        T::ZERO
    }
}

fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&a| a as f32).collect()
}

/// Inputs whose normalised values cross 0 and 6, so every branch of ReLU6 is taken.
fn case(n: usize, c: usize, hw: usize, seed: u64) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut rng = Rng::seed(seed);
    let x = rng.normal_vec(n * c * hw, 0.5, 2.0);
    let dy = rng.normal_vec(n * c * hw, 0.0, 1.0);
    let gamma = rng.uniform_vec(c, 0.5, 5.0);
    let beta = rng.uniform_vec(c, -1.0, 4.0);
    (x, dy, gamma, beta)
}

fn check_fused<T: Float>(
    x: &[T],
    dy: &[T],
    gamma: &[T],
    beta: &[T],
    n: usize,
    c: usize,
    hw: usize,
) {
    let eps = 1e-5;
    let (mean, var) = channel_mean_var(x, n, c, hw).unwrap();
    let z = batch_norm_forward(x, n, c, hw, &mean, &var, Some(gamma), Some(beta), eps).unwrap();
    for act in ACTS {
        let y = batch_norm_forward_act(x, n, c, hw, &mean, &var, Some(gamma), Some(beta), eps, act)
            .unwrap();
        let mut want = z.clone();
        act.apply(&mut want);
        assert_eq!(y, want, "{act:?} forward ({})", T::NAME);
        // Training backward = plain backward of the masked gradient.
        let masked: Vec<T> = dy
            .iter()
            .zip(&z)
            .map(|(&g, &zv)| g * act_deriv(act, zv))
            .collect();
        let got = batch_norm_act_backward_training(
            x,
            &y,
            dy,
            n,
            c,
            hw,
            &mean,
            &var,
            Some(gamma),
            eps,
            act,
        )
        .unwrap();
        let plain =
            batch_norm_backward_training(x, &masked, n, c, hw, &mean, &var, Some(gamma), eps)
                .unwrap();
        assert_eq!(got, plain, "{act:?} training backward ({})", T::NAME);
    }
}

proptest! {
    #![proptest_config(config(64))]

    #[test]
    fn fused_activation_is_batch_norm_then_the_activation_bit_for_bit(
        (n, c, hw) in (1usize..=4, 1usize..=5, 1usize..=700),
        seed in any::<u64>(),
    ) {
        prop_assume!(n * hw >= 2);
        let (x, dy, gamma, beta) = case(n, c, hw, seed);
        check_fused(&x, &dy, &gamma, &beta, n, c, hw);
        check_fused(&f32s(&x), &f32s(&dy), &f32s(&gamma), &f32s(&beta), n, c, hw);
    }

    #[test]
    fn eval_backward_matches_finite_differences(
        (n, c, hw) in (1usize..=3, 1usize..=3, 1usize..=9),
        act_i in 0usize..3,
        seed in any::<u64>(),
    ) {
        let act = ACTS[act_i];
        let (x, dy, gamma, beta) = case(n, c, hw, seed);
        let mut rng = Rng::seed(seed ^ 7);
        let mean = rng.normal_vec(c, 0.0, 1.0);
        let var = rng.uniform_vec(c, 0.2, 3.0);
        let eps = 1e-3;
        let fwd = |x: &[f64], g: &[f64], b: &[f64]| {
            batch_norm_forward_act(x, n, c, hw, &mean, &var, Some(g), Some(b), eps, act).unwrap()
        };
        let y = fwd(&x, &gamma, &beta);
        let (dx, dg, db) = batch_norm_act_backward_eval(&x, &y, &dy, n, c, hw, &mean, &var, Some(&gamma), eps, act).unwrap();
        let loss = |x: &[f64], g: &[f64], b: &[f64]| fwd(x, g, b).iter().zip(&dy).map(|(a, b)| a * b).sum::<f64>();
        let z = batch_norm_forward(&x, n, c, hw, &mean, &var, Some(&gamma), Some(&beta), eps).unwrap();
        let h = 1e-6;
        let mut xp = x.clone();
        for i in 0..x.len() {
            // Skip points within h of a kink, where the central difference straddles it.
            if z[i].abs() < 1e-3 || (z[i] - 6.0).abs() < 1e-3 {
                continue;
            }
            xp[i] = x[i] + h;
            let lp = loss(&xp, &gamma, &beta);
            xp[i] = x[i] - h;
            let lm = loss(&xp, &gamma, &beta);
            xp[i] = x[i];
            let fd = (lp - lm) / (2.0 * h);
            prop_assert!((fd - dx[i]).abs() < 1e-6 * (1.0 + max_abs(&dx)), "dx[{}]: fd {} vs {}", i, fd, dx[i]);
        }
        // dγ and dβ from the formulas, element by element.
        for ch in 0..c {
            let invstd = 1.0 / (var[ch] + eps).sqrt();
            let (mut wg, mut wb) = (0.0, 0.0);
            for ni in 0..n {
                for k in 0..hw {
                    let i = (ni * c + ch) * hw + k;
                    let g = dy[i] * act_deriv(act, z[i]);
                    wg += g * (x[i] - mean[ch]) * invstd;
                    wb += g;
                }
            }
            assert_close(&[dg[ch]], &[wg], 1e-12, 1e-12, "dgamma");
            assert_close(&[db[ch]], &[wb], 1e-12, 1e-12, "dbeta");
        }
    }
}

#[test]
fn fused_kernels_name_the_missing_output() {
    let x = vec![1.0f32, 2.0, 3.0, 4.0];
    let e = batch_norm_act_backward_training(
        &x,
        &[],
        &x,
        2,
        1,
        2,
        &[2.5],
        &[1.0],
        None,
        1e-5,
        Activation::Relu,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("output"), "{e}");
    let e = batch_norm_act_backward_eval(
        &x,
        &x,
        &x[..3],
        2,
        1,
        2,
        &[2.5],
        &[1.0],
        None,
        1e-5,
        Activation::Relu6,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("grad_output"), "{e}");
}
