//! Seed 002 (depth from aerial RGB on AirSim data) through the one trainer: Pix2Pix, CycleGAN,
//! Eigen's multi-scale network and the style-transfer CNN, scored by the paper's AE, MSE and
//! RMSLE on 8-bit depth images (eqs. 14–16, `fathom::experiment::uav_eval`).
//!
//! ```text
//! cargo run --release --example uav_depth -- --network pix2pix|cyclegan|multiscale|style-transfer
//! cargo run --release --example uav_depth -- --table 1|2|3 [--quick]
//! ```
//!
//! `--network` trains one network (the two-stage ones both stages: coarse then fine; the
//! auto-encoder then the transfer network) and prints its scores; `--table N` trains every row
//! of the paper's Table N and writes it, the paper's numbers beside ours and the budget stated,
//! into `docs/results/uav_depth.md` (each table its own section, the others kept). Table 1: the
//! four networks (the multi-scale one with the difference loss, as the paper's final choice);
//! Table 2: CycleGAN's cycle-weight sweep; Table 3: the multi-scale network with the
//! log-difference and the difference loss. The budget (`BUDGET` and each network's epochs) is
//! the 2-core one of the results document; `--quick` shrinks everything to a smoke run (its
//! tables go to `runs/uav_depth_quick.md` instead), `--data PATH` trains on an AirSim folder,
//! `--set key=value` overrides any configuration key of every run.

use std::path::Path;

use fathom::autograd::no_grad;
use fathom::data::Split;
use fathom::experiment::data::build_val;
use fathom::experiment::uav_eval::{UavAccumulator, UavScores};
use fathom::experiment::zoo::{build_task, load_weights};
use fathom::experiment::{train_run, ExperimentConfig};
use fathom::tensor::{Error, Result};
use fathom::train::{evaluate_each, OutputMode, RunDir};

/// Keeps freed tensor buffers for reuse (see `fathom::tensor::memory`).
#[global_allocator]
static ALLOC: fathom::tensor::memory::CachingAllocator = fathom::tensor::memory::CachingAllocator;

/// What every run shares: 250 synthetic aerial scenes at 128×128 written in the AirSim layout (up
/// to 200 m), which the AirSim loader splits 70 / 20 / 10 % into training, validation and test
/// scenes; no augmentation beyond the resize; validation at the end of each epoch.
const BUDGET: &[&str] = &[
    "data.dataset=\"synthetic\"",
    "data.kind=\"aerial\"",
    "data.height=128",
    "data.width=128",
    "data.train_samples=200",
    "data.val_samples=50",
    "data.augment=\"none\"",
];

/// Table 2's seven CycleGAN runs at a quarter of the pixels (on top of [`BUDGET`]).
const SWEEP: &[&str] = &["data.height=64", "data.width=64"];

/// The smoke-run budget of `--quick` (on top of [`BUDGET`]).
const QUICK: &[&str] = &[
    "data.train_samples=10",
    "data.val_samples=4",
    "data.height=64",
    "data.width=64",
];

/// Pix2Pix's and CycleGAN's original recipe: batch 1, Adam 2e-4 (β1 0.5, inside the tasks), the
/// rate constant for half the epochs, then falling linearly to zero.
fn gan_recipe(epochs: usize) -> Vec<String> {
    vec![
        "train.batch_size=1".into(),
        "train.lr=2e-4".into(),
        "train.schedule=\"linear_decay\"".into(),
        format!("train.epochs={epochs}"),
        format!("train.decay_epochs={}", epochs / 2),
    ]
}

/// Epochs of each network's stages at the default budget (see docs/results/uav_depth.md).
struct Epochs {
    gan: usize,
    cyclegan: usize,
    /// CycleGAN in Table 2's sweep.
    sweep: usize,
    multiscale: (usize, usize),
    style_transfer: (usize, usize),
}

const EPOCHS: Epochs = Epochs {
    gan: 12,
    cyclegan: 3,
    sweep: 2,
    multiscale: (15, 15),
    style_transfer: (15, 15),
};

