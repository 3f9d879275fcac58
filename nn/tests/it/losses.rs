//! Losses: values and gradients against PyTorch fixtures (f64 and f32), degenerate masks, and
//! gradcheck of every loss on random inputs.

use crate::loss_fixture;
use fathom_autograd::Var;
use fathom_nn::loss::{self, *};
use fathom_tensor::ops::nn::Pool2dOptions;
use fathom_tensor::{Float, Tensor};
use fathom_testkit::fixtures::Fixture;
use fathom_testkit::{
    assert_tensor_close as assert_close, check, config, distinct, kink_free_offsets, rand,
};
use proptest::prelude::*;
use serde_json::Value;

fn f(q: &Value, k: &str) -> f64 {
    q[k].as_f64()
        .unwrap_or_else(|| panic!("{k} missing in {q}"))
}
fn b(q: &Value, k: &str) -> bool {
    q[k].as_bool()
        .unwrap_or_else(|| panic!("{k} missing in {q}"))
}
fn s<'a>(q: &'a Value, k: &str) -> &'a str {
    q[k].as_str()
        .unwrap_or_else(|| panic!("{k} missing in {q}"))
}

/// Computes the loss of fixture `case` in precision `T` and compares value and gradients.
fn check_case<T: Float>(fx: &Fixture, case: &str, q: &Value) {
    let get = |r: &str| fx.get::<T>(case, r);
    let param = |r: &str| Var::param(get(r));
    let cst = |r: &str| Var::constant(get(r));
    let mut grads_of: Vec<(&str, Var<T>)> = vec![];
    let mut p_in = |r: &'static str| {
        let v = param(r);
        grads_of.push((r, v.clone()));
        v
    };
    let kind = s(q, "kind");
    let loss: Var<T> = match kind {
        "silog" => {
            let o = SilogOptions {
                lambda: f(q, "lambda"),
                alpha: f(q, "alpha"),
                sqrt: b(q, "sqrt"),
                log_eps: f(q, "log_eps"),
            };
            silog(&p_in("p"), &get("g"), Some(&get("m")), &o)
        }
        "rmse" => rmse(&p_in("p"), &get("g"), Some(&get("m"))),
        "mse" => mse(&p_in("p"), &get("g"), Some(&get("m"))),
        "l1" => l1(&p_in("p"), &get("g"), Some(&get("m"))),
        "berhu" => berhu(&p_in("p"), &get("g"), Some(&get("m"))),
        "kd" => {
            let o = KdOptions {
                teacher_pool: Pool2dOptions::new(f(q, "kt") as usize),
                student_pool: Pool2dOptions::new(f(q, "ks") as usize),
            };
            let t = p_in("t");
            mae_kd_loss(&t, &p_in("s"), &o)
        }
        "feature" => {
            let w: Vec<f64> = q["weights"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            let dist = match s(q, "dist") {
                "l1" => FeatureDistance::L1,
                _ => FeatureDistance::L2,
            };
            let p = [p_in("p0"), p_in("p1")];
            feature_loss(&p, &[cst("g0"), cst("g1")], Some(&w), dist)
        }
        "bce" => bce_with_logits(&p_in("p"), &get("g")),
        "gan" => {
            let mode = match s(q, "mode") {
                "vanilla" => GanMode::Vanilla,
                _ => GanMode::Lsgan,
            };
            gan_loss(&p_in("p"), b(q, "real"), mode)
        }
        "cycle" => cycle_loss(&p_in("p"), &cst("g"), f(q, "weight")),
        "ssim" => {
            let window = match s(q, "window") {
                "gaussian" => SsimWindow::Gaussian {
                    size: f(q, "size") as usize,
                    sigma: f(q, "sigma"),
                },
                _ => SsimWindow::Box3,
            };
            let o = SsimOptions {
                window,
                data_range: f(q, "L"),
                k1: f(q, "k1"),
                k2: f(q, "k2"),
                form: match s(q, "form") {
                    "half" => SsimLossForm::Half,
                    _ => SsimLossForm::Full,
                },
            };
            ssim_loss(&p_in("p"), &cst("g"), Some(&get("m")), &o)
        }
        "grad_l1" => {
            let m = get("m");
            gradient_l1_loss(&p_in("p"), &get("g"), b(q, "masked").then_some(&m))
        }
        "smooth" => {
            let m = get("m");
            edge_aware_smoothness(&p_in("p"), &get("img"), b(q, "masked").then_some(&m))
        }
        "normal" => normal_cosine_loss(&p_in("p"), &get("g"), Some(&get("m"))),
        "chamfer" => {
            let o = ChamferOptions {
                normalize_by_max: b(q, "normalize"),
                scale: f(q, "scale"),
            };
            bins_chamfer_loss(&p_in("c"), &get("g"), Some(&get("m")), &o)
        }
        "ssi" => {
            let o = SsiOptions {
                alpha: f(q, "alpha"),
                scales: f(q, "scales") as usize,
            };
            ssi_loss(&p_in("p"), &get("g"), Some(&get("m")), &o)
        }
        "xyz_normal" => {
            let (p, g) = (p_in("p"), get("g"));
            let [n, _, h, w] = [0, 1, 2, 3].map(|i| g.shape()[i]);
            let rays: Vec<Tensor<T>> = q["k"]
                .as_array()
                .unwrap()
                .iter()
                .take(n)
                .map(|k| {
                    let k: Vec<f64> = k
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|v| v.as_f64().unwrap())
                        .collect();
                    camera_rays(k[0], k[1], k[2], k[3], h, w)
                })
                .collect();
            let rays = Tensor::stack(&rays.iter().collect::<Vec<_>>(), 0).unwrap();
            xyz_normal_loss(&p, &g, &rays, &get("m"))
        }
        other => panic!("{case}: unknown kind {other}"),
    }
    .unwrap_or_else(|e| panic!("{case}: {e}"));
    let (rtol, atol) = if T::NAME == "f64" {
        (1e-9, 1e-12)
    } else {
        (1e-4, 1e-6)
    };
    let what = format!("{case} ({})", T::NAME);
    assert_eq!(loss.shape(), &[] as &[usize], "{what}: loss must be 0-d");
    assert_close(
        &format!("{what} loss"),
        loss.value(),
        &fx.want::<T>(case, "loss"),
        rtol,
        atol,
    );
    let grads = loss.backward().unwrap();
    for (r, v) in &grads_of {
        let g = grads
            .get(v)
            .cloned()
            .unwrap_or_else(|| Tensor::zeros(v.shape()));
        assert_close(
            &format!("{what} grad_{r}"),
            &g,
            &fx.want::<T>(case, &format!("grad_{r}")),
            rtol,
            atol,
        );
    }
}

