//! A process-wide count of the floating-point operations of convolutions and matrix products,
//! for `fathom info`'s forward-FLOP figure. Each kernel entry point adds its exact count
//! (`2 · multiply-accumulates`); elementwise ops, pooling and interpolation are not counted.

use std::sync::atomic::{AtomicU64, Ordering};

static FLOPS: AtomicU64 = AtomicU64::new(0);

/// Adds `n` operations (called by the conv and matmul entry points).
pub fn add(n: f64) {
    FLOPS.fetch_add(n as u64, Ordering::Relaxed);
}

/// Operations counted since the last [`reset`] (by every thread of the process).
pub fn read() -> u64 {
    FLOPS.load(Ordering::Relaxed)
}

/// Sets the count to zero.
pub fn reset() {
    FLOPS.store(0, Ordering::Relaxed);
}
