//! An op-by-op trace of a forward pass — each recorded op's name, output shape and the
//! convolution/matmul FLOPs it ran — for `fathom info`'s layer table (torchinfo-style).

use std::cell::RefCell;

/// One op of a traced forward.
#[derive(Clone, Debug, PartialEq)]
pub struct TraceEntry {
    /// The op's name (`Op::name`, e.g. `conv2d`, `batch_norm`, `relu`).
    pub op: &'static str,
    /// Shape of its output.
    pub shape: Vec<usize>,
    /// FLOPs counted by the tensor kernels while computing it (`fathom_tensor::flops`).
    pub flops: u64,
}

thread_local! {
    static TRACE: RefCell<Option<(Vec<TraceEntry>, u64)>> = const { RefCell::new(None) };
}

/// Runs `f` and returns its result with the ops it built through `Var::from_op` on this thread.
pub fn trace<R>(f: impl FnOnce() -> R) -> (R, Vec<TraceEntry>) {
    TRACE.with(|t| *t.borrow_mut() = Some((vec![], fathom_tensor::flops::read())));
    let r = f();
    let entries = TRACE.with(|t| t.borrow_mut().take().map(|(e, _)| e).unwrap_or_default());
    (r, entries)
}

/// Called by `Var::from_op` with each new op.
pub(crate) fn record(op: &'static str, shape: &[usize]) {
    TRACE.with(|t| {
        if let Some((entries, last)) = t.borrow_mut().as_mut() {
            let now = fathom_tensor::flops::read();
            entries.push(TraceEntry {
                op,
                shape: shape.to_vec(),
                flops: now.saturating_sub(*last),
            });
            *last = now;
        }
    });
}
