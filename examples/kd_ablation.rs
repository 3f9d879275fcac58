//! The whole ablation of "Towards Lightweight Underwater Depth Estimation" (seed 000) in one
//! command: the UwDepth teacher, the four student variants of Table I at α = 0.2, and the α sweep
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
//! re-run after Ctrl-C. Defaults: synthetic underwater scenes (FLSea layout with UwDepth feature
//! priors) at 224×256, 320 training / 64 validation samples, teacher 10 and students 4 epochs
//! with a short-budget recipe (see `teacher_recipe`; `--paper-recipe` keeps the configs' own).
//! Real data and the paper's size: `--set 'data.dataset="flsea"' --set 'data.root="DIR"'
//! --height 480 --width 640 --paper-recipe`.

use std::path::{Path, PathBuf};

use fathom::experiment::{train_run, ExperimentConfig};
use fathom::tensor::{Error, Result};
use fathom::train::OutputMode;
use serde_json::Value;

struct Opts {
    quick: bool,
    teacher_epochs: usize,
    student_epochs: usize,
    samples: usize,
    height: usize,
    width: usize,
    sets: Vec<String>,
    tables_only: bool,
    paper_recipe: bool,
    doc: Option<PathBuf>,
}

fn parse() -> Result<Opts> {
    let mut o = Opts {
        quick: false,
        teacher_epochs: 10,
        student_epochs: 4,
        samples: 320,
        height: 224,
        width: 256,
        sets: vec![],
        tables_only: false,
        paper_recipe: false,
        doc: None,
    };
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut it = args.iter();
    let num = |v: Option<&String>, what: &str| -> Result<usize> {
        v.and_then(|s| s.parse().ok())
            .ok_or_else(|| Error::invalid("kd_ablation", format!("{what} needs a number")))
    };
    while let Some(a) = it.next() {
        match a.as_str() {
            "--quick" => o.quick = true,
            "--tables-only" => o.tables_only = true,
            "--paper-recipe" => o.paper_recipe = true,
            "--teacher-epochs" => o.teacher_epochs = num(it.next(), a)?,
            "--student-epochs" => o.student_epochs = num(it.next(), a)?,
            "--samples" => o.samples = num(it.next(), a)?,
            "--height" => o.height = num(it.next(), a)?,
            "--width" => o.width = num(it.next(), a)?,
            "--set" => o.sets.push(it.next().cloned().unwrap_or_default()),
            "--doc" => o.doc = it.next().map(PathBuf::from),
            other => {
                return Err(Error::invalid(
                    "kd_ablation",
                    format!("unknown argument {other:?}"),
                ))
            }
        }
    }
    if o.quick {
        (o.teacher_epochs, o.student_epochs, o.samples) = (1, 1, 16);
    }
    Ok(o)
}

fn config(
    base: &str,
    o: &Opts,
    name: &str,
    extra: &[String],
    epochs: usize,
) -> Result<ExperimentConfig> {
    let path = std::env::temp_dir().join(format!("fathom-kd-{}-{name}.toml", std::process::id()));
    std::fs::write(&path, base).map_err(|e| Error::invalid("kd_ablation", e.to_string()))?;
    let mut sets = vec![
        format!("name=\"{name}\""),
        format!("data.height={}", o.height),
        format!("data.width={}", o.width),
        format!("data.train_samples={}", o.samples),
        format!("data.val_samples={}", (o.samples / 5).max(8)),
        format!("train.epochs={epochs}"),
        "train.step_epochs=1000".to_string(),
    ];
    sets.extend(extra.iter().cloned());
    sets.extend(o.sets.iter().cloned());
    let cfg = ExperimentConfig::load(Some(&path), &sets);
    let _ = std::fs::remove_file(&path);
    cfg
}

/// The short-budget recipe of the default ablation: a few hundred steps instead of the paper's
/// 20 epochs over FLSea, so one-cycle schedules with 10× the papers' learning rates (the configs
/// keep the papers' own: AdamW 3e-4 one-cycle for UwDepth, Adam 1e-4 step decay for the student).
fn teacher_recipe(o: &Opts) -> Vec<String> {
    if o.paper_recipe {
        vec![]
    } else {
        vec!["train.lr=1e-3".into()]
    }
}

