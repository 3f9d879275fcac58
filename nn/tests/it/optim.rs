//! Optimizers and schedules against PyTorch (fixtures from tools/fixtures/make_optim_fixtures.py),
//! fastai's one-cycle formulas, the LR finder, clipping, decay groups and optimizer-state resume.

use fathom_autograd::{Grads, Var};
use fathom_nn::layers::{BatchNorm2d, Conv2d, Sequential};
use fathom_nn::optim::{
    clip_grad_norm, lr_find, split_decay_groups, Adam, AdamConfig, LrFindOptions, Optimizer, Sgd,
    SgdConfig,
};
use fathom_nn::schedule::{sched_cos, OneCycle, Schedule, TorchSchedule};
use fathom_nn::Param;
use fathom_tensor::ops::nn::Conv2dOptions;
use fathom_tensor::{Float, Rng, Tensor};
use fathom_testkit::fixtures::Fixture;

fn fixture() -> Fixture {
    Fixture::load_path(
        &std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/optim.safetensors"),
        "optim",
    )
}

/// Gradients equal to `g` for `p`: the gradient of Σ p·g.
fn grads_of<T: Float>(p: &Param<T>, g: &Tensor<T>) -> Grads<T> {
    p.var()
        .mul(&Var::constant(g.clone()))
        .unwrap()
        .sum_all()
        .backward()
        .unwrap()
}

fn build<T: Float>(name: &str, p: Param<T>, meta: &serde_json::Value) -> Box<dyn Optimizer<T>> {
    let f = |k: &str| meta.get(k).and_then(|v| v.as_f64()).unwrap_or(0.0);
    match meta["optimizer"].as_str().unwrap() {
        "SGD" => Box::new(Sgd::new(
            vec![p],
            SgdConfig {
                lr: f("lr"),
                momentum: f("momentum"),
                dampening: f("dampening"),
                weight_decay: f("weight_decay"),
                nesterov: meta.get("nesterov").is_some_and(|v| v == true),
            },
        )),
        "Adam" => Box::new(Adam::new(
            vec![p],
            AdamConfig {
                weight_decay: f("weight_decay"),
                ..AdamConfig::adam(f("lr"))
            },
        )),
        "AdamW" => Box::new(Adam::new(
            vec![p],
            AdamConfig {
                weight_decay: f("weight_decay"),
                ..AdamConfig::adamw(f("lr"))
            },
        )),
        other => panic!("{name}: unknown optimizer {other}"),
    }
}

fn optimizers_match<T: Float>(rtol: f64) {
    let fx = fixture();
    for (case, meta) in fx.cases.iter().filter(|(c, _)| *c != "sched") {
        let p = Param::new(fx.get::<T>("p0", "").reshape(&[3, 4]).unwrap());
        let mut opt = build(case, p.clone(), meta);
        for i in 0..5 {
            let g = fx.get::<T>(&format!("g{i}"), "");
            opt.step(&grads_of(&p, &g)).unwrap();
            let want: Tensor<T> = fx.want(case, &format!("p{}", i + 1));
            assert!(
                p.value().all_close(&want, rtol, rtol),
                "{case} ({}) step {}: {:?} vs {:?}",
                T::NAME,
                i + 1,
                p.value(),
                want
            );
        }
    }
}

#[test]
fn sgd_adam_adamw_match_pytorch_over_five_steps() {
    optimizers_match::<f64>(1e-12);
    optimizers_match::<f32>(1e-6);
}

#[test]
fn schedules_match_pytorch() {
    let fx = fixture();
    let base = 0.1;
    let scheds = [
        (
            "step",
            TorchSchedule::Step {
                base,
                step_size: 3,
                gamma: 0.5,
            },
        ),
        (
            "multistep",
            TorchSchedule::MultiStep {
                base,
                milestones: vec![2, 5, 11],
                gamma: 0.3,
            },
        ),
        (
            "cosine",
            TorchSchedule::Cosine {
                base,
                t_max: 20,
                eta_min: 0.001,
            },
        ),
        (
            "exponential",
            TorchSchedule::Exponential { base, gamma: 0.9 },
        ),
        (
            "polynomial",
            TorchSchedule::Polynomial {
                base,
                total: 15,
                power: 2.0,
            },
        ),
    ];
    for (name, s) in scheds {
        let want = fx.get::<f64>("sched", name);
        for t in 0..20 {
            let w = want.data()[t];
            assert!(
                (s.lr(t) - w).abs() <= 1e-12 * w.abs().max(1e-3),
                "{name} t={t}: {} vs {w}",
                s.lr(t)
            );
        }
    }
}

