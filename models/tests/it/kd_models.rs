//! Training (one backward reaches every parameter), input-size errors, the sparse prior, the
//! output conventions and the KD loss of the underwater KD paper's models.

use fathom_autograd::Var;
use fathom_models::guidedepth::{inverse_depth_to_metres, metres_to_inverse_depth, GuideDepth};
use fathom_models::kd_student::{
    clamp_eval, kd_pool_options, kd_training_loss, KdInputs, KdStudent, KdVariant, DEFAULT_ALPHA,
};
use fathom_models::uwdepth::{
    parse_prior_csv, prior_from_points, prior_from_sparse_map, select_prior_points, PriorPoint,
    UwDepth,
};
use fathom_nn::{named_parameters, Forward, Module};
use fathom_tensor::{Rng, Tensor};

fn rand(shape: &[usize], lo: f64, hi: f64, seed: u64) -> Tensor<f32> {
    Tensor::rand_uniform(shape, lo, hi, &mut Rng::seed(seed))
}

/// Every parameter whose name does not start with one of `skip` has a finite gradient of
/// non-zero norm.
fn assert_all_grads(m: &dyn Module, loss: &Var<f32>, skip: &[&str]) {
    let grads = loss.backward().unwrap();
    let mut checked = 0;
    for (name, p) in named_parameters(m) {
        if skip.iter().any(|s| name.starts_with(s)) {
            continue;
        }
        let g = p
            .grad(&grads)
            .unwrap_or_else(|| panic!("{name}: no gradient"));
        assert!(
            g.data().iter().all(|v| v.is_finite()),
            "{name}: non-finite gradient"
        );
        let norm: f64 = g.data().iter().map(|&v| (v as f64).powi(2)).sum();
        assert!(norm > 0.0, "{name}: zero gradient");
        checked += 1;
    }
    assert!(checked > 0);
}

/// 64×384 is about the smallest input where the gradient reaches the bias of `layer5`'s last BN:
/// every consumer of that map is a training-mode BN, blind to a per-channel shift, unless the
/// DAPPM average pools cover unequal numbers of real pixels (they count padding), which needs a
/// low-resolution map at least 6 wide.
#[test]
fn guidedepth_trains() {
    for m in [
        GuideDepth::small(&mut Rng::seed(1)),
        GuideDepth::new(&mut Rng::seed(2)),
    ] {
        m.set_training(true);
        let x = Var::constant(rand(&[2, 3, 64, 384], 0.0, 1.0, 3));
        let y = m.forward(&x).unwrap();
        assert_eq!(y.shape(), &[2, 1, 64, 384]);
        let w = Var::constant(rand(&[2, 1, 64, 384], -1.0, 1.0, 4));
        assert_all_grads(&m, &y.mul(&w).unwrap().sum_all(), &[]);
    }
}

#[test]
fn guidedepth_rejects_bad_sizes() {
    let m = GuideDepth::small(&mut Rng::seed(1));
    m.set_training(false);
    let e = m
        .forward(&Var::constant(Tensor::zeros(&[1, 3, 36, 48])))
        .expect_err("36 is not a multiple of 8");
    let msg = e.to_string();
    assert!(
        msg.contains("GuideDepth") && msg.contains("multiples of 8"),
        "{msg}"
    );
    let e = m
        .forward(&Var::constant(Tensor::zeros(&[1, 1, 32, 32])))
        .expect_err("one channel");
    assert!(e.to_string().contains("N×3×H×W"), "{e}");
}

#[test]
fn inverse_depth_convention() {
    let d = Tensor::from_vec(vec![0.0, 0.05, 1.0, 2.5, 10.0, 30.0], &[6]).unwrap();
    let inv = metres_to_inverse_depth(&d, 10.0);
    assert_eq!(inv.data(), &[0.0, 100.0, 10.0, 4.0, 1.0, 1.0]);
    let back = inverse_depth_to_metres(&inv.narrow_vec(1), 10.0);
    assert_eq!(back.data(), &[0.1, 1.0, 2.5, 10.0, 10.0]);
    // Out-of-range network outputs are clamped to [D/100, D].
    let out = Tensor::from_vec(vec![1000.0, 0.5], &[2]).unwrap();
    assert_eq!(inverse_depth_to_metres(&out, 80.0).data(), &[0.8, 80.0]);
}

