//! DFNet, TransCG's depth-completion baseline (seed 004's comparison row), trained with
//! TransCG's recipe through the one trainer: `cargo run --release --example train_dfnet --
//! [--data PATH] [--epochs N] [--set key=value]… [--quick]`.
//!
//! Runs `configs/dfnet_transcg.toml` (the synthetic transparent tabletops at TransCG's 240×320,
//! AdamW 1e-3, multi-step γ 0.2, masked MSE + 0.001·normal loss; about 15 minutes on 2 cores) and
//! prints the validation metrics in TransCG's table layout beside TransCG's published DFNet row
//! (docs/models/dfnet.md). `--data PATH` trains on a TransCG folder instead.

use fathom::experiment::transcg_table::transcg_table;
use fathom::experiment::{train_run, ExperimentConfig};
use fathom::train::OutputMode;

/// Keeps freed tensor buffers for reuse (see `fathom::tensor::memory`).
#[global_allocator]
static ALLOC: fathom::tensor::memory::CachingAllocator = fathom::tensor::memory::CachingAllocator;

/// TransCG's published DFNet row (its released checkpoint on TransCG; docs/models/dfnet.md).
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

fn run() -> fathom::tensor::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let sets = common_sets(&args, "train_dfnet")?;
    let mut cfg = ExperimentConfig::from_toml(
        include_str!("../configs/dfnet_transcg.toml"),
        "configs/dfnet_transcg.toml",
        &sets.sets,
    )?;
    if sets.quick {
        cfg.name.push_str("-quick");
    }
    let s = train_run(&cfg, false, OutputMode::Bars)?;
    println!(
        "\ndfnet on {} ({}×{}), {} steps in {:.0} s; run folder {}\n",
        cfg.data.dataset,
        cfg.data.height,
        cfg.data.width,
        s.steps,
        s.seconds,
        s.dir.display()
    );
    let published = TRANSCG_DFNET
        .iter()
        .map(|(k, v)| (k.to_string(), *v))
        .collect();
    print!(
        "{}",
        transcg_table(&[
            ("DFNet (fathom)".to_string(), s.metrics),
            ("DFNet (TransCG, published)".to_string(), published),
        ])
    );
    Ok(())
}

/// The command line's `--set`s (with `--data`, `--epochs` and `--quick` turned into them).
struct Sets {
    sets: Vec<String>,
    quick: bool,
}

fn common_sets(args: &[String], example: &'static str) -> fathom::tensor::Result<Sets> {
    let mut sets: Vec<String> = vec![];
    let mut quick = false;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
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
                    example,
                    format!(
                    "unknown argument {other:?}; use --data PATH, --epochs N, --set k=v, --quick"
                ),
                ))
            }
        }
    }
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
    Ok(Sets { sets, quick })
}
