//! The training loop: loss falls, exact resume, gradient accumulation, NaN handling, best
//! checkpoint and the run folder's files.

use std::path::PathBuf;
use std::sync::Arc;

use fathom::autograd::Var;
use fathom::data::{Dataset, Loader, LoaderConfig, Sample};
use fathom::nn::layers::conv::Conv2d;
use fathom::nn::loss::depth::mse;
use fathom::nn::metrics::EvalOptions;
use fathom::nn::{named_parameters, Forward, Module};
use fathom::tensor::ops::nn::Conv2dOptions;
use fathom::tensor::{Result, Rng, Tensor};
use fathom::train::*;

/// Depth = 1 + 3·red: learnable by a tiny convolution.
struct RedDepth {
    n: usize,
    seed: u64,
}

impl Dataset for RedDepth {
    fn len(&self) -> usize {
        self.n
    }
    fn get(&self, i: usize) -> Result<Sample> {
        red_depth(self.seed, i, 8)
    }
    fn describe(&self, i: usize) -> String {
        format!("r{i}")
    }
}

/// [`RedDepth`] at `size × size` (32 for Pix2Pix's smallest U-Net).
pub(crate) struct RedDepthAt {
    pub(crate) n: usize,
    pub(crate) seed: u64,
    pub(crate) size: usize,
}

impl Dataset for RedDepthAt {
    fn len(&self) -> usize {
        self.n
    }
    fn get(&self, i: usize) -> Result<Sample> {
        red_depth(self.seed, i, self.size)
    }
    fn describe(&self, i: usize) -> String {
        format!("r{i}")
    }
}

fn red_depth(seed: u64, i: usize, size: usize) -> Result<Sample> {
    {
        let mut rng = Rng::seed(seed * 1000 + i as u64);
        let rgb = Tensor::rand_uniform(&[3, size, size], 0.0, 1.0, &mut rng);
        let red = rgb.narrow(0, 0, 1)?;
        let depth = red.mul_scalar(3.0).add_scalar(1.0);
        Ok(Sample::new(
            format!("r{i}"),
            rgb,
            depth,
            Tensor::ones(&[1, size, size]),
        ))
    }
}

struct TinyNet {
    conv1: Conv2d,
    conv2: Conv2d,
}

impl Module for TinyNet {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("conv1", &self.conv1);
        f("conv2", &self.conv2);
    }
}

struct TinyTask {
    net: TinyNet,
    /// Makes the loss NaN at these steps (counted in calls to `loss`).
    poison_at: Vec<usize>,
    calls: usize,
    /// Two layer groups (conv1, conv2) instead of none.
    grouped: bool,
}

impl TinyTask {
    fn new(seed: u64) -> Self {
        let mut rng = Rng::seed(seed);
        let o = Conv2dOptions::new().padding(1);
        TinyTask {
            net: TinyNet {
                conv1: Conv2d::new(3, 8, 3, o, true, &mut rng),
                conv2: Conv2d::new(8, 1, 3, o, true, &mut rng),
            },
            poison_at: vec![],
            calls: 0,
            grouped: false,
        }
    }
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let h = self.net.conv1.forward(x)?.relu();
        self.net.conv2.forward(&h)
    }
}

impl Task for TinyTask {
    fn name(&self) -> String {
        "tiny".into()
    }
    fn module(&self) -> &dyn Module<f32> {
        &self.net
    }
    fn loss(&mut self, batch: &fathom::data::Batch) -> Result<LossOutput> {
        self.calls += 1;
        let pred = self.forward(&Var::constant(batch.rgb.clone()))?;
        let mut loss = mse(&pred, &batch.depth, Some(&batch.mask))?;
        if self.poison_at.contains(&self.calls) {
            loss = loss.mul_scalar(f32::NAN);
        }
        Ok(LossOutput {
            loss,
            parts: vec![],
        })
    }
    fn predict(&self, batch: &fathom::data::Batch) -> Result<Tensor<f32>> {
        Ok(self
            .forward(&Var::constant(batch.rgb.clone()))?
            .value()
            .clone())
    }
    fn eval_options(&self) -> EvalOptions {
        EvalOptions {
            max_depth: 10.0,
            crop: fathom::nn::metrics::Crop::None,
            ..EvalOptions::nyu()
        }
    }
    fn layer_group(&self, name: &str) -> Option<usize> {
        self.grouped
            .then(|| usize::from(name.starts_with("conv2.")))
    }
    fn val_loss(&self, batch: &fathom::data::Batch, pred: &Tensor<f32>) -> Option<Result<f64>> {
        let l = mse(
            &Var::constant(pred.clone()),
            &batch.depth,
            Some(&batch.mask),
        );
        Some(l.map(|l| l.value().data()[0] as f64))
    }
}