trait NarrowVec {
    fn narrow_vec(&self, from: usize) -> Tensor<f32>;
}
impl NarrowVec for Tensor<f32> {
    fn narrow_vec(&self, from: usize) -> Tensor<f32> {
        let v = self.data()[from..].to_vec();
        let n = v.len();
        Tensor::from_vec(v, &[n]).unwrap()
    }
}

#[test]
fn uwdepth_trains_and_checks_sizes() {
    let m = UwDepth::new(&mut Rng::seed(5));
    m.set_training(true);
    let rgb = Var::constant(rand(&[2, 3, 224, 224], 0.0, 1.0, 6));
    let prior = Var::constant(rand(&[2, 2, 112, 112], 0.0, 1.0, 7));
    let out = m.forward(&rgb, &prior).unwrap();
    assert_eq!(out.depth.shape(), &[2, 1, 112, 112]);
    assert_eq!(out.bin_edges.shape(), &[2, 81]);
    assert_eq!(out.range_attention_maps.shape(), &[2, 48, 112, 112]);
    assert_eq!(out.mvit_input.shape(), &[2, 48, 112, 112]);
    let e = out.bin_edges.value().data();
    assert_eq!(e[0], 0.0);
    assert!(e[..81].windows(2).all(|w| w[1] > w[0]), "edges increase");
    let w = Var::constant(rand(&[2, 1, 112, 112], -1.0, 1.0, 8));
    let loss = out
        .depth
        .mul(&w)
        .unwrap()
        .sum_all()
        .add(&out.bin_edges.sum_all())
        .unwrap();
    // The torchvision classifier is part of the state_dict but not of UwDepth's forward.
    assert_all_grads(&m, &loss, &["encoder.original_model.classifier."]);

    m.set_training(false);
    let small = Var::constant(Tensor::zeros(&[1, 3, 160, 160]));
    let p = Var::constant(Tensor::zeros(&[1, 2, 80, 80]));
    let err = m.forward(&small, &p).err().expect("25 patches").to_string();
    assert!(
        err.contains("UwDepth") && err.contains("49 to 500"),
        "{err}"
    );
    let p = Var::constant(Tensor::zeros(&[1, 2, 100, 100]));
    let rgb = Var::constant(Tensor::zeros(&[1, 3, 224, 224]));
    let err = m.forward(&rgb, &p).err().expect("prior size").to_string();
    assert!(err.contains("prior"), "{err}");
}

#[test]
fn sparse_prior_parametrisation() {
    let pts = [
        PriorPoint {
            row: 1.0,
            col: 1.0,
            depth: 2.0,
        },
        PriorPoint {
            row: 1.0,
            col: 5.0,
            depth: 4.0,
        },
        PriorPoint {
            row: 3.0,
            col: 3.0,
            depth: -1.0, // dropped
        },
    ];
    let p = prior_from_points(&pts, 3, 7).unwrap();
    assert_eq!(p.shape(), &[2, 3, 7]);
    // Column 3 of row 1 is equidistant: the first probe wins.
    let mosaic = &p.data()[..21];
    assert_eq!(&mosaic[7..14], &[2.0, 2.0, 2.0, 2.0, 4.0, 4.0, 4.0]);
    let signal = &p.data()[21..];
    assert_eq!(signal[7 + 1], 1.0);
    assert!((signal[0] - (-2.0f32 / 200.0).exp()).abs() < 1e-7);
    assert!((signal[7 + 3] - (-4.0f32 / 200.0).exp()).abs() < 1e-7);
    // Coordinates round half to even (torch.round): 2.5 → 2.
    let q = prior_from_points(
        &[PriorPoint {
            row: 0.0,
            col: 2.5,
            depth: 1.0,
        }],
        1,
        4,
    )
    .unwrap();
    assert_eq!(q.data()[4 + 2], 1.0);
    // No probes: the null prior.
    let z = prior_from_points(&[], 4, 5).unwrap();
    assert!(z.data().iter().all(|&v| v == 0.0));
    // From a sparse map at a coarser grid.
    let mut map = vec![0f32; 2 * 3];
    map[4] = 7.0; // row 1, col 1
    let m = Tensor::from_vec(map, &[1, 2, 3]).unwrap();
    let p = prior_from_sparse_map(&m, 4, 6).unwrap();
    assert!(p.data()[..24].iter().all(|&v| v == 7.0));
    assert_eq!(p.data()[24 + 2 * 6 + 2], 1.0);
    // The CSV and the subset.
    let csv = "row,column,depth\n1.5,2,3.0\n4,5,0\n\n6,7,8.5\n";
    let pts = parse_prior_csv(csv).unwrap();
    assert_eq!(pts.len(), 3);
    let kept = select_prior_points(&pts, 200, &mut Rng::seed(0));
    assert_eq!(kept.len(), 2);
    let many: Vec<PriorPoint> = (0..500)
        .map(|i| PriorPoint {
            row: i as f32,
            col: 0.0,
            depth: 1.0 + i as f32,
        })
        .collect();
    let kept = select_prior_points(&many, 200, &mut Rng::seed(1));
    assert_eq!(kept.len(), 200);
    assert!(parse_prior_csv("row,column,depth\n1,2\n").is_err());
}