#[test]
fn one_cycle_follows_fastai() {
    let s = OneCycle::new(1e-3, 100);
    assert!((s.lr(0) - 1e-3 / 25.0).abs() < 1e-15);
    assert!((s.lr(25) - 1e-3).abs() < 1e-15, "peak at pct_start");
    assert!((s.lr(100) - 1e-3 / 1e5).abs() < 1e-15);
    assert_eq!(s.momentum(0), Some(0.95));
    assert!((s.momentum(25).unwrap() - 0.85).abs() < 1e-15);
    // fastai's SchedCos(start, end)(pos) = start + (1 + cos(π(1 − pos)))(end − start)/2.
    let pos = 60.0 / 100.0;
    let want = sched_cos(1e-3, 1e-8, (pos - 0.25) / 0.75);
    assert!((s.lr(60) - want).abs() < 1e-18);
    let by_hand = 1e-3
        + (1.0 + (std::f64::consts::PI * (1.0 - (pos - 0.25) / 0.75)).cos()) * (1e-8 - 1e-3) / 2.0;
    assert!((want - by_hand).abs() < 1e-18);
    assert!((1..100).all(|t| s.lr(t) > 0.0));
    // pix2pix: 100 epochs at the base rate (epoch_count 1), then 100 of linear decay.
    let p = TorchSchedule::LinearDecay {
        base: 2e-4,
        n_epochs: 100,
        n_epochs_decay: 100,
        epoch_count: 1,
    };
    assert_eq!(p.lr(0), 2e-4);
    assert_eq!(p.lr(98), 2e-4);
    assert!((p.lr(149) - 2e-4 * (1.0 - 50.0 / 101.0)).abs() < 1e-18);
}

#[test]
fn lr_finder_sweeps_stops_on_divergence_and_restores_weights() {
    // Minimise 500‖w − 3‖² with SGD: the curvature is 1000, so it diverges once lr > 2e-3.
    let w0 = Tensor::<f64>::from_vec(vec![0.0, 1.0], &[2]).unwrap();
    let p = Param::new(w0.clone());
    let mut opt = Sgd::new(vec![p.clone()], SgdConfig::new(0.1));
    // The target moves a little each step (like minibatch noise), so w never sits exactly on it.
    let mut i = 0.0f64;
    let r = lr_find(
        std::slice::from_ref(&p),
        &mut opt,
        &LrFindOptions::default(),
        |opt, _lr| {
            i += 1.0;
            let target = Var::constant(Tensor::full(&[2], 3.0 + 1e-3 * i.sin()));
            let d = p.var().sub(&target)?;
            let loss = d.square().sum_all().mul_scalar(500.0);
            let g = loss.backward()?;
            opt.step(&g)?;
            loss.value().item()
        },
    )
    .unwrap();
    assert_eq!(p.value(), w0, "weights restored");
    assert_eq!(opt.groups()[0].lr, 0.1, "learning rate restored");
    assert!(
        r.lrs.len() < 100,
        "stops when the loss diverges ({} steps)",
        r.lrs.len()
    );
    assert!(r.lrs.windows(2).all(|w| w[1] > w[0]));
    for s in [r.valley, r.minimum, r.steep] {
        assert!(s.is_finite() && s > 1e-7 && s < 10.0, "suggestion {s}");
    }
    assert!(
        r.minimum < 2e-3 && r.valley < 2e-3,
        "suggestions lie below the divergence point: {r:?}"
    );
}

