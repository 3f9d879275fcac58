//! The element types a [`Tensor`](crate::Tensor) can hold: `f32` for training, `f64` for gradient checks.
//!
//! Everything numeric in the engine is written once, generic over [`Float`]. The trait carries the
//! scalar maths the kernels need and the one entry point into faer's GEMM ([`Float::gemm`]), so that
//! kernels never name a concrete type.

use std::fmt::{Debug, Display};
use std::iter::Sum;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

use faer::{Accum, MatMut, MatRef, Par};

/// A strided matrix view over raw memory, in elements: `m[i][j] = ptr[i * row_stride + j * col_stride]`.
#[derive(Clone, Copy, Debug)]
pub struct MatLayout {
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// Distance in elements between two consecutive rows.
    pub row_stride: isize,
    /// Distance in elements between two consecutive columns.
    pub col_stride: isize,
}

impl MatLayout {
    /// A dense row-major `rows × cols` matrix.
    pub fn row_major(rows: usize, cols: usize) -> Self {
        MatLayout {
            rows,
            cols,
            row_stride: cols as isize,
            col_stride: 1,
        }
    }
    /// A row-major `rows × cols` matrix whose rows are `ld` elements apart.
    pub fn row_major_ld(rows: usize, cols: usize, ld: usize) -> Self {
        MatLayout {
            rows,
            cols,
            row_stride: ld as isize,
            col_stride: 1,
        }
    }
    /// The transpose of this view (no data moves).
    pub fn t(self) -> Self {
        MatLayout {
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
        }
    }
    /// The largest element offset the view touches, plus one (0 for an empty view).
    pub fn extent(&self) -> usize {
        if self.rows == 0 || self.cols == 0 {
            return 0;
        }
        ((self.rows - 1) as isize * self.row_stride + (self.cols - 1) as isize * self.col_stride)
            as usize
            + 1
    }
}

/// A floating-point element type of the engine (`f32` or `f64`).
pub trait Float:
    Copy
    + Send
    + Sync
    + 'static
    + Default
    + Debug
    + Display
    + PartialEq
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
    + Sum
    + bytemuck::Pod
{
    /// Additive identity.
    const ZERO: Self;
    /// Multiplicative identity.
    const ONE: Self;
    /// Positive infinity.
    const INFINITY: Self;
    /// Negative infinity.
    const NEG_INFINITY: Self;
    /// Machine epsilon.
    const EPSILON: Self;
    /// Name used in messages and file headers (`"f32"`, `"f64"`).
    const NAME: &'static str;

    /// Converts from `f64` (rounding to nearest for `f32`).
    fn from_f64(v: f64) -> Self;
    /// Converts to `f64` (exact).
    fn to_f64(self) -> f64;
    /// Converts from `f32` (exact).
    fn from_f32(v: f32) -> Self;
    /// Converts to `f32` (rounding to nearest for `f64`).
    fn to_f32(self) -> f32;
    /// Converts a count or index.
    fn from_usize(v: usize) -> Self {
        Self::from_f64(v as f64)
    }
    /// e^self.
    fn exp(self) -> Self;
    /// `e^v` of every element of `v`, in place: `f32` through the vectorised
    /// [`exp_f32_in_place`](crate::special::exp_f32_in_place) (relative error < 2·2⁻²³, 0 below
    /// −87.33), `f64` through the library `exp` (exact to the last bit, for gradient checks).
    fn exp_in_place(v: &mut [Self]);
    /// The logistic sigmoid of every element of `v`, in place: `f32` through the vectorised
    /// [`sigmoid_f32_in_place`](crate::special::sigmoid_f32_in_place) (relative error
    /// < 4·2⁻²³), `f64` through the library `exp`.
    fn sigmoid_in_place(v: &mut [Self]);
    /// ELU (`x` for `x > 0`, else `α·(eˣ − 1)`) of every element of `v`, in place: `f32`
    /// through the vectorised [`elu_f32_in_place`](crate::special::elu_f32_in_place), `f64`
    /// through the library `exp_m1`.
    fn elu_in_place(v: &mut [Self], alpha: Self);
    /// Natural logarithm.
    fn ln(self) -> Self;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Hyperbolic tangent.
    fn tanh(self) -> Self;
    /// Absolute value.
    fn abs(self) -> Self;
    /// self^e for a real exponent.
    fn powf(self, e: Self) -> Self;
    /// Largest integer not greater than self.
    fn floor(self) -> Self;
    /// Smallest integer not less than self.
    fn ceil(self) -> Self;
    /// Error function (used by the exact GELU).
    fn erf(self) -> Self;
    /// `ln(1 + self)`, accurate near zero.
    fn ln_1p(self) -> Self;
    /// `e^self - 1`, accurate near zero.
    fn exp_m1(self) -> Self;
    /// True for NaN.
    fn is_nan(self) -> bool;
    /// True unless NaN or ±∞.
    fn is_finite(self) -> bool;
    /// The larger of two values; NaN propagates (as `torch.maximum`).
    fn max(self, other: Self) -> Self {
        if self.is_nan() || other.is_nan() {
            return Self::from_f64(f64::NAN);
        }
        if self >= other {
            self
        } else {
            other
        }
    }
    /// The smaller of two values; NaN propagates (as `torch.minimum`).
    fn min(self, other: Self) -> Self {
        if self.is_nan() || other.is_nan() {
            return Self::from_f64(f64::NAN);
        }
        if self <= other {
            self
        } else {
            other
        }
    }

    /// `dst = alpha · lhs · rhs (+ dst if accumulate)` on faer.
    ///
    /// `lhs` is `m × k`, `rhs` is `k × n` and `dst` is `m × n`, each described by a [`MatLayout`] over
    /// its slice. `parallel` lets faer use the global rayon pool; kernels that already run in parallel
    /// pass `false` so that only one level of threading is active at a time.
    ///
    /// # Panics
    /// If the shapes disagree or a layout reaches past the end of its slice.
    #[allow(clippy::too_many_arguments)]
    fn gemm(
        dst: &mut [Self],
        dst_l: MatLayout,
        lhs: &[Self],
        lhs_l: MatLayout,
        rhs: &[Self],
        rhs_l: MatLayout,
        alpha: Self,
        accumulate: bool,
        parallel: bool,
    );
}

