//! The whole ablation of "Towards Lightweight Underwater Depth Estimation" (seed 000) in one
//! command: the UwDepth teacher, the four student variants of Table I at α = 0.2 (and GTM and
//! GLFM on the paper's inputs, `kd-gtm-paper` and `kd-gtm-glfm-paper`), and the α sweep
//! of Table II (0.2, 0.4, 0.6, 0.8 for KD-GTM+GLFM), then both tables in the paper's layout.
//!
//! ```sh
//! cargo run --release --example kd_ablation -- [--quick] [--teacher-epochs N] [--student-epochs N]
//!     [--samples N] [--height H --width W] [--paper-recipe] [--set key=value]… [--tables-only]
//!     [--doc FILE.md]
//! ```
//!
//! Every run goes through the one trainer into `runs/kd_*`; a run that already has a
//! `summary.json` is not trained again and an interrupted one resumes, so the command can be
//! re-run after Ctrl-C. `--tables-only` trains nothing: it evaluates every run's best checkpoint
//! on the validation split again and prints the tables. Defaults: synthetic underwater scenes (FLSea layout with UwDepth feature
//! priors) at 224×256, 320 training / 64 validation samples, teacher 10 and students 4 epochs
//! with a short-budget recipe (see `fathom::experiment::kd_recipe`; `--paper-recipe` keeps the
//! configs' own).
//! Real data and the paper's size: `--set 'data.dataset="flsea"' --set 'data.root="DIR"'
//! --height 480 --width 640 --paper-recipe`.

use std::path::PathBuf;

use fathom::data::Split;
use fathom::experiment::kd_recipe::{KdBudget, BUDGET_FLAGS};
use fathom::experiment::{evaluate_run, read_summary, run_completed, train_run, ExperimentConfig};
use fathom::tensor::{Error, Result};
use fathom::train::{FitStatus, OutputMode};
use serde_json::Value;

/// Keeps freed tensor buffers for reuse (see `fathom::tensor::memory`).
#[global_allocator]
static ALLOC: fathom::tensor::memory::CachingAllocator = fathom::tensor::memory::CachingAllocator;

struct Opts {
    budget: KdBudget,
    tables_only: bool,
    doc: Option<PathBuf>,
}

fn parse() -> Result<Opts> {
    let mut o = Opts {
        budget: KdBudget::default(),
        tables_only: false,
        doc: None,
    };
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        if o.budget.parse_flag("kd_ablation", a, &mut it)? {
            continue;
        }
        match a.as_str() {
            "--tables-only" => o.tables_only = true,
            "--doc" => o.doc = it.next().map(PathBuf::from),
            other => {
                return Err(Error::invalid(
                    "kd_ablation",
                    format!(
                        "unknown argument {other:?}; use {BUDGET_FLAGS} --tables-only --doc FILE"
                    ),
                ))
            }
        }
    }
    Ok(o)
}

fn train(cfg: &ExperimentConfig) -> Result<Value> {
    let dir = cfg.run_dir();
    if let Some(s) = read_summary(&dir).filter(run_completed) {
        eprintln!(
            "{}: already trained (delete {} to retrain)",
            cfg.name,
            dir.display()
        );
        return Ok(s);
    }
    let resume = dir.join("checkpoints/last.safetensors").is_file();
    let s = train_run(cfg, resume, OutputMode::Bars)?;
    if s.status == FitStatus::Interrupted {
        return Err(Error::invalid(
            "kd_ablation",
            format!(
                "{} was interrupted (checkpoint kept); run the same command again to resume",
                cfg.name
            ),
        ));
    }
    read_summary(&dir).ok_or_else(|| {
        Error::invalid(
            "kd_ablation",
            format!("{}: no summary.json after training", dir.display()),
        )
    })
}

/// The run's `summary.json` with its metrics replaced by a fresh evaluation of the best
/// checkpoint on the validation split (parameter count and training time kept).
fn evaluate_checkpoint(cfg: &ExperimentConfig) -> Result<Value> {
    let dir = cfg.run_dir();
    let mut s = read_summary(&dir).ok_or_else(|| {
        Error::invalid(
            "kd_ablation",
            format!("{}: not trained yet (no summary.json)", dir.display()),
        )
    })?;
    eprintln!(
        "evaluating {}",
        dir.join("checkpoints/best.safetensors").display()
    );
    let r = evaluate_run(&dir, Split::Val, &[], &[], &|m| eprintln!("{m}"))?;
    let m: serde_json::Map<String, Value> = r
        .evaluation
        .named()
        .into_iter()
        .map(|(k, v)| (k, Value::from(v)))
        .collect();
    s["metrics"] = Value::Object(m);
    Ok(s)
}

