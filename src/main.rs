//! The `fathom` command-line tool: synthesize data, train, evaluate, predict, find a learning rate,
//! inspect and benchmark models. Every user error prints one line saying what to fix and exits
//! with status 1 (2 for bad command-line syntax, from clap).

mod cli;

use std::process::ExitCode;

use clap::Parser;

/// Keeps freed tensor buffers for reuse (no page faults on every training step) and counts
/// allocations for `fathom bench --profile`; `FATHOM_ALLOC_CACHE_MIB` bounds the cache.
#[global_allocator]
static ALLOC: fathom::tensor::memory::CachingAllocator = fathom::tensor::memory::CachingAllocator;

fn main() -> ExitCode {
    // No backtraces for users by default: a panic is a bug, reported in one line.
    if std::env::var_os("RUST_BACKTRACE").is_none() {
        std::panic::set_hook(Box::new(|info| {
            eprintln!(
                "fathom: internal error: {info} (please report; set RUST_BACKTRACE=1 for details)"
            );
        }));
    }
    if let Some(mib) = std::env::var("FATHOM_ALLOC_CACHE_MIB")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
    {
        fathom::tensor::memory::set_cache_limit(mib << 20);
    }
    // This thread runs the kernels' shares itself instead of sleeping while the pool does.
    fathom::tensor::threads::init();
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
