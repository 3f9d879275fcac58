//! The integration tests of `fathom-tensor`, one module per file, linked into one test binary
//! (one link of the dependency tree instead of one per file). `cargo test -p fathom-tensor --test it
//! MODULE::` runs one file's tests.

mod channels_last;
mod conv_into;
mod conv_props;
mod interp_props;
mod norm_fused_props;
mod norm_props;
mod ops_props;
mod pool_props;
mod torch_fixtures;
mod winograd_props;
