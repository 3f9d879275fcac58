//! Elementwise ops with NumPy broadcasting, comparisons to masks, `where`, and unary activations.
//!
//! Broadcasting follows NumPy/PyTorch: shapes are aligned at their last dimension; each pair of
//! sizes must be equal or one of them 1. Masks are tensors of the same element type holding 0 or 1.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use super::{for_each_offset, par_map, par_zip, written_vec, PAR_THRESHOLD};
use crate::tensor::{numel, strides};
use crate::{Error, Float, Result, Tensor};

/// The broadcast shape of two shapes, or an error naming the op and both shapes.
pub fn broadcast_shape(op: &'static str, a: &[usize], b: &[usize]) -> Result<Vec<usize>> {
    let n = a.len().max(b.len());
    let mut out = vec![0; n];
    for i in 0..n {
        let da = if i + a.len() >= n {
            a[i + a.len() - n]
        } else {
            1
        };
        let db = if i + b.len() >= n {
            b[i + b.len() - n]
        } else {
            1
        };
        out[i] = if da == db || db == 1 {
            da
        } else if da == 1 {
            db
        } else {
            return Err(Error::mismatch(
                op,
                a,
                b,
                format!("dimension {i} of the broadcast: {da} vs {db}"),
            ));
        };
    }
    Ok(out)
}

/// Strides of `shape` read as if broadcast to `out` (0 along broadcast dimensions).
pub fn broadcast_strides(shape: &[usize], out: &[usize]) -> Vec<usize> {
    let st = strides(shape);
    let off = out.len() - shape.len();
    (0..out.len())
        .map(|i| {
            if i < off || shape[i - off] == 1 {
                0
            } else {
                st[i - off]
            }
        })
        .collect()
}

/// Materialises `x` broadcast to `shape` (a copy).
pub fn broadcast_to<T: Float>(x: &Tensor<T>, shape: &[usize]) -> Result<Tensor<T>> {
    let out = broadcast_shape("broadcast_to", x.shape(), shape)?;
    if out != shape {
        return Err(Error::mismatch(
            "broadcast_to",
            x.shape(),
            shape,
            "the tensor cannot be expanded to the target",
        ));
    }
    Ok(Tensor::from_parts(
        gather_broadcast(x.data(), x.shape(), shape),
        shape.to_vec(),
    ))
}

/// Reads `src` (of `shape`) at every index of `out`, row-major.
///
/// Two common layouts are block copies: a source that only lacks trailing dimensions (a
/// per-channel `N×C×1×1` expanded over `H×W`: each element fills a run) and one that only lacks
/// leading dimensions (a `C×H×W` repeated over `N`: the whole source is copied again and again).
fn gather_broadcast<T: Float>(src: &[T], shape: &[usize], out: &[usize]) -> Vec<T> {
    let n = numel(out);
    match (!src.is_empty()).then(|| blocks(shape, out)).flatten() {
        Some(Blocks::Runs(run)) => {
            let mut dst = Vec::with_capacity(n);
            for &v in src {
                dst.extend(std::iter::repeat_n(v, run));
            }
            return dst;
        }
        Some(Blocks::Repeats) => {
            let mut dst = Vec::with_capacity(n);
            while dst.len() < n {
                dst.extend_from_slice(src);
            }
            return dst;
        }
        None => {}
    }
    let bs = broadcast_strides(shape, out);
    let mut dst = Vec::with_capacity(n);
    for_each_offset(out, &bs, |o| dst.push(src[o]));
    dst
}