#[test]
fn kd_student_variants_train() {
    use KdInputs::{Paper, Taps};
    for (v, inputs) in [
        (KdVariant::Baseline, Taps),
        (KdVariant::Kd, Taps),
        (KdVariant::KdGtm, Taps),
        (KdVariant::KdGtmGlfm, Taps),
        (KdVariant::KdGtm, Paper),
        (KdVariant::KdGtmGlfm, Paper),
    ] {
        let m = KdStudent::with_inputs(v, inputs, &mut Rng::seed(9));
        let first_conv = |prefix: &str| {
            named_parameters(&m)
                .into_iter()
                .find(|(n, _)| n == &format!("{prefix}.encoder.0.weight"))
                .map(|(_, p)| p.shape())
        };
        // GTM reads up_2 (16 channels, 3×3 s2) or the RGB image (3, 4×4 s4); GLFM
        // cat[RGB, M_l, M_g] (5, 3×3 s2) or cat[M_l, M_g] (2, 4×4 s4).
        let (gtm, glfm) = match inputs {
            Taps => (vec![32, 16, 3, 3], vec![32, 5, 3, 3]),
            Paper => (vec![32, 3, 4, 4], vec![32, 2, 4, 4]),
        };
        assert_eq!(
            first_conv("gtm"),
            out_if(v != KdVariant::Baseline && v != KdVariant::Kd, gtm)
        );
        assert_eq!(first_conv("glfm"), out_if(v == KdVariant::KdGtmGlfm, glfm));
        m.set_training(true);
        let x = Var::constant(rand(&[2, 3, 64, 384], 0.0, 1.0, 10));
        let out = m.forward_all(&x).unwrap();
        assert_eq!(out.depth.shape(), &[2, 1, 64, 384]);
        assert!(
            out.depth.value().data().iter().all(|&d| d > 0.0),
            "softplus"
        );
        let mut gt = rand(&[2, 1, 64, 384], 0.5, 9.0, 11);
        gt.data_mut()[0] = 0.0; // an invalid pixel
        let teacher = rand(&[2, 48, 32, 192], 0.0, 2.0, 12);
        let kd = out.kd_features.as_ref().map(|f| {
            assert_eq!(f.shape(), &[2, 48, 16, 96], "{v:?}: F_S at H/4");
            (&teacher, f)
        });
        assert_eq!(kd.is_some(), v.distils());
        let l = kd_training_loss(&out.depth, &gt, None, kd, DEFAULT_ALPHA).unwrap();
        let want = 0.3 * l.rmse.value().item().unwrap()
            + 0.7 * l.silog.value().item().unwrap()
            + 0.2 * l.kd.as_ref().map_or(0.0, |k| k.value().item().unwrap());
        let total = l.total.value().item().unwrap();
        assert!((total - want).abs() <= 1e-5 * want.abs(), "{v:?}: eq. 7");
        assert_all_grads(&m, &l.total, &[]);
        assert_eq!(
            out.global.as_ref().map(|g| g.shape().to_vec()),
            out_if(
                matches!(v, KdVariant::KdGtm | KdVariant::KdGtmGlfm),
                vec![2, 1, 64, 384]
            )
        );
        assert_eq!(
            out.fused.as_ref().map(|f| f.shape().to_vec()),
            out_if(v == KdVariant::KdGtmGlfm, vec![2, 1, 64, 384])
        );
    }
}

/// `Some(x)` when `cond`.
fn out_if(cond: bool, x: Vec<usize>) -> Option<Vec<usize>> {
    cond.then_some(x)
}

