//! The original GuideDepth and GuideDepth-S through the registry and `fathom predict`: a
//! GuidedDecoding-style state dict (no prefix) loads strictly, the prediction is the original's
//! inference conversion `clamp(D/out, D/100, D)` of the raw network output, D follows
//! `model.max_depth` / `--max-depth`, and the loss is GuidedDecoding's three terms.

use std::path::PathBuf;
use std::process::Command;

use fathom::autograd::{no_grad, Var};
use fathom::data::Batch;
use fathom::experiment::{task_for_model, ModelConfig};
use fathom::models::guidedepth::{inverse_depth_to_metres, GuideDepth};
use fathom::nn::checkpoint::{self, DiskDtype};
use fathom::nn::{Entry, Forward, Module};
use fathom::tensor::{Rng, Tensor};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fathom-gd-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn batch(rgb: Tensor<f32>, depth: Tensor<f32>) -> Batch {
    let mask = depth.map(|d| if d > 0.0 { 1.0 } else { 0.0 });
    Batch::from_maps(rgb, depth, mask).unwrap()
}

fn model(name: &str, weights: &str, max_depth: f64) -> ModelConfig {
    ModelConfig {
        name: name.into(),
        weights: weights.into(),
        max_depth,
        ..ModelConfig::default()
    }
}

/// Random weights and BatchNorm statistics of GuideDepth-S written under the original names.
fn original_weights(path: &std::path::Path) -> GuideDepth {
    let net = GuideDepth::small(&mut Rng::seed(11));
    let mut rng = Rng::seed(12);
    net.visit("", &mut |name, e| {
        let draw = |shape: &[usize], rng: &mut Rng| {
            if name.ends_with("running_var") {
                Tensor::rand_uniform(shape, 0.5, 1.5, rng)
            } else {
                Tensor::rand_uniform(shape, -0.2, 0.2, rng)
            }
        };
        match e {
            Entry::Param(p) => p.set(draw(&p.shape(), &mut rng)).unwrap(),
            Entry::Buffer(b) => b.set(draw(b.value().shape(), &mut rng)).unwrap(),
            _ => {}
        }
    });
    checkpoint::save(&net, path, DiskDtype::F32).unwrap();
    net
}