/// Applies `f` to `a` and `b` broadcast together.
pub fn zip_broadcast<T: Float>(
    op: &'static str,
    a: &Tensor<T>,
    b: &Tensor<T>,
    f: impl Fn(T, T) -> T + Sync + Send,
) -> Result<Tensor<T>> {
    if a.shape() == b.shape() {
        if let (Some(x), Some(y)) = (a.channels_last_data(), b.channels_last_data()) {
            // Both channels-last: the same element order, so the result keeps it.
            return Tensor::from_channels_last(par_zip(x, y, f), a.shape());
        }
        return Ok(Tensor::from_parts(
            par_zip(a.data(), b.data(), f),
            a.shape().to_vec(),
        ));
    }
    if b.numel() == 1 && b.ndim() <= a.ndim() {
        let (s, f) = (b.data()[0], &f);
        let shape = broadcast_shape(op, a.shape(), b.shape())?;
        return Ok(Tensor::from_parts(
            par_map(a.data(), move |x| f(x, s)),
            shape,
        ));
    }
    if a.numel() == 1 && a.ndim() <= b.ndim() {
        let (s, f) = (a.data()[0], &f);
        let shape = broadcast_shape(op, a.shape(), b.shape())?;
        return Ok(Tensor::from_parts(
            par_map(b.data(), move |y| f(s, y)),
            shape,
        ));
    }
    let out = broadcast_shape(op, a.shape(), b.shape())?;
    if a.shape() == out.as_slice() {
        if let Some(y) = zip_blocks(a.data(), b.data(), b.shape(), &out, &f) {
            return Ok(Tensor::from_parts(y, out));
        }
    }
    if b.shape() == out.as_slice() {
        if let Some(y) = zip_blocks(b.data(), a.data(), a.shape(), &out, &|y, x| f(x, y)) {
            return Ok(Tensor::from_parts(y, out));
        }
    }
    let (sa, sb) = (
        broadcast_strides(a.shape(), &out),
        broadcast_strides(b.shape(), &out),
    );
    let nd = out.len();
    let inner = out[nd - 1];
    let (ia, ib) = (sa[nd - 1], sb[nd - 1]);
    let mut dst = vec![T::ZERO; numel(&out)];
    if dst.is_empty() {
        return Ok(Tensor::from_parts(dst, out));
    }
    let outer_shape = &out[..nd - 1];
    let (ad, bd) = (a.data(), b.data());
    let row = |r: usize, chunk: &mut [T]| {
        // Offsets of row `r` in a and b.
        let (mut oa, mut ob, mut rem) = (0, 0, r);
        for d in (0..nd - 1).rev() {
            let i = rem % outer_shape[d];
            rem /= outer_shape[d];
            oa += i * sa[d];
            ob += i * sb[d];
        }
        for (j, o) in chunk.iter_mut().enumerate() {
            *o = f(ad[oa + j * ia], bd[ob + j * ib]);
        }
    };
    if dst.len() >= PAR_THRESHOLD {
        dst.par_chunks_mut(inner)
            .enumerate()
            .for_each(|(r, c)| row(r, c));
    } else {
        dst.chunks_mut(inner)
            .enumerate()
            .for_each(|(r, c)| row(r, c));
    }
    Ok(Tensor::from_parts(dst, out))
}

/// How a smaller operand of `small` shape lines up with the full `out` shape, when it does so in
/// whole blocks: `Runs(r)` when it lacks only trailing dimensions (each of its elements pairs
/// with a run of `r` consecutive elements: a per-channel `N×C×1×1` against `N×C×H×W`),
/// `Repeats` when it lacks only leading ones (it pairs with each consecutive block of its own
/// size: `C×H×W` against `N×C×H×W`).
#[derive(Clone, Copy)]
enum Blocks {
    Runs(usize),
    Repeats,
}

fn blocks(small: &[usize], out: &[usize]) -> Option<Blocks> {
    let mut padded = vec![1; out.len().checked_sub(small.len())?];
    padded.extend_from_slice(small);
    let expanded = padded.iter().rev().take_while(|&&d| d == 1).count();
    let lead = out.len() - expanded;
    if padded[..lead] == out[..lead] {
        return Some(Blocks::Runs(numel(&out[lead..])));
    }
    let ones = padded.iter().take_while(|&&d| d == 1).count();
    (padded[ones..] == out[ones..]).then_some(Blocks::Repeats)
}