#[test]
fn gradient_clipping_matches_the_pytorch_rule() {
    let a = Param::new(Tensor::<f64>::zeros(&[2]));
    let b = Param::new(Tensor::<f64>::zeros(&[1]));
    let loss = a
        .var()
        .mul(&Var::constant(
            Tensor::from_vec(vec![3.0, 0.0], &[2]).unwrap(),
        ))
        .unwrap()
        .sum_all()
        .add(&b.var().mul_scalar(4.0).sum_all())
        .unwrap();
    let mut g = loss.backward().unwrap();
    let norm = clip_grad_norm(&mut g, &[a.clone(), b.clone()], 1.0);
    assert!((norm - 5.0).abs() < 1e-12);
    let coef = 1.0 / (5.0 + 1e-6);
    assert!((a.grad(&g).unwrap().data()[0] - 3.0 * coef).abs() < 1e-15);
    assert!((b.grad(&g).unwrap().data()[0] - 4.0 * coef).abs() < 1e-15);
}

#[test]
fn batch_norm_and_bias_parameters_skip_weight_decay() {
    let mut rng = Rng::seed(0);
    let m = Sequential::<f32>::new()
        .push(Conv2d::new(3, 4, 3, Conv2dOptions::new(), true, &mut rng))
        .push(BatchNorm2d::new(4));
    let (decay, no_decay) = split_decay_groups(&m);
    assert_eq!(decay.len(), 1, "only the conv weight decays");
    assert_eq!(no_decay.len(), 3, "conv bias, bn weight, bn bias");
}

#[test]
fn optimizer_state_round_trips_for_an_exact_resume() {
    let fx = fixture();
    let grads: Vec<Tensor<f64>> = (0..5).map(|i| fx.get(&format!("g{i}"), "")).collect();
    let p0 = fx.get::<f64>("p0", "").reshape(&[3, 4]).unwrap();
    let straight = Param::new(p0.clone());
    let mut a = Adam::new(vec![straight.clone()], AdamConfig::adamw(1e-2));
    for g in &grads {
        a.step(&grads_of(&straight, g)).unwrap();
    }
    let resumed = Param::new(p0);
    let mut b = Adam::new(vec![resumed.clone()], AdamConfig::adamw(1e-2));
    for g in &grads[..3] {
        b.step(&grads_of(&resumed, g)).unwrap();
    }
    let saved = (resumed.value(), b.state());
    let again = Param::new(saved.0);
    let mut c = Adam::new(vec![again.clone()], AdamConfig::adamw(1e-2));
    c.load_state(&saved.1).unwrap();
    for g in &grads[3..] {
        c.step(&grads_of(&again, g)).unwrap();
    }
    assert_eq!(
        again.value(),
        straight.value(),
        "resuming from saved state is exact"
    );
    let mut bad = saved.1.clone();
    bad.retain(|(n, _)| !n.ends_with("exp_avg_sq"));
    assert!(c
        .load_state(&bad)
        .unwrap_err()
        .to_string()
        .contains("exp_avg_sq"));
}

/// fastai's four suggestions (valley, slide, minimum, steep) from fastai's own functions on fixed
/// sweeps (nn/tests/fixtures/lr_find.json, tools/fixtures/make_lr_find_fixtures.py), the sweeps
/// rounded to float32 first as fastai's `lr_find` holds them.
#[test]
fn lr_finder_suggestions_are_fastai_s() {
    use fathom_nn::optim::lr_find::suggestions;
    use fathom_nn::optim::{slide, trimmed, SlideOptions};
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/lr_find.json");
    let cases: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    assert_eq!(cases.len(), 4);
    let f32s = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32 as f64)
            .collect()
    };
    for c in &cases {
        let name = c["name"].as_str().unwrap();
        let num_it = c["num_it"].as_u64().unwrap() as usize;
        let (lrs, losses) = (f32s(&c["lrs"]), f32s(&c["losses"]));
        let (valley, minimum, steep) = suggestions(&lrs, &losses, num_it);
        let (l, y) = trimmed(&lrs, &losses, num_it);
        let got = [
            ("valley", valley),
            ("minimum", minimum),
            ("steep", steep),
            ("slide", slide(l, y, SlideOptions::default())),
        ];
        for (k, v) in got {
            let want = c[k].as_f64().unwrap();
            assert!(
                (v - want).abs() <= 1e-6 * want,
                "{name} {k}: {v} against fastai's {want}"
            );
        }
    }
}
