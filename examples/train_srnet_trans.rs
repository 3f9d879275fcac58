//! SRNet-Trans (seed 004) on the synthetic transparent tabletops, with the paper's comparison
//! and its attention ablation: `cargo run --release --example train_srnet_trans -- [--table
//! comparison|ablation|all] [--data PATH] [--epochs N] [--set key=value]… [--quick]`.
//!
//! - `comparison` (default): SRNet-Trans (`configs/srnet_trans_transcg.toml`: Adam 1e-4, batch 8
//!   at 240×320, the paper's loss) and DFNet with TransCG's recipe (`configs/dfnet_transcg.toml`),
//!   scored on the same validation images under TransCG's protocol, beside the figures the two
//!   papers publish on the real TransCG (docs/models/dfnet.md, docs/models/srnet_trans.md).
//! - `ablation`: SRNet-Trans with and without its attention mechanism (gated convs with
//!   spectral norm and the SAGAN block; `model.variant = "no-attention"`).
//!
//! Each run is about 12–15 minutes on 2 cores; `all` trains the three networks once.
//! Results: docs/results/transparent_completion.md.

use fathom::experiment::transcg_table::transcg_table;
use fathom::experiment::{train_run, ExperimentConfig};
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

/// One network to train: a label, its config file and text, and extra `--set`s.
struct Job {
    label: &'static str,
    source: &'static str,
    config: &'static str,
    sets: &'static [&'static str],
}

const SRNET: Job = Job {
    label: "SRNet-Trans",
    source: "configs/srnet_trans_transcg.toml",
    config: include_str!("../configs/srnet_trans_transcg.toml"),
    sets: &[],
};
const SRNET_PLAIN: Job = Job {
    label: "SRNet-Trans without attention",
    source: "configs/srnet_trans_transcg.toml",
    config: include_str!("../configs/srnet_trans_transcg.toml"),
    sets: &[
        "model.variant=\"no-attention\"",
        "name=\"srnet_trans_no_attention\"",
    ],
};
const DFNET: Job = Job {
    label: "DFNet",
    source: "configs/dfnet_transcg.toml",
    config: include_str!("../configs/dfnet_transcg.toml"),
    sets: &[],
};

fn run() -> fathom::tensor::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut sets: Vec<String> = vec![];
    let (mut quick, mut table) = (false, "comparison".to_string());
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
            other => {
                return Err(fathom::tensor::Error::invalid(
                    "train_srnet_trans",
                    format!("unknown argument {other:?}; use --table comparison|ablation|all, --data PATH, --epochs N, --set k=v, --quick"),
                ))
            }
        }
    }
    let jobs: Vec<&Job> = match table.as_str() {
        "comparison" => vec![&SRNET, &DFNET],
        "ablation" => vec![&SRNET_PLAIN, &SRNET],
        "all" => vec![&SRNET_PLAIN, &SRNET, &DFNET],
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
    let mut rows = vec![];
    for job in jobs {
        let mut all: Vec<String> = job.sets.iter().map(|s| s.to_string()).collect();
        all.extend(sets.iter().cloned());
        let mut cfg = ExperimentConfig::from_toml(job.config, job.source, &all)?;
        if quick {
            cfg.name.push_str("-quick");
        }
        let s = train_run(&cfg, false, OutputMode::Bars)?;
        println!(
            "\n{}: {} steps in {:.0} s; run folder {}\n",
            job.label,
            s.steps,
            s.seconds,
            s.dir.display()
        );
        rows.push((format!("{} (fathom)", job.label), s.metrics));
    }
    if table != "ablation" {
        let published = |p: &[(&str, f64)]| p.iter().map(|(k, v)| (k.to_string(), *v)).collect();
        rows.push((
            "SRNet-Trans (paper, TransCG)".into(),
            published(PAPER_SRNET),
        ));
        rows.push((
            "DFNet (TransCG, published)".into(),
            published(TRANSCG_DFNET),
        ));
    }
    print!("{}", transcg_table(&rows));
    Ok(())
}
