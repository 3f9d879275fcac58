//! SRNet-Trans's structure and its geometric inputs: output shapes and ranges, state names of
//! both variants, gradients through both stages and the fusion, the sparse min pooling and the
//! XYZ map against their definitions, and size errors.

use fathom_autograd::Var;
use fathom_models::srnet_trans::{
    sparse_min_pool, xyz_map, xyz_pyramid, SrnetTrans, SrnetTransConfig,
};
use fathom_nn::{named_parameters, Module};
use fathom_tensor::{Rng, Tensor};

fn rays(n: usize, h: usize, w: usize) -> Tensor<f32> {
    let mut data = vec![];
    for _ in 0..n {
        for c in 0..2 {
            for v in 0..h {
                for u in 0..w {
                    let (p, centre, f) = if c == 0 {
                        (u, (w - 1) as f32 / 2.0, w as f32)
                    } else {
                        (v, (h - 1) as f32 / 2.0, w as f32)
                    };
                    data.push((p as f32 - centre) / f);
                }
            }
        }
    }
    Tensor::from_vec(data, &[n, 2, h, w]).unwrap()
}

fn inputs(n: usize, h: usize, w: usize, seed: u64) -> (Var, Tensor<f32>, Tensor<f32>) {
    let mut rng = Rng::seed(seed);
    let rgb = Var::constant(Tensor::rand_uniform(&[n, 3, h, w], 0.0, 1.0, &mut rng));
    let d = Tensor::<f32>::rand_uniform(&[n, 1, h, w], 0.4, 0.9, &mut rng);
    let u = Tensor::<f32>::rand_uniform(&[n, 1, h, w], 0.0, 1.0, &mut rng);
    let sparse = Tensor::from_vec(
        d.data()
            .iter()
            .zip(u.data())
            .map(|(&d, &u)| if u < 0.3 { 0.0 } else { d })
            .collect(),
        &[n, 1, h, w],
    )
    .unwrap();
    (rgb, sparse, rays(n, h, w))
}

#[test]
fn outputs_are_positive_depths_and_the_fusion_lies_between_the_stages() {
    let net = SrnetTrans::new(SrnetTransConfig::default(), &mut Rng::seed(1));
    let (rgb, sparse, r) = inputs(2, 64, 96, 2);
    let out = net.forward(&rgb, &sparse, &r).unwrap();
    for v in [
        &out.semantic,
        &out.depth_guided,
        &out.fused,
        &out.semantic_confidence,
        &out.depth_confidence,
    ] {
        assert_eq!(v.shape(), &[2, 1, 64, 96]);
    }
    let (d1, d2, d) = (
        out.semantic.value(),
        out.depth_guided.value(),
        out.fused.value(),
    );
    let (c1, c2) = (
        out.semantic_confidence.value(),
        out.depth_confidence.value(),
    );
    for i in 0..d.data().len() {
        let (a, b, f) = (d1.data()[i], d2.data()[i], d.data()[i]);
        assert!(a > 0.0 && b > 0.0);
        assert!(
            f >= a.min(b) * (1.0 - 1e-5) && f <= a.max(b) * (1.0 + 1e-5),
            "{a} {b} {f}"
        );
        // The fusion equation itself, in f64.
        let (w1, w2) = ((c1.data()[i] as f64).exp(), (c2.data()[i] as f64).exp());
        let want = (w1 * a as f64 + w2 * b as f64) / (w1 + w2 + 1e-6);
        assert!(
            (f as f64 - want).abs() <= 1e-5 * want,
            "pixel {i}: {f} vs {want}"
        );
    }
    assert!(out
        .semantic_confidence
        .value()
        .data()
        .iter()
        .all(|&c| c > 0.0 && c < 1.0));
}

#[test]
fn state_names_and_gradients_reach_both_stages() {
    let net = SrnetTrans::new(SrnetTransConfig::default(), &mut Rng::seed(3));
    let names: Vec<String> = named_parameters(&net).into_iter().map(|(n, _)| n).collect();
    for want in [
        "stage1.init.conv.feature.weight_orig",
        "stage1.layer1.conv2.conv.gate.weight_orig",
        "stage1.layer1.downsample.0.weight",
        "stage1.attention.gamma",
        "stage1.decoder5.0.weight",
        "stage2.init.conv.weight",
        "stage2.layer3.conv1.conv.weight",
        "stage2.confidence.bias",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} missing");
    }
    // Stage 2's third block reads XYZ (3) and stage 1's ½-scale decoder features (2b) beside
    // its own (2b): 4b + 3 input channels into its 1×1 reduction.
    let b = SrnetTransConfig::default().base;
    let w = named_parameters(&net)
        .into_iter()
        .find(|(n, _)| n == "stage2.layer3.conv1.conv.weight")
        .unwrap()
        .1;
    assert_eq!(w.shape()[1], 4 * b + 3);

    let (rgb, sparse, r) = inputs(2, 32, 64, 4);
    let out = net.forward(&rgb, &sparse, &r).unwrap();
    let grads = out.fused.mean_all().backward().unwrap();
    for name in [
        "stage1.init.conv.feature.weight_orig",
        "stage2.init.conv.weight",
        "stage1.confidence.weight",
        "stage2.out.weight",
    ] {
        let p = named_parameters(&net)
            .into_iter()
            .find(|(n, _)| n == name)
            .unwrap()
            .1;
        let g = grads
            .get(&p.var())
            .unwrap_or_else(|| panic!("no gradient for {name}"));
        assert!(g.data().iter().any(|v| *v != 0.0), "{name}: zero gradient");
    }

    let plain = SrnetTrans::new(
        SrnetTransConfig {
            attention: false,
            ..SrnetTransConfig::default()
        },
        &mut Rng::seed(3),
    );
    let names: Vec<String> = named_parameters(&plain)
        .into_iter()
        .map(|(n, _)| n)
        .collect();
    assert!(names.iter().any(|n| n == "stage1.init.conv.weight"));
    assert!(!names
        .iter()
        .any(|n| n.contains("attention") || n.contains("feature")));
    assert!(parameter_total(&plain) < parameter_total(&net));
}

