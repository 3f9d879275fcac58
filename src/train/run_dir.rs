//! A run's folder: resolved config, `metrics.csv`, `log.txt`, the plot, prediction panels and
//! checkpoints. Everything a run writes goes through here.
//!
//! ```text
//! runs/<name>/
//!   config.toml              the resolved configuration (what `--resume` reads back)
//!   metrics.csv              tidy: kind,epoch,step,lr,name,value — one value a row; kind is
//!                            step (training loss interval) or val (a validation)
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

/// The columns of `metrics.csv`: one named value a row, so that `pandas.read_csv` and the `csv`
/// crate read it as it is (`df.pivot_table(index=["kind", "step"], columns="name")` gives one
/// row per log interval or validation).
const CSV_COLUMNS: [&str; 6] = ["kind", "epoch", "step", "lr", "name", "value"];

/// The header of the format written before the tidy one (`name=value` pairs in a row), still
/// read so that an older run resumes.
const LEGACY_HEADER: &str = "kind,epoch,step,lr,values";

/// One log interval or validation: the rows of `metrics.csv` that share kind, epoch and step.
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
        fathom_tensor::fs::write_bytes_atomic("run", path, text.as_bytes())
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

    /// Reads `metrics.csv` back as records (empty if it does not exist yet): consecutive rows
    /// with the same kind, epoch and step form one record.
    pub fn read_metrics(&self) -> Result<Vec<MetricRow>> {
        let p = self.metrics_path();
        let Ok(text) = std::fs::read_to_string(&p) else {
            return Ok(vec![]);
        };
        if text.lines().next() == Some(LEGACY_HEADER) {
            return read_legacy_metrics(&p, &text);
        }
        let bad = |line: u64, what: &dyn std::fmt::Display| {
            Error::invalid("run", format!("{}:{line}: {what}", p.display()))
        };
        let mut reader = csv::Reader::from_reader(text.as_bytes());
        let header = reader.headers().map_err(|e| bad(1, &e))?;
        if header.iter().ne(CSV_COLUMNS) {
            let want = CSV_COLUMNS.join(",");
            return Err(bad(1, &format!("header is not {want}")));
        }
        let mut rows: Vec<MetricRow> = vec![];
        for rec in reader.records() {
            let rec = rec.map_err(|e| bad(e.position().map_or(0, |p| p.line()), &e))?;
            let line = rec.position().map_or(0, |p| p.line());
            let num = |i: usize| -> Result<f64> {
                rec[i].parse::<f64>().map_err(|_| {
                    bad(
                        line,
                        &format!("{} is not a number: {:?}", CSV_COLUMNS[i], &rec[i]),
                    )
                })
            };
            let int = |i: usize| -> Result<u64> {
                rec[i].parse::<u64>().map_err(|_| {
                    bad(
                        line,
                        &format!("{} is not a count: {:?}", CSV_COLUMNS[i], &rec[i]),
                    )
                })
            };
            let (kind, epoch, step, lr) = (&rec[0], int(1)?, int(2)?, num(3)?);
            let value = (rec[4].to_string(), num(5)?);
            match rows.last_mut() {
                // A name seen twice starts a new record (a step logged twice stays visible).
                Some(r)
                    if r.kind == kind
                        && r.epoch == epoch
                        && r.step == step
                        && r.values.iter().all(|(n, _)| *n != value.0) =>
                {
                    r.values.push(value)
                }
                _ => rows.push(MetricRow {
                    kind: kind.to_string(),
                    epoch,
                    step,
                    lr,
                    values: vec![value],
                }),
            }
        }
        Ok(rows)
    }

    /// Rewrites `metrics.csv` with `rows` (used on resume to drop rows past the checkpoint).
    pub fn write_metrics(&self, rows: &[MetricRow]) -> Result<()> {
        let p = self.metrics_path();
        fathom_tensor::fs::write_atomic("run", &p, |out| {
            let mut w = csv::Writer::from_writer(out);
            let fail = |e: csv::Error| Error::invalid("run", format!("{}: {e}", p.display()));
            w.write_record(CSV_COLUMNS).map_err(fail)?;
            for r in rows {
                write_records(&mut w, r).map_err(fail)?;
            }
            w.flush()
                .map_err(|e| Error::invalid("run", format!("{}: {e}", p.display())))
        })
    }

    /// Appends one record to `metrics.csv` (creating it with its header).
    pub fn append_metric(&self, row: &MetricRow) -> Result<()> {
        let p = self.metrics_path();
        let new = !p.exists();
        let f = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&p)
            .map_err(|e| io_err(&p, "cannot open metrics", e))?;
        let mut w = csv::Writer::from_writer(f);
        let fail = |e: csv::Error| {
            Error::invalid("run", format!("{}: cannot write metrics: {e}", p.display()))
        };
        if new {
            w.write_record(CSV_COLUMNS).map_err(fail)?;
        }
        write_records(&mut w, row).map_err(fail)?;
        w.flush().map_err(|e| io_err(&p, "cannot write metrics", e))
    }
}

