//! FastDepth (seed 003) training, indoor (NYU layout) or outdoor (KITTI layout), through the one
//! trainer: `cargo run --release --example train_fastdepth -- --data indoor|outdoor|PATH
//! [--epochs N] [--set key=value]… [--quick]`.
//!
//! `--paper` runs `configs/fastdepth_{nyu,kitti}.toml` as they are: the seed's recipe (Adam, lr 1e-4,
//! batch 64, 500 epochs) with the original augmentation pipelines at 224×224 / 224×896. The defaults replace
//! that with a short-budget recipe so both runs finish in under 45 minutes on 2 cores (about 8
//! minutes each here): smaller images and data set, batch 8, and a one-cycle schedule peaking at
//! 1e-3 — the seed's constant 1e-4 at batch 64 makes only ~15 updates per epoch of 1,000 images,
//! far too few in that time (see docs/results/fastdepth.md).
//! `--data PATH` trains on a real dataset folder (NYU DenseDepth layout for indoor, KITTI for
//! outdoor; pick with `--outdoor`).
//!
//! `--model midas-small` trains seed 003's comparison, MiDaS v2.1 small, with MiDaS's
//! scale-and-shift-invariant loss instead (scored after per-image scale-and-shift alignment).
//! `--table 2` regenerates the seed's Table 2 on the outdoor scenes: FastDepth and MiDaS small,
//! each trained with the outdoor budget at the seed's validation size 192×640 and scored on the
//! same validation images (docs/results/fastdepth.md).

use fathom::experiment::{metrics_table, train_run, ExperimentConfig};
use fathom::train::{FitStatus, OutputMode};

/// Keeps freed tensor buffers for reuse (see `fathom::tensor::memory`).
#[global_allocator]
static ALLOC: fathom::tensor::memory::CachingAllocator = fathom::tensor::memory::CachingAllocator;

/// The reduced budget of the default runs (on top of the paper config).
const INDOOR_BUDGET: &[&str] = &[
    "data.render_height=240",
    "data.render_width=320",
    "data.augment=\"basic\"",
    "data.height=128",
    "data.width=160",
    "data.train_samples=1000",
    "data.val_samples=100",
    "train.epochs=6",
    "train.batch_size=8",
    "train.lr=1e-3",
    "train.schedule=\"one_cycle\"",
];
const OUTDOOR_BUDGET: &[&str] = &[
    "data.render_height=192",
    "data.render_width=640",
    "data.augment=\"basic\"",
    "data.height=96",
    "data.width=320",
    "data.train_samples=600",
    "data.val_samples=80",
    "train.epochs=6",
    "train.batch_size=8",
    "train.lr=1e-3",
    "train.schedule=\"one_cycle\"",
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
    let mut data = "indoor".to_string();
    let mut sets: Vec<String> = vec![];
    let (mut paper, mut quick, mut outdoor_real, mut table2) = (false, false, false, false);
    let mut model = "fastdepth".to_string();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--data" => data = it.next().cloned().unwrap_or_default(),
            "--epochs" => sets.push(format!("train.epochs={}", it.next().cloned().unwrap_or_default())),
            "--set" => sets.push(it.next().cloned().unwrap_or_default()),
            "--paper" => paper = true,
            "--quick" => quick = true,
            "--outdoor" => outdoor_real = true,
            "--model" => model = it.next().cloned().unwrap_or_default(),
            "--table" if it.next().map(String::as_str) == Some("2") => table2 = true,
            other => {
                return Err(fathom::tensor::Error::invalid(
                    "train_fastdepth",
                    format!("unknown argument {other:?}; use --data indoor|outdoor|PATH, --epochs N, --set k=v, --paper, --quick, --outdoor, --model fastdepth|midas-small, --table 2"),
                ))
            }
        }
    }
    if table2 {
        return table_2(&data, quick, &sets);
    }
    if model != "fastdepth" {
        sets.insert(0, format!("model.name=\"{model}\""));
        sets.insert(
            1,
            format!(
                "name=\"{}_{}\"",
                model.replace('-', "_"),
                if data == "indoor" { "nyu" } else { "kitti" }
            ),
        );
    }
    let outdoor = data == "outdoor" || outdoor_real;
    let (config, budget) = if outdoor {
        (
            include_str!("../configs/fastdepth_kitti.toml"),
            OUTDOOR_BUDGET,
        )
    } else {
        (include_str!("../configs/fastdepth_nyu.toml"), INDOOR_BUDGET)
    };
    let mut all: Vec<String> = if paper {
        vec![]
    } else {
        budget.iter().map(|s| s.to_string()).collect()
    };
    if data != "indoor" && data != "outdoor" {
        all.push(format!(
            "data.dataset=\"{}\"",
            if outdoor { "kitti" } else { "nyu" }
        ));
        all.push(format!("data.root=\"{data}\""));
    }
    if quick {
        all.extend(
            [
                "data.train_samples=32",
                "data.val_samples=8",
                "data.height=64",
                "data.width=96",
                "train.epochs=1",
            ]
            .iter()
            .map(|s| s.to_string()),
        );
    }
    all.extend(sets);
    let source = if outdoor {
        "configs/fastdepth_kitti.toml"
    } else {
        "configs/fastdepth_nyu.toml"
    };
    let mut cfg = ExperimentConfig::from_toml(config, source, &all)?;
    if quick {
        cfg.name.push_str("-quick");
    }
    let s = train_run(&cfg, false, OutputMode::Bars)?;
    println!(
        "\n{} {} ({}×{}), {} steps in {:.0} s\n",
        cfg.model.name,
        if outdoor { "outdoor" } else { "indoor" },
        cfg.data.height,
        cfg.data.width,
        s.steps,
        s.seconds
    );
    print!("{}", metrics_table(&s.metrics, &s.baseline));
    let d1 = s
        .metrics
        .iter()
        .find(|(k, _)| k == "delta1")
        .map(|(_, v)| *v)
        .unwrap_or(f64::NAN);
    println!(
        "\n\"accuracy\" (δ1 < 1.25) as the seed reports it: {:.1} %  | run folder {}",
        d1 * 100.0,
        s.dir.display()
    );
    Ok(())
}

