//! The graph machinery: the checker catches wrong backwards, no_grad/detach, accumulation,
//! deep graphs, consumption and early release of op state.

use std::sync::atomic::{AtomicUsize, Ordering};

use fathom_autograd::{gradcheck, no_grad, BackwardCtx, GradcheckOptions, Op, Var};
use fathom_tensor::{Result, Tensor};
use fathom_testkit::rand;

/// y = a + b with b broadcast over rows, and a backward that can be broken on purpose.
struct BrokenAdd {
    bug: u8,
}
impl Op<f64> for BrokenAdd {
    fn name(&self) -> &'static str {
        "broken_add"
    }
    fn backward(
        &self,
        ctx: &BackwardCtx<f64>,
        g: &Tensor<f64>,
    ) -> Result<Vec<Option<Tensor<f64>>>> {
        let gb_right = g.sum_to(ctx.input(1).shape())?;
        Ok(match self.bug {
            0 => vec![Some(g.clone()), Some(gb_right)],
            1 => vec![Some(g.neg()), Some(gb_right)], // sign
            2 => vec![Some(g.mul_scalar(2.0)), Some(gb_right)], // factor 2
            _ => vec![Some(g.clone()), Some(g.narrow(0, 0, 1)?)], // one broadcast axis not summed
        })
    }
}

fn broken_add(a: &Var<f64>, b: &Var<f64>, bug: u8) -> Result<Var<f64>> {
    let y = a.value().add(b.value())?;
    Ok(Var::from_op(BrokenAdd { bug }, &[a, b], y))
}

#[test]
fn the_checker_catches_each_kind_of_wrong_backward() {
    let a = rand(&[3, 4], -1.0, 1.0, 1);
    let b = rand(&[1, 4], -1.0, 1.0, 2);
    let opts = GradcheckOptions::default();
    let ok = gradcheck(
        |v| broken_add(&v[0], &v[1], 0),
        &[a.clone(), b.clone()],
        &opts,
    )
    .unwrap();
    assert!(ok.passed(), "the correct backward must pass: {ok}");
    for bug in 1..=3 {
        let r = gradcheck(
            |v| broken_add(&v[0], &v[1], bug),
            &[a.clone(), b.clone()],
            &opts,
        )
        .unwrap();
        assert!(!r.passed(), "bug {bug} was not caught: {r}");
        assert!(r.failed > 0 && !r.mismatches.is_empty());
    }
}

#[test]
fn reused_values_accumulate_and_constants_get_nothing() {
    let x = Var::param(Tensor::<f64>::from_vec(vec![1.5, -2.0], &[2]).unwrap());
    let c = Var::constant(Tensor::from_vec(vec![3.0, 4.0], &[2]).unwrap());
    // L = Σ (x·x + x·c) → dL/dx = 2x + c
    let l = (&(&x * &x) + &(&x * &c)).sum_all();
    let g = l.backward().unwrap();
    assert_eq!(g.get(&x).unwrap().data(), &[6.0, 0.0]);
    assert!(g.get(&c).is_none(), "constants receive no gradient");
}

#[test]
fn no_grad_records_nothing_and_detach_cuts() {
    let x = Var::param(Tensor::<f64>::ones(&[3]));
    let y = no_grad(|| x.mul_scalar(2.0).exp());
    assert!(!y.requires_grad() && y.is_leaf());
    assert!(fathom_autograd::grad_enabled(), "no_grad restores the flag");
    let z = (&x.detach() * &x).sum_all();
    let g = z.backward().unwrap();
    assert_eq!(
        g.get(&x).unwrap().data(),
        &[1.0, 1.0, 1.0],
        "only the tracked factor contributes"
    );
    let e = y.sum_all().backward().unwrap();
    assert!(e.is_empty());
}

#[test]
fn deep_chains_do_not_overflow_the_stack() {
    let x = Var::param(Tensor::<f64>::from_vec(vec![0.5], &[1]).unwrap());
    let mut y = x.clone();
    for _ in 0..200_000 {
        y = y.add_scalar(1e-6);
    }
    let g = y.sum_all().backward().unwrap();
    assert_eq!(g.get(&x).unwrap().data(), &[1.0]);
}

#[test]
fn a_consumed_graph_reports_a_clear_error() {
    let x = Var::param(Tensor::<f64>::ones(&[2]));
    let l = x.exp().sum_all();
    l.backward().unwrap();
    let e = l.backward().unwrap_err().to_string();
    assert!(e.contains("already consumed"), "{e}");
}

static DROPPED: AtomicUsize = AtomicUsize::new(0);