/// `f(full[i], small[broadcast i])` for a `small` operand that lines up in whole blocks
/// ([`blocks`]); `None` otherwise. Parallel over blocks of at least a few thousand elements.
fn zip_blocks<T: Float>(
    full: &[T],
    small: &[T],
    small_shape: &[usize],
    out: &[usize],
    f: &(impl Fn(T, T) -> T + Sync),
) -> Option<Vec<T>> {
    if small.is_empty() || full.is_empty() {
        return None;
    }
    let blocks = blocks(small_shape, out)?;
    // A unit is the part of `full` one element of `small` (a run) or all of it (a repeat) covers.
    let unit = match blocks {
        Blocks::Runs(run) => run,
        Blocks::Repeats => small.len(),
    };
    // Several units per task when they are short.
    let units = (4096 / unit.max(1)).max(1);
    let body = |(k, (d, x)): (usize, (&mut [MaybeUninit<T>], &[T]))| {
        for (u, (d, x)) in d.chunks_mut(unit).zip(x.chunks(unit)).enumerate() {
            match blocks {
                Blocks::Runs(_) => {
                    let v = small[k * units + u];
                    d.iter_mut().zip(x).for_each(|(o, &a)| {
                        o.write(f(a, v));
                    });
                }
                Blocks::Repeats => {
                    for ((o, &a), &b) in d.iter_mut().zip(x).zip(small) {
                        o.write(f(a, b));
                    }
                }
            }
        }
    };
    let fill = |dst: &mut [MaybeUninit<T>]| {
        if full.len() >= PAR_THRESHOLD {
            dst.par_chunks_mut(unit * units)
                .zip(full.par_chunks(unit * units))
                .enumerate()
                .for_each(body);
        } else {
            dst.chunks_mut(unit * units)
                .zip(full.chunks(unit * units))
                .enumerate()
                .for_each(body);
        }
    };
    // SAFETY: `dst` is chunked exactly as `full` (same length), and every chunk is zipped with
    // the chunk of `full` of its length, element by element; a repeat's unit is `small.len()`
    // long, so the zip with `small` covers it too.
    Some(unsafe { written_vec(full.len(), fill) })
}

