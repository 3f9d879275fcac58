//! The thread pool the kernels run on.
//!
//! Every parallel kernel runs on rayon's global pool. Called from a thread outside the pool (a
//! program's main thread), each parallel kernel is handed to the pool's workers while the caller
//! sleeps until they finish: two thread wake-ups per kernel, tens of microseconds each on a
//! loaded machine, hundreds of kernels per inference. [`init`] makes the calling thread worker 0
//! of the global pool instead (rayon's `use_current_thread`), so a kernel it starts is split
//! in place: it runs a share itself and takes back what no other worker picked up, and neither
//! side waits for a wake-up. PyTorch's and ONNX Runtime's pools work the same way (the caller
//! is one of the intra-op threads).

/// Makes the calling thread one of the global pool's `RAYON_NUM_THREADS` workers (default: one
/// per CPU); call it first thing in `main`, before anything runs on rayon. Returns false, and
/// changes nothing, when the global pool already exists (built by an earlier call or by a first
/// parallel kernel) or when `FATHOM_MAIN_WORKER=0` asks for rayon's default (the caller outside
/// the pool, to compare the two).
///
/// The calling thread must stay alive while the pool is used: call it from the main thread.
pub fn init() -> bool {
    if std::env::var("FATHOM_MAIN_WORKER").as_deref() == Ok("0") {
        return false;
    }
    rayon::ThreadPoolBuilder::new()
        .use_current_thread()
        .build_global()
        .is_ok()
}
