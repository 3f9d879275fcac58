//! Subcommands of the `fathom` binary (clap). Each lives in its own file and is a thin layer over
//! the library (`fathom::experiment`, `fathom::train`, `fathom::data`).

mod bench_convs;
mod common;
mod eval;
mod fill;
mod info;
mod predict;
mod synth;
pub mod tensors;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use fathom::tensor::Result;

/// Monocular depth estimation and depth completion on fathom's own CPU tensor engine.
#[derive(Parser, Debug)]
#[command(name = "fathom", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Generate synthetic scenes in a real dataset's on-disk layout.
    Synth(synth::Args),
    /// Train a model from a TOML config (default: FastDepth on synthetic indoor scenes).
    Train(train::Args),
    /// Evaluate a run, a weights file, or predictions made elsewhere.
    Eval(eval::Args),
    /// Predict depth from tensors or images.
    Predict(predict::Args),
    /// Layer table of a model: output shapes and parameter counts at an input size.
    Info(info::Args),
    /// fastai's learning-rate finder on a config's model and data, with its plot and suggestion.
    LrFind(train::LrFindArgs),
    /// Training-step and inference timings of a model at a size.
    Bench(info::BenchArgs),
    /// Fill a depth map's holes guided by its RGB image (the NYU toolbox's colorization fill).
    Fill(fill::Args),
}

/// Runs the parsed command; the exit status of a command that succeeded (`train` exits 130 when a
/// signal stopped it after saving).
pub fn run(cli: Cli) -> Result<ExitCode> {
    let done = |r: Result<()>| r.map(|()| ExitCode::SUCCESS);
    match cli.command {
        Command::Synth(a) => done(synth::run(a)),
        Command::Train(a) => train::run(a),
        Command::Eval(a) => done(eval::run(a)),
        Command::Predict(a) => done(predict::run(a)),
        Command::Info(a) => done(info::run(a)),
        Command::LrFind(a) => done(train::lr_find(a)),
        Command::Bench(a) => done(info::bench(a)),
        Command::Fill(a) => done(fill::run(a)),
    }
}
