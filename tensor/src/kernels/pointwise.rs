//! A direct (GEMM-free) 1×1 convolution for few input channels: `y[n][co][p] = bias[co] +
//! Σ_ci w[co][ci] · x[n][ci][p]`, then an activation, written into a caller-provided buffer.
//!
//! Input rows of NCHW are contiguous pixel runs, so the kernel needs no packing: a register
//! tile of `CO` output channels × `V` vectors of `L` pixels (`L` = 64 bytes of `T`) accumulates
//! `w[co][ci] · x[ci][p..p+V·L]` over the input channels (one broadcast weight per channel and
//! row, `V` vector loads of `x` per channel shared by the `CO` rows), starting from the bias,
//! and applies the activation as the tile is stored. For a small reduction dimension
//! (`C_in` ≲ 128) this beats the packed GEMM, whose packing is then a large share of the work
//! (FastDepth's high-resolution pointwise convs). Tasks are `(image, block of output channels)`
//! pairs walking the pixels in cache-sized tiles. The summation order is `ci = 0, 1, …` from
//! the bias, so results differ from the GEMM path by rounding only.

use rayon::prelude::*;

use super::conv::Activation;
use super::simd::{dispatch, lanes, level, SimdLevel};
use crate::{ensure, Float, Result};

/// Pixels per cache tile (a `C_in × TILE` slab of the input stays in L2 across channel blocks).
const TILE: usize = 1024;

/// `CO` rows × `V·L` pixels starting at pixel `p0`: `rows[r][p0..]` = bias + Σ w·x.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn tile<T: Float, const L: usize, const CO: usize, const V: usize>(
    c_in: usize,
    hw: usize,
    x: &[T],
    w: &[T],
    bias: &[T; CO],
    p0: usize,
    rows: &mut [&mut [T]],
    act: Activation,
) {
    let mut acc = [[[T::ZERO; L]; V]; CO];
    for (a, &b) in acc.iter_mut().zip(bias) {
        *a = [[b; L]; V];
    }
    for ci in 0..c_in {
        let xr = &x[ci * hw + p0..][..V * L];
        let mut xv = [[T::ZERO; L]; V];
        for v in 0..V {
            xv[v] = xr[v * L..][..L].try_into().unwrap();
        }
        for r in 0..CO {
            let wv = w[r * c_in + ci];
            for v in 0..V {
                for l in 0..L {
                    acc[r][v][l] += wv * xv[v][l];
                }
            }
        }
    }
    for r in 0..CO {
        let out = &mut rows[r][p0..][..V * L];
        for v in 0..V {
            out[v * L..][..L].copy_from_slice(&acc[r][v]);
        }
        act.apply(out);
    }
}

/// Pixels `p0..p1` of `CO` rows, one pixel at a time (the tail after the vector tiles).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn scalar_tail<T: Float>(
    c_in: usize,
    hw: usize,
    x: &[T],
    w: &[T],
    bias: &[T],
    p0: usize,
    p1: usize,
    rows: &mut [&mut [T]],
    act: Activation,
) {
    for (r, row) in rows.iter_mut().enumerate() {
        for p in p0..p1 {
            let mut s = bias[r];
            for ci in 0..c_in {
                s += w[r * c_in + ci] * x[ci * hw + p];
            }
            row[p] = s;
        }
        act.apply(&mut row[p0..p1]);
    }
}

/// All pixels of the output rows `rows` (channels `co0..co0 + rows.len()`) of one image.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn block<T: Float, const L: usize, const CO: usize, const V: usize>(
    c_in: usize,
    hw: usize,
    x: &[T],
    w: &[T],
    bias: &[T],
    rows: &mut [&mut [T]],
    act: Activation,
) {
    let nrows = rows.len();
    let vec_end = hw / L * L;
    let mut t0 = 0;
    while t0 < hw {
        let t1 = (t0 + TILE).min(hw);
        let mut r0 = 0;
        while r0 < nrows {
            let cor = (nrows - r0).min(CO);
            let wr = &w[r0 * c_in..][..cor * c_in];
            let br = &bias[r0..r0 + cor];
            let rr = &mut rows[r0..r0 + cor];
            let mut p = t0;
            if cor == CO {
                let b: &[T; CO] = br.try_into().unwrap();
                while p + V * L <= t1 {
                    tile::<T, L, CO, V>(c_in, hw, x, wr, b, p, rr, act);
                    p += V * L;
                }
                while p + L <= t1.min(vec_end) {
                    tile::<T, L, CO, 1>(c_in, hw, x, wr, b, p, rr, act);
                    p += L;
                }
            } else {
                for (i, row) in rr.iter_mut().enumerate() {
                    let b = [br[i]];
                    let wi = &wr[i * c_in..][..c_in];
                    let mut q = p;
                    let one = std::slice::from_mut(row);
                    while q + V * L <= t1 {
                        tile::<T, L, 1, V>(c_in, hw, x, wi, &b, q, one, act);
                        q += V * L;
                    }
                    while q + L <= t1.min(vec_end) {
                        tile::<T, L, 1, 1>(c_in, hw, x, wi, &b, q, one, act);
                        q += L;
                    }
                    scalar_tail(c_in, hw, x, wi, &b, q, t1, one, act);
                }
                r0 += cor;
                continue;
            }
            scalar_tail(c_in, hw, x, wr, br, p, t1, rr, act);
            r0 += cor;
        }
        t0 = t1;
    }
}