const QUICK_EPOCHS: Epochs = Epochs {
    gan: 1,
    cyclegan: 1,
    sweep: 1,
    multiscale: (1, 1),
    style_transfer: (1, 1),
};

/// One trained row: its scores and what it cost.
struct Row {
    label: String,
    scores: UavScores,
    steps: u64,
    seconds: f64,
}

/// The settings every run of this invocation shares.
struct Common {
    sets: Vec<String>,
    epochs: Epochs,
    quick: bool,
}

impl Common {
    /// A configuration named `name` from [`BUDGET`], `extra`, then the user's `--set`s.
    fn config(&self, name: &str, extra: &[String]) -> Result<ExperimentConfig> {
        let mut all: Vec<String> = BUDGET.iter().map(|s| s.to_string()).collect();
        if self.quick {
            all.extend(QUICK.iter().map(|s| s.to_string()));
        }
        all.push(format!(
            "name=\"uav-{name}{}\"",
            if self.quick { "-quick" } else { "" }
        ));
        all.extend(extra.iter().cloned());
        all.extend(self.sets.iter().cloned());
        ExperimentConfig::load(None, &all)
    }

    /// Trains one configuration; its best weights' scores on the test split.
    fn train(&self, label: &str, name: &str, extra: &[String]) -> Result<(Row, String)> {
        let cfg = self.config(name, extra)?;
        eprintln!("\n== {label}: {} ({name})", cfg.model.name);
        let s = train_run(&cfg, false, OutputMode::Bars)?;
        let weights = RunDir::open(&s.dir)?.best_weights();
        let scores = score(&cfg, &weights)?;
        let row = Row {
            label: label.to_string(),
            scores,
            steps: s.steps,
            seconds: s.seconds,
        };
        Ok((row, weights.to_string_lossy().into_owned()))
    }

    /// Both stages of a two-stage network, `first` then `second` with the first's weights under
    /// `key`; the row is the second's, its cost both stages'.
    fn two_stages(
        &self,
        label: &str,
        name: &str,
        first: Vec<String>,
        second: Vec<String>,
        key: &str,
    ) -> Result<Row> {
        let (a, weights) = self.train(
            &format!("{label}, first stage"),
            &format!("{name}-1"),
            &first,
        )?;
        let mut second = second;
        second.push(format!("{key}=\"{weights}\""));
        let (mut b, _) = self.train(label, &format!("{name}-2"), &second)?;
        b.steps += a.steps;
        b.seconds += a.seconds;
        Ok(b)
    }

    fn pix2pix(&self) -> Result<Row> {
        let mut extra = gan_recipe(self.epochs.gan);
        extra.push("model.name=\"pix2pix\"".into());
        Ok(self.train("Pix2Pix", "pix2pix", &extra)?.0)
    }

    /// CycleGAN at cycle weights λ_A / λ_B; `sweep`: at Table 2's smaller budget ([`SWEEP`]).
    fn cyclegan(&self, lambda_a: f64, lambda_b: f64, sweep: bool) -> Result<Row> {
        let epochs = if sweep {
            self.epochs.sweep
        } else {
            self.epochs.cyclegan
        };
        let mut extra = gan_recipe(epochs);
        if sweep {
            extra.extend(SWEEP.iter().map(|s| s.to_string()));
        }
        extra.push("model.name=\"cyclegan\"".into());
        extra.push(format!("model.lambda_a={lambda_a:?}"));
        extra.push(format!("model.lambda_b={lambda_b:?}"));
        let sweep_tag = if sweep { "sweep-" } else { "" };
        let name = format!("cyclegan-{sweep_tag}{lambda_a}-{lambda_b}");
        Ok(self
            .train(&format!("CycleGAN {lambda_a}/{lambda_b}"), &name, &extra)?
            .0)
    }

