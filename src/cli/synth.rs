//! `fathom synth`: synthetic scenes written in the matching real layout.

use std::path::PathBuf;
use std::time::Instant;

use fathom::data::export::{write_synthetic, SynthSpec};
use fathom::data::synth::SceneKind;
use fathom::tensor::{Error, Result};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use super::common::one_of;

/// Arguments of `fathom synth`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene family: indoor (→ NYU CSV+PNG), driving (→ KITTI), aerial (→ AirSim),
    /// underwater (→ FLSea), transparent (→ TransCG).
    #[arg(long, value_parser = one_of(SceneKind::ALL.map(SceneKind::name)))]
    kind: String,
    /// Training samples.
    #[arg(long, default_value_t = 100)]
    count: usize,
    /// Validation samples (default: a tenth of --count).
    #[arg(long)]
    val: Option<usize>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Image height.
    #[arg(long, default_value_t = 240)]
    height: usize,
    /// Image width.
    #[arg(long, default_value_t = 320)]
    width: usize,
    /// Generator seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// Runs `fathom synth`.
pub fn run(a: Args) -> Result<()> {
    let kind = SceneKind::parse(&a.kind).ok_or_else(|| {
        Error::invalid(
            "synth",
            format!(
                "unknown --kind {:?}; use indoor, driving, aerial, underwater or transparent",
                a.kind
            ),
        )
    })?;
    let spec = SynthSpec {
        kind,
        train: a.count,
        val: a.val.unwrap_or(a.count.div_ceil(10)),
        seed: a.seed,
        height: a.height,
        width: a.width,
    };
    let t = Instant::now();
    // Drawn only when stderr is a terminal (indicatif hides it otherwise: no `\r` in logs).
    let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template("synth [{bar:30}] {pos}/{len} samples ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let n = write_synthetic(&a.out, &spec, &|done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    });
    bar.finish_and_clear();
    let n = n?;
    let s = t.elapsed().as_secs_f64();
    println!(
        "wrote {n} {} samples ({}×{}) to {} in {s:.1} s ({:.0} samples/s, rendering and encoding)",
        kind.name(),
        a.height,
        a.width,
        a.out.display(),
        n as f64 / s
    );
    Ok(())
}
