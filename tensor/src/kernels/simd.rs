//! Runtime CPU-feature dispatch for the direct (non-GEMM) kernels.
//!
//! The direct kernels are written once as plain generic loops marked `#[inline(always)]`. [`dispatch`]
//! runs such a loop nest inside a wrapper compiled with `#[target_feature(enable = ...)]`, so LLVM
//! inlines the loops into the wrapper and auto-vectorises them for the wider registers (AVX-512 or
//! AVX2), while the portable build keeps the baseline instruction set. The level is detected once
//! with `is_x86_feature_detected!` and cached; on non-x86 targets the closure just runs.
//!
//! No wrapper changes results: without explicit `mul_add`, LLVM never contracts `a * b + c` into an
//! FMA, so every level computes bit-identical values.

use std::sync::OnceLock;

/// The instruction-set level [`dispatch`] compiles the kernels for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimdLevel {
    /// x86-64 with AVX-512F (and AVX2/FMA).
    Avx512,
    /// x86-64 with AVX2 and FMA.
    Avx2,
    /// Baseline instructions of the target.
    Portable,
}

/// The best level this CPU supports (detected once, then cached).
///
/// Setting the environment variable `FATHOM_SIMD=portable` (or `avx2`) caps the level, which lets
/// tests and benchmarks compare the paths. A cap below AVX-512 on an AVX-512 CPU also moves every
/// GEMM to the AVX2 kernels (`src/gemm_capped.rs`); GEMM has no portable kernels of its own and
/// stays at AVX2 under `portable`.
pub fn level() -> SimdLevel {
    static LEVEL: OnceLock<SimdLevel> = OnceLock::new();
    *LEVEL.get_or_init(|| {
        let detected = detect();
        match std::env::var("FATHOM_SIMD").as_deref() {
            Ok("portable") => SimdLevel::Portable,
            Ok("avx2") if detected == SimdLevel::Avx512 => SimdLevel::Avx2,
            _ => detected,
        }
    })
}

#[cfg(target_arch = "x86_64")]
fn detect() -> SimdLevel {
    if is_x86_feature_detected!("avx512f")
        && is_x86_feature_detected!("avx2")
        && is_x86_feature_detected!("fma")
    {
        SimdLevel::Avx512
    } else if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
        SimdLevel::Avx2
    } else {
        SimdLevel::Portable
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn detect() -> SimdLevel {
    SimdLevel::Portable
}

/// Lanes of one 64-byte vector of `T` (16 `f32`, 8 `f64`): the width the direct kernels block
/// their loops by, whatever the level (narrower levels split each block into two or four
/// registers).
pub(crate) const fn lanes<T>() -> usize {
    64 / std::mem::size_of::<T>()
}

/// The `L` elements of `s` from `at`, without a bounds check: kernels check the whole window a
/// block reads once instead of every load, which keeps LLVM free to schedule the loads.
///
/// # Safety
/// `at + L <= s.len()`.
#[inline(always)]
pub(crate) unsafe fn load_lanes<T: Copy, const L: usize>(s: &[T], at: usize) -> [T; L] {
    debug_assert!(at + L <= s.len());
    // SAFETY: the caller guarantees the range is inside `s`; `read_unaligned` asks for no
    // alignment.
    unsafe { (s.as_ptr().add(at) as *const [T; L]).read_unaligned() }
}

/// Runs `f` compiled for the best instruction set of this CPU (see the module docs).
///
/// Mark the closure `#[inline(always)]` and have it call `#[inline(always)]` kernels, so that the
/// whole loop nest is inlined into the feature-enabled wrapper (a plain closure is usually not
/// inlined, and then runs at the baseline level, which is still correct but narrower):
///
/// ```
/// # use fathom_tensor::kernels::simd::dispatch;
/// let x = vec![1.0f32; 64];
/// let s: f32 = dispatch(#[inline(always)] || x.iter().map(|v| v * 2.0).sum());
/// assert_eq!(s, 128.0);
/// ```
#[inline]
pub fn dispatch<R, F: FnOnce() -> R>(f: F) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        match level() {
            // SAFETY: `level()` only reports a level whose features the running CPU has.
            SimdLevel::Avx512 => unsafe { run_avx512(f) },
            // SAFETY: as above.
            SimdLevel::Avx2 => unsafe { run_avx2(f) },
            SimdLevel::Portable => f(),
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        f()
    }
}

/// Marks the upper halves of the vector registers of the calling thread clean (`vzeroupper`).
///
/// faer's AVX-512 GEMM micro-kernels return with dirty upper register state. Until something
/// clears it, every legacy-SSE instruction on that thread — all scalar `f32`/`f64` code of the
/// portable build, `expf`, the loops of the element-wise ops — pays a merge penalty: a channel
/// softmax ran 12× slower on a rayon worker that had just run a GEMM. Call this after code that
/// may leave the state dirty; it costs a cycle and does nothing on other targets.
#[inline]
pub fn clear_upper_state() {
    #[cfg(target_arch = "x86_64")]
    if level() != SimdLevel::Portable || std::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU has AVX (every non-portable level implies it; otherwise it was detected).
        unsafe { zero_upper() }
    }
}

/// [`clear_upper_state`] on every thread of the current rayon pool and on the caller, for after a
/// parallel GEMM whose pieces ran on the pool's workers.
pub fn clear_upper_state_everywhere() {
    rayon::broadcast(|_| clear_upper_state());
    clear_upper_state();
}

/// Cleans the upper register state after a GEMM ran with `parallel` (faer's kernels and the
/// capped AVX2 ones leave it dirty): on every thread of the pool after a parallel product, on
/// the calling thread only after a sequential one — that is one task of a parallel kernel, and
/// broadcasting from inside it would make it wait for every other thread's task.
pub fn clear_upper_state_after_gemm(parallel: bool) {
    if parallel {
        clear_upper_state_everywhere();
    } else {
        clear_upper_state();
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn zero_upper() {
    std::arch::x86_64::_mm256_zeroupper();
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn run_avx2<R, F: FnOnce() -> R>(f: F) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn run_avx512<R, F: FnOnce() -> R>(f: F) -> R {
    f()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dispatch_runs_the_closure_once_and_returns_its_value() {
        let mut calls = 0;
        let v = dispatch(|| {
            calls += 1;
            (0..100).map(|i| i as f32 * 0.5).sum::<f32>()
        });
        assert_eq!(calls, 1);
        assert_eq!(v, 2475.0);
        let l = level();
        assert!(matches!(
            l,
            SimdLevel::Avx512 | SimdLevel::Avx2 | SimdLevel::Portable
        ));
    }
}