fn check_gemm(
    dst_len: usize,
    d: MatLayout,
    lhs_len: usize,
    l: MatLayout,
    rhs_len: usize,
    r: MatLayout,
) {
    assert!(
        d.rows == l.rows && d.cols == r.cols && l.cols == r.rows,
        "gemm: shape mismatch, dst {}x{} = lhs {}x{} · rhs {}x{}",
        d.rows,
        d.cols,
        l.rows,
        l.cols,
        r.rows,
        r.cols
    );
    assert!(d.row_stride >= 0 && d.col_stride >= 0 && l.row_stride >= 0 && l.col_stride >= 0);
    assert!(
        r.row_stride >= 0 && r.col_stride >= 0,
        "gemm: negative strides are not supported"
    );
    assert!(
        d.extent() <= dst_len,
        "gemm: dst layout {d:?} exceeds its buffer of {dst_len}"
    );
    assert!(
        l.extent() <= lhs_len,
        "gemm: lhs layout {l:?} exceeds its buffer of {lhs_len}"
    );
    assert!(
        r.extent() <= rhs_len,
        "gemm: rhs layout {r:?} exceeds its buffer of {rhs_len}"
    );
}

/// The library `exp` of every element, in place.
fn exp_f64_in_place(v: &mut [f64]) {
    v.iter_mut().for_each(|x| *x = x.exp());
}

/// The sigmoid of every element by the library `exp`, in place (the scalar
/// [`sigmoid`](crate::ops::elementwise::sigmoid)).
fn sigmoid_f64_in_place(v: &mut [f64]) {
    v.iter_mut()
        .for_each(|x| *x = crate::ops::elementwise::sigmoid(*x));
}

/// ELU of every element by the library `exp_m1`, in place.
fn elu_f64_in_place(v: &mut [f64], alpha: f64) {
    v.iter_mut()
        .for_each(|x| *x = if *x > 0.0 { *x } else { alpha * x.exp_m1() });
}

