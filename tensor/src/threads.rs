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
/// parallel kernel), when `FATHOM_MAIN_WORKER=0` asks for rayon's default (the caller outside
/// the pool, to compare the two), or when the pool has a single thread.
///
/// A single-thread pool keeps its own worker: the calling thread runs pool work only while it
/// waits inside rayon, so work sent to the pool by another thread (the data loader's
/// prefetching) would never run while the main thread waits on that thread for a batch.
///
/// The calling thread must stay alive while the pool is used: call it from the main thread.
pub fn init() -> bool {
    let threads = pool_threads();
    if std::env::var("FATHOM_MAIN_WORKER").as_deref() == Ok("0") || threads < 2 {
        return false;
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .use_current_thread()
        .build_global()
        .is_ok()
}

/// The pool's thread count: `RAYON_NUM_THREADS` when it is a positive number, else the CPUs
/// available to this process (rayon's own rule, made explicit because [`init`] decides on it).
fn pool_threads() -> usize {
    std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}
