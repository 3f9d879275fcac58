//! The integration tests of `fathom-data`, one module per file, linked into one test binary
//! (one link of the dependency tree instead of one per file). `cargo test -p fathom-data --test it
//! MODULE::` runs one file's tests.

mod augment;
mod datasets;
mod export;
mod fill;
mod inpaint;
mod io_roundtrip;
mod loader;
#[cfg(feature = "hdf5")]
mod nyu_h5;
mod refine;
mod synth;
mod transcg_prep;
mod viz;
