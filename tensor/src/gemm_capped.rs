//! GEMM at a capped instruction set.
//!
//! faer chooses its x86 GEMM kernels by runtime detection alone, so with `FATHOM_SIMD=avx2` on an
//! AVX-512 CPU the direct kernels ran their AVX2 code while every GEMM (the convolutions, the
//! matmuls) still ran AVX-512: a measurement of "the AVX2 path" on such a machine was half of one.
//! When the level is capped below the CPU's AVX-512 ([`capped_below_avx512`]), [`Float::gemm`]
//! calls the GEMM faer calls, `private-gemm-x86`, itself, with the AVX2 instruction set and the
//! same arguments and thread rule as faer.
//!
//! [`Float::gemm`]: crate::Float::gemm

use crate::MatLayout;

/// True when `FATHOM_SIMD` caps the level below the AVX-512 this CPU has.
pub(crate) fn capped_below_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::sync::OnceLock;
        static CAPPED: OnceLock<bool> = OnceLock::new();
        *CAPPED.get_or_init(|| {
            crate::kernels::simd::level() != crate::kernels::simd::SimdLevel::Avx512
                && is_x86_feature_detected!("avx512f")
                && is_x86_feature_detected!("avx2")
                && is_x86_feature_detected!("fma")
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The element type of a [`gemm_avx2`] call.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Elem {
    F32,
    F64,
}

/// `dst = alpha · lhs · rhs` (`+ dst` with `accumulate`) with the AVX2 kernels of
/// `private-gemm-x86`, on `rayon`'s threads when `parallel` and the product is not tiny (faer's
/// rule). Strides are in elements, as in [`MatLayout`].
///
/// # Safety
/// The CPU must have AVX2 and FMA; `elem` must name `T`; every element the layouts address must
/// lie in its slice; `lhs.cols == rhs.rows`, and `dst` is `lhs.rows × rhs.cols`.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn gemm_avx2<T: Copy>(
    elem: Elem,
    dst: &mut [T],
    d: MatLayout,
    lhs: &[T],
    l: MatLayout,
    rhs: &[T],
    r: MatLayout,
    alpha: T,
    accumulate: bool,
    parallel: bool,
) {
    use private_gemm_x86 as pg;
    let (dtype, size) = match elem {
        Elem::F32 => (pg::DType::F32, 4),
        Elem::F64 => (pg::DType::F64, 8),
    };
    let (m, n, k) = (d.rows, d.cols, l.cols);
    // faer's thread rule: parallel from 4096 multiply-adds per byte of an element on.
    let threads = if parallel && m.saturating_mul(n).saturating_mul(k) >= 4096 * size {
        rayon::current_num_threads()
    } else {
        1
    };
    // SAFETY: the caller's contract is `private_gemm_x86::gemm`'s (full destination, no row or
    // column indices, no diagonal scaling); `dst` is borrowed mutably, so it aliases neither
    // operand.
    unsafe {
        pg::gemm(
            dtype,
            pg::IType::U64,
            pg::InstrSet::Avx256,
            m,
            n,
            k,
            dst.as_mut_ptr().cast(),
            d.row_stride,
            d.col_stride,
            std::ptr::null(),
            std::ptr::null(),
            pg::DstKind::Full,
            if accumulate {
                pg::Accum::Add
            } else {
                pg::Accum::Replace
            },
            lhs.as_ptr().cast(),
            l.row_stride,
            l.col_stride,
            false,
            std::ptr::null(),
            0,
            rhs.as_ptr().cast(),
            r.row_stride,
            r.col_stride,
            false,
            (&raw const alpha).cast(),
            threads,
        )
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use crate::Rng;

    /// `alpha · lhs · rhs (+ dst)` by the definition, in f64.
    #[allow(clippy::too_many_arguments)]
    fn reference(
        dst: &[f64],
        d: MatLayout,
        lhs: &[f64],
        l: MatLayout,
        rhs: &[f64],
        r: MatLayout,
        alpha: f64,
        accumulate: bool,
    ) -> Vec<f64> {
        let at = |m: &MatLayout, i: usize, j: usize| {
            (i as isize * m.row_stride + j as isize * m.col_stride) as usize
        };
        let mut out = dst.to_vec();
        for i in 0..d.rows {
            for j in 0..d.cols {
                let s: f64 = (0..l.cols)
                    .map(|p| lhs[at(&l, i, p)] * rhs[at(&r, p, j)])
                    .sum();
                let o = &mut out[at(&d, i, j)];
                *o = alpha * s + if accumulate { *o } else { 0.0 };
            }
        }
        out
    }

    /// Row-major or column-major (`t`) `rows × cols`.
    fn layout(rows: usize, cols: usize, t: bool) -> MatLayout {
        if t {
            MatLayout::row_major(cols, rows).t()
        } else {
            MatLayout::row_major(rows, cols)
        }
    }

    /// [`gemm_avx2`] for the test's dense layouts.
    #[allow(clippy::too_many_arguments)]
    fn run<T: Copy>(
        elem: Elem,
        dst: &mut [T],
        lhs: &[T],
        rhs: &[T],
        alpha: T,
        (d, l, r): (MatLayout, MatLayout, MatLayout),
        accumulate: bool,
        parallel: bool,
    ) {
        // SAFETY: the test checked AVX2 + FMA and passes `elem` for `T`; the layouts are dense
        // over slices of their size.
        unsafe { gemm_avx2(elem, dst, d, lhs, l, rhs, r, alpha, accumulate, parallel) };
    }

    /// The AVX2 call agrees with the definition over shapes from tiny to several cache blocks, both
    /// storage orders of every operand, accumulation and threads, in f64 and f32 (the CPU needs
    /// AVX2 and FMA only, so this runs on AVX2 machines too).
    #[test]
    fn avx2_gemm_matches_the_definition() {
        if !(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")) {
            return;
        }
        let mut rng = Rng::seed(7);
        let shapes = [
            (1, 1, 1),
            (3, 5, 7),
            (17, 33, 9),
            (64, 48, 130),
            (130, 257, 70),
        ];
        for (case, &(m, k, n)) in shapes.iter().enumerate() {
            for flags in 0..32u32 {
                let (td, tl, tr) = (flags & 1 != 0, flags & 2 != 0, flags & 4 != 0);
                let (accumulate, parallel) = (flags & 8 != 0, flags & 16 != 0);
                let (d, l, r) = (layout(m, n, td), layout(m, k, tl), layout(k, n, tr));
                let lhs = rng.uniform_vec::<f64>(m * k, -1.0, 1.0);
                let rhs = rng.uniform_vec::<f64>(k * n, -1.0, 1.0);
                let dst0 = rng.uniform_vec::<f64>(m * n, -1.0, 1.0);
                let alpha = 0.75;
                let want = reference(&dst0, d, &lhs, l, &rhs, r, alpha, accumulate);
                let mut got = dst0.clone();
                run(
                    Elem::F64,
                    &mut got,
                    &lhs,
                    &rhs,
                    alpha,
                    (d, l, r),
                    accumulate,
                    parallel,
                );
                for (g, w) in got.iter().zip(&want) {
                    assert!(
                        (g - w).abs() <= 1e-12 * (k as f64),
                        "f64 case {case} flags {flags}"
                    );
                }
                let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
                let (lhs32, rhs32, mut got32) = (f(&lhs), f(&rhs), f(&dst0));
                let alpha32 = alpha as f32;
                let layouts = (d, l, r);
                run(
                    Elem::F32,
                    &mut got32,
                    &lhs32,
                    &rhs32,
                    alpha32,
                    layouts,
                    accumulate,
                    parallel,
                );
                for (g, w) in got32.iter().zip(&want) {
                    let tol = 1e-5 * (k as f64 + 2.0);
                    assert!(
                        (*g as f64 - w).abs() <= tol,
                        "f32 case {case} flags {flags}"
                    );
                }
            }
        }
    }
}
