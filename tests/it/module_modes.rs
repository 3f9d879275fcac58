//! Every BatchNorm, Dropout and spectral norm of every model follows `set_training`: the modes
//! come from the same `children` listing as the `state_dict`, so no layer is left in training
//! mode at evaluation (PyTorch's `model.eval()`).

use fathom::experiment::{task_for_model, ModelConfig, MODELS};
use fathom::models::kd_student::{KdStudent, KdVariant};
use fathom::nn::{training_modes, Entry, Module};
use fathom::tensor::Rng;

/// How many modules with a training mode the `state_dict` shows: a BatchNorm's
/// `num_batches_tracked`, a Dropout's generator, a spectral norm's `weight_u`.
fn moded_by_entries(m: &dyn Module<f32>) -> usize {
    let mut n = 0;
    m.visit("", &mut |name, e| match e {
        Entry::Counter(_) if name.ends_with("num_batches_tracked") => n += 1,
        Entry::Rng(_) => n += 1,
        Entry::Buffer(_) if name.ends_with("weight_u") => n += 1,
        _ => {}
    });
    n
}

/// Switches `m` to evaluation and back, checking every mode below it each time.
fn check(what: &str, m: &dyn Module<f32>) {
    let modes = training_modes(m);
    // CycleGAN's networks normalise with instance norm (no running statistics) and have no
    // dropout: nothing in them depends on the mode.
    if what == "cyclegan" {
        assert!(
            modes.is_empty() && moded_by_entries(m) == 0,
            "{what}: {modes:?}"
        );
        return;
    }
    assert!(!modes.is_empty(), "{what}: no BatchNorm or Dropout found");
    assert_eq!(
        modes.len(),
        moded_by_entries(m),
        "{what}: the state_dict shows modules that the children listing does not reach"
    );
    for on in [false, true, false] {
        m.set_training(on);
        let wrong: Vec<String> = training_modes(m)
            .into_iter()
            .filter(|(_, mode)| *mode != on)
            .map(|(path, _)| path)
            .collect();
        assert!(
            wrong.is_empty(),
            "{what}: after set_training({on}) these stay in the other mode: {wrong:?}"
        );
    }
}

#[test]
fn every_zoo_model_follows_set_training() {
    for (name, _) in MODELS {
        // The distilled students need a teacher file; their networks are checked below.
        if *name == "kd-student" {
            continue;
        }
        let model = ModelConfig {
            name: name.to_string(),
            ..ModelConfig::default()
        };
        let task = task_for_model(&model, 64, 64).unwrap();
        check(name, task.module());
    }
}

#[test]
fn every_kd_student_variant_follows_set_training() {
    for v in [
        KdVariant::Baseline,
        KdVariant::Kd,
        KdVariant::KdGtm,
        KdVariant::KdGtmGlfm,
    ] {
        let m = KdStudent::new(v, &mut Rng::seed(0));
        check(&format!("kd-student {v:?}"), &m);
    }
}

#[test]
fn a_module_that_does_not_forward_set_training_is_caught() {
    // A composite that overrides set_training and forgets its child: the check must fail.
    struct Forgetful(fathom::nn::layers::BatchNorm2d<f32>);
    impl Module for Forgetful {
        fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
            f("bn", &self.0);
        }
        fn set_training(&self, _: bool) {}
    }
    let m = Forgetful(fathom::nn::layers::BatchNorm2d::new(4));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| check("forgetful", &m)));
    assert!(
        r.is_err(),
        "a BatchNorm left in training mode went unnoticed"
    );
}
