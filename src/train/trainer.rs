//! The one training loop every example and the CLI use.
//!
//! Per optimizer step: the learning rate (and one-cycle momentum) is set from the schedule,
//! `accumulate` batches each run forward + backward (their gradients summed, each loss scaled by
//! `1/accumulate`), the global gradient norm is clipped if asked, and the optimizer steps. A NaN or
//! infinite loss stops the run naming the step (or, with `nan_policy = "skip"`, drops the batch
//! and counts it). Validation runs every `val_every_epochs` epochs and/or `val_every_steps` steps,
//! keeps `best.safetensors` on `best_metric`, draws a prediction panel, and drives early stopping.
//!
//! Never losing work: `last.safetensors` (weights, optimizer moments, module RNGs, epoch, step)
//! is written atomically at every epoch end, every `checkpoint_every_steps`, and when SIGINT or
//! SIGTERM arrives (the run then stops cleanly after the current step). Resuming reloads it and
//! continues at the exact batch: data order and augmentation are functions of (seed, epoch,
//! sample), so the resumed run sees the batches the uninterrupted one would have.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use fathom_autograd::Grads;
use fathom_data::{Batch, Loader};
use fathom_nn::optim::{
    clip_grad_norm, split_decay_groups, Adam, AdamConfig, Optimizer, ParamGroup, Sgd, SgdConfig,
};
use fathom_nn::schedule::{OneCycle, Schedule};
use fathom_nn::train_state::{load_training, save_training, Progress};
use fathom_nn::{checkpoint, named_parameters, set_trainable, Param};
use fathom_tensor::{Error, Result, Rng};
use serde::{Deserialize, Serialize};

use super::config::{NanPolicy, OptimizerKind, ScheduleKind, TrainConfig};
use super::evaluate::{evaluate, Evaluation};
use super::plot::draw_run_plot;
use super::report::{OutputMode, Reporter};
use super::run_dir::{MetricRow, RunDir};
use super::task::Task;

/// Set by the SIGINT/SIGTERM handler; the loop checks it after every step.
static STOP: AtomicBool = AtomicBool::new(false);

/// Installs the SIGINT/SIGTERM handler (once per process; later calls are no-ops).
pub fn install_stop_handler() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = ctrlc::set_handler(|| {
            if STOP.swap(true, Ordering::SeqCst) {
                // A second Ctrl-C while saving: leave at once.
                std::process::exit(130);
            }
            eprintln!(
                "\nstopping: saving a checkpoint after the current step (Ctrl-C again to abort)"
            );
        });
    });
}

/// Data of a run.
pub struct TrainData {
    /// Training batches (shuffled, augmented).
    pub train: Loader,
    /// Validation batches (in order, not augmented).
    pub val: Loader,
}

/// Options of one [`fit`] call that are not part of the run's configuration.
#[derive(Clone, Debug)]
pub struct FitOptions {
    /// Continue from the run folder's `last.safetensors` if it exists.
    pub resume: bool,
    /// Output style.
    pub output: OutputMode,
    /// The constant-depth baseline's value of `best_metric`, drawn in the plot.
    pub baseline_metric: Option<f64>,
    /// Set it to stop the run after its current step, as SIGINT/SIGTERM do (for embedding
    /// applications and tests).
    pub stop: Arc<AtomicBool>,
}

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FitStatus {
    /// All epochs (or `max_steps`) done.
    Finished,
    /// Early stopping triggered.
    EarlyStopped,
    /// Stopped by a signal (or [`FitOptions::stop`]) after saving.
    Interrupted,
}

/// The outcome of [`fit`].
#[derive(Clone, Debug)]
pub struct FitOutcome {
    /// How it ended.
    pub status: FitStatus,
    /// Optimizer steps done in total.
    pub steps: u64,
    /// Epochs completed.
    pub epochs: u64,
    /// Best value of `best_metric` and the step it was reached at.
    pub best: Option<(f64, u64)>,
    /// Metrics of the last validation.
    pub last_validation: Vec<(String, f64)>,
    /// Batches skipped for a non-finite loss.
    pub skipped_batches: u64,
    /// Training samples skipped because they failed to decode (`data.skip_bad`): name → error.
    pub skipped_samples: BTreeMap<String, String>,
    /// Training samples whose ground truth had non-finite depth, made invalid pixels: name →
    /// pixels.
    pub non_finite_depth: BTreeMap<String, u64>,
    /// Wall-clock seconds of this call.
    pub seconds: f64,
}