#[test]
fn losses_match_pytorch_in_f64_and_f32() {
    let fx = loss_fixture();
    let mut n = 0;
    for (case, q) in &fx.cases {
        if matches!(s(q, "kind"), "metrics" | "align") {
            continue;
        }
        check_case::<f64>(&fx, case, q);
        check_case::<f32>(&fx, case, q);
        n += 1;
    }
    assert!(n >= 59, "only {n} loss cases in the fixture");
}

/// Every masked depth loss, evaluated on `p` and `g` with mask `m`.
fn depth_losses(p: &Var<f64>, g: &Tensor<f64>, m: &Tensor<f64>) -> Vec<(&'static str, Var<f64>)> {
    vec![
        ("silog_eigen", silog_eigen(p, g, Some(m), 0.5).unwrap()),
        (
            "silog_uw",
            silog(p, g, Some(m), &SilogOptions::uwdepth()).unwrap(),
        ),
        ("rmse", rmse(p, g, Some(m)).unwrap()),
        ("mse", mse(p, g, Some(m)).unwrap()),
        ("l1", l1(p, g, Some(m)).unwrap()),
        ("berhu", berhu(p, g, Some(m)).unwrap()),
        ("grad_l1", gradient_l1_loss(p, g, Some(m)).unwrap()),
        ("normal", normal_cosine_loss(p, g, Some(m)).unwrap()),
        (
            "smooth",
            edge_aware_smoothness(p, &Tensor::ones(g.shape()), Some(m)).unwrap(),
        ),
        (
            "ssim",
            ssim_loss(
                p,
                &Var::constant(g.map(|v| if v.is_finite() { v } else { 0.0 })),
                Some(m),
                &SsimOptions::box3(1.0),
            )
            .unwrap(),
        ),
    ]
}