/// Identity whose saved state reports when it is released.
struct Tracked {
    #[allow(dead_code)]
    saved: Tensor<f64>,
    check_released_before_me: usize,
}
impl Drop for Tracked {
    fn drop(&mut self) {
        DROPPED.fetch_add(1, Ordering::SeqCst);
    }
}
impl Op<f64> for Tracked {
    fn name(&self) -> &'static str {
        "tracked"
    }
    fn backward(&self, _: &BackwardCtx<f64>, g: &Tensor<f64>) -> Result<Vec<Option<Tensor<f64>>>> {
        // Ops nearer the output ran their backward earlier and must be gone already.
        assert!(
            DROPPED.load(Ordering::SeqCst) >= self.check_released_before_me,
            "state of later ops still alive during the backward of an earlier op"
        );
        Ok(vec![Some(g.clone())])
    }
}

#[test]
fn op_state_is_released_as_the_backward_pass_proceeds() {
    DROPPED.store(0, Ordering::SeqCst);
    let x = Var::param(Tensor::<f64>::ones(&[1000]));
    let mut y = x.clone();
    let depth = 10;
    for i in 0..depth {
        let v = y.value().clone();
        // The op made at step i runs its backward after the (depth-1-i) ops made later.
        y = Var::from_op(
            Tracked {
                saved: v.clone(),
                check_released_before_me: depth - 1 - i,
            },
            &[&y],
            v,
        );
    }
    let g = y.sum_all().backward().unwrap();
    assert_eq!(DROPPED.load(Ordering::SeqCst), depth);
    assert_eq!(g.get(&x).unwrap().sum_all(), 1000.0);
}

#[test]
#[should_panic(expected = "add: shapes [2] and [3] do not fit")]
fn operators_panic_with_the_op_and_shapes() {
    let a = Var::param(Tensor::<f32>::ones(&[2]));
    let b = Var::param(Tensor::<f32>::ones(&[3]));
    let _ = &a + &b;
}

/// True when the graph (or anything else) still shares the storage of `t`, a clone of a forward
/// value whose own `Var` handles are gone.
fn still_held(t: &mut Tensor<f64>) -> bool {
    t.data_mut_unshared().is_none()
}

#[test]
fn values_no_backward_reads_are_freed_with_their_last_handle() {
    use fathom_tensor::ops::nn::{InterpMode, InterpTarget};
    let x = Var::param(rand(&[1, 2, 3, 3], -1.0, 1.0, 11));
    let w = Var::param(rand(&[1, 2, 6, 6], -1.0, 1.0, 12));
    // interpolate → concat → square → sum: neither the interpolation nor the concatenation
    // reads a forward value; the square reads its input (the concatenation's output).
    let up = x.interpolate(
        InterpTarget::Size(6, 6),
        InterpMode::Bilinear {
            align_corners: false,
        },
    );
    let up = up.unwrap();
    let cat = Var::concat(&[&up, &w], 1).unwrap();
    let (mut up_value, mut cat_value) = (up.value().clone(), cat.value().clone());
    let loss = cat.square().sum_all();
    drop((up, cat));
    assert!(
        !still_held(&mut up_value),
        "the interpolation's output outlived its handles"
    );
    assert!(
        still_held(&mut cat_value),
        "the square's input must stay for its backward"
    );
    let g = loss.backward().unwrap();
    assert!(
        !still_held(&mut cat_value),
        "the consumed graph let go of the square's input"
    );
    // The gradient is that of the whole chain all the same: d/dw Σ cat² = 2·w.
    let gw = g.get(&w).unwrap();
    let want = w.value().mul_scalar(2.0);
    assert_eq!(gw.data(), want.data());
    assert_eq!(g.get(&x).unwrap().shape(), &[1, 2, 3, 3]);
}

#[test]
fn a_conv_keeps_its_input_only_when_the_weight_needs_a_gradient() {
    use fathom_tensor::ops::nn::Conv2dOptions;
    let o = Conv2dOptions::default();
    for trainable in [true, false] {
        let x = Var::param(rand(&[1, 2, 4, 4], -1.0, 1.0, 13));
        let wv = rand(&[3, 2, 3, 3], -1.0, 1.0, 14);
        let w = if trainable {
            Var::param(wv)
        } else {
            Var::constant(wv)
        };
        // A fresh value for the conv's input, which the scaling's backward does not read.
        let h = x.mul_scalar(2.0);
        let mut h_value = h.value().clone();
        let loss = h.conv2d(&w, None, &o).unwrap().sum_all();
        drop(h);
        assert_eq!(
            still_held(&mut h_value),
            trainable,
            "trainable weight: {trainable}"
        );
        let g = loss.backward().unwrap();
        assert_eq!(g.get(&w).is_some(), trainable);
        assert!(g.get(&x).is_some());
    }
}