/// See [`teacher_recipe`].
fn student_recipe(o: &Opts) -> Vec<String> {
    if o.paper_recipe {
        vec![]
    } else {
        vec![
            "train.schedule=\"one_cycle\"".into(),
            "train.lr=1e-3".into(),
        ]
    }
}

fn summary(dir: &Path) -> Option<Value> {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).ok()?).ok()
}

fn train(cfg: &ExperimentConfig) -> Result<Value> {
    let dir = cfg.run_dir();
    if let Some(s) = summary(&dir) {
        eprintln!(
            "{}: already trained (delete {} to retrain)",
            cfg.name,
            dir.display()
        );
        return Ok(s);
    }
    let resume = dir.join("checkpoints/last.safetensors").is_file();
    train_run(cfg, resume, OutputMode::Bars)?;
    summary(&dir).ok_or_else(|| {
        Error::invalid(
            "kd_ablation",
            format!("{}: no summary.json after training", dir.display()),
        )
    })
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
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let o = parse()?;
    let q = if o.quick { "-quick" } else { "" };
    let teacher_cfg = config(
        include_str!("../configs/kd_underwater_uwdepth.toml"),
        &o,
        &format!("kd_teacher{q}"),
        &teacher_recipe(&o),
        o.teacher_epochs,
    )?;
    let teacher_weights = teacher_cfg.run_dir().join("checkpoints/best.safetensors");
    let student = |variant: &str, alpha: f64| -> Result<ExperimentConfig> {
        let name = format!("kd_{variant}_a{}{q}", (alpha * 10.0).round() as u32);
        let mut extra = student_recipe(&o);
        extra.extend([
            format!("model.variant=\"{variant}\""),
            format!("model.alpha={alpha}"),
            format!("model.teacher=\"{}\"", teacher_weights.display()),
        ]);
        config(
            include_str!("../configs/kd_underwater_student.toml"),
            &o,
            &name,
            &extra,
            o.student_epochs,
        )
    };
    let table1 = [
        ("GuideDepth (baseline)", "baseline"),
        ("+ KD", "kd"),
        ("+ KD-GTM", "kd-gtm"),
        ("+ KD-GTM + GLFM", "kd-gtm-glfm"),
    ];
    let alphas = [0.2, 0.4, 0.6, 0.8];
    let started = std::time::Instant::now();
    let get = |cfg: &ExperimentConfig| -> Result<Value> {
        if o.tables_only {
            summary(&cfg.run_dir()).ok_or_else(|| {
                Error::invalid(
                    "kd_ablation",
                    format!("{}: not trained yet", cfg.run_dir().display()),
                )
            })
        } else {
            train(cfg)
        }
    };
    let t = get(&teacher_cfg)?;
    let mut rows1 = vec![row("UwDepth (teacher)", &t)];
    for (label, v) in table1 {
        rows1.push(row(label, &get(&student(v, 0.2)?)?));
    }
    let mut rows2 = vec![];
    for a in alphas {
        rows2.push(row(&format!("α = {a}"), &get(&student("kd-gtm-glfm", a)?)?));
    }
    let text = format!(
        "Table I — ablation ({}×{}, {} training samples, teacher {} / students {} epochs)\n\n{HEADER}\n{}\n\nTable II — α sweep (KD-GTM + GLFM)\n\n{HEADER}\n{}\n\nconstant-depth baseline on the same validation split: RMSE {:.3}, δ1 {:.3}\ntotal time of this invocation: {:.1} min\n",
        o.height,
        o.width,
        o.samples,
        o.teacher_epochs,
        o.student_epochs,
        rows1.join("\n"),
        rows2.join("\n"),
        t["constant_baseline"]["metrics"]["rmse"].as_f64().unwrap_or(f64::NAN),
        t["constant_baseline"]["metrics"]["delta1"].as_f64().unwrap_or(f64::NAN),
        started.elapsed().as_secs_f64() / 60.0
    );
    println!("\n{text}");
    if let Some(doc) = &o.doc {
        std::fs::write(doc, &text)
            .map_err(|e| Error::invalid("kd_ablation", format!("{}: {e}", doc.display())))?;
    }
    Ok(())
}
