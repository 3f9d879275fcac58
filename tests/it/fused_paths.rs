//! Every model of the zoo gives the same training step (loss and every parameter gradient) and the
//! same prediction with the batch-norm fusions on as with them off (`fathom::nn::layers::unfused`:
//! batch norm and its activation as separate ops, evaluation-mode batch norm as elementwise ops).

use fathom::autograd::no_grad;
use fathom::data::Batch;
use fathom::experiment::{task_for_model, ModelConfig};
use fathom::nn::layers::unfused;
use fathom::nn::{named_parameters, Entry, Module};
use fathom::tensor::{Rng, Tensor};
use fathom::train::Task;

fn task(name: &str, variant: &str, teacher: &str, h: usize, w: usize) -> Box<dyn Task> {
    let model = ModelConfig {
        name: name.to_string(),
        variant: variant.to_string(),
        teacher: teacher.to_string(),
        ..ModelConfig::default()
    };
    task_for_model(&model, h, w).unwrap()
}

fn batch(n: usize, h: usize, w: usize, seed: u64) -> Batch {
    let mut rng = Rng::seed(seed);
    let depth = Tensor::rand_uniform(&[n, 1, h, w], 0.5, 8.0, &mut rng);
    let rgb = Tensor::rand_uniform(&[n, 3, h, w], 0.0, 1.0, &mut rng);
    Batch::from_maps(rgb, depth, Tensor::ones(&[n, 1, h, w])).unwrap()
}

/// Every buffer (running statistics) of `m` with its name.
fn buffers(m: &dyn Module<f32>) -> Vec<(String, Tensor<f32>)> {
    let mut out = vec![];
    m.visit("", &mut |name, e| {
        if let Entry::Buffer(b) = e {
            out.push((name.to_string(), b.value()));
        }
    });
    out
}

fn rel_diff(a: &Tensor<f32>, b: &Tensor<f32>) -> f64 {
    let scale = b
        .data()
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs() as f64))
        .max(1e-12);
    let diff = a
        .data()
        .iter()
        .zip(b.data())
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs() as f64));
    diff / scale
}

/// One training step (loss + gradients) and one eval-mode prediction, fused and unfused, from the
/// same weights; the running statistics the training step updates are compared as well.
fn check(name: &str, variant: &str, teacher: &str, h: usize, w: usize) {
    check_on(name, variant, teacher, &batch(2, h, w, 5));
}

/// [`check`] on the batch `b`.
fn check_on(name: &str, variant: &str, teacher: &str, b: &Batch) {
    let (h, w) = (b.depth.shape()[2], b.depth.shape()[3]);
    let what = format!("{name} {variant}");
    let mut fused = task(name, variant, teacher, h, w);
    let mut plain = task(name, variant, teacher, h, w);

    let lf = fused.loss(b).unwrap();
    let lp = unfused(|| plain.loss(b)).unwrap();
    let (vf, vp) = (
        lf.loss.value().item().unwrap(),
        lp.loss.value().item().unwrap(),
    );
    assert!(
        (vf - vp).abs() <= 1e-5 * vp.abs().max(1.0),
        "{what}: loss {vf} vs {vp}"
    );
    let gf = lf.loss.backward().unwrap();
    let gp = unfused(|| lp.loss.backward()).unwrap();
    let (pf, pp) = (
        named_parameters(fused.module()),
        named_parameters(plain.module()),
    );
    assert_eq!(pf.len(), pp.len());
    let mut compared = 0;
    for ((n, a), (_, b)) in pf.iter().zip(&pp) {
        match (gf.get(&a.var()), gp.get(&b.var())) {
            (Some(x), Some(y)) => {
                let r = rel_diff(x, y);
                assert!(
                    r <= 1e-4,
                    "{what}: gradient of {n} differs by {r:.2e} (relative to its largest entry)"
                );
                compared += 1;
            }
            (None, None) => {}
            _ => panic!("{what}: {n} has a gradient on one path only"),
        }
    }
    assert!(compared > 10, "{what}: only {compared} gradients compared");
    let (bf, bp) = (buffers(fused.module()), buffers(plain.module()));
    assert_eq!(bf.len(), bp.len());
    for ((n, a), (_, b)) in bf.iter().zip(&bp) {
        assert!(rel_diff(a, b) <= 1e-5, "{what}: buffer {n} differs");
    }

    fused.module().set_training(false);
    plain.module().set_training(false);
    let yf = no_grad(|| fused.predict(b)).unwrap();
    let yp = unfused(|| no_grad(|| plain.predict(b))).unwrap();
    let r = rel_diff(&yf, &yp);
    assert!(r <= 1e-5, "{what}: prediction differs by {r:.2e}");
}

#[test]
fn fastdepth_fused_equals_unfused() {
    check("fastdepth", "", "", 64, 64);
}

#[test]
fn guidedepth_fused_equals_unfused() {
    check("guidedepth", "", "", 64, 96);
}

#[test]
fn unet_fused_equals_unfused() {
    check("unet-resnet34", "", "", 64, 64);
}

#[test]
fn uwdepth_fused_equals_unfused() {
    check("uwdepth", "", "", 224, 224);
}

#[test]
fn kd_students_fused_equal_unfused() {
    let dir = std::env::temp_dir().join(format!("fathom-fused-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let teacher = dir.join("teacher.safetensors");
    let t = task("uwdepth", "", "", 224, 224);
    fathom::nn::checkpoint::save(t.module(), &teacher, fathom::nn::checkpoint::DiskDtype::F32)
        .unwrap();
    let teacher = teacher.to_str().unwrap();
    for variant in ["kd", "kd-gtm", "kd-gtm-glfm", "kd-gtm-glfm-paper"] {
        check("kd-student", variant, teacher, 224, 224);
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn midas_small_fused_equals_unfused() {
    check("midas-small", "", "", 64, 64);
}

#[test]
fn dfnet_fused_equals_unfused() {
    check_on(
        "dfnet",
        "",
        "",
        &crate::dfnet_task::transparent_batch(2, 32, 48, 5),
    );
}

#[test]
fn srnet_trans_fused_equals_unfused() {
    let b = crate::dfnet_task::transparent_batch(2, 32, 64, 5);
    check_on("srnet-trans", "", "", &b);
    check_on("srnet-trans", "no-attention", "", &b);
}