#[test]
fn kd_pooling_reconciles_resolutions() {
    // Teacher R at 240×320 (480×640 input), student F_S at 120×160: k4 vs k2 → 60×80.
    let o = kd_pool_options(&[1, 48, 240, 320], &[1, 48, 120, 160]).unwrap();
    assert_eq!(o.teacher_pool.kernel, (4, 4));
    assert_eq!(o.student_pool.kernel, (2, 2));
    assert!(kd_pool_options(&[1, 48, 240, 320], &[1, 48, 100, 160]).is_err());
    assert!(kd_pool_options(&[1, 46, 240, 320], &[1, 48, 120, 160]).is_err());
    let d = Tensor::from_vec(vec![0.01, 5.0, 20.0], &[3]).unwrap();
    assert_eq!(clamp_eval(&d, 10.0).data(), &[0.1, 5.0, 10.0]);
    assert_eq!(clamp_eval(&d, 12.0).data(), &[0.1, 5.0, 12.0]);
}

#[test]
fn mvit_encoder_layer_has_attention_dropout() {
    use fathom_models::uwdepth::mvit::EncoderLayer;
    let l = EncoderLayer::new(48, 4, 1024, 0.1, &mut Rng::seed(13));
    let x = Var::constant(rand(&[10, 2, 48], -1.0, 1.0, 14));
    // Eval mode: the same function as fathom_nn's TransformerEncoderLayer with these weights.
    l.set_training(false);
    let a = l.forward(&x).unwrap();
    let b = l.layer.forward(&x).unwrap();
    let d = a
        .value()
        .data()
        .iter()
        .zip(b.value().data())
        .fold(0f32, |m, (p, q)| m.max((p - q).abs()));
    assert!(d < 1e-6, "eval forward differs by {d}");
    // Training mode with only the attention dropout active: the output changes.
    l.set_training(true);
    for dr in &l.layer.dropout {
        <fathom_nn::layers::Dropout as Module>::set_training(dr, false);
    }
    let c = l.forward(&x).unwrap();
    assert_ne!(c.value().data(), a.value().data());
}

#[test]
fn nyu_half_resolution_eval() {
    // 240×320 (NYU "half"): the DAPPM runs on 4×5 maps.
    let m = KdStudent::new(KdVariant::KdGtmGlfm, &mut Rng::seed(15));
    m.set_training(false);
    let x = Var::constant(rand(&[1, 3, 240, 320], 0.0, 1.0, 16));
    let out = fathom_autograd::no_grad(|| m.forward_all(&x).unwrap());
    assert_eq!(out.depth.shape(), &[1, 1, 240, 320]);
    assert_eq!(out.kd_features.unwrap().shape(), &[1, 48, 60, 80]);
    let d = clamp_eval(out.depth.value(), 10.0);
    assert!(d.data().iter().all(|v| (0.1..=10.0).contains(v)));
}

#[test]
fn uwdepth_native_resolution_teacher_tap() {
    use fathom_models::kd_student::{teacher_features, TeacherTap};
    // 480×640 with a 240×320 prior: 300 mViT tokens; F_T = R is 48×240×320, and pools k4 onto
    // the student's 120×160 F_S pooled k2.
    let m = UwDepth::new(&mut Rng::seed(17));
    let rgb = rand(&[1, 3, 480, 640], 0.0, 1.0, 18);
    let pts: Vec<PriorPoint> = (0..200)
        .map(|i| PriorPoint {
            row: (i * 37 % 240) as f32,
            col: (i * 53 % 320) as f32,
            depth: 1.0 + (i % 9) as f32,
        })
        .collect();
    let prior = prior_from_points(&pts, 240, 320)
        .unwrap()
        .unsqueeze(0)
        .unwrap();
    let ft = teacher_features(&m, &rgb, &prior, TeacherTap::RangeMaps).unwrap();
    assert_eq!(ft.shape(), &[1, 48, 240, 320]);
    let o = kd_pool_options(ft.shape(), &[1, 48, 120, 160]).unwrap();
    assert_eq!(o.teacher_pool.kernel, (4, 4));
    let m_in = teacher_features(&m, &rgb, &prior, TeacherTap::MvitInput).unwrap();
    assert_eq!(m_in.shape(), &[1, 48, 240, 320]);
}