#[test]
fn all_invalid_mask_gives_exactly_zero_and_finite_gradients() {
    let shape = [2, 1, 4, 5];
    // Invalid targets hold 0, NaN and ∞; predictions are negative or zero there.
    let mut g = rand(&shape, 1.0, 5.0, 1);
    let mut p = rand(&shape, -1.0, 0.0, 2);
    for (i, v) in g.data_mut().iter_mut().enumerate() {
        *v = [0.0, f64::NAN, f64::INFINITY][i % 3];
    }
    p.data_mut()[0] = 0.0;
    let m = Tensor::zeros(&shape);
    let pv = Var::param(p);
    for (name, l) in depth_losses(&pv, &g, &m) {
        // SSIM's index over no valid pixel is 0, so its loss is (1 − 0)/2; all others are 0.
        let want = if name == "ssim" { 0.5 } else { 0.0 };
        assert_eq!(l.value().item().unwrap(), want, "{name}");
        let gr = l.backward().unwrap();
        let gp = gr
            .get(&pv)
            .cloned()
            .unwrap_or_else(|| Tensor::zeros(&shape));
        assert!(gp.data().iter().all(|v| *v == 0.0), "{name}: {:?}", gp);
    }
    // Chamfer: no valid pixel in the batch → 0, zero gradient.
    let c = Var::param(rand(&[2, 4], 0.0, 5.0, 3));
    let l = bins_chamfer_loss(&c, &g, Some(&m), &ChamferOptions::uwdepth()).unwrap();
    assert_eq!(l.value().item().unwrap(), 0.0);
    let gc = l.backward().unwrap().get(&c).unwrap().clone();
    assert!(gc.data().iter().all(|v| *v == 0.0));
}

#[test]
fn ssim_with_no_valid_pixel_is_zero_index() {
    let x = Var::param(rand(&[1, 1, 5, 5], 0.0, 1.0, 4));
    let y = Var::constant(rand(&[1, 1, 5, 5], 0.0, 1.0, 5));
    let m = Tensor::zeros(&[1, 1, 5, 5]);
    let s = ssim(&x, &y, Some(&m), &SsimOptions::default()).unwrap();
    assert_eq!(s.value().item().unwrap(), 0.0);
    let g = s.backward().unwrap().get(&x).unwrap().clone();
    assert!(g.data().iter().all(|v| *v == 0.0));
}

#[test]
fn perfect_prediction_gives_zero_loss_and_zero_gradient() {
    let shape = [1, 1, 4, 4];
    let g = rand(&shape, 0.5, 5.0, 6);
    let p = Var::param(g.clone());
    let m = Tensor::ones(&shape);
    for (name, l) in depth_losses(&p, &g, &m) {
        if name == "smooth" {
            continue; // a regulariser of the prediction alone: not zero at p == g
        }
        let v = l.value().item().unwrap();
        assert!(v.abs() < 1e-15, "{name}: {v}");
        let gp = l
            .backward()
            .unwrap()
            .get(&p)
            .cloned()
            .unwrap_or_else(|| Tensor::zeros(&shape));
        assert!(
            gp.data().iter().all(|v| v.is_finite() && v.abs() < 1e-12),
            "{name}: {gp:?}"
        );
    }
}

#[test]
fn scale_invariance_and_single_pixel() {
    // λ = 1 SILog is invariant to a global scale of the prediction…
    let g = rand(&[1, 1, 3, 4], 0.5, 5.0, 7);
    let p = rand(&[1, 1, 3, 4], 0.5, 5.0, 8);
    let o = SilogOptions {
        lambda: 1.0,
        ..SilogOptions::eigen()
    };
    let a = silog(&Var::constant(p.clone()), &g, None, &o).unwrap();
    let b = silog(&Var::constant(p.mul_scalar(3.7)), &g, None, &o).unwrap();
    let (a, b) = (a.value().item().unwrap(), b.value().item().unwrap());
    assert!(a > 1e-3 && (a - b).abs() < 1e-12, "{a} vs {b}");
    // …and is 0 with a single valid pixel, while λ = 0.5 is not.
    let mut m = Tensor::zeros(&[1, 1, 3, 4]);
    m.data_mut()[5] = 1.0;
    let pv = Var::constant(p.clone());
    assert!(
        silog(&pv, &g, Some(&m), &o)
            .unwrap()
            .value()
            .item()
            .unwrap()
            .abs()
            < 1e-15
    );
    let d = p.data()[5].ln() - g.data()[5].ln();
    let e = silog_eigen(&pv, &g, Some(&m), 0.5)
        .unwrap()
        .value()
        .item()
        .unwrap();
    assert!((e - 0.5 * d * d).abs() < 1e-14);
    // RMSE with one valid pixel is |p − g| there.
    let r = loss::rmse(&pv, &g, Some(&m))
        .unwrap()
        .value()
        .item()
        .unwrap();
    assert!((r - (p.data()[5] - g.data()[5]).abs()).abs() < 1e-14);
}

