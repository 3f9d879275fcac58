//! The integration tests of `fathom-autograd`, one module per file, linked into one test binary
//! (one link of the dependency tree instead of one per file). `cargo test -p fathom-autograd --test it
//! MODULE::` runs one file's tests.

mod grad_props;
mod graph;
mod kernel_grads;
mod torch_edges;
mod torch_grads;