/// Direct 1×1 convolution (stride 1, no padding) into `y`: `x` is `n × c_in × hw`, `w` is
/// `c_out × c_in`, `bias` has `c_out` elements, `y` (`n × c_out × hw`) is fully overwritten.
/// The lengths are checked; see the module documentation for when this beats the GEMM path.
#[allow(clippy::too_many_arguments)]
pub fn pointwise_forward_into<T: Float>(
    n: usize,
    c_in: usize,
    c_out: usize,
    hw: usize,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
    y: &mut [T],
) -> Result<()> {
    let op = "pointwise_forward_into";
    let d = format!("n {n}, c_in {c_in}, c_out {c_out}, pixels {hw}");
    ensure!(c_in >= 1 && c_out >= 1, op, "zero channels ({d})");
    ensure!(
        x.len() == n * c_in * hw,
        op,
        "x has {} elements, expected {} ({d})",
        x.len(),
        n * c_in * hw
    );
    ensure!(
        w.len() == c_out * c_in,
        op,
        "weight has {} elements, expected {} ({d})",
        w.len(),
        c_out * c_in
    );
    ensure!(
        y.len() == n * c_out * hw,
        op,
        "y has {} elements, expected {} ({d})",
        y.len(),
        n * c_out * hw
    );
    let zeros;
    let bias = match bias {
        Some(b) => {
            ensure!(
                b.len() == c_out,
                op,
                "bias has {} elements, expected {c_out} ({d})",
                b.len()
            );
            b
        }
        None => {
            zeros = vec![T::ZERO; c_out];
            &zeros
        }
    };
    if hw == 0 || n == 0 {
        return Ok(());
    }
    // Output-channel blocks per image: enough tasks for every thread, multiples of 4 rows.
    let threads = rayon::current_num_threads().max(1);
    let per = (c_out * n).div_ceil(2 * threads).div_ceil(n).max(1);
    let cob = per.div_ceil(4) * 4;
    let wide = level() == SimdLevel::Avx512;
    y.par_chunks_mut(c_out * hw)
        .enumerate()
        .flat_map(|(ni, yi)| {
            yi.par_chunks_mut(cob * hw)
                .enumerate()
                .map(move |(b, yb)| (ni, b, yb))
        })
        .for_each(|(ni, b, yb)| {
            let co0 = b * cob;
            let mut rows: Vec<&mut [T]> = yb.chunks_mut(hw).collect();
            let nr = rows.len();
            let xi = &x[ni * c_in * hw..][..c_in * hw];
            let wb = &w[co0 * c_in..][..nr * c_in];
            let bb = &bias[co0..co0 + nr];
            match (lanes::<T>(), wide) {
                (16, true) => dispatch(
                    #[inline(always)]
                    || block::<T, 16, 4, 4>(c_in, hw, xi, wb, bb, &mut rows, act),
                ),
                (16, false) => dispatch(
                    #[inline(always)]
                    || block::<T, 16, 4, 1>(c_in, hw, xi, wb, bb, &mut rows, act),
                ),
                (8, true) => dispatch(
                    #[inline(always)]
                    || block::<T, 8, 4, 4>(c_in, hw, xi, wb, bb, &mut rows, act),
                ),
                _ => dispatch(
                    #[inline(always)]
                    || block::<T, 8, 4, 1>(c_in, hw, xi, wb, bb, &mut rows, act),
                ),
            }
        });
    Ok(())
}
