//! The integration tests of `fathom-models`, one module per file, linked into one test binary
//! (one link of the dependency tree instead of one per file). `cargo test -p fathom-models --test it
//! MODULE::` runs one file's tests.

mod dfnet;
mod fastdepth;
mod gan_nets;
mod kd_models;
mod midas_small;
mod multiscale;
mod param_counts;
mod parity;
mod resnet;
mod seed002_parity;
mod srnet_trans;
mod srnet_trans_parity;
mod style_transfer;
mod unet;
