//! `fathom train` and `fathom lr-find`.

use std::path::PathBuf;
use std::process::ExitCode;

use fathom::experiment::data::build_data;
use fathom::experiment::{build_task, metrics_table, train_run, ExperimentConfig};
use fathom::nn::named_parameters;
use fathom::nn::optim::{lr_find as sweep, LrFindOptions, Optimizer};
use fathom::tensor::{Error, Result};
use fathom::train::plot::draw_lr_plot;
use fathom::train::{optimizer_for, FitStatus, OutputMode, RunDir};
use serde_json::json;

/// Arguments of `fathom train`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run configuration (see configs/); without it, the defaults: FastDepth on synthetic indoor
    /// scenes.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override a key, e.g. `--set train.epochs=3 --set data.kind=\"driving\"` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Continue the run in this folder from its last checkpoint (its config.toml is used).
    #[arg(long, value_name = "RUN_DIR")]
    resume: Option<PathBuf>,
    /// Print only validations and the final table.
    #[arg(long, conflicts_with = "json")]
    quiet: bool,
    /// Print JSON lines on stdout (one object per event, the last `{"event":"summary",…}`)
    /// instead of progress bars and tables.
    #[arg(long)]
    json: bool,
    /// Smoke-test mode: a tiny data set, size and budget (seconds), run name suffixed `-quick`.
    #[arg(long)]
    quick: bool,
}

fn output_mode(quiet: bool, json: bool) -> OutputMode {
    if json {
        OutputMode::Json
    } else if quiet {
        OutputMode::Quiet
    } else {
        OutputMode::Bars
    }
}

/// The quick-mode overrides (applied after the user's).
const QUICK: &[&str] = &[
    "data.train_samples=48",
    "data.val_samples=16",
    "data.height=64",
    "data.width=64",
    "train.epochs=1",
    "train.batch_size=8",
    "train.log_every_steps=2",
    "train.panel_images=2",
];

/// Loads the configuration of `fathom train` (or of the run being resumed).
fn load_config(a: &Args) -> Result<ExperimentConfig> {
    if let Some(dir) = &a.resume {
        let run = RunDir::open(dir)?;
        let mut cfg = ExperimentConfig::load(Some(&run.config_path()), &a.set)?;
        // The run folder is where it is, whatever the copied config says.
        cfg.output.runs = dir
            .parent()
            .map(|p| p.display().to_string())
            .unwrap_or_default();
        cfg.name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or(cfg.name);
        return Ok(cfg);
    }
    let mut set = a.set.clone();
    if a.quick {
        set.extend(QUICK.iter().map(|s| s.to_string()));
    }
    let mut cfg = ExperimentConfig::load(a.config.as_deref(), &set)?;
    if a.quick {
        cfg.name = format!("{}-quick", cfg.name);
    }
    Ok(cfg)
}

/// Runs `fathom train`. Exits 0 when the run finished or stopped early, 130 (as a shell reports
/// SIGINT) when a signal stopped it after saving its checkpoint, so `fathom train … && fathom
/// eval …` goes on only after a complete run.
pub fn run(a: Args) -> Result<ExitCode> {
    let cfg = load_config(&a)?;
    let out = output_mode(a.quiet, a.json);
    let s = train_run(&cfg, a.resume.is_some(), out)?;
    let code = match s.status {
        FitStatus::Interrupted => ExitCode::from(130),
        _ => ExitCode::SUCCESS,
    };
    if a.json {
        let mut event = json!({"event": "summary", "run": s.dir.display().to_string()});
        if let (Some(e), Some(summary)) = (event.as_object_mut(), s.summary.as_object()) {
            e.extend(summary.iter().map(|(k, v)| (k.clone(), v.clone())));
        }
        println!("{event}");
        return Ok(code);
    }
    match s.status {
        FitStatus::Interrupted => {
            println!(
                "interrupted after {} steps; resume with: fathom train --resume {}",
                s.steps,
                s.dir.display()
            );
            return Ok(code);
        }
        FitStatus::EarlyStopped => println!("early stopping after {} steps", s.steps),
        FitStatus::Finished => {}
    }
    println!(
        "\n{} on {} ({}×{}): best weights on the validation split, {} steps in {:.0} s\n",
        cfg.model.name, cfg.data.dataset, cfg.data.height, cfg.data.width, s.steps, s.seconds
    );
    print!("{}", metrics_table(&s.metrics, &s.baseline));
    println!(
        "\nconstant depth = {:.3} m (training mean). Run folder: {} (metrics.csv, plot.png, panel_best.png, checkpoints/)",
        s.baseline_depth,
        s.dir.display()
    );
    Ok(code)
}

