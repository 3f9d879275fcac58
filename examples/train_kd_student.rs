//! The student of the underwater distillation paper (seed 000): GuideDepth, optionally with the
//! GTM and GLFM modules, distilling a trained UwDepth teacher with `L = 0.3·RMSE + 0.7·SILog +
//! α·L_KD` (eq. 7), through the one trainer.
//!
//! ```sh
//! cargo run --release --example train_kd_student -- --variant baseline|kd|kd-gtm|kd-gtm-glfm|kd-gtm-paper|kd-gtm-glfm-paper
//!     [--alpha 0.2] [--teacher T.safetensors] [--height H --width W] [--samples N]
//!     [--student-epochs N] [--paper-recipe] [--quick] [--set section.key=value]…
//! ```
//!
//! `--teacher` defaults to the best weights `train_uwdepth` writes with the same budget flags
//! (`runs/kd_teacher/checkpoints/best.safetensors`); `baseline` needs none. Defaults
//! (`KdBudget::default`): synthetic underwater scenes at 224×256, 320 training samples, 4
//! epochs, Adam one-cycle peaking at 1e-3; the run goes to `runs/kd_<variant>_a<10·α>`.

use std::path::PathBuf;

use fathom::experiment::kd_recipe::{KdBudget, BUDGET_FLAGS};
use fathom::experiment::{metrics_table, train_run};
use fathom::tensor::{Error, Result};
use fathom::train::OutputMode;

/// Keeps freed tensor buffers for reuse (see `fathom::tensor::memory`).
#[global_allocator]
static ALLOC: fathom::tensor::memory::CachingAllocator = fathom::tensor::memory::CachingAllocator;

fn main() {
    fathom::tensor::threads::init();
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut budget = KdBudget::default();
    let (mut variant, mut alpha, mut teacher) = ("kd-gtm-glfm".to_string(), 0.2, None);
    let mut it = args.iter();
    let usage = || format!("use --variant V, --alpha A, --teacher FILE, {BUDGET_FLAGS}");
    while let Some(a) = it.next() {
        if budget.parse_flag("train_kd_student", a, &mut it)? {
            continue;
        }
        let mut value = || {
            it.next()
                .cloned()
                .ok_or_else(|| Error::invalid("train_kd_student", format!("{a} needs a value")))
        };
        match a.as_str() {
            "--variant" => variant = value()?,
            "--alpha" => {
                let v = value()?;
                alpha = v.parse().map_err(|_| {
                    Error::invalid("train_kd_student", format!("--alpha {v:?} is not a number"))
                })?
            }
            "--teacher" => teacher = Some(PathBuf::from(value()?)),
            other => {
                return Err(Error::invalid(
                    "train_kd_student",
                    format!("unknown argument {other:?}; {}", usage()),
                ))
            }
        }
    }
    let teacher = match teacher {
        Some(t) => t,
        None => budget.teacher_weights()?,
    };
    if variant != "baseline" && !teacher.is_file() {
        return Err(Error::invalid(
            "train_kd_student",
            format!(
                "variant {variant:?} distils a teacher, and {} does not exist: train one with \
                 `cargo run --release --example train_uwdepth` (same budget flags) or pass --teacher",
                teacher.display()
            ),
        ));
    }
    let cfg = budget.student(&variant, alpha, &teacher)?;
    let resume = cfg.run_dir().join("checkpoints/last.safetensors").is_file();
    let s = train_run(&cfg, resume, OutputMode::Bars)?;
    println!(
        "\nstudent {variant} (α = {alpha}, {}×{}), {} steps in {:.0} s\n",
        cfg.data.height, cfg.data.width, s.steps, s.seconds
    );
    print!("{}", metrics_table(&s.metrics, &s.baseline));
    Ok(())
}