#[test]
fn uwdepth_inverted_mask_term_is_zero_when_every_pixel_is_valid() {
    let g = rand(&[1, 1, 3, 3], 1.0, 5.0, 9);
    let p = Var::param(rand(&[1, 1, 3, 3], 1.0, 5.0, 10));
    let all = Tensor::ones(&[1, 1, 3, 3]);
    let inv = loss::invert_mask(&all);
    assert!(inv.data().iter().all(|&v| v == 0.0));
    let o = SilogOptions::uwdepth();
    let main = silog(&p, &g, Some(&all), &o).unwrap();
    let extra = silog(&p, &g, Some(&inv), &o).unwrap().mul_scalar(0.02);
    let total = main.add(&extra).unwrap();
    assert_eq!(total.value().item().unwrap(), main.value().item().unwrap());
    let gp = total.backward().unwrap().get(&p).unwrap().clone();
    assert!(gp.data().iter().all(|v| v.is_finite()) && gp.data().iter().any(|&v| v != 0.0));
}

#[test]
fn shape_errors_are_reported() {
    let p = Var::constant(Tensor::<f64>::ones(&[1, 1, 3, 3]));
    assert!(rmse(&p, &Tensor::ones(&[1, 1, 3, 4]), None).is_err());
    assert!(l1(
        &p,
        &Tensor::ones(&[1, 1, 3, 3]),
        Some(&Tensor::ones(&[2, 1, 1, 1]))
    )
    .is_err());
    let t = Var::constant(Tensor::<f64>::ones(&[1, 2, 8, 8]));
    let st = Var::constant(Tensor::<f64>::ones(&[1, 2, 8, 8]));
    assert!(mae_kd_loss(&t, &st, &KdOptions::default()).is_err());
    assert!(feature_loss::<f64>(&[], &[], None, FeatureDistance::L2).is_err());
}

#[test]
fn bce_is_stable_for_huge_logits() {
    let x = Var::param(Tensor::from_vec(vec![1000.0f32, -1000.0, 0.0], &[3]).unwrap());
    let y = Tensor::from_vec(vec![1.0f32, 0.0, 1.0], &[3]).unwrap();
    let l = bce_with_logits(&x, &y).unwrap();
    let v = l.value().item().unwrap();
    assert!((v - (2f32.ln() / 3.0)).abs() < 1e-6, "{v}");
    let g = l.backward().unwrap().get(&x).unwrap().clone();
    assert_eq!(g.data()[0], 0.0);
    assert_eq!(g.data()[1], 0.0);
    assert!((g.data()[2] + 0.5 / 3.0).abs() < 1e-7);
}

fn mask(shape: &[usize], seed: u64) -> Tensor<f64> {
    rand(shape, 0.0, 1.0, seed).map(|v| if v > 0.3 { 1.0 } else { 0.0 })
}