macro_rules! impl_float {
    ($t:ty, $name:literal, $erf:path, $exp_slice:path, $sigmoid_slice:path, $elu_slice:path) => {
        impl Float for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            const INFINITY: Self = <$t>::INFINITY;
            const NEG_INFINITY: Self = <$t>::NEG_INFINITY;
            const EPSILON: Self = <$t>::EPSILON;
            const NAME: &'static str = $name;

            #[inline(always)]
            fn from_f64(v: f64) -> Self {
                v as $t
            }
            #[inline(always)]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline(always)]
            fn from_f32(v: f32) -> Self {
                v as $t
            }
            #[inline(always)]
            fn to_f32(self) -> f32 {
                self as f32
            }
            #[inline(always)]
            fn exp(self) -> Self {
                <$t>::exp(self)
            }
            fn exp_in_place(v: &mut [Self]) {
                $exp_slice(v)
            }
            fn sigmoid_in_place(v: &mut [Self]) {
                $sigmoid_slice(v)
            }
            fn elu_in_place(v: &mut [Self], alpha: Self) {
                $elu_slice(v, alpha)
            }
            #[inline(always)]
            fn ln(self) -> Self {
                <$t>::ln(self)
            }
            #[inline(always)]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline(always)]
            fn tanh(self) -> Self {
                <$t>::tanh(self)
            }
            #[inline(always)]
            fn abs(self) -> Self {
                <$t>::abs(self)
            }
            #[inline(always)]
            fn powf(self, e: Self) -> Self {
                <$t>::powf(self, e)
            }
            #[inline(always)]
            fn floor(self) -> Self {
                <$t>::floor(self)
            }
            #[inline(always)]
            fn ceil(self) -> Self {
                <$t>::ceil(self)
            }
            #[inline(always)]
            fn erf(self) -> Self {
                $erf(self)
            }
            #[inline(always)]
            fn ln_1p(self) -> Self {
                <$t>::ln_1p(self)
            }
            #[inline(always)]
            fn exp_m1(self) -> Self {
                <$t>::exp_m1(self)
            }
            #[inline(always)]
            fn is_nan(self) -> bool {
                <$t>::is_nan(self)
            }
            #[inline(always)]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }

            fn gemm(
                dst: &mut [Self],
                d: MatLayout,
                lhs: &[Self],
                l: MatLayout,
                rhs: &[Self],
                r: MatLayout,
                alpha: Self,
                accumulate: bool,
                parallel: bool,
            ) {
                check_gemm(dst.len(), d, lhs.len(), l, rhs.len(), r);
                if d.rows == 0 || d.cols == 0 {
                    return;
                }
                if l.cols == 0 {
                    if !accumulate {
                        for i in 0..d.rows {
                            for j in 0..d.cols {
                                dst[i * d.row_stride as usize + j * d.col_stride as usize] = 0.0;
                            }
                        }
                    }
                    return;
                }
                #[cfg(target_arch = "x86_64")]
                if crate::gemm_capped::capped_below_avx512() {
                    let elem = if std::mem::size_of::<Self>() == 4 {
                        crate::gemm_capped::Elem::F32
                    } else {
                        crate::gemm_capped::Elem::F64
                    };
                    // SAFETY: capped below AVX-512 on an AVX-512 CPU means AVX2 and FMA are
                    // there; `elem` names `Self`; `check_gemm` verified the shapes and that the
                    // views lie inside their slices.
                    unsafe {
                        crate::gemm_capped::gemm_avx2(
                            elem, dst, d, lhs, l, rhs, r, alpha, accumulate, parallel,
                        )
                    };
                    crate::kernels::simd::clear_upper_state_after_gemm(parallel);
                    return;
                }
                // SAFETY: `check_gemm` verified that every element each view addresses lies inside
                // its slice, and `dst` is borrowed mutably so it cannot alias `lhs` or `rhs`.
                let (dm, lm, rm) = unsafe {
                    (
                        MatMut::from_raw_parts_mut(
                            dst.as_mut_ptr(),
                            d.rows,
                            d.cols,
                            d.row_stride,
                            d.col_stride,
                        ),
                        MatRef::from_raw_parts(
                            lhs.as_ptr(),
                            l.rows,
                            l.cols,
                            l.row_stride,
                            l.col_stride,
                        ),
                        MatRef::from_raw_parts(
                            rhs.as_ptr(),
                            r.rows,
                            r.cols,
                            r.row_stride,
                            r.col_stride,
                        ),
                    )
                };
                let par = if parallel { Par::rayon(0) } else { Par::Seq };
                let beta = if accumulate {
                    Accum::Add
                } else {
                    Accum::Replace
                };
                faer::linalg::matmul::matmul(dm, beta, lm, rm, alpha, par);
                // faer's kernels leave the vector registers' upper state dirty, which slows every
                // later SSE instruction on the threads that ran them (see `clear_upper_state`).
                crate::kernels::simd::clear_upper_state_after_gemm(parallel);
            }
        }
    };
}

impl_float!(
    f32,
    "f32",
    crate::special::erf_f32,
    crate::special::exp_f32_in_place,
    crate::special::sigmoid_f32_in_place,
    crate::special::elu_f32_in_place
);
impl_float!(
    f64,
    "f64",
    crate::special::erf_f64,
    exp_f64_in_place,
    sigmoid_f64_in_place,
    elu_f64_in_place
);
