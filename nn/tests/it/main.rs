//! The integration tests of `fathom-nn`, one module per file, linked into one test binary
//! (one link of the dependency tree instead of one per file). `cargo test -p fathom-nn --test it
//! MODULE::` runs one file's tests.

mod layers;
mod losses;
mod metrics;
mod modules;
mod normalised_layers;
mod optim;
mod resume;

use std::path::Path;

use fathom_testkit::fixtures::Fixture;

/// The loss and metric fixtures (`nn/tests/fixtures/losses.safetensors`, written by
/// `tools/fixtures/make_loss_fixtures.py`).
pub fn loss_fixture() -> Fixture {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/losses.safetensors");
    Fixture::load_path(&path, "losses")
}
