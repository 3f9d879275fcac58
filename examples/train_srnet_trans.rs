//! SRNet-Trans (seed 004) on the synthetic transparent tabletops, with the paper's comparison
//! and its attention ablation: `cargo run --release --example train_srnet_trans -- [--table
//! comparison|ablation|all] [--data PATH] [--epochs N] [--set key=value]… [--quick]
//! [--tables-only | --resume]`. `--tables-only` trains nothing: it scores the runs a previous
//! call left in `runs/` and prints the tables. `--resume` continues each run from its last
//! checkpoint (a finished run is only scored again).
//!
//! - `comparison` (default): SRNet-Trans (`configs/srnet_trans_transcg.toml`: Adam 1e-4, batch 8
//!   at 240×320, the paper's loss) and DFNet with TransCG's recipe (`configs/dfnet_transcg.toml`),
//!   scored on the same validation images under TransCG's protocol, beside the figures the two
//!   papers publish on the real TransCG (docs/models/dfnet.md, docs/models/srnet_trans.md).
//! - `ablation`: the backbone variants M1–M5 of §4.3 without the attention mechanism (gated
//!   convs with spectral norm and the SAGAN block; `model.variant = "m1"` … `"m5"`, M4 =
//!   `"no-attention"`), M4 with it (SRNet-Trans), and with the global
//!   refinement ("Re", `model.refine`: the best weights' predictions refined with the raw depth
//!   by `fathom::data::refine`; DFNet gets that row too).
//!
//! Each run is about 10–15 minutes on 2 cores; `all` trains the seven networks once, the
//! comparison's first.
//! Results: docs/results/transparent_completion.md.

use fathom::data::Split;
use fathom::experiment::transcg_table::transcg_table;
use fathom::experiment::{evaluate_run, read_summary, run_completed, train_run, ExperimentConfig};
use fathom::train::OutputMode;

/// Keeps freed tensor buffers for reuse (see `fathom::tensor::memory`).
#[global_allocator]
static ALLOC: fathom::tensor::memory::CachingAllocator = fathom::tensor::memory::CachingAllocator;

/// SRNet-Trans's published figures on TransCG (its §4.4 text gives these three).
const PAPER_SRNET: &[(&str, f64)] = &[("rmse", 0.0138), ("abs_rel", 0.0155), ("mae", 0.0107)];
/// TransCG's published DFNet row (docs/models/dfnet.md).
const TRANSCG_DFNET: &[(&str, f64)] = &[
    ("rmse", 0.018),
    ("abs_rel", 0.026),
    ("mae", 0.013),
    ("delta_1.05", 0.8494),
    ("delta_1.10", 0.9657),
    ("delta1", 0.9985),
];

fn main() {
    fathom::tensor::threads::init();
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

/// A table row: its label and its metrics.
type Row = (String, Vec<(String, f64)>);

/// One network to train: a label, its config file and text, and extra `--set`s.
struct Job {
    label: &'static str,
    source: &'static str,
    config: &'static str,
    sets: &'static [&'static str],
    /// Also score the best weights with the refinement (`model.refine`), as a row of its own.
    refine_row: bool,
}

