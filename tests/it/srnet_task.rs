//! SRNet-Trans as a task: its loss has both regions' three terms and reaches both stages, its
//! prediction is the fused depth, and missing inputs are clear errors.

use fathom::autograd::no_grad;
use fathom::experiment::{task_for_model, ModelConfig};
use fathom::nn::named_parameters;
use fathom::tensor::PadMode;
use fathom::train::Task;

use crate::dfnet_task::transparent_batch;

fn srnet(variant: &str, h: usize, w: usize) -> Box<dyn Task> {
    let model = ModelConfig {
        name: "srnet-trans".into(),
        variant: variant.into(),
        ..ModelConfig::default()
    };
    task_for_model(&model, h, w).unwrap()
}

#[test]
fn loss_has_both_regions_and_reaches_both_stages() {
    let mut task = srnet("", 32, 64);
    let b = transparent_batch(2, 32, 64, 1);
    let out = task.loss(&b).unwrap();
    let names: Vec<&str> = out.parts.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "si",
            "ssim",
            "smooth",
            "object_si",
            "object_ssim",
            "object_smooth"
        ]
    );
    let p: Vec<f64> = out.parts.iter().map(|(_, v)| *v).collect();
    let want = p[0] + 0.1 * p[1] + 0.01 * p[2] + p[3] + 0.1 * p[4] + 0.01 * p[5];
    let total = out.loss.value().item().unwrap() as f64;
    assert!(
        (total - want).abs() <= 1e-5 * want.abs(),
        "{total} vs {want}"
    );
    let grads = out.loss.backward().unwrap();
    for (name, param) in named_parameters(task.module()) {
        if name == "stage1.init.conv.feature.weight_orig" || name == "stage2.init.conv.weight" {
            let g = grads
                .get(&param.var())
                .unwrap_or_else(|| panic!("no gradient for {name}"));
            assert!(g.data().iter().any(|v| *v != 0.0), "{name}: zero gradient");
        }
    }
}

#[test]
fn prediction_is_the_fused_depth_and_bad_input_is_named() {
    let task = srnet("no-attention", 32, 64);
    task.module().set_training(false);
    let b = transparent_batch(2, 32, 64, 2);
    let pred = no_grad(|| task.predict(&b)).unwrap();
    assert_eq!(pred.shape(), &[2, 1, 32, 64]);
    assert!(pred.data().iter().all(|&d| d > 0.0 && d.is_finite()));

    let mut missing = b.clone();
    missing.raw_depth = None;
    let e = no_grad(|| task.predict(&missing)).unwrap_err().to_string();
    assert!(e.contains("raw_depth"), "{e}");
    let mut missing = b.clone();
    missing.intrinsics[0] = None;
    let e = no_grad(|| task.predict(&missing)).unwrap_err().to_string();
    assert!(e.contains(&b.names[0]) && e.contains("intrinsics"), "{e}");

    let model = ModelConfig {
        name: "srnet-trans".into(),
        variant: "tiny".into(),
        ..ModelConfig::default()
    };
    let e = task_for_model(&model, 32, 64)
        .err()
        .expect("unknown variant")
        .to_string();
    assert!(e.contains("no-attention"), "{e}");
}

#[test]
fn sizes_that_are_not_multiples_of_32_are_padded_and_cropped() {
    // 40×72 runs as 64×96: the prediction keeps the batch's size and equals the top-left of the
    // prediction for the same inputs padded by hand (RGB edge repeated, raw depth missing there).
    let task = srnet("", 40, 72);
    task.module().set_training(false);
    let b = transparent_batch(1, 40, 72, 3);
    let pred = no_grad(|| task.predict(&b)).unwrap();
    assert_eq!(pred.shape(), &[1, 1, 40, 72]);
    let pads = [(0, 24), (0, 24)];
    let mut big = b.clone();
    big.rgb = b.rgb.pad(&pads, PadMode::Replicate).unwrap();
    for map in [&mut big.depth, &mut big.mask] {
        *map = map.pad(&pads, PadMode::Constant(0.0)).unwrap();
    }
    big.raw_depth = Some(
        b.raw_depth
            .as_ref()
            .unwrap()
            .pad(&pads, PadMode::Constant(0.0))
            .unwrap(),
    );
    big.object_mask = Some(
        b.object_mask
            .as_ref()
            .unwrap()
            .pad(&pads, PadMode::Constant(0.0))
            .unwrap(),
    );
    let full = no_grad(|| task.predict(&big)).unwrap();
    let corner = full.narrow(2, 0, 40).unwrap().narrow(3, 0, 72).unwrap();
    for (a, c) in pred.data().iter().zip(corner.data()) {
        assert!((a - c).abs() <= 1e-5 * c.abs(), "{a} vs {c}");
    }
}

#[test]
fn each_ablation_variant_sets_its_switches() {
    use fathom::experiment::srnet_task::srnet_variant;
    let get = |v: &str| {
        let c = srnet_variant(v).unwrap();
        (c.attention, c.stage1_sparse, c.stage2_dense, c.guidance)
    };
    assert_eq!(get(""), (true, true, true, false));
    assert_eq!(get("no-attention"), (false, true, true, false));
    assert_eq!(get("m4"), get("no-attention"));
    assert_eq!(get("m1"), (false, false, false, false));
    assert_eq!(get("m2"), (false, true, false, false));
    assert_eq!(get("m3"), (false, false, true, false));
    assert_eq!(get("m5"), (false, true, true, true));
    let e = srnet_variant("m6").unwrap_err().to_string();
    assert!(e.contains("m6") && e.contains("m5"), "{e}");
}
