//! The `fathom` command-line tool. Its subcommands (train, eval, predict, synth, …) arrive with the
//! CLI issue; for now it tells the user what exists.

fn main() {
    println!("fathom {}: the CLI arrives with the trainer; see README.md for the kernel benchmark and tests.", env!("CARGO_PKG_VERSION"));
}