const SRNET: Job = Job {
    label: "SRNet-Trans",
    source: "configs/srnet_trans_transcg.toml",
    config: include_str!("../configs/srnet_trans_transcg.toml"),
    sets: &[],
    refine_row: true,
};
/// A backbone variant of the ablation (§4.3), without the attention mechanism.
const fn backbone(label: &'static str, sets: &'static [&'static str]) -> Job {
    Job {
        label,
        source: "configs/srnet_trans_transcg.toml",
        config: include_str!("../configs/srnet_trans_transcg.toml"),
        sets,
        refine_row: false,
    }
}
const M1: Job = backbone(
    "M1: stage 1 RGB, stage 2 sparse",
    &["model.variant=\"m1\"", "name=\"srnet_trans_m1\""],
);
const M2: Job = backbone(
    "M2: stage 1 RGB + sparse, stage 2 sparse",
    &["model.variant=\"m2\"", "name=\"srnet_trans_m2\""],
);
const M3: Job = backbone(
    "M3: stage 1 RGB, stage 2 sparse + D1",
    &["model.variant=\"m3\"", "name=\"srnet_trans_m3\""],
);
const M5: Job = backbone(
    "M5: M4 + guidance map",
    &["model.variant=\"m5\"", "name=\"srnet_trans_m5\""],
);
const SRNET_PLAIN: Job = Job {
    label: "M4: stage 1 RGB + sparse, stage 2 sparse + D1",
    source: "configs/srnet_trans_transcg.toml",
    config: include_str!("../configs/srnet_trans_transcg.toml"),
    sets: &[
        "model.variant=\"no-attention\"",
        "name=\"srnet_trans_no_attention\"",
    ],
    refine_row: false,
};
const DFNET: Job = Job {
    label: "DFNet",
    source: "configs/dfnet_transcg.toml",
    config: include_str!("../configs/dfnet_transcg.toml"),
    sets: &[],
    refine_row: true,
};

fn run() -> fathom::tensor::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut sets: Vec<String> = vec![];
    let (mut quick, mut table) = (false, "comparison".to_string());
    let (mut tables_only, mut resume) = (false, false);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--table" => table = it.next().cloned().unwrap_or_default(),
            "--data" => {
                let path = it.next().cloned().unwrap_or_default();
                sets.push("data.dataset=\"transcg\"".into());
                sets.push(format!("data.root=\"{path}\""));
            }
            "--epochs" => sets.push(format!(
                "train.epochs={}",
                it.next().cloned().unwrap_or_default()
            )),
            "--set" => sets.push(it.next().cloned().unwrap_or_default()),
            "--quick" => quick = true,
            "--tables-only" => tables_only = true,
            "--resume" => resume = true,
            other => {
                return Err(fathom::tensor::Error::invalid(
                    "train_srnet_trans",
                    format!("unknown argument {other:?}; use --table comparison|ablation|all, --data PATH, --epochs N, --set k=v, --quick, --tables-only, --resume"),
                ))
            }
        }
    }
    let comparison: &[&Job] = &[&SRNET, &DFNET];
    let ablation: &[&Job] = &[&M1, &M2, &M3, &SRNET_PLAIN, &M5, &SRNET];
    let tables: Vec<&[&Job]> = match table.as_str() {
        "comparison" => vec![comparison],
        "ablation" => vec![ablation],
        "all" => vec![comparison, ablation],
        other => {
            return Err(fathom::tensor::Error::invalid(
                "train_srnet_trans",
                format!("unknown --table {other:?}; use comparison, ablation or all"),
            ))
        }
    };
    if quick {
        let small = [
            "data.train_samples=16",
            "data.val_samples=4",
            "data.height=64",
            "data.width=80",
            "train.epochs=1",
            "train.val_every_epochs=0",
        ];
        sets.splice(0..0, small.iter().map(|s| s.to_string()));
    }
    // Each network once, in the order of the tables; its rows by label.
    let mut jobs: Vec<&Job> = vec![];
    for j in tables.iter().flat_map(|t| t.iter()) {
        if !jobs.iter().any(|k| k.label == j.label) {
            jobs.push(j);
        }
    }
    let mut results: Vec<(&str, Vec<Row>)> = vec![];
    for job in jobs {
        let mut rows = vec![];
        let mut all: Vec<String> = job.sets.iter().map(|s| s.to_string()).collect();
        all.extend(sets.iter().cloned());
        let mut cfg = ExperimentConfig::from_toml(job.config, job.source, &all)?;
        if quick {
            cfg.name.push_str("-quick");
        }
        let say = |m: &str| eprintln!("{m}");
        let (dir, metrics) = if tables_only {
            // The runs already trained: their best weights scored again on the validation split;
            // a network without a completed run is left out of the tables, with a line saying so.
            let dir = cfg.run_dir();
            if !read_summary(&dir).is_some_and(|s| run_completed(&s)) {
                eprintln!(
                    "{}: no completed run in {}; left out",
                    job.label,
                    dir.display()
                );
                continue;
            }
            let r = evaluate_run(&dir, Split::Val, &[], &[], &say)?;
            (dir, r.evaluation.named())
        } else {
            let s = train_run(&cfg, resume, OutputMode::Bars)?;
            println!(
                "\n{}: {} steps in {:.0} s; run folder {}\n",
                job.label,
                s.steps,
                s.seconds,
                s.dir.display()
            );
            (s.dir, s.metrics)
        };
        rows.push((format!("{} (fathom)", job.label), metrics));
        if job.refine_row {
            // The same best weights, each prediction refined with the raw depth (`model.refine`).
            let t = std::time::Instant::now();
            let r = evaluate_run(&dir, Split::Val, &["model.refine=true".into()], &[], &say)?;
            println!(
                "{} + Re: scored in {:.1} s (network and refinement)",
                job.label,
                t.elapsed().as_secs_f64()
            );
            rows.push((format!("{} + Re (fathom)", job.label), r.evaluation.named()));
        }
        results.push((job.label, rows));
    }
    for t in tables {
        let mut rows: Vec<Row> = t
            .iter()
            .flat_map(|j| {
                results
                    .iter()
                    .filter(|(l, _)| *l == j.label)
                    .flat_map(|(_, r)| r.clone())
            })
            .collect();
        if std::ptr::eq(t, comparison) {
            let published =
                |p: &[(&str, f64)]| p.iter().map(|(k, v)| (k.to_string(), *v)).collect();
            rows.push((
                "SRNet-Trans (paper, TransCG)".into(),
                published(PAPER_SRNET),
            ));
            rows.push((
                "DFNet (TransCG, published)".into(),
                published(TRANSCG_DFNET),
            ));
        }
        println!();
        print!("{}", transcg_table(&rows));
    }
    Ok(())
}