fn row(label: &str, s: &Value) -> String {
    let m = &s["metrics"];
    let f = |k: &str| {
        m[k].as_f64()
            .map(|v| format!("{v:.3}"))
            .unwrap_or_else(|| "–".into())
    };
    let p = s["parameters"].as_f64().unwrap_or(0.0) / 1e6;
    let minutes = s["seconds"].as_f64().unwrap_or(f64::NAN) / 60.0;
    format!(
        "| {label} | {} | {} | {} | {} | {} | {} | {p:.2} M | {minutes:.1} |",
        f("rmse"),
        f("abs_rel"),
        f("log10"),
        f("delta1"),
        f("delta2"),
        f("delta3")
    )
}

const HEADER: &str = "| model | RMSE ↓ | REL ↓ | log10 ↓ | δ1 ↑ | δ2 ↑ | δ3 ↑ | #params | train min |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|";

fn main() {
    fathom::tensor::threads::init();
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let o = parse()?;
    let b = &o.budget;
    let teacher_cfg = b.teacher()?;
    let teacher_weights = b.teacher_weights()?;
    let student = |variant: &str, alpha: f64| b.student(variant, alpha, &teacher_weights);
    let table1 = [
        ("GuideDepth (baseline)", "baseline"),
        ("+ KD", "kd"),
        ("+ KD-GTM", "kd-gtm"),
        ("+ KD-GTM + GLFM", "kd-gtm-glfm"),
        ("+ KD-GTM, the paper's inputs", "kd-gtm-paper"),
        ("+ KD-GTM + GLFM, the paper's inputs", "kd-gtm-glfm-paper"),
    ];
    let alphas = [0.2, 0.4, 0.6, 0.8];
    let started = std::time::Instant::now();
    let get = |cfg: &ExperimentConfig| -> Result<Value> {
        if o.tables_only {
            evaluate_checkpoint(cfg)
        } else {
            train(cfg)
        }
    };
    let t = get(&teacher_cfg)?;
    let seconds = |s: &Value| s["seconds"].as_f64().unwrap_or(0.0);
    let mut train_seconds = seconds(&t);
    let mut rows1 = vec![row("UwDepth (teacher)", &t)];
    for (label, v) in table1 {
        let s = get(&student(v, 0.2)?)?;
        train_seconds += seconds(&s);
        rows1.push(row(label, &s));
    }
    let table1_seconds = train_seconds;
    let mut rows2 = vec![];
    for a in alphas {
        let s = get(&student("kd-gtm-glfm", a)?)?;
        if a != 0.2 {
            train_seconds += seconds(&s); // α = 0.2 is Table I's last run
        }
        rows2.push(row(&format!("α = {a}"), &s));
    }
    let text = format!(
        "Table I — ablation ({}×{}, {} training samples, teacher {} / students {} epochs)\n\n{HEADER}\n{}\n\nTable II — α sweep (KD-GTM + GLFM)\n\n{HEADER}\n{}\n\nconstant-depth baseline on the same validation split: RMSE {:.3}, δ1 {:.3}\ntraining time of the runs: {:.1} min (teacher + Table I: {:.1} min); this invocation: {:.1} min\n",
        b.height,
        b.width,
        teacher_cfg.data.train_samples,
        teacher_cfg.train.epochs,
        b.student("baseline", 0.2, &teacher_weights)?.train.epochs,
        rows1.join("\n"),
        rows2.join("\n"),
        t["constant_baseline"]["metrics"]["rmse"].as_f64().unwrap_or(f64::NAN),
        t["constant_baseline"]["metrics"]["delta1"].as_f64().unwrap_or(f64::NAN),
        train_seconds / 60.0,
        table1_seconds / 60.0,
        started.elapsed().as_secs_f64() / 60.0
    );
    println!("\n{text}");
    if let Some(doc) = &o.doc {
        std::fs::write(doc, &text)
            .map_err(|e| Error::invalid("kd_ablation", format!("{}: {e}", doc.display())))?;
    }
    Ok(())
}
