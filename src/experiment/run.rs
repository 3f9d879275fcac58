//! `fathom train`: a whole run from a configuration — data, model, the trainer, panels, the final
//! evaluation of the best weights against the constant-depth baseline, and `summary.json`.

use std::path::Path;

use fathom_autograd::no_grad;
use fathom_data::viz::{depth_panel, tile_grid};
use fathom_nn::parameter_count;
use fathom_tensor::{Error, Result};
use serde_json::json;

use super::config::ExperimentConfig;
use super::data::build_data;
use super::zoo::{build_task, load_weights};
use crate::train::{
    constant_baseline, depth_stats, evaluate, evaluate_each, fit, FitOptions, FitStatus,
    OutputMode, Reporter, RunDir, Task, TrainData,
};

/// What a finished (or interrupted) run reports.
#[derive(Clone, Debug)]
pub struct RunSummary {
    /// The run folder.
    pub dir: std::path::PathBuf,
    /// How training ended.
    pub status: FitStatus,
    /// Final metrics of the best weights on the validation split.
    pub metrics: Vec<(String, f64)>,
    /// The same metrics of the constant (training-mean) depth predictor.
    pub baseline: Vec<(String, f64)>,
    /// The constant the baseline predicts (metres).
    pub baseline_depth: f32,
    /// Optimizer steps.
    pub steps: u64,
    /// Wall-clock seconds of training.
    pub seconds: f64,
    /// What `summary.json` holds (status, metrics, baseline, data issues, protocol and crop).
    pub summary: serde_json::Value,
}

/// The `summary.json` of the run in `dir`, if it has one that parses.
pub fn read_summary(dir: &Path) -> Option<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).ok()?).ok()
}

/// True when `summary` (as [`train_run`] writes it) is of a run that ran to its end: finished or
/// early-stopped. An interrupted run's summary is not: the run resumes.
pub fn run_completed(summary: &serde_json::Value) -> bool {
    let status = summary["status"].as_str();
    [FitStatus::Finished, FitStatus::EarlyStopped]
        .iter()
        .any(|s| status == Some(format!("{s:?}").as_str()))
}

/// Draws the first `n` validation images as RGB | prediction | ground truth | error rows.
pub fn write_panel(task: &dyn Task, data: &TrainData, n: usize, path: &Path) -> Result<()> {
    if n == 0 {
        return Ok(());
    }
    task.module().set_training(false);
    let mut rows = vec![];
    for batch in data.val.epoch(0) {
        let batch = batch?;
        let pred = no_grad(|| task.predict(&batch))?;
        for i in 0..batch.len() {
            if rows.len() == n {
                break;
            }
            let pick =
                |t: &fathom_tensor::Tensor<f32>| t.narrow(0, i, 1).and_then(|x| x.squeeze(0));
            rows.push(depth_panel(
                &pick(&batch.rgb)?,
                &pick(&pred)?,
                &pick(&batch.depth)?,
                Some(&pick(&batch.mask)?),
            )?);
        }
        if rows.len() == n {
            break;
        }
    }
    task.module().set_training(true);
    fathom_data::io::write_rgb_png(path, &tile_grid(&rows, 1, 2, 1.0)?)
}

/// A metrics table of the model beside the baseline.
pub fn metrics_table(model: &[(String, f64)], baseline: &[(String, f64)]) -> String {
    let mut s = format!(
        "{:<10} {:>10} {:>14}\n",
        "metric", "model", "constant depth"
    );
    for (k, v) in model {
        if ![
            "rmse", "abs_rel", "log10", "delta1", "delta2", "delta3", "mae", "rmse_log", "sq_rel",
        ]
        .contains(&k.as_str())
        {
            continue;
        }
        let b = baseline
            .iter()
            .find(|(n, _)| n == k)
            .map(|(_, b)| *b)
            .unwrap_or(f64::NAN);
        s.push_str(&format!("{k:<10} {v:>10.4} {b:>14.4}\n"));
    }
    s
}