/// Bookkeeping saved beside the checkpoint.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
struct TrainerState {
    best: Option<f64>,
    best_step: u64,
    bad_validations: usize,
    skipped_batches: u64,
    last_validation: Vec<(String, f64)>,
    last_val_step: Option<u64>,
    #[serde(default)]
    skipped_samples: BTreeMap<String, String>,
    #[serde(default)]
    non_finite_depth: BTreeMap<String, u64>,
}

/// The optimizer the config asks for, over every parameter of `task` (frozen ones included, so
/// unfreezing later trains them); biases and norm parameters get no weight decay.
fn build_optimizer(task: &dyn Task, cfg: &TrainConfig) -> Box<dyn Optimizer<f32>> {
    let (decay, no_decay) = split_decay_groups(task.module());
    let group = |params: Vec<Param<f32>>, wd: f64, momentum: f64| {
        let mut g = ParamGroup::new(params, cfg.lr);
        g.weight_decay = wd;
        g.momentum = momentum;
        g
    };
    match cfg.optimizer {
        OptimizerKind::Sgd => {
            let c = SgdConfig {
                momentum: cfg.momentum,
                weight_decay: cfg.weight_decay,
                ..SgdConfig::new(cfg.lr)
            };
            Box::new(Sgd::with_groups(
                vec![
                    group(decay, cfg.weight_decay, cfg.momentum),
                    group(no_decay, 0.0, cfg.momentum),
                ],
                c,
            ))
        }
        kind => {
            let mut c = match kind {
                OptimizerKind::Adam => AdamConfig::adam(cfg.lr),
                OptimizerKind::AdamW => AdamConfig::adamw(cfg.lr),
                _ => AdamConfig::fastai(cfg.lr),
            };
            c.weight_decay = cfg.weight_decay;
            Box::new(Adam::with_groups(
                vec![
                    group(decay, cfg.weight_decay, c.beta1),
                    group(no_decay, 0.0, c.beta1),
                ],
                c,
            ))
        }
    }
}

/// Learning rate and (for one-cycle) momentum at `step` of `total`.
fn schedule_at(
    cfg: &TrainConfig,
    step: u64,
    total: u64,
    steps_per_epoch: u64,
) -> (f64, Option<f64>) {
    match cfg.schedule {
        ScheduleKind::Constant => (cfg.lr, None),
        ScheduleKind::OneCycle => {
            let s = OneCycle {
                pct_start: cfg.pct_start,
                div: cfg.div,
                div_final: cfg.div_final,
                ..OneCycle::new(cfg.lr, total as usize)
            };
            (s.lr(step as usize), s.momentum(step as usize))
        }
        ScheduleKind::Step => {
            let epoch = step / steps_per_epoch.max(1);
            (
                cfg.lr
                    * cfg
                        .gamma
                        .powi((epoch / cfg.step_epochs.max(1) as u64) as i32),
                None,
            )
        }
        ScheduleKind::Cosine => {
            let t = (step as f64 / total.max(1) as f64).min(1.0);
            (
                cfg.lr * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()),
                None,
            )
        }
    }
}

/// Checks the configuration against the data before anything runs.
fn validate_config(cfg: &TrainConfig, data: &TrainData) -> Result<()> {
    let bad = |m: String| Err(Error::invalid("train config", m));
    if cfg.epochs == 0 && cfg.max_steps == 0 {
        return bad("epochs and max_steps are both 0: nothing to train".into());
    }
    if cfg.accumulate == 0 {
        return bad("accumulate must be at least 1".into());
    }
    if !(cfg.lr.is_finite() && cfg.lr > 0.0) {
        return bad(format!("lr must be a positive number, got {}", cfg.lr));
    }
    if data.train.batches_per_epoch() < cfg.accumulate {
        return bad(format!(
            "the training set gives {} batches per epoch, fewer than accumulate = {} (use a smaller batch_size or more data)",
            data.train.batches_per_epoch(),
            cfg.accumulate
        ));
    }
    Ok(())
}

