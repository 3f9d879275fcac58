//! The global refinement against a dense solve of the toolbox's system with a pull at every
//! pixel (the fill's reference, `fill::toolbox_system`, with its diagonal and right-hand side
//! replaced), and its behaviour: agreeing measurements anchor, disputed ones do not, a
//! prediction that already fits is kept, and bad input is a clear error.

use fathom_data::refine::{anchors, refine_depth, RefineOptions};
use fathom_tensor::{Rng, Tensor};
use proptest::prelude::*;

use crate::fill::{dense_solve, reference_gray, toolbox_system};

/// The refinement by the dense reference: anchors by their definition, the toolbox's `A` (no
/// pixel measured) plus the pulls on its diagonal; row-major `H·W` out.
fn reference_refine(
    rgb: &Tensor<f32>,
    pred: &[f32],
    raw: &[f32],
    h: usize,
    w: usize,
    o: &RefineOptions,
) -> Vec<f64> {
    let plane = h * w;
    let gray = reference_gray(rgb);
    let (mut a, _) = toolbox_system(&gray, &vec![false; plane], &vec![0.0; plane], h, w, 1.0);
    let mut b = vec![0.0; plane];
    for r in 0..plane {
        let p = (r % w) * h + r / w; // the reference's column-major index
        let agrees =
            raw[r] > 0.0 && ((raw[r] - pred[r]).abs() as f64) <= o.tolerance * pred[r] as f64;
        let (g, t) = if agrees {
            (o.anchor_pull, raw[r] as f64)
        } else {
            (o.prior_pull, pred[r] as f64)
        };
        a[p][p] += g;
        b[p] = g * t;
    }
    let x = dense_solve(a, b);
    (0..plane).map(|r| x[(r % w) * h + r / w]).collect()
}

/// A random image, a prediction in [0.5, 1.5] m and a raw depth that is the prediction within
/// ±10 % at some pixels, a hole at others and an unrelated value at the rest.
fn scene(h: usize, w: usize, seed: u64) -> (Tensor<f32>, Tensor<f32>, Tensor<f32>) {
    let mut rng = Rng::seed(seed);
    let rgb = Tensor::rand_uniform(&[3, h, w], 0.0, 1.0, &mut rng);
    let pred = Tensor::rand_uniform(&[1, h, w], 0.5, 1.5, &mut rng);
    let u = Tensor::<f32>::rand_uniform(&[1, h, w], 0.0, 1.0, &mut rng);
    let e = Tensor::<f32>::rand_uniform(&[1, h, w], -0.1, 0.1, &mut rng);
    let raw: Vec<f32> = pred
        .data()
        .iter()
        .zip(u.data().iter().zip(e.data()))
        .map(|(&p, (&u, &e))| {
            if u < 0.5 {
                p * (1.0 + e)
            } else if u < 0.75 {
                0.0
            } else {
                2.0 + e
            }
        })
        .collect();
    (rgb, pred, Tensor::from_vec(raw, &[1, h, w]).unwrap())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn refine_matches_a_dense_solve(
        h in 1usize..8, w in 2usize..9, seed in 0u64..1_000_000,
        anchor_pull in 0.1f64..3.0, prior_pull in 0.01f64..1.0, tolerance in 0.0f64..0.12,
    ) {
        let (rgb, pred, raw) = scene(h, w, seed);
        let o = RefineOptions { anchor_pull, prior_pull, tolerance };
        let got = refine_depth(&rgb, &pred, &raw, &o, "scene").unwrap();
        prop_assert_eq!(got.shape(), &[1, h, w]);
        let want = reference_refine(&rgb, pred.data(), raw.data(), h, w, &o);
        for (i, (&g, &r)) in got.data().iter().zip(&want).enumerate() {
            prop_assert!((g as f64 - r).abs() <= 1e-5 * r.abs().max(1.0), "pixel {}: {} vs {}", i, g, r);
        }
    }
}

#[test]
fn only_measurements_that_agree_with_the_prediction_anchor() {
    let pred = [1.0f32, 1.0, 1.0, 1.0, 1.0];
    let raw = [1.04f32, 0.96, 1.06, 0.0, f32::NAN];
    assert_eq!(
        anchors(&pred, &raw, 0.05),
        vec![true, true, false, false, false]
    );
}

#[test]
fn a_prediction_that_the_measurements_confirm_is_kept() {
    // A constant plane measured everywhere but on a see-through patch that reads the wall behind:
    // the patch is disputed, so it keeps the prediction instead of the wrong raw depth.
    let (h, w) = (12, 16);
    let mut rng = Rng::seed(3);
    let rgb = Tensor::rand_uniform(&[3, h, w], 0.0, 1.0, &mut rng);
    let pred = Tensor::full(&[1, h, w], 0.8);
    let mut raw = pred.clone();
    for i in 4..8 {
        for j in 5..10 {
            raw.data_mut()[i * w + j] = 1.6;
        }
    }
    let got = refine_depth(&rgb, &pred, &raw, &RefineOptions::default(), "plane").unwrap();
    for (i, &g) in got.data().iter().enumerate() {
        assert!((g - 0.8).abs() < 1e-5, "pixel {i}: {g}");
    }
}

#[test]
fn anchors_pull_a_biased_prediction_towards_the_measurements() {
    // The prediction is 10 % too far everywhere; the raw depth (within τ) measures the truth
    // on the left half and nothing on the right: the result moves towards the truth on both.
    let (h, w) = (10, 12);
    let rgb = Tensor::full(&[3, h, w], 0.5);
    let pred = Tensor::full(&[1, h, w], 1.1);
    let mut raw = Tensor::zeros(&[1, h, w]);
    for i in 0..h {
        for j in 0..w / 2 {
            raw.data_mut()[i * w + j] = 1.06;
        }
    }
    let o = RefineOptions {
        tolerance: 0.05,
        ..RefineOptions::default()
    };
    let got = refine_depth(&rgb, &pred, &raw, &o, "biased").unwrap();
    for i in 0..h {
        let (left, right) = (got.data()[i * w], got.data()[i * w + w - 1]);
        assert!((left - 1.06).abs() < 0.01, "row {i} left: {left}");
        assert!(right < 1.1 - 1e-3 && right > 1.06, "row {i} right: {right}");
    }
}

#[test]
fn bad_input_is_a_clear_error() {
    let (rgb, pred, raw) = scene(6, 7, 1);
    let msg = |r: fathom_tensor::Result<Tensor<f32>>| r.unwrap_err().to_string();
    let o = RefineOptions::default();
    let e = msg(refine_depth(
        &rgb,
        &pred,
        &Tensor::zeros(&[1, 6, 8]),
        &o,
        "frame 3",
    ));
    assert!(e.contains("frame 3") && e.contains("one size"), "{e}");
    let mut nan = pred.clone();
    nan.data_mut()[8] = f32::NAN;
    let e = msg(refine_depth(&rgb, &nan, &raw, &o, "frame 3"));
    assert!(e.contains("not finite at pixel (1, 1)"), "{e}");
    let bad = RefineOptions {
        prior_pull: 0.0,
        ..o
    };
    assert!(msg(refine_depth(&rgb, &pred, &raw, &bad, "s")).contains("pulls"));
    // No anchor at all is no error: the prediction is smoothed along the image only.
    let none = refine_depth(&rgb, &pred, &Tensor::zeros(&[1, 6, 7]), &o, "holes").unwrap();
    assert!(none.data().iter().all(|v| v.is_finite()));
}