/// Arguments of `fathom lr-find`.
#[derive(clap::Args, Debug)]
pub struct LrFindArgs {
    /// Run configuration.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override a key (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Lowest rate of the sweep.
    #[arg(long, default_value_t = 1e-7)]
    start: f64,
    /// Highest rate of the sweep.
    #[arg(long, default_value_t = 10.0)]
    end: f64,
    /// Steps of the sweep.
    #[arg(long, default_value_t = 100)]
    steps: usize,
    /// Where to write the plot.
    #[arg(long, default_value = "lr_find.png")]
    plot: PathBuf,
    /// Print one JSON object (the suggestions and the whole sweep) instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `fathom lr-find`: fastai's exponential sweep with the config's optimizer (`train.optimizer`
/// with its weight decay and parameter groups, as fastai's `lr_find` steps the learner's own),
/// weights and optimizer state restored afterwards.
pub fn lr_find(a: LrFindArgs) -> Result<()> {
    let cfg = ExperimentConfig::load(a.config.as_deref(), &a.set)?;
    let say = |m: &str| eprintln!("{m}");
    let (data, info) = build_data(&cfg, &say)?;
    let mut task = build_task(&cfg, &info)?;
    let params: Vec<_> = named_parameters(task.module())
        .into_iter()
        .map(|(_, p)| p)
        .collect();
    let mut opt = optimizer_for(task.as_ref(), &cfg.train);
    let opts = LrFindOptions {
        start_lr: a.start,
        end_lr: a.end,
        num_it: a.steps,
        ..LrFindOptions::default()
    };
    let mut epoch = 0u64;
    let mut batches = data.train.epoch(epoch);
    task.module().set_training(true);
    let result = sweep(
        &params,
        &mut opt,
        &opts,
        |opt: &mut Box<dyn Optimizer<f32>>, _lr| {
            let batch = match batches.next() {
                Some(b) => b?,
                None => {
                    epoch += 1;
                    batches = data.train.epoch(epoch);
                    batches
                        .next()
                        .ok_or_else(|| Error::invalid("lr-find", "the training set is empty"))??
                }
            };
            let out = task.loss(&batch)?;
            let loss = out.loss.value().data()[0] as f64;
            let grads = out.loss.backward()?;
            opt.step(&grads)?;
            Ok(loss)
        },
    )?;
    draw_lr_plot(
        &a.plot,
        &result.lrs,
        &result.losses,
        &[
            ("valley", result.valley),
            ("minimum/10", result.minimum),
            ("steep", result.steep),
            ("slide", result.slide),
        ],
    )?;
    if a.json {
        let v = json!({
            "valley": result.valley,
            "minimum": result.minimum,
            "steep": result.steep,
            "slide": result.slide,
            "steps": result.lrs.len(),
            "plot": a.plot.display().to_string(),
            "lrs": result.lrs,
            "losses": result.losses,
        });
        println!("{v}");
        return Ok(());
    }
    println!(
        "suggested learning rates: valley {:.2e}, minimum/10 {:.2e}, steepest {:.2e}, slide {:.2e} ({} steps; plot {})",
        result.valley,
        result.minimum,
        result.steep,
        result.slide,
        result.lrs.len(),
        a.plot.display()
    );
    Ok(())
}
