//! The teacher of the underwater distillation paper (seed 000): UwDepth with sparse priors,
//! trained with its loss `0.6·SILog + 0.1·chamfer + 0.3·RMSE` and AdamW, through the one trainer.
//!
//! ```sh
//! cargo run --release --example train_uwdepth -- [--height H --width W] [--samples N]
//!     [--teacher-epochs N] [--paper-recipe] [--quick] [--set section.key=value]…
//! ```
//!
//! Defaults (`KdBudget::default`): synthetic underwater scenes in the FLSea layout, 224×256, 320
//! training samples, 10 epochs, AdamW one-cycle peaking at 1e-3 — the teacher of
//! `kd_ablation`, written to `runs/kd_teacher` (its `checkpoints/best.safetensors` is what
//! `train_kd_student` distils). FLSea on disk at the paper's size:
//! `--set 'data.dataset="flsea"' --set 'data.root="DIR"' --height 480 --width 640 --paper-recipe`.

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
    let mut it = args.iter();
    while let Some(a) = it.next() {
        if !budget.parse_flag("train_uwdepth", a, &mut it)? {
            return Err(Error::invalid(
                "train_uwdepth",
                format!("unknown argument {a:?}; use {BUDGET_FLAGS}"),
            ));
        }
    }
    let cfg = budget.teacher()?;
    let resume = cfg.run_dir().join("checkpoints/last.safetensors").is_file();
    let s = train_run(&cfg, resume, OutputMode::Bars)?;
    println!(
        "\nUwDepth teacher ({}×{}), {} steps in {:.0} s\n",
        cfg.data.height, cfg.data.width, s.steps, s.seconds
    );
    print!("{}", metrics_table(&s.metrics, &s.baseline));
    println!(
        "\nteacher weights: {}",
        s.dir.join("checkpoints/best.safetensors").display()
    );
    Ok(())
}