/// Trains `task` on `data` as `cfg` says, writing everything into `run`.
pub fn fit(
    task: &mut dyn Task,
    data: &TrainData,
    cfg: &TrainConfig,
    run: &RunDir,
    opts: &FitOptions,
    on_validation: &mut dyn FnMut(&dyn Task, &Evaluation, u64) -> Result<()>,
) -> Result<FitOutcome> {
    validate_config(cfg, data)?;
    install_stop_handler();
    let started = Instant::now();
    let mut reporter = Reporter::new(opts.output);
    let mut opt = build_optimizer(task, cfg);
    let params: Vec<Param<f32>> = named_parameters(task.module())
        .into_iter()
        .map(|(_, p)| p)
        .collect();
    for prefix in &cfg.freeze {
        if set_trainable(task.module(), prefix, false) == 0 {
            return Err(Error::invalid(
                "train config",
                format!(
                    "freeze prefix {prefix:?} matches no parameter of {}",
                    task.name()
                ),
            ));
        }
    }

    let bpe = data.train.batches_per_epoch() as u64;
    let accumulate = cfg.accumulate as u64;
    let steps_per_epoch = bpe / accumulate;
    // Batches an epoch consumes (a remainder smaller than `accumulate` is left out).
    let batches_used = (steps_per_epoch * accumulate) as usize;
    let mut total = steps_per_epoch * cfg.epochs as u64;
    if cfg.max_steps > 0 && (total == 0 || cfg.max_steps < total) {
        total = cfg.max_steps;
    }
    let epochs = if cfg.epochs == 0 {
        total.div_ceil(steps_per_epoch.max(1)) as usize
    } else {
        cfg.epochs
    };

    // Resume.
    let mut progress = Progress {
        epoch: 0,
        step: 0,
        rng: Rng::seed(cfg.seed),
    };
    let mut state = TrainerState::default();
    if opts.resume && run.last_checkpoint().is_file() {
        progress = load_training(&run.last_checkpoint(), task.module(), opt.as_mut())?;
        if let Ok(text) = std::fs::read_to_string(run.trainer_state()) {
            state = serde_json::from_str(&text).map_err(|e| {
                Error::invalid("resume", format!("{}: {e}", run.trainer_state().display()))
            })?;
        }
        let rows: Vec<MetricRow> = run
            .read_metrics()?
            .into_iter()
            .filter(|r| r.step <= progress.step)
            .collect();
        run.write_metrics(&rows)?;
        reporter.line(&format!(
            "resuming {} at epoch {}, step {}",
            run.root().display(),
            progress.epoch + 1,
            progress.step
        ));
        run.log(&format!(
            "resumed at epoch {} step {}",
            progress.epoch, progress.step
        ))?;
    } else {
        run.write_metrics(&[])?;
    }
    if progress.epoch as usize >= cfg.unfreeze_epoch && cfg.unfreeze_epoch > 0 {
        for prefix in &cfg.freeze {
            set_trainable(task.module(), prefix, true);
        }
    }

    let save = |progress: &Progress,
                state: &TrainerState,
                opt: &dyn Optimizer<f32>,
                task: &dyn Task|
     -> Result<()> {
        save_training(&run.last_checkpoint(), task.module(), opt, progress)?;
        let text = serde_json::to_string_pretty(state)
            .map_err(|e| Error::invalid("checkpoint", e.to_string()))?;
        run.write_text(&run.trainer_state(), &text)
    };

    let mut status = FitStatus::Finished;
    let mut validate = |task: &mut dyn Task,
                        progress: &Progress,
                        state: &mut TrainerState,
                        reporter: &mut Reporter,
                        lr: f64|
     -> Result<bool> {
        let eval = evaluate(task, &data.val, &task.eval_options(), &mut |_, _| Ok(()))?;
        let named = eval.named();
        let value = named
            .iter()
            .find(|(k, _)| *k == cfg.best_metric)
            .map(|(_, v)| *v)
            .ok_or_else(|| {
                Error::invalid(
                    "train config",
                    format!(
                        "best_metric {:?} is not a metric; choose one of {}",
                        cfg.best_metric,
                        named
                            .iter()
                            .map(|(k, _)| k.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                )
            })?;
        let better = match state.best {
            None => true,
            Some(b) if cfg.higher_is_better() => value > b,
            Some(b) => value < b,
        };
        if better {
            state.best = Some(value);
            state.best_step = progress.step;
            state.bad_validations = 0;
            checkpoint::save(
                task.module(),
                &run.best_weights(),
                checkpoint::DiskDtype::F32,
            )?;
        } else {
            state.bad_validations += 1;
        }
        state.last_validation = named.clone();
        state.last_val_step = Some(progress.step);
        reporter.validation(progress.epoch, progress.step, &named, better);
        run.append_metric(&MetricRow {
            kind: "val".into(),
            epoch: progress.epoch,
            step: progress.step,
            lr,
            values: named.clone(),
        })?;
        run.log(&format!(
            "validation at step {}: {} = {value:.5}{}",
            progress.step,
            cfg.best_metric,
            if better { " (best)" } else { "" }
        ))?;
        on_validation(task, &eval, progress.step)?;
        draw_run_plot(
            &run.plot_path(),
            &run.read_metrics()?,
            &cfg.best_metric,
            opts.baseline_metric,
        )?;
        Ok(cfg.early_stopping_patience > 0 && state.bad_validations >= cfg.early_stopping_patience)
    };

    let mut lr = cfg.lr;
    let (mut window_loss, mut window_n) = (0.0f64, 0usize);
    let mut window_parts: Vec<(String, f64)> = vec![];
    'epochs: while (progress.epoch as usize) < epochs && progress.step < total {
        let epoch = progress.epoch;
        if cfg.unfreeze_epoch > 0 && epoch as usize == cfg.unfreeze_epoch {
            for prefix in &cfg.freeze {
                set_trainable(task.module(), prefix, true);
            }
            reporter.line(&format!("epoch {}: unfreezing {:?}", epoch + 1, cfg.freeze));
        }
        let start_batch = (progress.step - epoch * steps_per_epoch) * accumulate;
        reporter.epoch_start(epoch, epochs, batches_used, start_batch as usize);
        task.module().set_training(true);
        let mut batches = data.train.epoch_from(epoch, start_batch as usize);
        'steps: while progress.step < total
            && (progress.step - epoch * steps_per_epoch) < steps_per_epoch
        {
            let (l, m) = schedule_at(cfg, progress.step, total, steps_per_epoch);
            lr = l;
            opt.set_lr(l);
            if let Some(m) = m {
                opt.set_momentum(m);
            }
            let mut grads: Option<Grads<f32>> = None;
            let mut step_loss = 0.0;
            for _ in 0..cfg.accumulate {
                let batch: Batch = match batches.next() {
                    Some(b) => b?,
                    None => break 'steps,
                };
                let images = batch.len();
                if let Some(outcome) = task.custom_step(&batch, progress.step, l / cfg.lr) {
                    let outcome = outcome?;
                    step_loss += outcome.loss / cfg.accumulate as f64;
                    window_parts = merge_parts(window_parts, &outcome.parts);
                    reporter.batch(progress.step, outcome.loss, images, l);
                    continue;
                }
                let out = task.loss(&batch)?;
                let value = out.loss.value().data()[0] as f64;
                if !value.is_finite() {
                    match cfg.nan_policy {
                        NanPolicy::Stop => {
                            reporter.epoch_end();
                            let msg = format!(
                                "loss is {value} at step {} (epoch {}, batch of {}): stopping; the last good checkpoint is {}",
                                progress.step,
                                epoch + 1,
                                batch.names.first().cloned().unwrap_or_default(),
                                run.last_checkpoint().display()
                            );
                            run.log(&msg)?;
                            return Err(Error::invalid("train", msg));
                        }
                        NanPolicy::Skip => {
                            state.skipped_batches += 1;
                            reporter.line(&format!(
                                "step {}: non-finite loss, batch skipped ({} so far)",
                                progress.step, state.skipped_batches
                            ));
                            continue;
                        }
                    }
                }
                let scaled = if cfg.accumulate > 1 {
                    out.loss.mul_scalar(1.0 / cfg.accumulate as f32)
                } else {
                    out.loss
                };
                let g = scaled.backward()?;
                match &mut grads {
                    None => grads = Some(g),
                    Some(acc) => acc.merge(g)?,
                }
                step_loss += value / cfg.accumulate as f64;
                window_parts = merge_parts(window_parts, &out.parts);
                reporter.batch(progress.step, value, images, l);
            }
            if let Some(mut g) = grads {
                if cfg.clip_grad_norm > 0.0 {
                    clip_grad_norm(&mut g, &params, cfg.clip_grad_norm);
                }
                opt.step(&g)?;
            }
            // A step whose batches were all skipped makes no update but still counts, so the
            // data position and schedule move on.
            progress.step += 1;
            window_loss += step_loss;
            window_n += 1;
            if cfg.log_every_steps > 0 && progress.step % cfg.log_every_steps == 0 {
                let mut values = vec![("loss".to_string(), window_loss / window_n as f64)];
                values.extend(
                    window_parts
                        .iter()
                        .map(|(k, v)| (k.clone(), v / window_n as f64)),
                );
                run.append_metric(&MetricRow {
                    kind: "step".into(),
                    epoch,
                    step: progress.step,
                    lr,
                    values,
                })?;
                (window_loss, window_n) = (0.0, 0);
                window_parts.clear();
            }
            if cfg.checkpoint_every_steps > 0 && progress.step % cfg.checkpoint_every_steps == 0 {
                save(&progress, &state, opt.as_ref(), task)?;
            }
            if cfg.val_every_steps > 0 && progress.step % cfg.val_every_steps == 0 {
                reporter.epoch_end();
                let stop = validate(task, &progress, &mut state, &mut reporter, lr)?;
                save(&progress, &state, opt.as_ref(), task)?;
                if stop {
                    status = FitStatus::EarlyStopped;
                    break 'epochs;
                }
                reporter.epoch_start(
                    epoch,
                    epochs,
                    batches_used,
                    ((progress.step - epoch * steps_per_epoch) * accumulate) as usize,
                );
            }
            if STOP.load(Ordering::SeqCst) || opts.stop.load(Ordering::SeqCst) {
                reporter.epoch_end();
                save(&progress, &state, opt.as_ref(), task)?;
                run.log(&format!(
                    "interrupted at step {}; checkpoint saved",
                    progress.step
                ))?;
                reporter.line(&format!(
                    "saved {} at step {}; continue with --resume {}",
                    run.last_checkpoint().display(),
                    progress.step,
                    run.root().display()
                ));
                status = FitStatus::Interrupted;
                break 'epochs;
            }
        }
        report_data_issues(&batches, epoch, &mut state, run, &mut reporter)?;
        drop(batches);
        reporter.epoch_end();
        let epoch_complete = progress.step >= (epoch + 1) * steps_per_epoch;
        if epoch_complete {
            progress.epoch += 1;
        }
        let last = progress.epoch as usize >= epochs || progress.step >= total;
        if !epoch_complete && !last {
            return Err(Error::invalid(
                "train",
                format!(
                    "the training loader ran out of batches in epoch {} at step {}",
                    epoch + 1,
                    progress.step
                ),
            ));
        }
        let due = epoch_complete
            && cfg.val_every_epochs > 0
            && progress.epoch % cfg.val_every_epochs as u64 == 0;
        let validated_now = state.last_val_step == Some(progress.step);
        let mut stop = false;
        if !validated_now && (due || last) {
            stop = validate(task, &progress, &mut state, &mut reporter, lr)?;
        }
        save(&progress, &state, opt.as_ref(), task)?;
        if stop {
            reporter.line(&format!(
                "early stopping: {} has not improved for {} validations",
                cfg.best_metric, cfg.early_stopping_patience
            ));
            status = FitStatus::EarlyStopped;
            break;
        }
    }
    Ok(FitOutcome {
        status,
        steps: progress.step,
        epochs: progress.epoch,
        best: state.best.map(|b| (b, state.best_step)),
        last_validation: state.last_validation.clone(),
        skipped_batches: state.skipped_batches,
        skipped_samples: state.skipped_samples.clone(),
        non_finite_depth: state.non_finite_depth.clone(),
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// Logs what the training loader dropped or repaired in `epoch` — samples skipped under
/// `data.skip_bad` and files whose non-finite depth became invalid pixels — and keeps each file
/// once in the trainer state (so `summary.json` lists them, across resumes too). Each file is
/// named in the run log the first time it is met; the console gets a count per epoch.
fn report_data_issues(
    epoch_batches: &fathom_data::loader::Epoch,
    epoch: u64,
    state: &mut TrainerState,
    run: &RunDir,
    reporter: &mut Reporter,
) -> Result<()> {
    let (skipped, non_finite) = (epoch_batches.skipped(), epoch_batches.non_finite_depth());
    for s in &skipped {
        if state
            .skipped_samples
            .insert(s.name.clone(), s.error.clone())
            .is_none()
        {
            run.log(&format!(
                "skipped sample {} (index {}): {}",
                s.name, s.index, s.error
            ))?;
        }
    }
    for f in &non_finite {
        if state
            .non_finite_depth
            .insert(f.name.clone(), f.pixels as u64)
            .is_none()
        {
            run.log(&format!(
                "{} (index {}): {} non-finite depth pixels treated as invalid",
                f.name, f.index, f.pixels
            ))?;
        }
    }
    if !skipped.is_empty() || !non_finite.is_empty() {
        reporter.line(&format!(
            "epoch {}: {} samples skipped (undecodable), {} with non-finite depth made invalid (run log lists them)",
            epoch + 1,
            skipped.len(),
            non_finite.len()
        ));
    }
    Ok(())
}

/// Adds `parts` into the running sums `acc` by name.
fn merge_parts(mut acc: Vec<(String, f64)>, parts: &[(String, f64)]) -> Vec<(String, f64)> {
    for (k, v) in parts {
        match acc.iter_mut().find(|(n, _)| n == k) {
            Some((_, s)) => *s += v,
            None => acc.push((k.clone(), *v)),
        }
    }
    acc
}
