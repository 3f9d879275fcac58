//! `fathom synth`: synthetic scenes written in the matching real layout.

use std::path::PathBuf;
use std::time::Instant;

use fathom::data::export::{write_synthetic, SynthSpec};
use fathom::data::synth::SceneKind;
use fathom::tensor::{Error, Result};

/// Arguments of `fathom synth`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene family: indoor (→ NYU CSV+PNG), driving (→ KITTI), aerial (→ AirSim),
    /// underwater (→ FLSea), transparent (→ TransCG).
    #[arg(long)]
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
    let n = write_synthetic(&a.out, &spec, &|done, total| {
        eprint!("\r{done}/{total} samples")
    })?;
    let s = t.elapsed().as_secs_f64();
    eprintln!();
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