/// The rows of one record, one per named value.
fn write_records<W: Write>(w: &mut csv::Writer<W>, r: &MetricRow) -> csv::Result<()> {
    let (epoch, step, lr) = (
        r.epoch.to_string(),
        r.step.to_string(),
        format!("{:e}", r.lr),
    );
    for (name, value) in &r.values {
        w.write_record([
            r.kind.as_str(),
            &epoch,
            &step,
            &lr,
            name,
            &value.to_string(),
        ])?;
    }
    Ok(())
}

/// Reads the older `kind,epoch,step,lr,name=value,name=value,…` rows.
fn read_legacy_metrics(p: &Path, text: &str) -> Result<Vec<MetricRow>> {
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

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> RunDir {
        let d = std::env::temp_dir().join(format!("fathom-rundir-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        RunDir::create(d).unwrap()
    }

    fn row(kind: &str, step: u64, values: &[(&str, f64)]) -> MetricRow {
        MetricRow {
            kind: kind.into(),
            epoch: step / 10,
            step,
            lr: 1e-3 / (step + 1) as f64,
            values: values.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
        }
    }

    #[test]
    fn metrics_csv_is_tidy_and_reads_back() {
        let run = scratch("tidy");
        let rows = vec![
            row("step", 2, &[("loss", 0.5), ("l1", 0.25), ("ssim", 0.125)]),
            row("val", 2, &[("rmse", 1.5), ("delta1", 0.75)]),
            row("step", 4, &[("loss", 0.375)]),
        ];
        run.append_metric(&rows[0]).unwrap();
        run.append_metric(&rows[1]).unwrap();
        run.append_metric(&rows[2]).unwrap();
        assert_eq!(run.read_metrics().unwrap(), rows);
        // Any CSV reader sees six columns in every row, one value each.
        let mut r = csv::Reader::from_path(run.metrics_path()).unwrap();
        assert_eq!(r.headers().unwrap(), CSV_COLUMNS.as_slice());
        let recs: Vec<csv::StringRecord> = r.records().map(|r| r.unwrap()).collect();
        assert_eq!(recs.len(), 6);
        assert!(recs.iter().all(|r| r.len() == 6));
        assert_eq!(
            &recs[3],
            vec!["val", "0", "2", "3.333333333333333e-4", "rmse", "1.5"].as_slice()
        );
        // A rewrite gives the same file.
        let before = std::fs::read_to_string(run.metrics_path()).unwrap();
        run.write_metrics(&rows).unwrap();
        assert_eq!(std::fs::read_to_string(run.metrics_path()).unwrap(), before);
        let _ = std::fs::remove_dir_all(run.root());
    }

    #[test]
    fn a_step_logged_twice_stays_two_records() {
        let run = scratch("twice");
        let a = row("step", 2, &[("loss", 0.5)]);
        run.append_metric(&a).unwrap();
        run.append_metric(&a).unwrap();
        assert_eq!(run.read_metrics().unwrap(), vec![a.clone(), a]);
        let _ = std::fs::remove_dir_all(run.root());
    }

    #[test]
    fn the_older_format_still_reads_and_bad_rows_name_their_line() {
        let run = scratch("legacy");
        std::fs::write(
            run.metrics_path(),
            "kind,epoch,step,lr,values\nstep,0,2,1e-3,loss=0.5,l1=0.25\nval,0,2,1e-3,rmse=1.5\n",
        )
        .unwrap();
        let rows = run.read_metrics().unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(
            rows[0].values,
            vec![("loss".into(), 0.5), ("l1".into(), 0.25)]
        );
        std::fs::write(
            run.metrics_path(),
            "kind,epoch,step,lr,name,value\nstep,0,2,1e-3,loss,0.5\nstep,0,x,1e-3,loss,0.5\n",
        )
        .unwrap();
        let e = run.read_metrics().unwrap_err().to_string();
        assert!(e.contains("metrics.csv:3") && e.contains("step"), "{e}");
        let _ = std::fs::remove_dir_all(run.root());
    }
}