    /// Coarse then fine, with the log-difference loss or (`difference`) the difference one.
    fn multiscale(&self, difference: bool) -> Result<Row> {
        let suffix = if difference { "-difference" } else { "" };
        let stage = |variant: &str, epochs: usize| {
            vec![
                "model.name=\"multiscale\"".to_string(),
                format!("model.variant=\"{variant}{suffix}\""),
                "train.batch_size=8".into(),
                "train.lr=1e-4".into(),
                format!("train.epochs={epochs}"),
            ]
        };
        let (e1, e2) = self.epochs.multiscale;
        let label = if difference {
            "Multi-Scale Deep Network (difference)"
        } else {
            "Multi-Scale Deep Network (log-difference)"
        };
        let name = format!("multiscale{suffix}");
        self.two_stages(
            label,
            &name,
            stage("coarse", e1),
            stage("fine", e2),
            "model.weights",
        )
    }

    /// The auto-encoder, then the transfer network from it: Adam 1e-3, mini-batches of five.
    fn style_transfer(&self) -> Result<Row> {
        let stage = |variant: &str, epochs: usize| {
            vec![
                "model.name=\"style-transfer\"".to_string(),
                format!("model.variant=\"{variant}\""),
                "train.batch_size=5".into(),
                "train.lr=1e-3".into(),
                format!("train.epochs={epochs}"),
            ]
        };
        let (e1, e2) = self.epochs.style_transfer;
        self.two_stages(
            "Style Transfer CNN",
            "style-transfer",
            stage("autoencoder", e1),
            stage("transfer", e2),
            "model.teacher",
        )
    }
}

/// Eqs. 14–16 of `weights` as `cfg`'s model over `cfg`'s test split.
fn score(cfg: &ExperimentConfig, weights: &Path) -> Result<UavScores> {
    let (loader, info) = build_val(cfg, Split::Test, &|m| eprintln!("{m}"))?;
    let task = build_task(cfg, &info)?;
    load_weights(task.module(), &weights.to_string_lossy(), &cfg.model.name)?;
    let max_depth = info.model_max_depth(cfg.model.max_depth)?;
    let mut acc = UavAccumulator::new(max_depth)?;
    no_grad(|| {
        evaluate_each(
            task.as_ref(),
            &loader,
            std::slice::from_ref(&info.eval),
            &mut |batch, pred| acc.add(pred, &batch.depth, &batch.mask),
        )
    })?;
    acc.finish()
}

/// The paper's rows of each table: label, AE, MSE, RMSLE.
const PAPER_TABLE_1: [(&str, f64, f64, f64); 4] = [
    ("Pix2Pix", 15.7, 676.5, 0.357),
    ("CycleGAN", 22.6, 1165.7, 0.348),
    ("Multi-Scale Deep Network", 15.9, 659.9, 0.399),
    ("Style Transfer CNN", 22.4, 1080.5, 0.434),
];

/// Table 2: (λ_A, λ_B), AE, MSE, RMSLE.
const PAPER_TABLE_2: [((f64, f64), f64, f64, f64); 7] = [
    ((1.0, 1.0), 37.6, 2219.6, 0.484),
    ((5.0, 5.0), 23.7, 1310.4, 0.489),
    ((10.0, 10.0), 22.6, 1165.7, 0.348),
    ((20.0, 20.0), 23.9, 1315.7, 0.450),
    ((5.0, 10.0), 24.4, 1367.5, 0.450),
    ((1.0, 5.0), 28.1, 1660.6, 0.479),
    ((5.0, 1.0), 26.8, 1301.3, 0.450),
];

/// Table 3: loss, AE, MSE, RMSLE.
const PAPER_TABLE_3: [(&str, f64, f64, f64); 2] = [
    ("Logarithmic Difference", 42.2, 3246.7, 0.632),
    ("Difference", 15.9, 659.9, 0.399),
];

/// A paper row's (AE, MSE, RMSLE).
type PaperScores = (f64, f64, f64);

