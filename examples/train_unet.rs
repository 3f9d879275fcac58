//! The Dynamic U-Net thesis (seed 001) through the one trainer: fastai's U-Net on ResNet-34 or
//! ResNet-50 on KITTI-layout data. `cargo run --release --example train_unet -- --encoder
//! resnet34|resnet50 [--data PATH] [--epochs N] [--set key=value]… [--paper] [--quick]`.
//!
//! `--paper` runs `configs/unet_kitti_{resnet34,resnet50}.toml` as they are: the thesis's network
//! and augmentation at 224×224, batch 32 / 8, fastai's Adam and its final hyper-parameters (Table
//! 4.2): blocks of epochs at falling learning rates, each one `fit_one_cycle` (50 epochs for
//! ResNet-34, 20 for ResNet-50). The defaults keep the network and the recipe but shrink the
//! budget for 2 cores, the blocks in proportion: ResNet-34 on 96×320 crops of the synthetic
//! driving scenes (KITTI's aspect), 400 training images, batch 4, 8 epochs in blocks of 5 / 2 / 1;
//! ResNet-50 (13× the step time) on 64×224 crops, 200 images, 4 epochs in blocks of 2 / 1 / 1.
//! `--epochs N` trains one block of N epochs at the first block's 1e-3 instead of the three;
//! `--data PATH` trains on a real KITTI folder (raw/ and depth/).

use fathom::experiment::{metrics_table, train_run, ExperimentConfig};
use fathom::train::OutputMode;

/// Keeps freed tensor buffers for reuse (see `fathom::tensor::memory`).
#[global_allocator]
static ALLOC: fathom::tensor::memory::CachingAllocator = fathom::tensor::memory::CachingAllocator;

/// The reduced budget of the default ResNet-34 run (on top of the paper config).
const BUDGET_RESNET34: &[&str] = &[
    "data.render_height=192",
    "data.render_width=640",
    "data.height=96",
    "data.width=320",
    "data.train_samples=400",
    "data.val_samples=50",
    "train.batch_size=4",
    "train.epochs=8",
    "train.cycles=[{epochs=5,lr=1e-3},{epochs=2,lr=1e-5},{epochs=1,lr=1e-6}]",
];

/// The reduced budget of the default ResNet-50 run.
const BUDGET_RESNET50: &[&str] = &[
    "data.render_height=192",
    "data.render_width=640",
    "data.height=64",
    "data.width=224",
    "data.train_samples=200",
    "data.val_samples=50",
    "train.batch_size=4",
    "train.epochs=4",
    "train.cycles=[{epochs=2,lr=1e-3},{epochs=1,lr=1e-4},{epochs=1,lr=1e-6}]",
];

fn main() {
    fathom::tensor::threads::init();
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run() -> fathom::tensor::Result<()> {
    let bad = |m: String| fathom::tensor::Error::invalid("train_unet", m);
    let mut encoder = "resnet34".to_string();
    let mut data = String::new();
    let mut sets: Vec<String> = vec![];
    let (mut paper, mut quick) = (false, false);
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or_else(|| bad(format!("{a} needs a value")));
        match a.as_str() {
            "--encoder" => encoder = value()?,
            "--data" => data = value()?,
            "--epochs" => {
                let n = value()?;
                sets.push(format!("train.epochs={n}"));
                sets.push(format!("train.cycles=[{{epochs={n},lr=1e-3}}]"));
            }
            "--set" => sets.push(value()?),
            "--paper" => paper = true,
            "--quick" => quick = true,
            other => {
                return Err(bad(format!(
                    "unknown argument {other:?}; use --encoder resnet34|resnet50, --data PATH, --epochs N, --set k=v, --paper, --quick"
                )))
            }
        }
    }
    let (config, source, budget) = match encoder.as_str() {
        "resnet34" => (
            include_str!("../configs/unet_kitti_resnet34.toml"),
            "configs/unet_kitti_resnet34.toml",
            BUDGET_RESNET34,
        ),
        "resnet50" => (
            include_str!("../configs/unet_kitti_resnet50.toml"),
            "configs/unet_kitti_resnet50.toml",
            BUDGET_RESNET50,
        ),
        other => {
            return Err(bad(format!(
                "unknown encoder {other:?}; use resnet34 or resnet50"
            )))
        }
    };
    let mut all: Vec<String> = if paper {
        vec![]
    } else {
        budget.iter().map(|s| s.to_string()).collect()
    };
    if !data.is_empty() {
        all.push("data.dataset=\"kitti\"".into());
        all.push(format!("data.root=\"{data}\""));
    }
    if quick {
        all.extend(
            [
                "data.train_samples=16",
                "data.val_samples=4",
                "data.height=64",
                "data.width=64",
                "train.batch_size=2",
                "train.epochs=1",
                "train.cycles=[{epochs=1,lr=1e-3}]",
            ]
            .iter()
            .map(|s| s.to_string()),
        );
    }
    all.extend(sets);
    let mut cfg = ExperimentConfig::from_toml(config, source, &all)?;
    if quick {
        cfg.name.push_str("-quick");
    }
    let s = train_run(&cfg, false, OutputMode::Bars)?;
    println!(
        "\nU-Net {encoder} ({}×{}), {} steps in {:.0} s\n",
        cfg.data.height, cfg.data.width, s.steps, s.seconds
    );
    print!("{}", metrics_table(&s.metrics, &s.baseline));
    println!("\nrun folder {}", s.dir.display());
    Ok(())
}