fn data(batch: usize) -> TrainData {
    let cfg = LoaderConfig {
        seed: 3,
        ..LoaderConfig::train(batch)
    };
    TrainData {
        train: Loader::new(Arc::new(RedDepth { n: 32, seed: 1 }), cfg).unwrap(),
        val: Loader::new(Arc::new(RedDepth { n: 8, seed: 2 }), LoaderConfig::eval(4)).unwrap(),
    }
}

pub(crate) fn run_dir(name: &str) -> (RunDir, PathBuf) {
    let p = std::env::temp_dir().join(format!("fathom-trainer-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    (RunDir::create(&p).unwrap(), p)
}

pub(crate) fn config() -> TrainConfig {
    TrainConfig {
        epochs: 4,
        batch_size: 4,
        lr: 3e-3,
        log_every_steps: 2,
        seed: 3,
        ..TrainConfig::default()
    }
}

pub(crate) fn opts() -> FitOptions {
    FitOptions {
        resume: true,
        output: OutputMode::Quiet,
        baseline_metric: None,
        stop: Default::default(),
    }
}

pub(crate) fn weights(t: &dyn Task) -> Vec<(String, Vec<f32>)> {
    named_parameters(t.module())
        .into_iter()
        .map(|(n, p)| (n, p.value().data().to_vec()))
        .collect()
}

/// [`RedDepth`] whose samples `poisoned` have NaN and +∞ depth pixels (a corrupt float TIFF).
struct PoisonedDepth {
    inner: RedDepth,
    poisoned: Vec<usize>,
}

impl Dataset for PoisonedDepth {
    fn len(&self) -> usize {
        self.inner.len()
    }
    fn get(&self, i: usize) -> Result<Sample> {
        let mut s = self.inner.get(i)?;
        if self.poisoned.contains(&i) {
            let mut d = s.depth.data().to_vec();
            d[0] = f32::NAN;
            d[9] = f32::INFINITY;
            d[10] = f32::NEG_INFINITY;
            s.depth = Tensor::from_vec(d, s.depth.shape())?;
        }
        Ok(s)
    }
    fn describe(&self, i: usize) -> String {
        format!("poisoned/r{i}.tif")
    }
}

#[test]
fn non_finite_ground_truth_becomes_invalid_pixels_and_is_reported_per_file() {
    let (run, path) = run_dir("non-finite");
    let mut task = TinyTask::new(0);
    let train = PoisonedDepth {
        inner: RedDepth { n: 32, seed: 1 },
        poisoned: vec![3, 17],
    };
    let d = TrainData {
        train: Loader::new(
            Arc::new(train),
            LoaderConfig {
                seed: 3,
                ..LoaderConfig::train(4)
            },
        )
        .unwrap(),
        val: Loader::new(Arc::new(RedDepth { n: 8, seed: 2 }), LoaderConfig::eval(4)).unwrap(),
    };
    let out = fit(&mut task, &d, &config(), &run, &opts(), &mut |_, _, _| {
        Ok(())
    })
    .unwrap();
    // Training went on with finite losses: the bad pixels were masked out, not learned from.
    assert_eq!(out.status, FitStatus::Finished);
    assert_eq!(out.skipped_batches, 0);
    let files: Vec<(&str, u64)> = out
        .non_finite_depth
        .iter()
        .map(|(k, v)| (k.as_str(), *v))
        .collect();
    assert_eq!(files, vec![("poisoned/r17.tif", 3), ("poisoned/r3.tif", 3)]);
    let log = std::fs::read_to_string(path.join("log.txt")).unwrap();
    assert!(
        log.contains("poisoned/r3.tif (index 3): 3 non-finite depth pixels treated as invalid"),
        "{log}"
    );
    // Once per file, not once per epoch.
    assert_eq!(log.matches("poisoned/r17.tif").count(), 1, "{log}");
}

#[test]
fn loss_falls_and_the_run_folder_is_complete() {
    let (run, path) = run_dir("falls");
    let mut task = TinyTask::new(0);
    let d = data(4);
    let before = evaluate(&task, &d.val, &task.eval_options(), &mut |_, _| Ok(())).unwrap();
    let out = fit(&mut task, &d, &config(), &run, &opts(), &mut |_, _, _| {
        Ok(())
    })
    .unwrap();
    assert_eq!(out.status, FitStatus::Finished);
    assert_eq!((out.steps, out.epochs), (32, 4));
    let after = out
        .last_validation
        .iter()
        .find(|(k, _)| k == "rmse")
        .unwrap()
        .1;
    let rmse0 = before.image_mean().unwrap().rmse;
    assert!(after < 0.5 * rmse0, "rmse {rmse0} -> {after}");
    for f in [
        "metrics.csv",
        "log.txt",
        "plot.png",
        "checkpoints/last.safetensors",
        "checkpoints/best.safetensors",
        "checkpoints/trainer.json",
    ] {
        assert!(path.join(f).is_file(), "{f} missing");
    }
    let rows = run.read_metrics().unwrap();
    assert_eq!(rows.iter().filter(|r| r.kind == "val").count(), 4);
    assert_eq!(rows.iter().filter(|r| r.kind == "step").count(), 16);
    let losses: Vec<f64> = rows
        .iter()
        .filter(|r| r.kind == "step")
        .map(|r| r.values[0].1)
        .collect();
    assert!(losses.last().unwrap() < &(0.5 * losses[0]), "{losses:?}");
    let _ = std::fs::remove_dir_all(path);
}

#[test]
fn an_interrupted_run_resumes_exactly() {
    let d = data(4);
    let (run_a, pa) = run_dir("straight");
    let mut a = TinyTask::new(7);
    fit(
        &mut a,
        &d,
        &config(),
        &run_a,
        &opts(),
        &mut |_, _, _| Ok(()),
    )
    .unwrap();

    // Stop mid-epoch (step 13 of 8 per epoch) with a checkpoint, then resume in a fresh process
    // state: a newly initialised task with a different seed, loaded from the checkpoint.
    let (run_b, pb) = run_dir("resumed");
    let mut b = TinyTask::new(7);
    let cut = TrainConfig {
        max_steps: 13,
        checkpoint_every_steps: 13,
        ..config()
    };
    let first = fit(
        &mut b,
        &d,
        &cut,
        &run_b,
        &FitOptions {
            resume: false,
            ..opts()
        },
        &mut |_, _, _| Ok(()),
    )
    .unwrap();
    assert_eq!(first.steps, 13);
    // A stop request (what SIGINT does) at the step-20 validation saves and ends the run.
    let mut c = TinyTask::new(99);
    let stopper = opts();
    let flag = stopper.stop.clone();
    let every5 = TrainConfig {
        val_every_steps: 20,
        ..config()
    };
    let second = fit(&mut c, &d, &every5, &run_b, &stopper, &mut |_, _, step| {
        if step == 20 {
            flag.store(true, std::sync::atomic::Ordering::SeqCst);
        }
        Ok(())
    })
    .unwrap();
    assert_eq!((second.status, second.steps), (FitStatus::Interrupted, 20));
    let mut c = TinyTask::new(98);
    let third = fit(
        &mut c,
        &d,
        &config(),
        &run_b,
        &opts(),
        &mut |_, _, _| Ok(()),
    )
    .unwrap();
    assert_eq!(third.steps, 32);
    assert_eq!(
        weights(&a),
        weights(&c),
        "resumed weights differ from the uninterrupted run"
    );
    // metrics.csv holds each step row once.
    let steps: Vec<u64> = run_b
        .read_metrics()
        .unwrap()
        .iter()
        .filter(|r| r.kind == "step")
        .map(|r| r.step)
        .collect();
    let mut dedup = steps.clone();
    dedup.dedup();
    assert_eq!(steps, dedup);
    let _ = (std::fs::remove_dir_all(pa), std::fs::remove_dir_all(pb));
}

#[test]
fn accumulating_two_half_batches_equals_one_full_batch() {
    // SGD so the update is linear in the gradient; mean-reduced loss over equal halves.
    let base = TrainConfig {
        epochs: 1,
        optimizer: OptimizerKind::Sgd,
        momentum: 0.0,
        lr: 0.05,
        ..config()
    };
    let full = TrainConfig {
        batch_size: 4,
        ..base.clone()
    };
    let halves = TrainConfig {
        batch_size: 2,
        accumulate: 2,
        ..base
    };
    let (r1, p1) = run_dir("acc1");
    let (r2, p2) = run_dir("acc2");
    let mut a = TinyTask::new(5);
    let mut b = TinyTask::new(5);
    // Same sample order: unshuffled loaders.
    let mk = |batch| TrainData {
        train: Loader::new(
            Arc::new(RedDepth { n: 32, seed: 1 }),
            LoaderConfig {
                shuffle: false,
                ..LoaderConfig::train(batch)
            },
        )
        .unwrap(),
        val: Loader::new(Arc::new(RedDepth { n: 4, seed: 2 }), LoaderConfig::eval(4)).unwrap(),
    };
    fit(&mut a, &mk(4), &full, &r1, &opts(), &mut |_, _, _| Ok(())).unwrap();
    fit(&mut b, &mk(2), &halves, &r2, &opts(), &mut |_, _, _| Ok(())).unwrap();
    for ((n, x), (_, y)) in weights(&a).iter().zip(weights(&b)) {
        for (u, v) in x.iter().zip(&y) {
            assert!((u - v).abs() <= 1e-5 * (1.0 + u.abs()), "{n}: {u} vs {v}");
        }
    }
    let _ = (std::fs::remove_dir_all(p1), std::fs::remove_dir_all(p2));
}

#[test]
fn a_nan_loss_stops_naming_the_step_or_is_skipped() {
    let d = data(4);
    let (run, p) = run_dir("nan");
    let mut t = TinyTask::new(1);
    t.poison_at = vec![11];
    let err = fit(
        &mut t,
        &d,
        &config(),
        &run,
        &FitOptions {
            resume: false,
            ..opts()
        },
        &mut |_, _, _| Ok(()),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        err.contains("at step 10") && err.contains("last good checkpoint"),
        "{err}"
    );
    // The epoch-1 checkpoint (step 8) is intact and loads.
    assert!(run.last_checkpoint().is_file());
    let mut t = TinyTask::new(1);
    t.poison_at = vec![3, 20];
    let skip = TrainConfig {
        nan_policy: NanPolicy::Skip,
        ..config()
    };
    let (run2, p2) = run_dir("nan-skip");
    let out = fit(&mut t, &d, &skip, &run2, &opts(), &mut |_, _, _| Ok(())).unwrap();
    assert_eq!(out.skipped_batches, 2);
    assert_eq!(out.steps, 32);
    let _ = (std::fs::remove_dir_all(p), std::fs::remove_dir_all(p2));
}

#[test]
fn early_stopping_and_config_errors() {
    let d = data(4);
    let (run, p) = run_dir("early");
    let mut t = TinyTask::new(2);
    // lr 0 is rejected; an impossible improvement threshold is simulated with a huge lr that
    // diverges after the first validation, triggering patience.
    let bad = TrainConfig {
        lr: 0.0,
        ..config()
    };
    let err = fit(&mut t, &d, &bad, &run, &opts(), &mut |_, _, _| Ok(()))
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("lr must be a positive number"), "{err}");
    let unknown = TrainConfig {
        best_metric: "accuracy".into(),
        ..config()
    };
    let err = fit(
        &mut t,
        &d,
        &unknown,
        &run,
        &FitOptions {
            resume: false,
            ..opts()
        },
        &mut |_, _, _| Ok(()),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        err.contains("best_metric \"accuracy\"") && err.contains("rmse"),
        "{err}"
    );
    let frozen = TrainConfig {
        freeze: vec!["encoder.".into()],
        ..config()
    };
    let err = fit(
        &mut t,
        &d,
        &frozen,
        &run,
        &FitOptions {
            resume: false,
            ..opts()
        },
        &mut |_, _, _| Ok(()),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(err.contains("matches no parameter"), "{err}");
    let (run2, p2) = run_dir("early2");
    let mut t = TinyTask::new(2);
    let diverge = TrainConfig {
        epochs: 20,
        lr: 0.0001,
        early_stopping_patience: 1,
        best_metric: "rmse".into(),
        optimizer: OptimizerKind::Sgd,
        momentum: 0.0,
        ..config()
    };
    // With a tiny SGD step the metric still improves monotonically, so no early stop; then
    // freezing everything makes every later validation equal (no improvement) → stop after 1.
    let frozen_all = TrainConfig {
        freeze: vec!["conv".into()],
        ..diverge
    };
    let out = fit(&mut t, &d, &frozen_all, &run2, &opts(), &mut |_, _, _| {
        Ok(())
    })
    .unwrap();
    assert_eq!(out.status, FitStatus::EarlyStopped);
    assert_eq!(out.epochs, 2);
    let _ = (std::fs::remove_dir_all(p), std::fs::remove_dir_all(p2));
}

/// A task that runs its own step (as a GAN's two optimizers will): plain SGD on its parameters.
struct ManualStep {
    inner: TinyTask,
    steps_seen: Vec<u64>,
}

impl Task for ManualStep {
    fn name(&self) -> String {
        "manual".into()
    }
    fn module(&self) -> &dyn Module<f32> {
        self.inner.module()
    }
    fn loss(&mut self, _batch: &fathom::data::Batch) -> Result<LossOutput> {
        panic!("custom_step replaces loss()");
    }
    fn predict(&self, batch: &fathom::data::Batch) -> Result<Tensor<f32>> {
        self.inner.predict(batch)
    }
    fn eval_options(&self) -> EvalOptions {
        self.inner.eval_options()
    }
    fn custom_step(
        &mut self,
        batch: &fathom::data::Batch,
        step: u64,
        lr_scale: f64,
    ) -> Option<Result<StepOutcome>> {
        self.steps_seen.push(step);
        let mut run = || -> Result<StepOutcome> {
            let out = self.inner.loss(batch)?;
            let grads = out.loss.backward()?;
            for (_, p) in named_parameters(self.inner.module()) {
                if let Some(g) = p.grad(&grads) {
                    p.set(p.value().sub(&g.mul_scalar((0.01 * lr_scale) as f32))?)?;
                }
            }
            let loss = out.loss.value().data()[0] as f64;
            Ok(StepOutcome {
                loss,
                parts: vec![("g_loss".into(), loss)],
            })
        };
        Some(run())
    }
}

#[test]
fn a_custom_step_drives_its_own_update() {
    let d = data(4);
    let (run, p) = run_dir("custom");
    let mut t = ManualStep {
        inner: TinyTask::new(4),
        steps_seen: vec![],
    };
    let before = weights(&t.inner);
    let out = fit(
        &mut t,
        &d,
        &TrainConfig {
            epochs: 2,
            ..config()
        },
        &run,
        &opts(),
        &mut |_, _, _| Ok(()),
    )
    .unwrap();
    assert_eq!(out.steps, 16);
    assert_eq!(t.steps_seen, (0..16).collect::<Vec<u64>>());
    assert_ne!(
        before,
        weights(&t.inner),
        "the custom step updated the weights"
    );
    let rows = run.read_metrics().unwrap();
    assert!(
        rows.iter()
            .any(|r| r.values.iter().any(|(k, _)| k == "g_loss")),
        "parts are logged"
    );
    let _ = std::fs::remove_dir_all(p);
}

/// fastai's `fine_tune`: during the `freeze_epochs` epoch only the last layer group trains; after
/// it every group does.
#[test]
fn fine_tune_trains_the_last_group_first() {
    let run_for = |epochs: usize, name: &str| {
        let (run, path) = run_dir(name);
        let mut task = TinyTask::new(0);
        task.grouped = true;
        let before = weights(&task);
        let cfg = TrainConfig {
            epochs,
            schedule: ScheduleKind::FineTune,
            freeze_epochs: 1,
            ..config()
        };
        fit(&mut task, &data(4), &cfg, &run, &opts(), &mut |_, _, _| {
            Ok(())
        })
        .unwrap();
        let _ = std::fs::remove_dir_all(path);
        let after = weights(&task);
        before
            .iter()
            .zip(&after)
            .map(|((n, a), (_, b))| (n.clone(), a != b))
            .collect::<Vec<_>>()
    };
    let changed = |v: &[(String, bool)], name: &str| v.iter().find(|(n, _)| n == name).unwrap().1;
    let frozen_only = run_for(1, "fine-tune-1");
    assert!(!changed(&frozen_only, "conv1.weight") && !changed(&frozen_only, "conv1.bias"));
    assert!(changed(&frozen_only, "conv2.weight") && changed(&frozen_only, "conv2.bias"));
    let both = run_for(2, "fine-tune-2");
    assert!(both.iter().all(|(_, c)| *c), "{both:?}");
}

/// A `fine_tune` run stopped inside its first unfrozen epoch resumes to the uninterrupted run's
/// weights: the optimizer state cleared at the unfreezing is not cleared again on resuming.
#[test]
fn a_fine_tune_run_resumes_exactly_inside_the_unfrozen_phase() {
    let cfg = TrainConfig {
        schedule: ScheduleKind::FineTune,
        freeze_epochs: 1,
        optimizer: OptimizerKind::Fastai,
        val_every_steps: 12,
        ..config()
    };
    // Stopped at the step-12 validation (epoch 2 of 4, 8 steps an epoch, unfrozen at step 8).
    resume_case("fine-tune", &data(4), &cfg, 12, &grouped_tiny);
}

/// A [`TinyTask`] with two layer groups.
fn grouped_tiny(seed: u64) -> TinyTask {
    let mut t = TinyTask::new(seed);
    t.grouped = true;
    t
}

/// A `cycles` run (two `fit_one_cycle` calls, the second with its own rate and slice over the
/// layer groups) stopped inside its second cycle resumes to the uninterrupted run's weights,
/// and the second cycle's rates are not the first's continued.
#[test]
fn a_cycles_run_resumes_exactly_inside_its_second_cycle() {
    let d = data(4);
    let cycle = |epochs, lr, lr_min| CycleConfig {
        epochs,
        lr,
        lr_min,
        pct_start: Some(0.5),
    };
    let cfg = TrainConfig {
        schedule: ScheduleKind::Cycles,
        cycles: vec![cycle(2, 3e-3, 0.0), cycle(2, 1e-3, 1e-5)],
        moms: vec![0.975, 0.93],
        optimizer: OptimizerKind::Fastai,
        val_every_steps: 20,
        ..config()
    };
    // Stopped at the step-20 validation: 8 steps an epoch, the second cycle from step 16.
    let (a, _) = resume_case("cycles", &d, &cfg, 20, &grouped_tiny);
    // One cycle over all four epochs trains to other weights.
    let (run_o, po) = run_dir("cycles-as-one");
    let mut o = grouped_tiny(5);
    let one = TrainConfig {
        schedule: ScheduleKind::OneCycle,
        cycles: vec![],
        ..cfg.clone()
    };
    fit(&mut o, &d, &one, &run_o, &opts(), &mut |_, _, _| Ok(())).unwrap();
    assert_ne!(weights(&a), weights(&o));
    let _ = std::fs::remove_dir_all(po);
}

/// fastai's `valid_loss`: the task's criterion on each validation batch, averaged weighted by
/// the batch sizes (batches of 4, 4 and 2 here), reported beside the metrics and in the run's
/// validation rows.
#[test]
fn the_validation_loss_is_the_batch_size_weighted_mean() {
    let task = TinyTask::new(5);
    let val = Loader::new(Arc::new(RedDepth { n: 10, seed: 2 }), LoaderConfig::eval(4)).unwrap();
    let eval = evaluate(&task, &val, &task.eval_options(), &mut |_, _| Ok(())).unwrap();
    let (mut sum, mut n, mut batches) = (0.0, 0, 0);
    for batch in val.epoch(0) {
        let batch = batch.unwrap();
        let pred = task.predict(&batch).unwrap();
        let d: Vec<f64> = pred
            .data()
            .iter()
            .zip(batch.depth.data())
            .map(|(p, t)| (*p as f64 - *t as f64).powi(2))
            .collect();
        sum += d.iter().sum::<f64>() / d.len() as f64 * batch.len() as f64;
        n += batch.len();
        batches += 1;
    }
    assert_eq!((batches, n), (3, 10));
    let got = eval.loss.unwrap();
    assert!(
        (got - sum / 10.0).abs() <= 1e-5 * got,
        "{got} against {}",
        sum / 10.0
    );
    let named = eval.named();
    assert_eq!(named.last().unwrap(), &("valid_loss".to_string(), got));
    // In the run's validation rows.
    let (run, p) = run_dir("valid-loss");
    let mut t = TinyTask::new(5);
    let cfg = TrainConfig {
        epochs: 1,
        ..config()
    };
    fit(&mut t, &data(4), &cfg, &run, &opts(), &mut |_, _, _| Ok(())).unwrap();
    let rows = run.read_metrics().unwrap();
    let val_row = rows.iter().find(|r| r.kind == "val").unwrap();
    assert!(val_row
        .values
        .iter()
        .any(|(k, v)| k == "valid_loss" && v.is_finite()));
    let _ = std::fs::remove_dir_all(p);
}

fn gan_data() -> TrainData {
    TrainData {
        train: Loader::new(
            Arc::new(RedDepthAt {
                n: 8,
                seed: 1,
                size: 32,
            }),
            LoaderConfig {
                seed: 3,
                ..LoaderConfig::train(2)
            },
        )
        .unwrap(),
        val: Loader::new(
            Arc::new(RedDepthAt {
                n: 2,
                seed: 2,
                size: 32,
            }),
            LoaderConfig::eval(2),
        )
        .unwrap(),
    }
}

pub(crate) fn gan_info() -> fathom::experiment::data::DataInfo {
    fathom::experiment::data::DataInfo {
        eval: EvalOptions {
            max_depth: 10.0,
            crop: fathom::nn::metrics::Crop::None,
            ..EvalOptions::nyu()
        },
        protocol: "nyu".into(),
        root: Default::default(),
        max_depth: 10.0,
        notes: vec![],
    }
}

/// pix2pix's schedule, validating (and so able to stop) at step 6 of 8.
fn gan_config() -> TrainConfig {
    TrainConfig {
        epochs: 2,
        batch_size: 2,
        lr: 2e-4,
        schedule: ScheduleKind::LinearDecay,
        decay_epochs: 1,
        val_every_steps: 6,
        log_every_steps: 1,
        ..config()
    }
}

/// Runs `make(5)`'s task straight through, and again stopped at the validation of step `stop`
/// and resumed by a fresh task (`make(77)`); the weights must agree. Returns the straight run's
/// task and its metric rows.
fn resume_case<T: Task>(
    name: &str,
    d: &TrainData,
    cfg: &TrainConfig,
    stop: u64,
    make: &dyn Fn(u64) -> T,
) -> (T, Vec<MetricRow>) {
    let (run_a, pa) = run_dir(&format!("{name}-straight"));
    let mut a = make(5);
    fit(&mut a, d, cfg, &run_a, &opts(), &mut |_, _, _| Ok(())).unwrap();
    let rows = run_a.read_metrics().unwrap();
    let (run_b, pb) = run_dir(&format!("{name}-resumed"));
    let stopper = FitOptions {
        resume: false,
        ..opts()
    };
    let flag = stopper.stop.clone();
    let mut b = make(5);
    let first = fit(&mut b, d, cfg, &run_b, &stopper, &mut |_, _, step| {
        if step == stop {
            flag.store(true, std::sync::atomic::Ordering::SeqCst);
        }
        Ok(())
    })
    .unwrap();
    assert_eq!((first.status, first.steps), (FitStatus::Interrupted, stop));
    let mut c = make(77);
    fit(&mut c, d, cfg, &run_b, &opts(), &mut |_, _, _| Ok(())).unwrap();
    assert_eq!(weights(&a), weights(&c), "{name}: resumed weights differ");
    let _ = (std::fs::remove_dir_all(pa), std::fs::remove_dir_all(pb));
    (a, rows)
}

pub(crate) fn logged(rows: &[MetricRow], part: &str) -> bool {
    rows.iter()
        .any(|r| r.kind == "step" && r.values.iter().any(|(k, v)| k == part && v.is_finite()))
}

/// CycleGAN through the trainer's custom step: both generators' update, then both
/// discriminators' on pooled fakes; the optimizers and the pools (small here, so that they fill
/// and swap within the run) in the checkpoint, so a stopped run resumes exactly.
#[test]
fn a_cyclegan_run_resumes_exactly() {
    use fathom::experiment::cyclegan_task::CycleGanTask;
    let info = gan_info();
    let make = |seed| {
        CycleGanTask::new((32, 32), 2e-4, 0.0, &mut Rng::seed(seed), &info)
            .unwrap()
            .with_pool_size(3, 11)
    };
    let (task, rows) = resume_case("cyclegan", &gan_data(), &gan_config(), 6, &make);
    for part in ["g_a", "cycle_a", "idt_b", "d_a", "d_b"] {
        assert!(logged(&rows, part), "{part} logged");
    }
    assert!(named_parameters(task.module())
        .iter()
        .all(|(_, p)| p.trainable()));
}

/// Pix2Pix through the trainer's custom step: the discriminator's and the generator's updates
/// each step (their losses logged), both Adam optimizers' state in the checkpoint, so a run
/// stopped mid-way resumes to the uninterrupted run's weights (dropout generators and BatchNorm
/// statistics included) under pix2pix's linear decay; the discriminator trains again after each
/// generator update.
#[test]
fn a_pix2pix_run_resumes_exactly() {
    use fathom::experiment::pix2pix_task::Pix2PixTask;
    let info = gan_info();
    let make = |seed| Pix2PixTask::new((32, 32), 2e-4, 0.0, &mut Rng::seed(seed), &info).unwrap();
    let before = weights(&make(5));
    let (a, rows) = resume_case("pix2pix", &gan_data(), &gan_config(), 6, &make);
    assert_eq!(
        rows.iter().filter(|r| r.kind == "val").count(),
        3,
        "steps 4, 6, 8"
    );
    let after = weights(&a);
    let moved = |prefix: &str| {
        before
            .iter()
            .zip(&after)
            .any(|((n, x), (_, y))| n.starts_with(prefix) && x != y)
    };
    assert!(moved("netG.") && moved("netD."), "both networks train");
    assert!(
        named_parameters(a.module())
            .iter()
            .all(|(_, p)| p.trainable()),
        "the discriminator is trainable again after the generator's update"
    );
    for part in ["d_loss", "g_gan", "g_l1"] {
        assert!(logged(&rows, part), "{part} logged");
    }
}