macro_rules! binary_ops {
    ($($(#[$doc:meta])* $name:ident => $f:expr;)*) => {
        impl<T: Float> Tensor<T> {
            $(
                $(#[$doc])*
                pub fn $name(&self, other: &Self) -> Result<Self> {
                    zip_broadcast(stringify!($name), self, other, $f)
                }
            )*
        }
    };
}

binary_ops! {
    /// `self + other`, broadcasting.
    add => |a, b| a + b;
    /// `self - other`, broadcasting.
    sub => |a, b| a - b;
    /// `self * other`, broadcasting.
    mul => |a, b| a * b;
    /// `self / other`, broadcasting.
    div => |a, b| a / b;
    /// `self ^ other` elementwise (`torch.pow`), broadcasting.
    pow => |a: T, b| a.powf(b);
    /// Elementwise maximum (NaN propagates), broadcasting.
    maximum => |a: T, b| a.max(b);
    /// Elementwise minimum (NaN propagates), broadcasting.
    minimum => |a: T, b| a.min(b);
    /// Mask of `self == other` (1 or 0), broadcasting.
    eq => |a, b| if a == b { T::ONE } else { T::ZERO };
    /// Mask of `self != other`.
    ne => |a, b| if a != b { T::ONE } else { T::ZERO };
    /// Mask of `self < other`.
    lt => |a, b| if a < b { T::ONE } else { T::ZERO };
    /// Mask of `self <= other`.
    le => |a, b| if a <= b { T::ONE } else { T::ZERO };
    /// Mask of `self > other`.
    gt => |a, b| if a > b { T::ONE } else { T::ZERO };
    /// Mask of `self >= other`.
    ge => |a, b| if a >= b { T::ONE } else { T::ZERO };
}

impl<T: Float> Tensor<T> {
    /// `self += other` for tensors of the same shape, written into `self`'s storage when no other
    /// tensor shares it (gradient accumulation without a new buffer); otherwise a new tensor.
    pub fn add_assign(&mut self, other: &Self) -> Result<()> {
        if self.shape() == other.shape() {
            if let Some(dst) = self.data_mut_unshared() {
                let src = other.data();
                if dst.len() >= crate::ops::PAR_THRESHOLD {
                    dst.par_chunks_mut(4096)
                        .zip(src.par_chunks(4096))
                        .for_each(|(d, s)| d.iter_mut().zip(s).for_each(|(d, &s)| *d += s));
                } else {
                    dst.iter_mut().zip(src).for_each(|(d, &s)| *d += s);
                }
                return Ok(());
            }
        }
        *self = self.add(other)?;
        Ok(())
    }
}

/// `torch.where(mask != 0, a, b)` with all three broadcast together.
pub fn where_<T: Float>(mask: &Tensor<T>, a: &Tensor<T>, b: &Tensor<T>) -> Result<Tensor<T>> {
    let s = broadcast_shape("where", mask.shape(), a.shape())?;
    let s = broadcast_shape("where", &s, b.shape())?;
    // Operands of the full shape or single values (a masked fill): read in place, in parallel.
    fn source<'t, T: Float>(t: &'t Tensor<T>, s: &[usize]) -> Option<Source<'t, T>> {
        match t.numel() {
            1 => Some(Source::Scalar(t.data()[0])),
            _ if t.shape() == s => Some(Source::Full(t.data())),
            _ => None,
        }
    }
    if let (Some(m), Some(x), Some(y)) = (source(mask, &s), source(a, &s), source(b, &s)) {
        let data = super::fill_chunks(numel(&s), |i, out| {
            for (j, o) in out.iter_mut().enumerate() {
                let k = i + j;
                o.write(if m.at(k) != T::ZERO { x.at(k) } else { y.at(k) });
            }
        });
        return Ok(Tensor::from_parts(data, s));
    }
    let (m, a, b) = (
        broadcast_to(mask, &s)?,
        broadcast_to(a, &s)?,
        broadcast_to(b, &s)?,
    );
    let data = m
        .data()
        .iter()
        .zip(a.data())
        .zip(b.data())
        .map(|((&m, &x), &y)| if m != T::ZERO { x } else { y })
        .collect();
    Ok(Tensor::from_parts(data, s))
}

/// An operand of [`where_`] read in place: data of the output's shape, or one value.
#[derive(Clone, Copy)]
enum Source<'a, T> {
    Full(&'a [T]),
    Scalar(T),
}

impl<T: Float> Source<'_, T> {
    #[inline(always)]
    fn at(self, i: usize) -> T {
        match self {
            Source::Full(v) => v[i],
            Source::Scalar(s) => s,
        }
    }
}

