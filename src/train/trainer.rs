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
use fathom_data::loader::Epoch;
use fathom_data::{Batch, Loader};
use fathom_nn::optim::{clip_grad_norm, Optimizer};
use fathom_nn::train_state::{load_training, save_training, Progress};
use fathom_nn::{checkpoint, named_parameters, set_trainable, Param};
use fathom_tensor::{Error, Result, Rng};
use serde::{Deserialize, Serialize};

use super::checkpointed::Checkpointed;
use super::config::{NanPolicy, TrainConfig};
use super::evaluate::{evaluate, Evaluation};
use super::plot::draw_run_plot;
use super::report::{OutputMode, Reporter};
use super::run_dir::{MetricRow, RunDir};
use super::schedule::{layer_lr_mults, schedule_at};
use super::setup::{
    build_optimizer, group_freezing, group_frozen_params, layer_of_group, validate_config, Plan,
};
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

/// Trains `task` on `data` as `cfg` says, writing everything into `run`: resume (when asked and a
/// checkpoint exists), then per epoch the train steps, the validations with their best-weights
/// checkpoint, and the resumable checkpoint.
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
    let mut fit = Fit::new(task, data, cfg, run, opts)?;
    fit.resume()?;
    let status = fit.run_epochs(on_validation)?;
    let state = &fit.state;
    Ok(FitOutcome {
        status,
        steps: fit.progress.step,
        epochs: fit.progress.epoch,
        best: state.best.map(|b| (b, state.best_step)),
        last_validation: state.last_validation.clone(),
        skipped_batches: state.skipped_batches,
        skipped_samples: state.skipped_samples.clone(),
        non_finite_depth: state.non_finite_depth.clone(),
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// The training loss logged to `metrics.csv` every `log_every_steps`: running sums since the
/// last row.
#[derive(Default)]
struct LossWindow {
    loss: f64,
    steps: usize,
    parts: Vec<(String, f64)>,
}

/// One `fit` call: the task, its data and configuration, and what changes as it trains.
struct Fit<'a> {
    task: &'a mut dyn Task,
    data: &'a TrainData,
    cfg: &'a TrainConfig,
    run: &'a RunDir,
    opts: &'a FitOptions,
    plan: Plan,
    opt: Box<dyn Optimizer<f32>>,
    /// How many layer groups the optimizer's groups cover (`train.lr_min`, `fine_tune`).
    layers: usize,
    /// Layer groups frozen at the start (`train.freeze_groups`, `fine_tune`), their parameters,
    /// and the epoch that unfreezes them (with the prefixes of `train.freeze`; 0 = never).
    frozen_groups: usize,
    group_frozen: Vec<Param<f32>>,
    unfreeze_epoch: usize,
    params: Vec<Param<f32>>,
    reporter: Reporter,
    progress: Progress,
    state: TrainerState,
    window: LossWindow,
    /// Learning rate of the last step (logged with validations).
    lr: f64,
}

impl<'a> Fit<'a> {
    /// The optimizer, the frozen prefixes and the step plan of a fresh run.
    fn new(
        task: &'a mut dyn Task,
        data: &'a TrainData,
        cfg: &'a TrainConfig,
        run: &'a RunDir,
        opts: &'a FitOptions,
    ) -> Result<Self> {
        let setup = build_optimizer(task, cfg);
        let (frozen_groups, unfreeze_epoch) = group_freezing(cfg, setup.layers);
        let group_frozen = group_frozen_params(task, frozen_groups)?;
        for p in &group_frozen {
            p.set_trainable(false);
        }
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
        Ok(Fit {
            plan: Plan::new(cfg, data.train.batches_per_epoch()),
            task,
            data,
            cfg,
            run,
            opts,
            opt: setup.opt,
            layers: setup.layers,
            frozen_groups,
            group_frozen,
            unfreeze_epoch,
            params,
            reporter: Reporter::new(opts.output),
            progress: Progress {
                epoch: 0,
                step: 0,
                rng: Rng::seed(cfg.seed),
            },
            state: TrainerState::default(),
            window: LossWindow::default(),
            lr: cfg.lr,
        })
    }

    /// Continues from `last.safetensors` when resuming (weights, optimizer, position, trainer
    /// state; `metrics.csv` rows past the checkpoint dropped), or starts `metrics.csv` afresh.
    fn resume(&mut self) -> Result<()> {
        let run = self.run;
        if self.opts.resume && run.last_checkpoint().is_file() {
            let mut opts = Checkpointed {
                main: self.opt.as_mut(),
                task: vec![],
            };
            self.progress = load_training(&run.last_checkpoint(), self.task.module(), &mut opts)?;
            let task_state = opts.task;
            self.task.load_training_state(&task_state)?;
            if let Ok(text) = std::fs::read_to_string(run.trainer_state()) {
                self.state = serde_json::from_str(&text).map_err(|e| {
                    Error::invalid("resume", format!("{}: {e}", run.trainer_state().display()))
                })?;
            }
            let step = self.progress.step;
            let rows: Vec<MetricRow> = run
                .read_metrics()?
                .into_iter()
                .filter(|r| r.step <= step)
                .collect();
            run.write_metrics(&rows)?;
            self.reporter.line(&format!(
                "resuming {} at epoch {}, step {step}",
                run.root().display(),
                self.progress.epoch + 1,
            ));
            run.log(&format!(
                "resumed at epoch {} step {step}",
                self.progress.epoch
            ))?;
        } else {
            run.write_metrics(&[])?;
        }
        if self.unfreeze_epoch > 0 && self.progress.epoch as usize >= self.unfreeze_epoch {
            self.unfreeze();
        }
        Ok(())
    }

    /// Makes the `train.freeze` prefixes and the frozen layer groups trainable again.
    fn unfreeze(&self) {
        for prefix in &self.cfg.freeze {
            set_trainable(self.task.module(), prefix, true);
        }
        for p in &self.group_frozen {
            p.set_trainable(true);
        }
    }

    /// Every epoch left, to the end, early stopping or a stop request.
    fn run_epochs(
        &mut self,
        on_validation: &mut dyn FnMut(&dyn Task, &Evaluation, u64) -> Result<()>,
    ) -> Result<FitStatus> {
        let (cfg, plan) = (self.cfg, self.plan);
        while (self.progress.epoch as usize) < plan.epochs && self.progress.step < plan.total {
            let epoch = self.progress.epoch;
            if self.unfreeze_epoch > 0 && epoch as usize == self.unfreeze_epoch {
                self.unfreeze();
                // fastai's `freeze_to` clears the optimizer state when it unfreezes groups; a
                // run resumed inside this epoch already holds the state built since.
                if self.frozen_groups > 0 && plan.steps_into(epoch, self.progress.step) == 0 {
                    self.opt.load_state(&[])?;
                }
                let groups = match self.frozen_groups {
                    0 => String::new(),
                    n => format!(" and the first {n} layer group(s), optimizer state cleared"),
                };
                self.reporter.line(&format!(
                    "epoch {}: unfreezing {:?}{groups}",
                    epoch + 1,
                    cfg.freeze
                ));
            }
            if let Some(status) = self.run_epoch(epoch, on_validation)? {
                return Ok(status);
            }
            let epoch_complete = self.progress.step >= (epoch + 1) * plan.steps_per_epoch;
            if epoch_complete {
                self.progress.epoch += 1;
            }
            let last =
                self.progress.epoch as usize >= plan.epochs || self.progress.step >= plan.total;
            if !epoch_complete && !last {
                return Err(Error::invalid(
                    "train",
                    format!(
                        "the training loader ran out of batches in epoch {} at step {}",
                        epoch + 1,
                        self.progress.step
                    ),
                ));
            }
            let due = epoch_complete
                && cfg.val_every_epochs > 0
                && self.progress.epoch % cfg.val_every_epochs as u64 == 0;
            let validated_now = self.state.last_val_step == Some(self.progress.step);
            let stop = !validated_now && (due || last) && self.validate(on_validation)?;
            self.save()?;
            if stop {
                self.reporter.line(&format!(
                    "early stopping: {} has not improved for {} validations",
                    cfg.best_metric, cfg.early_stopping_patience
                ));
                return Ok(FitStatus::EarlyStopped);
            }
        }
        Ok(FitStatus::Finished)
    }

    /// The steps of `epoch` from where the run stands; `Some(status)` when the run ends inside
    /// it (early stopping at a step validation, or a stop request after saving).
    fn run_epoch(
        &mut self,
        epoch: u64,
        on_validation: &mut dyn FnMut(&dyn Task, &Evaluation, u64) -> Result<()>,
    ) -> Result<Option<FitStatus>> {
        let (cfg, plan) = (self.cfg, self.plan);
        let start_batch = plan.steps_into(epoch, self.progress.step) * plan.accumulate;
        self.reporter
            .epoch_start(epoch, plan.epochs, plan.batches_used, start_batch as usize);
        self.task.module().set_training(true);
        let mut batches = self.data.train.epoch_from(epoch, start_batch as usize);
        let mut ended = None;
        while self.progress.step < plan.total
            && plan.steps_into(epoch, self.progress.step) < plan.steps_per_epoch
        {
            if !self.train_step(&mut batches)? {
                break;
            }
            self.log_window(epoch)?;
            let step = self.progress.step;
            if cfg.checkpoint_every_steps > 0 && step % cfg.checkpoint_every_steps == 0 {
                self.save()?;
            }
            if cfg.val_every_steps > 0 && step % cfg.val_every_steps == 0 {
                self.reporter.epoch_end();
                let stop = self.validate(on_validation)?;
                self.save()?;
                if stop {
                    ended = Some(FitStatus::EarlyStopped);
                    break;
                }
                let at = plan.steps_into(epoch, self.progress.step) * plan.accumulate;
                self.reporter
                    .epoch_start(epoch, plan.epochs, plan.batches_used, at as usize);
            }
            if STOP.load(Ordering::SeqCst) || self.opts.stop.load(Ordering::SeqCst) {
                self.interrupt()?;
                ended = Some(FitStatus::Interrupted);
                break;
            }
        }
        if ended.is_none() {
            report_data_issues(
                &batches,
                epoch,
                &mut self.state,
                self.run,
                &mut self.reporter,
            )?;
        }
        drop(batches);
        self.reporter.epoch_end();
        Ok(ended)
    }

    /// One optimizer step: the schedule's rate, `accumulate` batches forward and backward (or
    /// the task's own step), clipping, the update. False when the loader ran out of batches
    /// first (no step counted).
    fn train_step(&mut self, batches: &mut Epoch) -> Result<bool> {
        let (cfg, plan) = (self.cfg, self.plan);
        let step = self.progress.step;
        let (lr, momentum) = schedule_at(cfg, step, plan.total, plan.steps_per_epoch);
        self.lr = lr;
        let mults = layer_lr_mults(cfg, self.layers, step, plan.total, plan.steps_per_epoch);
        for (i, g) in self.opt.groups_mut().iter_mut().enumerate() {
            g.lr = lr * mults[layer_of_group(i)];
        }
        if let Some(m) = momentum {
            self.opt.set_momentum(m);
        }
        let mut grads: Option<Grads<f32>> = None;
        let mut step_loss = 0.0;
        let share = 1.0 / cfg.accumulate as f64;
        for _ in 0..cfg.accumulate {
            let batch: Batch = match batches.next() {
                Some(b) => b?,
                None => return Ok(false),
            };
            let images = batch.len();
            if let Some(outcome) = self.task.custom_step(&batch, step, lr / cfg.lr) {
                let outcome = outcome?;
                step_loss += outcome.loss * share;
                self.window.parts =
                    merge_parts(std::mem::take(&mut self.window.parts), &outcome.parts);
                self.reporter.batch(step, outcome.loss, images, lr);
                continue;
            }
            let out = self.task.loss(&batch)?;
            let value = out.loss.value().data()[0] as f64;
            if !value.is_finite() {
                self.non_finite_loss(value, &batch)?;
                continue;
            }
            let scaled = if cfg.accumulate > 1 {
                out.loss.mul_scalar(share as f32)
            } else {
                out.loss
            };
            let g = scaled.backward()?;
            match &mut grads {
                None => grads = Some(g),
                Some(acc) => acc.merge(g)?,
            }
            step_loss += value * share;
            self.window.parts = merge_parts(std::mem::take(&mut self.window.parts), &out.parts);
            self.reporter.batch(step, value, images, lr);
        }
        if let Some(mut g) = grads {
            if cfg.clip_grad_norm > 0.0 {
                clip_grad_norm(&mut g, &self.params, cfg.clip_grad_norm);
            }
            self.opt.step(&g)?;
        }
        // A step whose batches were all skipped makes no update but still counts, so the data
        // position and schedule move on.
        self.progress.step += 1;
        self.window.loss += step_loss;
        self.window.steps += 1;
        Ok(true)
    }

    /// A NaN or infinite loss: an error naming the step (`nan_policy = "stop"`), or the batch
    /// dropped and counted (`"skip"`).
    fn non_finite_loss(&mut self, value: f64, batch: &Batch) -> Result<()> {
        match self.cfg.nan_policy {
            NanPolicy::Stop => {
                self.reporter.epoch_end();
                let msg = format!(
                    "loss is {value} at step {} (epoch {}, batch of {}): stopping; the last good checkpoint is {}",
                    self.progress.step,
                    self.progress.epoch + 1,
                    batch.names.first().cloned().unwrap_or_default(),
                    self.run.last_checkpoint().display()
                );
                self.run.log(&msg)?;
                Err(Error::invalid("train", msg))
            }
            NanPolicy::Skip => {
                self.state.skipped_batches += 1;
                self.reporter.line(&format!(
                    "step {}: non-finite loss, batch skipped ({} so far)",
                    self.progress.step, self.state.skipped_batches
                ));
                Ok(())
            }
        }
    }

    /// Writes the training-loss row of `metrics.csv` when `log_every_steps` says so.
    fn log_window(&mut self, epoch: u64) -> Result<()> {
        let every = self.cfg.log_every_steps;
        if every == 0 || self.progress.step % every != 0 {
            return Ok(());
        }
        let w = std::mem::take(&mut self.window);
        let n = w.steps as f64;
        let mut values = vec![("loss".to_string(), w.loss / n)];
        values.extend(w.parts.into_iter().map(|(k, v)| (k, v / n)));
        self.run.append_metric(&MetricRow {
            kind: "step".into(),
            epoch,
            step: self.progress.step,
            lr: self.lr,
            values,
        })
    }

    /// Validation: the metrics, `best.safetensors` when `best_metric` improved, the metrics row,
    /// the log line, the caller's hook and the plot. True when early stopping is due.
    fn validate(
        &mut self,
        on_validation: &mut dyn FnMut(&dyn Task, &Evaluation, u64) -> Result<()>,
    ) -> Result<bool> {
        let (cfg, run) = (self.cfg, self.run);
        let eval = evaluate(
            &*self.task,
            &self.data.val,
            &self.task.eval_options(),
            &mut |_, _| Ok(()),
        )?;
        let named = eval.named();
        let value = named
            .iter()
            .find(|(k, _)| *k == cfg.best_metric)
            .map(|(_, v)| *v)
            .ok_or_else(|| {
                let names: Vec<&str> = named.iter().map(|(k, _)| k.as_str()).collect();
                Error::invalid(
                    "train config",
                    format!(
                        "best_metric {:?} is not a metric; choose one of {}",
                        cfg.best_metric,
                        names.join(", ")
                    ),
                )
            })?;
        let state = &mut self.state;
        let better = match state.best {
            None => true,
            Some(b) if cfg.higher_is_better() => value > b,
            Some(b) => value < b,
        };
        let (epoch, step) = (self.progress.epoch, self.progress.step);
        if better {
            state.best = Some(value);
            state.best_step = step;
            state.bad_validations = 0;
            checkpoint::save(
                self.task.module(),
                &run.best_weights(),
                checkpoint::DiskDtype::F32,
            )?;
        } else {
            state.bad_validations += 1;
        }
        state.last_validation = named.clone();
        state.last_val_step = Some(step);
        self.reporter.validation(epoch, step, &named, better);
        run.append_metric(&MetricRow {
            kind: "val".into(),
            epoch,
            step,
            lr: self.lr,
            values: named,
        })?;
        run.log(&format!(
            "validation at step {step}: {} = {value:.5}{}",
            cfg.best_metric,
            if better { " (best)" } else { "" }
        ))?;
        on_validation(&*self.task, &eval, step)?;
        draw_run_plot(
            &run.plot_path(),
            &run.read_metrics()?,
            &cfg.best_metric,
            self.opts.baseline_metric,
        )?;
        Ok(cfg.early_stopping_patience > 0
            && self.state.bad_validations >= cfg.early_stopping_patience)
    }

    /// Writes the resumable checkpoint and the trainer state beside it.
    fn save(&mut self) -> Result<()> {
        let run = self.run;
        save_training(
            &run.last_checkpoint(),
            self.task.module(),
            &Checkpointed {
                main: self.opt.as_mut(),
                task: self.task.training_state(),
            },
            &self.progress,
        )?;
        let text = serde_json::to_string_pretty(&self.state)
            .map_err(|e| Error::invalid("checkpoint", e.to_string()))?;
        run.write_text(&run.trainer_state(), &text)
    }

    /// A stop request (signal or [`FitOptions::stop`]): the checkpoint is saved and logged.
    fn interrupt(&mut self) -> Result<()> {
        self.reporter.epoch_end();
        self.save()?;
        let (run, step) = (self.run, self.progress.step);
        run.log(&format!("interrupted at step {step}; checkpoint saved"))?;
        self.reporter.line(&format!(
            "saved {} at step {step}; continue with --resume {}",
            run.last_checkpoint().display(),
            run.root().display()
        ));
        Ok(())
    }
}

/// Logs what the training loader dropped or repaired in `epoch` — samples skipped under
/// `data.skip_bad` and files whose non-finite depth became invalid pixels — and keeps each file
/// once in the trainer state (so `summary.json` lists them, across resumes too). Each file is
/// named in the run log the first time it is met; the console gets a count per epoch.
fn report_data_issues(
    epoch_batches: &Epoch,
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
