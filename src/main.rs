//! The `fathom` command-line tool: synthesize data, train, evaluate, predict, find a learning rate,
//! inspect and benchmark models. Every user error prints one line saying what to fix and exits
//! with status 1 (2 for bad command-line syntax, from clap).

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    // No backtraces for users by default: a panic is a bug, reported in one line.
    if std::env::var_os("RUST_BACKTRACE").is_none() {
        std::panic::set_hook(Box::new(|info| {
            eprintln!(
                "fathom: internal error: {info} (please report; set RUST_BACKTRACE=1 for details)"
            );
        }));
    }
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