impl<T: Float> Tensor<T> {
    /// `torch.where(self != 0, a, b)`: `self` is the mask.
    pub fn select(&self, a: &Self, b: &Self) -> Result<Self> {
        where_(self, a, b)
    }
    /// `self + s`.
    pub fn add_scalar(&self, s: T) -> Self {
        self.map(move |v| v + s)
    }
    /// `self * s`.
    pub fn mul_scalar(&self, s: T) -> Self {
        self.map(move |v| v * s)
    }
    /// `self ^ e` for a scalar exponent.
    pub fn powf(&self, e: T) -> Self {
        self.map(move |v| v.powf(e))
    }
    /// `-self`.
    pub fn neg(&self) -> Self {
        self.map(|v| -v)
    }
    /// `|self|`.
    pub fn abs(&self) -> Self {
        self.map(|v| v.abs())
    }
    /// `e^self`, on the vector `exp` of [`Float::exp_in_place`] (for `f32`: within 2 ulp, 0 where
    /// the exact value is subnormal; see `special::exp_f32_branchless`).
    pub fn exp(&self) -> Self {
        let v = super::par_copy_apply(self.data(), T::exp_in_place);
        Tensor::from_parts(v, self.shape().to_vec())
    }
    /// Natural logarithm.
    pub fn ln(&self) -> Self {
        self.map(|v| v.ln())
    }
    /// Square root.
    pub fn sqrt(&self) -> Self {
        self.map(|v| v.sqrt())
    }
    /// `1 / sqrt(self)`.
    pub fn rsqrt(&self) -> Self {
        self.map(|v| T::ONE / v.sqrt())
    }
    /// `self²`.
    pub fn square(&self) -> Self {
        self.map(|v| v * v)
    }
    /// `1 / self`.
    pub fn recip(&self) -> Self {
        self.map(|v| T::ONE / v)
    }
    /// Logistic sigmoid `1 / (1 + e^-x)`, computed without overflow for large |x|; vectorised
    /// for `f32` ([`Float::sigmoid_in_place`]).
    pub fn sigmoid(&self) -> Self {
        let v = super::par_copy_apply(self.data(), T::sigmoid_in_place);
        Tensor::from_parts(v, self.shape().to_vec())
    }
    /// Hyperbolic tangent.
    pub fn tanh(&self) -> Self {
        self.map(|v| v.tanh())
    }
    /// `max(x, 0)`.
    pub fn relu(&self) -> Self {
        self.map(|v| if v > T::ZERO { v } else { T::ZERO })
    }
    /// `min(max(x, 0), 6)`.
    pub fn relu6(&self) -> Self {
        self.map(|v| {
            if v <= T::ZERO {
                T::ZERO
            } else if v >= T::from_f64(6.0) {
                T::from_f64(6.0)
            } else {
                v
            }
        })
    }
    /// `x` for `x > 0`, else `slope·x`.
    pub fn leaky_relu(&self, slope: T) -> Self {
        self.map(move |v| if v > T::ZERO { v } else { v * slope })
    }
    /// `x` for `x > 0`, else `alpha·(e^x − 1)`; vectorised for `f32` ([`Float::elu_in_place`]).
    pub fn elu(&self, alpha: T) -> Self {
        let v = super::par_copy_apply(self.data(), |v| T::elu_in_place(v, alpha));
        Tensor::from_parts(v, self.shape().to_vec())
    }
    /// Exact GELU `x·Φ(x) = x/2·(1 + erf(x/√2))` (PyTorch's default `approximate='none'`).
    pub fn gelu(&self) -> Self {
        self.map(gelu)
    }
    /// GELU with PyTorch's `approximate='tanh'`.
    pub fn gelu_tanh(&self) -> Self {
        self.map(|x| {
            let k = T::from_f64((2.0 / std::f64::consts::PI).sqrt());
            T::from_f64(0.5) * x * (T::ONE + (k * (x + T::from_f64(0.044715) * x * x * x)).tanh())
        })
    }
    /// `softplus(x) = 1/β · ln(1 + e^{βx})`, linear where `βx > threshold` (PyTorch: β=1, threshold=20).
    pub fn softplus(&self, beta: T, threshold: T) -> Self {
        self.map(move |x| softplus(x, beta, threshold))
    }
    /// Clamps into `[lo, hi]`; either bound may be absent (NaN stays NaN).
    pub fn clamp(&self, lo: Option<T>, hi: Option<T>) -> Self {
        self.map(move |v| {
            let mut v = v;
            if let Some(l) = lo {
                if v < l {
                    v = l;
                }
            }
            if let Some(h) = hi {
                if v > h {
                    v = h;
                }
            }
            v
        })
    }
}

/// Logistic sigmoid of one value, stable for large |x|.
pub fn sigmoid<T: Float>(v: T) -> T {
    if v >= T::ZERO {
        T::ONE / (T::ONE + (-v).exp())
    } else {
        let e = v.exp();
        e / (T::ONE + e)
    }
}

/// Exact GELU of one value.
pub fn gelu<T: Float>(x: T) -> T {
    T::from_f64(0.5) * x * (T::ONE + (x * T::from_f64(std::f64::consts::FRAC_1_SQRT_2)).erf())
}

/// Softplus of one value with PyTorch's threshold rule.
pub fn softplus<T: Float>(x: T, beta: T, threshold: T) -> T {
    if x * beta > threshold {
        x
    } else {
        (x * beta).exp().ln_1p() / beta
    }
}