/// Trains `cfg` (resuming if `resume` and the run folder has a checkpoint).
pub fn train_run(cfg: &ExperimentConfig, resume: bool, output: OutputMode) -> Result<RunSummary> {
    let reporter = Reporter::new(output);
    let say = |m: &str| reporter.line(m);
    let run = RunDir::create(cfg.run_dir())?;
    if !resume || !run.config_path().is_file() {
        run.write_text(&run.config_path(), &cfg.to_toml()?)?;
    }
    let (data, info) = build_data(cfg, &say)?;
    let mut task = build_task(cfg, &info)?;
    let params = parameter_count(task.module());
    say(&format!(
        "{}: {} parameters | data {} ({}) {} train / {} val samples at {}×{} | protocol {} (crop {}) | run {}",
        task.name(),
        params,
        cfg.data.dataset,
        info.root.display(),
        data.train.dataset().len(),
        data.val.dataset().len(),
        cfg.data.height,
        cfg.data.width,
        info.protocol,
        info.eval.crop.name(),
        run.root().display()
    ));
    run.log(&format!("model {} with {params} parameters", task.name()))?;
    let stats = depth_stats(&data.train, 32)?;
    let baseline_depth = stats.mean;
    let baseline = constant_baseline(baseline_depth, &data.val, &info.eval)?.named();
    let fresh = !(resume && run.last_checkpoint().is_file()) && cfg.model.weights.is_empty();
    if fresh {
        task.init_output(stats)?;
    }
    let baseline_metric = baseline
        .iter()
        .find(|(k, _)| *k == cfg.train.best_metric)
        .map(|(_, v)| *v);
    let opts = FitOptions {
        resume,
        output,
        baseline_metric,
        stop: Default::default(),
    };
    let panels = cfg.train.panel_images;
    let outcome = fit(
        task.as_mut(),
        &data,
        &cfg.train,
        &run,
        &opts,
        &mut |t, _, step| write_panel(t, &data, panels, &run.panel_path(step)),
    )?;
    // Final numbers: the best weights on the validation split.
    let final_metrics = if run.best_weights().is_file() && outcome.status != FitStatus::Interrupted
    {
        load_weights(
            task.module(),
            &run.best_weights().to_string_lossy(),
            &cfg.model.name,
        )?;
        let eval = evaluate(task.as_ref(), &data.val, &info.eval, &mut |_, _| Ok(()))?;
        write_panel(
            task.as_ref(),
            &data,
            panels,
            &run.root().join("panel_best.png"),
        )?;
        eval.named()
    } else {
        outcome.last_validation.clone()
    };
    let summary = json!({
        "model": task.name(),
        "parameters": params,
        "status": format!("{:?}", outcome.status),
        "steps": outcome.steps,
        "epochs": outcome.epochs,
        "seconds": outcome.seconds,
        "best": outcome.best.map(|(v, s)| json!({"metric": cfg.train.best_metric, "value": v, "step": s})),
        "metrics": final_metrics.iter().map(|(k, v)| (k.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
        "constant_baseline": {
            "depth": baseline_depth,
            "metrics": baseline.iter().map(|(k, v)| (k.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
        },
        "skipped_batches": outcome.skipped_batches,
        "skipped_samples": outcome.skipped_samples,
        "non_finite_depth": {
            "files": outcome.non_finite_depth.len(),
            "pixels": outcome.non_finite_depth.values().sum::<u64>(),
            "by_file": outcome.non_finite_depth,
        },
        "data_notes": info.notes,
        "protocol": info.protocol,
        "crop": info.eval.crop.name(),
    });
    let text = serde_json::to_string_pretty(&summary)
        .map_err(|e| Error::invalid("summary", e.to_string()))?;
    run.write_text(&run.root().join("summary.json"), &text)?;
    Ok(RunSummary {
        dir: run.root().to_path_buf(),
        status: outcome.status,
        metrics: final_metrics,
        baseline,
        baseline_depth,
        steps: outcome.steps,
        seconds: outcome.seconds,
        summary,
    })
}

/// A run's best weights evaluated again (see [`evaluate_run`]).
pub struct RunEvaluation {
    /// The run's configuration (with the overrides applied).
    pub config: ExperimentConfig,
    /// The evaluation protocol used (caps, δ thresholds), e.g. `flsea`.
    pub protocol: String,
    /// The evaluation crop used (`none`, `garg`, `eigen`, `guidedepth`).
    pub crop: String,
    /// The metrics.
    pub evaluation: crate::train::Evaluation,
    /// The metrics of ground truth below each requested depth (metres), in request order.
    pub ranges: Vec<(f64, crate::train::Evaluation)>,
}

/// Evaluates the best weights of the run in `dir` on `split` of its own data (its `config.toml`,
/// with `overrides` applied): what `fathom eval --run` and `kd_ablation --tables-only` print.
pub fn evaluate_run(
    dir: &Path,
    split: fathom_data::Split,
    overrides: &[String],
    ranges: &[f64],
    progress: &dyn Fn(&str),
) -> Result<RunEvaluation> {
    let run = RunDir::open(dir)?;
    let config = ExperimentConfig::load(Some(&run.config_path()), overrides)?;
    evaluate_weights(config, &run.best_weights(), split, ranges, progress)
}

/// Evaluates `weights` as `config`'s model on `split` of `config`'s data (`fathom eval
/// --weights W --config C`; [`evaluate_run`] with a run's best weights). Each of `ranges` adds
/// the metrics of ground truth below that many metres, from the same predictions.
pub fn evaluate_weights(
    config: ExperimentConfig,
    weights: &Path,
    split: fathom_data::Split,
    ranges: &[f64],
    progress: &dyn Fn(&str),
) -> Result<RunEvaluation> {
    let (loader, info) = super::data::build_val(&config, split, progress)?;
    let task = build_task(&config, &info)?;
    load_weights(
        task.module(),
        &weights.to_string_lossy(),
        &config.model.name,
    )?;
    let mut opts = vec![info.eval.clone()];
    opts.extend(ranges.iter().map(|&r| info.eval.clone().below(r)));
    let mut all = evaluate_each(task.as_ref(), &loader, &opts, &mut |_, _| Ok(()))?.into_iter();
    let evaluation = all.next().expect("the whole range is always evaluated");
    Ok(RunEvaluation {
        config,
        protocol: info.protocol.clone(),
        crop: info.eval.crop.name().to_string(),
        evaluation,
        ranges: ranges.iter().copied().zip(all).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finished_and_early_stopped_runs_are_complete_interrupted_ones_not() {
        for (status, complete) in [
            (FitStatus::Finished, true),
            (FitStatus::EarlyStopped, true),
            (FitStatus::Interrupted, false),
        ] {
            let s = json!({ "status": format!("{status:?}") });
            assert_eq!(run_completed(&s), complete, "{status:?}");
        }
        assert!(!run_completed(&json!({})));
    }
}