#[test]
fn original_state_dict_loads_and_predicts_the_original_conversion() {
    let d = dir("predict");
    let w = d.join("gds.safetensors");
    let net = original_weights(&w);
    // The file has GuidedDecoding's names: no `guidedepth.` prefix.
    let bytes = std::fs::read(&w).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    assert!(st
        .names()
        .iter()
        .any(|n| n.starts_with("feature_extractor.conv1.0.")));
    assert!(st.names().iter().all(|n| !n.starts_with("guidedepth.")));

    let x = Tensor::<f32>::rand_uniform(&[1, 3, 64, 96], 0.0, 1.0, &mut Rng::seed(5));
    net.set_training(false);
    let raw = no_grad(|| net.forward(&Var::constant(x.clone()))).unwrap();
    for d_max in [10.0f64, 80.0] {
        let task =
            task_for_model(&model("guidedepth-s", w.to_str().unwrap(), d_max), 64, 96).unwrap();
        task.module().set_training(false);
        let got =
            no_grad(|| task.predict(&batch(x.clone(), Tensor::zeros(&[1, 1, 64, 96])))).unwrap();
        let want = inverse_depth_to_metres(raw.value(), d_max as f32);
        assert_eq!(got.shape(), want.shape());
        assert!(
            got.all_close(&want, 1e-6, 1e-6),
            "D = {d_max}: prediction differs"
        );
        let (lo, hi) = (d_max as f32 / 100.0, d_max as f32);
        assert!(
            got.data().iter().all(|&v| v >= lo && v <= hi),
            "D = {d_max}: outside [D/100, D]"
        );
    }

    // `fathom predict` on a tensor file with --max-depth 80 gives the same numbers.
    let bytes: Vec<u8> = x.data().iter().flat_map(|v| v.to_le_bytes()).collect();
    let view =
        safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![1, 3, 64, 96], &bytes)
            .unwrap();
    std::fs::write(
        d.join("x.safetensors"),
        safetensors::serialize([("rgb", view)], None).unwrap(),
    )
    .unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_fathom"))
        .args([
            "predict",
            "--model",
            "guidedepth-s",
            "--weights",
            "gds.safetensors",
        ])
        .args([
            "--input",
            "x.safetensors",
            "--output",
            "y.safetensors",
            "--max-depth",
            "80",
        ])
        .current_dir(&d)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bytes = std::fs::read(d.join("y.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let y: Vec<f32> = st
        .tensor("depth")
        .unwrap()
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let want = inverse_depth_to_metres(raw.value(), 80.0);
    let err = y
        .iter()
        .zip(want.data())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(
        err <= 1e-4,
        "fathom predict differs from the original conversion by {err}"
    );
}

#[test]
fn prefixed_or_full_size_weights_are_refused_with_the_key() {
    let d = dir("refuse");
    let w = d.join("gds.safetensors");
    original_weights(&w);
    // GuideDepth-S weights into GuideDepth: the shapes differ; the error names a key.
    let err = task_for_model(&model("guidedepth", w.to_str().unwrap(), 0.0), 64, 64)
        .err()
        .expect("GuideDepth-S weights must not load into GuideDepth")
        .to_string();
    assert!(err.contains("guidedepth") && err.contains("up_"), "{err}");
    // The KD baseline's weights (prefix `guidedepth.`) do not load into the original.
    let baseline = ModelConfig {
        variant: "baseline".into(),
        ..model("kd-student", "", 0.0)
    };
    let kd = task_for_model(&baseline, 64, 64).unwrap();
    let kw = d.join("kd.safetensors");
    checkpoint::save(kd.module(), &kw, DiskDtype::F32).unwrap();
    let err = task_for_model(&model("guidedepth", kw.to_str().unwrap(), 0.0), 64, 64)
        .err()
        .expect("prefixed KD weights must not load")
        .to_string();
    assert!(err.contains("guidedepth."), "{err}");
}

#[test]
fn loss_is_the_three_terms_of_guided_decoding_on_inverse_depth() {
    let mut task = task_for_model(&model("guidedepth-s", "", 10.0), 32, 32).unwrap();
    let mut rng = Rng::seed(3);
    let x = Tensor::<f32>::rand_uniform(&[2, 3, 32, 32], 0.0, 1.0, &mut rng);
    // Depth in metres with a few missing pixels.
    let depth = Tensor::<f32>::rand_uniform(&[2, 1, 32, 32], 0.5, 9.0, &mut rng).map(|v| {
        if v < 0.7 {
            0.0
        } else {
            v
        }
    });
    let out = task.loss(&batch(x, depth)).unwrap();
    let parts: std::collections::HashMap<_, _> = out.parts.iter().cloned().collect();
    let (l1, ssim, grad) = (parts["l1"], parts["ssim"], parts["grad"]);
    let total = out.loss.value().data()[0] as f64;
    assert!((total - (0.1 * l1 + ssim + grad)).abs() <= 1e-5 * total.abs().max(1.0));
    assert!((0.0..=1.0).contains(&ssim), "ssim term {ssim}");
    // Targets are D/d ∈ [1, 10/0.7] where depth exists: an untrained network is far from them.
    assert!(l1 > 0.1 && grad > 0.0, "l1 {l1}, grad {grad}");
    let g = out.loss.backward().unwrap();
    let mut with_grad = 0;
    task.module().visit("", &mut |_, e| {
        if let Entry::Param(p) = e {
            if g.get(&p.var()).is_some() {
                with_grad += 1;
            }
        }
    });
    assert!(
        with_grad > 100,
        "only {with_grad} parameters got a gradient"
    );
}