#[test]
fn leaky_relu_keeps_the_output_for_a_non_negative_slope_and_the_input_otherwise() {
    for slope in [0.1, 0.0, -0.3] {
        let x = Var::param(rand(&[64], -1.0, 1.0, 15));
        let h = x.exp().add_scalar(-1.5); // both signs, a fresh value
        let mut h_value = h.value().clone();
        let y = h.leaky_relu(slope);
        let mut y_value = y.value().clone();
        let loss = y.sum_all();
        drop((h, y));
        assert_eq!(
            still_held(&mut h_value),
            slope < 0.0,
            "input, slope {slope}"
        );
        assert_eq!(
            still_held(&mut y_value),
            slope >= 0.0,
            "output, slope {slope}"
        );
        let g = loss.backward().unwrap();
        // d/dx Σ leaky(eˣ - 1.5) = eˣ · (1 or slope).
        let gx = g.get(&x).unwrap();
        for ((&gi, &hi), &xi) in gx.data().iter().zip(h_value.data()).zip(x.value().data()) {
            let want = xi.exp() * if hi > 0.0 { 1.0 } else { slope };
            assert!((gi - want).abs() < 1e-12, "slope {slope}: {gi} vs {want}");
        }
    }
    // And numerically, on both sides of zero, for a negative slope too.
    let x0 = rand(&[2, 5], -1.0, 1.0, 16);
    let r = gradcheck(
        |v| Ok(v[0].leaky_relu(-0.3)),
        &[x0],
        &GradcheckOptions::default(),
    )
    .unwrap();
    assert!(r.passed(), "{r}");
}

/// `2·x`, declaring that its backward does not read the input, and reading it all the same.
struct ReadsWhatItDidNotSave;
impl Op<f64> for ReadsWhatItDidNotSave {
    fn name(&self) -> &'static str {
        "reads_what_it_did_not_save"
    }
    fn saves_input(&self, _: usize) -> bool {
        false
    }
    fn backward(
        &self,
        ctx: &BackwardCtx<f64>,
        g: &Tensor<f64>,
    ) -> Result<Vec<Option<Tensor<f64>>>> {
        let _ = ctx.input(0);
        Ok(vec![Some(g.mul_scalar(2.0))])
    }
}

#[test]
#[should_panic(
    expected = "op reads_what_it_did_not_save: backward read the value of input 0, but saves_input(0) is false"
)]
fn reading_an_unsaved_input_names_the_op() {
    let x = Var::param(Tensor::<f64>::ones(&[3]));
    let y = Var::from_op(ReadsWhatItDidNotSave, &[&x], x.value().mul_scalar(2.0));
    let _ = y.sum_all().backward();
}

#[test]
fn products_keep_an_operand_only_for_the_other_ones_gradient() {
    for trainable in [false, true] {
        let x = Var::param(rand(&[4, 3], -1.0, 1.0, 17));
        let (mv, wv) = (rand(&[4, 3], -1.0, 1.0, 18), rand(&[3, 5], -1.0, 1.0, 19));
        let (m, w) = if trainable {
            (Var::param(mv), Var::param(wv))
        } else {
            (Var::constant(mv), Var::constant(wv))
        };
        // Fresh values that the scalings' backwards do not read: only the products can hold them.
        let (h1, h2) = (x.mul_scalar(2.0), x.mul_scalar(3.0));
        let (mut h1_value, mut h2_value) = (h1.value().clone(), h2.value().clone());
        let loss = h1
            .mul(&m)
            .unwrap()
            .sum_all()
            .add(&h2.matmul(&w).unwrap().sum_all());
        let loss = loss.unwrap();
        drop((h1, h2));
        assert_eq!(
            still_held(&mut h1_value),
            trainable,
            "mul, trainable {trainable}"
        );
        assert_eq!(
            still_held(&mut h2_value),
            trainable,
            "matmul, trainable {trainable}"
        );
        let g = loss.backward().unwrap();
        // d/dx = 2·m + 3·Σ_j w[k][j] (the row sums of w, broadcast over the rows of x).
        let (gx, mvals, wvals) = (g.get(&x).unwrap(), m.value().data(), w.value().data());
        for (i, &gi) in gx.data().iter().enumerate() {
            let k = i % 3;
            let want = 2.0 * mvals[i] + 3.0 * wvals[k * 5..k * 5 + 5].iter().sum::<f64>();
            assert!(
                (gi - want).abs() < 1e-12,
                "trainable {trainable}: {gi} vs {want}"
            );
        }
        assert_eq!(g.get(&m).is_some(), trainable);
    }
}