fn parameter_total(m: &dyn Module) -> usize {
    named_parameters(m)
        .iter()
        .map(|(_, p)| p.shape().iter().product::<usize>())
        .sum()
}

#[test]
fn min_pool_keeps_the_nearest_valid_depth_of_each_window() {
    let d = Tensor::from_vec(
        vec![
            0.0, 0.7, 0.0, 0.0, 0.5, 0.9, 0.0, 0.0, 1.0, 0.0, 0.3, 0.2, 0.0, 0.0, 0.4, 0.0,
        ],
        &[1, 1, 4, 4],
    )
    .unwrap();
    let p = sparse_min_pool(&d).unwrap();
    assert_eq!(p.shape(), &[1, 1, 2, 2]);
    assert_eq!(p.data(), &[0.5, 0.0, 1.0, 0.2]);
}

#[test]
fn xyz_back_projects_and_the_pyramid_halves() {
    let z = Tensor::from_vec(vec![2.0f32, 0.5], &[1, 1, 1, 2]).unwrap();
    let r = Tensor::from_vec(vec![-0.25f32, 0.25, 0.1, 0.1], &[1, 2, 1, 2]).unwrap();
    let p = xyz_map(&z, &r).unwrap();
    assert_eq!(p.data(), &[-0.5, 0.125, 0.2, 0.05, 2.0, 0.5]);
    let (_, sparse, r) = inputs(1, 64, 64, 5);
    let pyr = xyz_pyramid(&sparse, &r, 6).unwrap();
    let sizes: Vec<usize> = pyr.iter().map(|v| v.shape()[2]).collect();
    assert_eq!(sizes, [64, 32, 16, 8, 4, 2]);
}

#[test]
fn sizes_that_do_not_halve_five_times_are_errors() {
    let net = SrnetTrans::new(SrnetTransConfig::default(), &mut Rng::seed(6));
    let (rgb, sparse, r) = inputs(1, 48, 64, 7);
    let e = net
        .forward(&rgb, &sparse, &r)
        .err()
        .expect("48 rows")
        .to_string();
    assert!(e.contains("32"), "{e}");
    let (rgb, _, r) = inputs(1, 64, 64, 7);
    let e = net
        .forward(&rgb, &Tensor::zeros(&[1, 1, 32, 64]), &r)
        .err()
        .expect("size")
        .to_string();
    assert!(e.contains("sparse"), "{e}");
}

#[test]
fn the_ablation_switches_change_what_each_stage_reads() {
    let (rgb, sparse, rays) = inputs(1, 32, 64, 4);
    let full = SrnetTransConfig {
        attention: false,
        ..SrnetTransConfig::default()
    };
    let in_channels = |cfg: SrnetTransConfig| {
        let net = SrnetTrans::new(cfg, &mut Rng::seed(1));
        let shape = |prefix: &str| {
            named_parameters(&net)
                .into_iter()
                .find(|(n, _)| n.starts_with(prefix) && n.ends_with("weight"))
                .map(|(_, p)| p.value().shape()[1])
                .unwrap()
        };
        let out = net.forward(&rgb, &sparse, &rays).unwrap();
        assert_eq!(out.fused.shape(), &[1, 1, 32, 64]);
        let guidance = named_parameters(&net)
            .iter()
            .any(|(n, _)| n.starts_with("stage1.guidance."));
        (
            shape("stage1.init."),
            shape("stage2.init."),
            guidance,
            out.fused.value().clone(),
        )
    };
    let (s1, s2, g, m4) = in_channels(full);
    assert_eq!((s1, s2, g), (4, 2, false));
    let (s1, s2, g, m1) = in_channels(SrnetTransConfig {
        stage1_sparse: false,
        stage2_dense: false,
        ..full
    });
    assert_eq!((s1, s2, g), (3, 1, false));
    let (s1, s2, g, m5) = in_channels(SrnetTransConfig {
        guidance: true,
        ..full
    });
    assert_eq!((s1, s2, g), (4, 3, true));
    // Different inputs, different outputs (same seed).
    for other in [&m1, &m5] {
        assert!(m4
            .data()
            .iter()
            .zip(other.data())
            .any(|(a, b)| (a - b).abs() > 1e-6));
    }
}
