//! The integration tests of `fathom`, one module per file, linked into one test binary
//! (one link of the dependency tree instead of one per file). `cargo test -p fathom --test it
//! MODULE::` runs one file's tests.

mod cli;
mod configs;
mod dfnet_task;
mod fused_paths;
mod guidedepth_original;
mod midas_task;
mod module_modes;
mod seed002_stages;
mod srnet_task;
mod trainer;