/// A markdown table of `rows` beside the paper's scores.
fn table(rows: &[Row], paper: &[PaperScores]) -> String {
    let mut s = String::from(
        "| network | AE | MSE | RMSLE | paper AE | paper MSE | paper RMSLE | steps | minutes |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for (r, p) in rows.iter().zip(paper) {
        s += &format!(
            "| {} | {:.1} | {:.1} | {:.3} | {} | {} | {} | {} | {:.1} |\n",
            r.label,
            r.scores.ae,
            r.scores.mse,
            r.scores.rmsle,
            p.0,
            p.1,
            p.2,
            r.steps,
            r.seconds / 60.0
        );
    }
    s
}

/// Which network of `rows` has the lowest score by `key`.
fn best(rows: &[Row], key: fn(&UavScores) -> f64) -> &str {
    rows.iter()
        .min_by(|a, b| key(&a.scores).total_cmp(&key(&b.scores)))
        .map(|r| r.label.as_str())
        .unwrap_or("none")
}

/// Replaces (or appends) the section between `<!-- table N -->` markers of `path`.
fn write_section(path: &Path, n: u32, body: &str) -> Result<()> {
    let io = |e: std::io::Error| Error::invalid("uav_depth", format!("{}: {e}", path.display()));
    let old = std::fs::read_to_string(path).unwrap_or_else(|_| {
        "# Seed 002: depth from aerial RGB (AirSim layout)\n\nWritten by `cargo run --release --example uav_depth -- --table N`; see docs/models/gan_nets.md, docs/models/multiscale.md and docs/models/style_transfer.md for the networks and `src/experiment/uav_eval.rs` for the metrics' 8-bit encoding.\n".into()
    });
    let (open, close) = (
        format!("<!-- table {n} -->"),
        format!("<!-- /table {n} -->"),
    );
    let section = format!("{open}\n{body}{close}\n");
    let new = match (old.find(&open), old.find(&close)) {
        (Some(a), Some(b)) if b > a => {
            format!(
                "{}{section}{}",
                &old[..a],
                old[b + close.len()..].trim_start_matches('\n')
            )
        }
        _ => format!(
            "{}\n{section}",
            old.trim_end_matches('\n').to_string() + "\n"
        ),
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    std::fs::write(path, new).map_err(io)
}

fn budget_line(c: &Common, n: u32) -> String {
    let e = &c.epochs;
    if n == 2 {
        return format!(
            "Budget: {}{}, then {}; CycleGAN {} epochs each (batch 1, the rate decaying over the second half). The 250 generated scenes are split 70/20/10 by the AirSim loader; scores on the test scenes, every pixel pooled.\n\n",
            BUDGET.join(", "),
            if c.quick { format!(", {}", QUICK.join(", ")) } else { String::new() },
            SWEEP.join(", "),
            e.sweep
        );
    }
    format!(
        "Budget: {}{}; Pix2Pix {} epochs, CycleGAN {} epochs (batch 1, the rate decaying over the second half); multi-scale {} + {} epochs (coarse, fine; batch 8, Adam 1e-4); style transfer {} + {} epochs (auto-encoder, transfer; batch 5, Adam 1e-3). The 250 generated scenes are split 70/20/10 by the AirSim loader; scores on the test scenes (never seen in training or model selection), every pixel pooled.\n\n",
        BUDGET.join(", "),
        if c.quick { format!(", {}", QUICK.join(", ")) } else { String::new() },
        e.gan, e.cyclegan, e.multiscale.0, e.multiscale.1, e.style_transfer.0, e.style_transfer.1
    )
}

fn run_table(c: &Common, n: u32, out: &Path) -> Result<()> {
    let (title, rows, paper): (&str, Vec<Row>, Vec<PaperScores>) = match n {
        1 => (
            "Table 1: the four networks",
            vec![
                c.pix2pix()?,
                c.cyclegan(10.0, 10.0, false)?,
                c.multiscale(true)?,
                c.style_transfer()?,
            ],
            PAPER_TABLE_1.iter().map(|r| (r.1, r.2, r.3)).collect(),
        ),
        2 => {
            let mut rows = vec![];
            for ((a, b), ..) in PAPER_TABLE_2 {
                rows.push(c.cyclegan(a, b, true)?);
            }
            (
                "Table 2: CycleGAN's cycle weights λ_A / λ_B",
                rows,
                PAPER_TABLE_2.iter().map(|r| (r.1, r.2, r.3)).collect(),
            )
        }
        3 => {
            let mut rows = vec![c.multiscale(false)?, c.multiscale(true)?];
            for (r, (label, ..)) in rows.iter_mut().zip(PAPER_TABLE_3) {
                r.label = label.to_string();
            }
            (
                "Table 3: the multi-scale network's loss",
                rows,
                PAPER_TABLE_3.iter().map(|r| (r.1, r.2, r.3)).collect(),
            )
        }
        other => {
            return Err(Error::invalid(
                "uav_depth",
                format!("no table {other}; use 1, 2 or 3"),
            ))
        }
    };
    let mut body = format!("## {title}\n\n{}", budget_line(c, n));
    body += &table(&rows, &paper);
    body += &format!(
        "\nLowest AE: {}; lowest MSE: {}; lowest RMSLE: {}.\n\n",
        best(&rows, |s| s.ae),
        best(&rows, |s| s.mse),
        best(&rows, |s| s.rmsle)
    );
    println!("{body}");
    write_section(out, n, &body)?;
    println!("written to {}", out.display());
    Ok(())
}

fn main() {
    fathom::tensor::threads::init();
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let bad = |m: String| Error::invalid("uav_depth", m);
    let (mut network, mut tables) = (None::<String>, vec![]);
    let mut common = Common {
        sets: vec![],
        epochs: EPOCHS,
        quick: false,
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or_else(|| bad(format!("{a} needs a value")));
        match a.as_str() {
            "--network" => network = Some(value()?),
            "--table" => {
                let v = value()?;
                tables.push(v.parse::<u32>().map_err(|_| bad(format!("--table {v:?}: use 1, 2 or 3")))?);
            }
            "--data" => {
                let root = value()?;
                common.sets.push("data.dataset=\"airsim\"".into());
                common.sets.push(format!("data.root=\"{root}\""));
            }
            "--set" => common.sets.push(value()?),
            "--quick" => {
                common.quick = true;
                common.epochs = QUICK_EPOCHS;
            }
            other => {
                return Err(bad(format!(
                    "unknown argument {other:?}; use --network pix2pix|cyclegan|multiscale|style-transfer, --table 1|2|3, --quick, --data PATH, --set k=v"
                )))
            }
        }
    }
    if network.is_none() && tables.is_empty() {
        return Err(bad("say what to train: --network NAME or --table N".into()));
    }
    if let Some(net) = network {
        let row = match net.as_str() {
            "pix2pix" => common.pix2pix()?,
            "cyclegan" => common.cyclegan(10.0, 10.0, false)?,
            "multiscale" => common.multiscale(true)?,
            "style-transfer" => common.style_transfer()?,
            other => {
                return Err(bad(format!(
                    "unknown network {other:?}; use pix2pix, cyclegan, multiscale or style-transfer"
                )))
            }
        };
        println!(
            "\n{}: AE {:.1}, MSE {:.1}, RMSLE {:.3} over {} pixels ({} steps, {:.1} min)",
            row.label,
            row.scores.ae,
            row.scores.mse,
            row.scores.rmsle,
            row.scores.pixels,
            row.steps,
            row.seconds / 60.0
        );
    }
    let out = if common.quick {
        Path::new("runs/uav_depth_quick.md").to_path_buf()
    } else {
        Path::new("docs/results/uav_depth.md").to_path_buf()
    };
    for n in tables {
        run_table(&common, n, &out)?;
    }
    Ok(())
}
