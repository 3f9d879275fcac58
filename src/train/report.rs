//! How a run talks to its user: progress bars (indicatif) with loss, images/s and ETA; a quiet
//! mode that prints only validations and the end; JSON lines on stdout for scripts.

use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde_json::json;

/// Output style of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputMode {
    /// Progress bars on stderr plus one line per validation.
    Bars,
    /// One line per validation and a final summary only.
    Quiet,
    /// One JSON object per event on stdout.
    Json,
}

/// Reports training progress.
pub struct Reporter {
    mode: OutputMode,
    bar: Option<ProgressBar>,
    images: usize,
    since: Instant,
}

impl Reporter {
    /// A reporter in `mode`.
    pub fn new(mode: OutputMode) -> Self {
        Reporter {
            mode,
            bar: None,
            images: 0,
            since: Instant::now(),
        }
    }

    /// Starts an epoch of `batches` batches, `done` of which are already behind (resume).
    pub fn epoch_start(&mut self, epoch: u64, epochs: usize, batches: usize, done: usize) {
        self.images = 0;
        self.since = Instant::now();
        match self.mode {
            OutputMode::Bars => {
                let bar = ProgressBar::with_draw_target(
                    Some(batches as u64),
                    ProgressDrawTarget::stderr(),
                );
                bar.set_style(
                    ProgressStyle::with_template(
                        "epoch {prefix} [{bar:30}] {pos}/{len} {msg} ETA {eta}",
                    )
                    .unwrap_or_else(|_| ProgressStyle::default_bar())
                    .progress_chars("=> "),
                );
                bar.set_prefix(format!("{}/{}", epoch + 1, epochs));
                bar.set_position(done as u64);
                bar.enable_steady_tick(Duration::from_millis(500));
                self.bar = Some(bar);
            }
            OutputMode::Json => {
                println!(
                    "{}",
                    json!({"event": "epoch_start", "epoch": epoch, "batches": batches})
                );
            }
            OutputMode::Quiet => {}
        }
    }

    /// One batch done.
    pub fn batch(&mut self, step: u64, loss: f64, images: usize, lr: f64) {
        self.images += images;
        let rate = self.images as f64 / self.since.elapsed().as_secs_f64().max(1e-9);
        match self.mode {
            OutputMode::Bars => {
                if let Some(b) = &self.bar {
                    b.set_message(format!("loss {loss:.4} | {rate:.1} img/s | lr {lr:.2e}"));
                    b.inc(1);
                }
            }
            OutputMode::Json => println!(
                "{}",
                json!({"event": "batch", "step": step, "loss": loss, "images_per_s": rate, "lr": lr})
            ),
            OutputMode::Quiet => {}
        }
    }

    /// Ends the epoch's bar.
    pub fn epoch_end(&mut self) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
    }

    /// A validation result line.
    pub fn validation(&mut self, epoch: u64, step: u64, metrics: &[(String, f64)], best: bool) {
        let text: Vec<String> = metrics
            .iter()
            .filter(|(k, _)| {
                [
                    "rmse", "abs_rel", "delta1", "delta2", "delta3", "log10", "mae",
                ]
                .contains(&k.as_str())
            })
            .map(|(k, v)| format!("{k} {v:.4}"))
            .collect();
        match self.mode {
            OutputMode::Json => {
                let m: serde_json::Map<String, serde_json::Value> =
                    metrics.iter().map(|(k, v)| (k.clone(), json!(v))).collect();
                println!(
                    "{}",
                    json!({"event": "validation", "epoch": epoch, "step": step, "metrics": m, "best": best})
                );
            }
            _ => self.line(&format!(
                "val after epoch {epoch}, step {step}: {}{}",
                text.join(", "),
                if best { "  (best)" } else { "" }
            )),
        }
    }

    /// A free-form message (printed above any bar).
    pub fn line(&self, text: &str) {
        match (self.mode, &self.bar) {
            (OutputMode::Json, _) => println!("{}", json!({"event": "message", "text": text})),
            (_, Some(b)) => b.println(text),
            _ => eprintln!("{text}"),
        }
    }
}