proptest! {
    #![proptest_config(config(6))]

    #[test]
    fn depth_losses_pass_gradcheck(seed in 0u64..1_000_000) {
        let shape = [2, 1, 4, 5];
        // p − g and its spatial differences stay clear of |·|'s kink (L1, gradient-L1).
        let g = rand(&shape, 1.5, 5.0, seed);
        let p = g.add(&kink_free_offsets(&shape, seed + 1)).unwrap();
        let m = mask(&shape, seed + 2);
        let img = rand(&[2, 3, 4, 5], 0.0, 1.0, seed + 3);
        check("silog_eigen", |v| silog_eigen(&v[0], &g, Some(&m), 0.5), std::slice::from_ref(&p));
        check("silog_uw", |v| silog(&v[0], &g, Some(&m), &SilogOptions::uwdepth()), std::slice::from_ref(&p));
        check("rmse", |v| rmse(&v[0], &g, Some(&m)), std::slice::from_ref(&p));
        check("mse", |v| mse(&v[0], &g, Some(&m)), std::slice::from_ref(&p));
        check("l1", |v| l1(&v[0], &g, Some(&m)), std::slice::from_ref(&p));
        // c fixed: berhu's own c is detached, so finite differences through it would not match.
        check("berhu", |v| berhu_with_threshold(&v[0], &g, Some(&m), 0.8), std::slice::from_ref(&p));
        check("grad_l1", |v| gradient_l1_loss(&v[0], &g, Some(&m)), std::slice::from_ref(&p));
        check("smooth", |v| edge_aware_smoothness(&v[0], &img, Some(&m)), std::slice::from_ref(&p));
        check("normal", |v| normal_cosine_loss(&v[0], &g, Some(&m)), std::slice::from_ref(&p));
        // Through the per-image least-squares scale and shift, at every level of the gradient term.
        let disp = g.map(|v| 1.0 / v);
        check("ssi", |v| ssi_loss(&v[0], &disp, Some(&m), &SsiOptions { alpha: 0.5, scales: 2 }), std::slice::from_ref(&p));
        // Through the back-projection, the cross product and both normalisations.
        let rays = Tensor::stack(&[&camera_rays(4.0, 3.5, 2.0, 1.5, 4, 5), &camera_rays(5.0, 5.0, 1.7, 2.2, 4, 5)], 0).unwrap();
        check("xyz_normal", |v| xyz_normal_loss(&v[0], &g, &rays, &m), std::slice::from_ref(&p));
    }

    #[test]
    fn structure_and_adversarial_losses_pass_gradcheck(seed in 0u64..1_000_000) {
        let x = rand(&[1, 2, 6, 6], 0.0, 1.0, seed);
        // Off x everywhere, so the cycle and identity L1 terms never sit on |·|'s kink.
        let y = x.add(&kink_free_offsets(&[1, 2, 6, 6], seed + 1)).unwrap();
        let yc = Var::constant(y.clone());
        check("ssim gaussian", |v| ssim_loss(&v[0], &yc, None, &SsimOptions::gaussian(1.0)), std::slice::from_ref(&x));
        check("ssim box3", |v| ssim_loss(&v[0], &yc, None, &SsimOptions::box3(1.0)), std::slice::from_ref(&x));
        // SSIM w.r.t. both inputs.
        check("ssim both", |v| ssim(&v[0], &v[1], None, &SsimOptions::box3(2.0)), &[x.clone(), y.clone()]);
        let logits = rand(&[2, 1, 3, 3], -4.0, 4.0, seed + 2);
        let labels = rand(&[2, 1, 3, 3], 0.0, 1.0, seed + 3);
        check("bce", |v| bce_with_logits(&v[0], &labels), std::slice::from_ref(&logits));
        check("gan vanilla", |v| gan_loss(&v[0], true, GanMode::Vanilla), std::slice::from_ref(&logits));
        check("gan lsgan", |v| gan_loss(&v[0], false, GanMode::Lsgan), std::slice::from_ref(&logits));
        check("cycle", |v| cycle_loss(&v[0], &v[1], 10.0), &[x.clone(), y.clone()]);
        check("identity", |v| identity_loss(&v[0], &yc, 5.0), std::slice::from_ref(&x));
    }

    #[test]
    fn feature_losses_pass_gradcheck(seed in 0u64..1_000_000) {
        let t = distinct(&[1, 2, 8, 8], seed);
        let st = distinct(&[1, 2, 4, 4], seed + 1);
        check("mae_kd", |v| mae_kd_loss(&v[0], &v[1], &KdOptions::default()), &[t, st]);
        let a = rand(&[1, 3, 4, 4], -1.0, 1.0, seed + 2);
        let b = rand(&[1, 3, 2, 2], -1.0, 1.0, seed + 3);
        let ta = Var::constant(rand(&[1, 3, 4, 4], -1.0, 1.0, seed + 4));
        let tb = Var::constant(rand(&[1, 3, 2, 2], -1.0, 1.0, seed + 5));
        for dist in [FeatureDistance::L1, FeatureDistance::L2] {
            check("feature", |v| feature_loss(&[v[0].clone(), v[1].clone()], &[ta.clone(), tb.clone()], Some(&[1.0, 0.3]), dist), &[a.clone(), b.clone()]);
        }
        let g = rand(&[2, 1, 4, 4], 1.0, 9.0, seed + 6);
        let m = mask(&[2, 1, 4, 4], seed + 7);
        let c = distinct(&[2, 6], seed + 8).map(|v| v * 20.0 + 5.0);
        check("chamfer uw", |v| bins_chamfer_loss(&v[0], &g, Some(&m), &ChamferOptions::uwdepth()), std::slice::from_ref(&c));
        check("chamfer adabins", |v| bins_chamfer_loss(&v[0], &g, None, &ChamferOptions::adabins()), std::slice::from_ref(&c));
    }
}
