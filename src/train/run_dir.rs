//! A run's folder: resolved config, `metrics.csv`, `log.txt`, the plot, prediction panels and
//! checkpoints. Everything a run writes goes through here.
//!
//! ```text
//! runs/<name>/
//!   config.toml              the resolved configuration (what `--resume` reads back)
//!   metrics.csv              one row per log interval (kind=step) and per validation (kind=val)
//!   log.txt                  human-readable log
//!   plot.png                 training loss and validation metric curves, redrawn as the run goes
//!   panels/val_<step>.png    RGB | prediction | ground truth | error on fixed validation images
//!   checkpoints/last.safetensors   resumable state (weights, optimizer, RNGs, position)
//!   checkpoints/best.safetensors   weights of the best validation so far
//!   checkpoints/trainer.json       best metric, patience counter, skipped batches
//!   summary.json             final metrics (written at the end)
//! ```

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

use fathom_tensor::{Error, Result};

/// The header line of `metrics.csv`.
const CSV_HEADER: &str = "kind,epoch,step,lr,values\n";

/// One row of `metrics.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct MetricRow {
    /// `step` (training loss interval) or `val` (a validation).
    pub kind: String,
    /// Epoch (0-based) the row belongs to.
    pub epoch: u64,
    /// Optimizer steps done.
    pub step: u64,
    /// Learning rate of the first parameter group.
    pub lr: f64,
    /// Named values (`loss`, loss parts, or validation metrics).
    pub values: Vec<(String, f64)>,
}

/// The folder of one run.
#[derive(Clone, Debug)]
pub struct RunDir {
    root: PathBuf,
}

fn io_err(path: &Path, what: &str, e: std::io::Error) -> Error {
    Error::invalid("run", format!("{}: {what}: {e}", path.display()))
}

impl RunDir {
    /// Creates (or reopens) the run folder and its sub-folders.
    pub fn create(root: impl AsRef<Path>) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        for d in [root.clone(), root.join("checkpoints"), root.join("panels")] {
            std::fs::create_dir_all(&d).map_err(|e| io_err(&d, "cannot create folder", e))?;
        }
        Ok(RunDir { root })
    }

    /// Opens an existing run folder (for `--resume` and `eval --run`), which must hold `config.toml`.
    pub fn open(root: impl AsRef<Path>) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        if !root.join("config.toml").is_file() {
            return Err(Error::invalid(
                "run",
                format!("{}: not a run folder (no config.toml)", root.display()),
            ));
        }
        Ok(RunDir { root })
    }

    /// The folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `config.toml`.
    pub fn config_path(&self) -> PathBuf {
        self.root.join("config.toml")
    }

    /// The resumable checkpoint.
    pub fn last_checkpoint(&self) -> PathBuf {
        self.root.join("checkpoints/last.safetensors")
    }

    /// Weights of the best validation.
    pub fn best_weights(&self) -> PathBuf {
        self.root.join("checkpoints/best.safetensors")
    }

    /// Trainer bookkeeping beside the checkpoint.
    pub fn trainer_state(&self) -> PathBuf {
        self.root.join("checkpoints/trainer.json")
    }

    /// `metrics.csv`.
    pub fn metrics_path(&self) -> PathBuf {
        self.root.join("metrics.csv")
    }

    /// The curve plot.
    pub fn plot_path(&self) -> PathBuf {
        self.root.join("plot.png")
    }

    /// The panel of the validation after `step` steps.
    pub fn panel_path(&self, step: u64) -> PathBuf {
        self.root.join(format!("panels/val_{step:07}.png"))
    }

    /// Writes a text file atomically (temporary file + rename).
    pub fn write_text(&self, path: &Path, text: &str) -> Result<()> {
        fathom_nn::checkpoint::write_atomic(path, text.as_bytes())
    }

    /// Appends a line to `log.txt`.
    pub fn log(&self, line: &str) -> Result<()> {
        let p = self.root.join("log.txt");
        let mut f = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&p)
            .map_err(|e| io_err(&p, "cannot open log", e))?;
        writeln!(f, "{line}").map_err(|e| io_err(&p, "cannot write log", e))
    }

    /// Reads every row of `metrics.csv` (empty if it does not exist yet).
    pub fn read_metrics(&self) -> Result<Vec<MetricRow>> {
        let p = self.metrics_path();
        let Ok(text) = std::fs::read_to_string(&p) else {
            return Ok(vec![]);
        };
        let mut rows = vec![];
        for (n, line) in text.lines().enumerate().skip(1) {
            let f: Vec<&str> = line.split(',').collect();
            let bad = || Error::invalid("run", format!("{}:{}: malformed row", p.display(), n + 1));
            if f.len() < 5 {
                return Err(bad());
            }
            let values = f[4..]
                .iter()
                .filter(|kv| !kv.is_empty())
                .map(|kv| {
                    let (k, v) = kv.split_once('=').ok_or_else(bad)?;
                    Ok((k.to_string(), v.parse::<f64>().map_err(|_| bad())?))
                })
                .collect::<Result<Vec<_>>>()?;
            rows.push(MetricRow {
                kind: f[0].to_string(),
                epoch: f[1].parse().map_err(|_| bad())?,
                step: f[2].parse().map_err(|_| bad())?,
                lr: f[3].parse().map_err(|_| bad())?,
                values,
            });
        }
        Ok(rows)
    }

    /// Rewrites `metrics.csv` with `rows` (used on resume to drop rows past the checkpoint).
    pub fn write_metrics(&self, rows: &[MetricRow]) -> Result<()> {
        let mut text = String::from(CSV_HEADER);
        for r in rows {
            text.push_str(&format_row(r));
        }
        self.write_text(&self.metrics_path(), &text)
    }

    /// Appends one row to `metrics.csv` (creating it with its header).
    pub fn append_metric(&self, row: &MetricRow) -> Result<()> {
        let p = self.metrics_path();
        let new = !p.exists();
        let mut f = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&p)
            .map_err(|e| io_err(&p, "cannot open metrics", e))?;
        if new {
            f.write_all(CSV_HEADER.as_bytes())
                .map_err(|e| io_err(&p, "cannot write metrics", e))?;
        }
        f.write_all(format_row(row).as_bytes())
            .map_err(|e| io_err(&p, "cannot write metrics", e))
    }
}

/// `kind,epoch,step,lr,name=value,name=value,…` — self-describing so rows of different kinds
/// (training loss parts, validation metrics) share one file.
fn format_row(r: &MetricRow) -> String {
    let mut s = format!("{},{},{},{:e}", r.kind, r.epoch, r.step, r.lr);
    for (k, v) in &r.values {
        s.push_str(&format!(",{k}={v}"));
    }
    s.push('\n');
    s
}
