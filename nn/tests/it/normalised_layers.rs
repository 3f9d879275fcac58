//! Numerical gradient checks in f64 of the weight- and spectrally-normalised layers and fastai's
//! self-attention, over random shapes and values: the input gradient through `gradcheck`, every
//! parameter's gradient by central differences on the parameter itself.

use fathom_autograd::gradcheck::{gradcheck, GradcheckOptions};
use fathom_autograd::Var;
use fathom_nn::layers::{Conv2d, SelfAttention, WeightNormConv2d};
use fathom_nn::{named_parameters, Forward, Module};
use fathom_tensor::ops::nn::Conv2dOptions;
use fathom_tensor::{Rng, Tensor};
use proptest::prelude::*;

/// Checks d(Σ w·f())/dp of every parameter p of `m` at up to eight entries each against central
/// differences (step 1e-6), to 1e-6 + 1e-4·|numeric|.
fn check_parameters(what: &str, m: &dyn Module<f64>, f: &dyn Fn() -> Var<f64>, rng: &mut Rng) {
    let y = f();
    let w = Tensor::<f64>::rand_uniform(y.shape(), -1.0, 1.0, rng);
    let grads = y.backward_with(w.clone()).unwrap();
    let loss = || -> f64 {
        let out = f();
        out.value()
            .data()
            .iter()
            .zip(w.data())
            .map(|(a, b)| a * b)
            .sum()
    };
    for (name, p) in named_parameters(m) {
        let analytic = p.grad(&grads).expect("every parameter is reached").clone();
        let base = p.value();
        let n = base.numel();
        for k in 0..n.min(8) {
            let i = (k * 7919) % n;
            let at = |d: f64| {
                let mut v = base.data().to_vec();
                v[i] += d;
                p.set(Tensor::from_vec(v, base.shape()).unwrap()).unwrap();
                loss()
            };
            let eps = 1e-6;
            let numeric = (at(eps) - at(-eps)) / (2.0 * eps);
            p.set(base.clone()).unwrap();
            let a = analytic.data()[i];
            assert!(
                (a - numeric).abs() <= 1e-6 + 1e-4 * numeric.abs(),
                "{what}: d/d{name}[{i}] analytic {a} numeric {numeric}"
            );
        }
    }
}

fn rand(shape: &[usize], rng: &mut Rng) -> Tensor<f64> {
    Tensor::rand_uniform(shape, -1.0, 1.0, rng)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 6, ..ProptestConfig::default() })]

    #[test]
    fn weight_norm_conv_gradients(seed in 0u64..1_000_000, c_in in 1usize..4, c_out in 1usize..4, k in 1usize..4) {
        let mut rng = Rng::seed(seed);
        let conv = Conv2d::<f64>::new(c_in, c_out, k, Conv2dOptions::new().padding(k / 2), true, &mut rng);
        let m = WeightNormConv2d::new(conv);
        m.g.set(rand(&[c_out, 1, 1, 1], &mut rng)).unwrap();
        let x = rand(&[2, c_in, 5, 4], &mut rng);
        let r = gradcheck(|v| m.forward(&v[0]), std::slice::from_ref(&x), &GradcheckOptions::default()).unwrap();
        prop_assert!(r.passed(), "{r}");
        let xv = Var::constant(x);
        check_parameters("weight norm", &m, &|| m.forward(&xv).unwrap(), &mut rng);
    }

    /// In evaluation mode (stored u, v: a deterministic function of the weights, σ's gradient
    /// included) with γ ≠ 0, so the attention path is in every gradient.
    #[test]
    fn self_attention_gradients(seed in 0u64..1_000_000, c8 in 1usize..3, h in 1usize..4, w in 1usize..4) {
        let mut rng = Rng::seed(seed);
        let c = 8 * c8;
        let m = SelfAttention::<f64>::new(c, &mut rng);
        m.gamma.set(Tensor::from_vec(vec![0.7], &[1]).unwrap()).unwrap();
        m.set_training(false);
        let x = rand(&[2, c, h, w], &mut rng);
        let r = gradcheck(|v| m.forward(&v[0]), std::slice::from_ref(&x), &GradcheckOptions::default()).unwrap();
        prop_assert!(r.passed(), "{r}");
        let xv = Var::constant(x);
        check_parameters("self-attention", &m, &|| m.forward(&xv).unwrap(), &mut rng);
    }
}

/// γ = 0 (fastai's start) makes the block the identity; a wrong channel count is an error.
#[test]
fn self_attention_starts_as_the_identity() {
    let mut rng = Rng::seed(1);
    let m = SelfAttention::<f64>::new(16, &mut rng);
    let x = rand(&[1, 16, 3, 2], &mut rng);
    let y = m.forward(&Var::constant(x.clone())).unwrap();
    assert_eq!(y.value().data(), x.data());
    let e = m
        .forward(&Var::constant(rand(&[1, 8, 3, 2], &mut rng)))
        .map(|_| ())
        .expect_err("an error")
        .to_string();
    assert!(e.contains("SelfAttention") && e.contains("16"), "{e}");
}