/// Seed 003's Table 2 on the outdoor scenes: FastDepth (metric, L1) and MiDaS v2.1 small
/// (relative, SSI loss, aligned per image when scored), both trained with the outdoor budget at
/// 192×640 — the seed's validation size — rendered at that size, and scored on the same
/// validation images under the KITTI protocol (80 m cap, no crop on synthetic scenes).
fn table_2(data: &str, quick: bool, sets: &[String]) -> fathom::tensor::Result<()> {
    let mut rows = vec![];
    for model in ["fastdepth", "midas-small"] {
        let mut all: Vec<String> = OUTDOOR_BUDGET.iter().map(|s| s.to_string()).collect();
        all.extend(
            [
                "data.height=192",
                "data.width=640",
                &format!("model.name=\"{model}\""),
                &format!("name=\"table2_{}\"", model.replace('-', "_")),
            ]
            .iter()
            .map(|s| s.to_string()),
        );
        if data != "outdoor" && data != "indoor" {
            all.push("data.dataset=\"kitti\"".into());
            all.push(format!("data.root=\"{data}\""));
        }
        if quick {
            all.extend(
                [
                    "data.train_samples=16",
                    "data.val_samples=4",
                    "train.epochs=1",
                ]
                .iter()
                .map(|s| s.to_string()),
            );
        }
        all.extend(sets.iter().cloned());
        let mut cfg = ExperimentConfig::from_toml(
            include_str!("../configs/fastdepth_kitti.toml"),
            "configs/fastdepth_kitti.toml",
            &all,
        )?;
        if quick {
            cfg.name.push_str("-quick");
        }
        let s = train_run(&cfg, false, OutputMode::Bars)?;
        if s.status == FitStatus::Interrupted {
            return Err(fathom::tensor::Error::invalid(
                "train_fastdepth",
                format!(
                    "{model} interrupted; resume it with: fathom train --resume {}",
                    s.dir.display()
                ),
            ));
        }
        rows.push((model, s));
    }
    println!(
        "\nSeed 003 Table 2 on the outdoor scenes at 192×640 (KITTI protocol, per-image means)\n"
    );
    println!("| model | steps | train s | RMSE (m) | abs rel | δ1 (\"accuracy\") | δ2 | δ3 |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    let get = |m: &[(String, f64)], k: &str| {
        m.iter()
            .find(|(n, _)| n == k)
            .map(|(_, v)| *v)
            .unwrap_or(f64::NAN)
    };
    for (model, s) in &rows {
        let m = &s.metrics;
        println!(
            "| {model} | {} | {:.0} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
            s.steps,
            s.seconds,
            get(m, "rmse"),
            get(m, "abs_rel"),
            get(m, "delta1"),
            get(m, "delta2"),
            get(m, "delta3")
        );
    }
    let b = &rows[0].1.baseline;
    println!(
        "| constant depth ({:.1} m) | | | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
        rows[0].1.baseline_depth,
        get(b, "rmse"),
        get(b, "abs_rel"),
        get(b, "delta1"),
        get(b, "delta2"),
        get(b, "delta3")
    );
    for (model, s) in &rows {
        println!("run folder of {model}: {}", s.dir.display());
    }
    Ok(())
}
