//! Depthwise forward on NCHW planes, vectorised along the output row: no channel-blocked
//! repacking of the input or the output.
//!
//! A task takes a run of `(image, output channel)` planes. For each it copies the input plane
//! `oc / m` into a zero-padded scratch split by column phase: with horizontal stride `s`, phase
//! `φ` holds the padded columns `φ, φ + s, φ + 2s, …`, so output column `ox` and kernel column
//! `kx` read phase `(kx·d) mod s` at index `ox + ⌊kx·d / s⌋` — a contiguous run for every tap,
//! whatever the stride and dilation. Each output row is then computed `L·R` pixels at a time
//! with the accumulators in registers (`acc += w[ky][kx] · row[ox + off]` over the taps),
//! biased from the start, and written out with the activation applied; the vectors left over
//! run in one block of as many accumulators. Planes of one or two vectors per row (14×14 and
//! 7×7 in f32 on AVX2) compute two or four rows at a time instead, so that every block keeps
//! `R` independent addition chains. The tap loops check their scratch window once per block
//! and load without bounds checks.
//!
//! Against the channel-blocked kernel of [`super::depthwise`], this reads the input once and
//! writes the output once, where the blocked one transposes both; that matters most for the
//! small batch-1 planes of inference, where the transposes are most of the work.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use super::conv::{Activation, ConvPlan};
use super::im2col::with_scratch;
use super::simd::{dispatch, level, load_lanes, SimdLevel};
use crate::Float;

/// Scratch geometry of one plane: rows, phases (the stride), phase width, padded output width.
#[derive(Clone, Copy)]
struct Layout {
    rows: usize,
    phases: usize,
    width: usize,
    wo_pad: usize,
}

impl Layout {
    fn new(p: &ConvPlan, lanes: usize) -> Layout {
        let rows = (p.ho - 1) * p.sh + (p.kh - 1) * p.dh + 1;
        let wo_pad = p.wo.div_ceil(lanes) * lanes;
        let reach = (p.kw - 1) * p.dw / p.sw;
        let width = (wo_pad + reach + 1).max((p.pl + p.w).div_ceil(p.sw));
        Layout {
            rows,
            phases: p.sw,
            width,
            wo_pad,
        }
    }
    fn len(&self) -> usize {
        self.rows * self.phases * self.width
    }
}

/// One plane's work: the geometry, its scratch layout and tap offsets, its input plane, kernel,
/// bias and activation.
struct Plane<'a, T: Float> {
    p: &'a ConvPlan,
    lay: &'a Layout,
    cols: &'a [usize],
    x: &'a [T],
    w: &'a [T],
    bias: T,
    act: Activation,
}

/// Copies input plane `x` (`h × w`) into the phase-split scratch `s`. Only the positions of
/// input pixels are written, the same ones for every plane of a geometry: the padding, zeroed
/// once per task, stays zero.
#[inline(always)]
fn fill<T: Float>(p: &ConvPlan, lay: &Layout, x: &[T], s: &mut [T]) {
    let (st, ph_len) = (p.sw, lay.rows * lay.width);
    for r in 0..lay.rows {
        let Some(ih) = r.checked_sub(p.pt).filter(|&ih| ih < p.h) else {
            continue;
        };
        let src = &x[ih * p.w..][..p.w];
        if st == 1 {
            s[r * lay.width + p.pl..][..p.w].copy_from_slice(src);
            continue;
        }
        if st == 2 {
            // Columns in pairs: iw = 2i goes to phase pl mod 2, iw = 2i + 1 to the other one.
            let a = p.pl % 2;
            let (ia, ib) = (p.pl / 2, p.pl.div_ceil(2));
            let base = r * lay.width;
            let (lo, hi) = s.split_at_mut(ph_len);
            let (even, odd) = (&mut lo[base..][..lay.width], &mut hi[base..][..lay.width]);
            let (da, db) = if a == 0 { (even, odd) } else { (odd, even) };
            let pairs = src.chunks_exact(2);
            if let [last] = pairs.remainder() {
                da[ia + p.w / 2] = *last;
            }
            for ((pair, x), y) in pairs.zip(&mut da[ia..]).zip(&mut db[ib..]) {
                *x = pair[0];
                *y = pair[1];
            }
            continue;
        }
        // Phase φ takes the input columns iw ≡ φ − pl (mod s), at consecutive indices.
        for phase in 0..st {
            let iw0 = (phase + st - p.pl % st) % st;
            if iw0 >= p.w {
                continue;
            }
            let dst = &mut s[phase * ph_len + r * lay.width + (iw0 + p.pl) / st..];
            for (d, &v) in dst.iter_mut().zip(src[iw0..].iter().step_by(st)) {
                *d = v;
            }
        }
    }
}

/// Where kernel column `kx` reads in the scratch, relative to the output column: phase
/// `(kx·d) mod s` and index `⌊kx·d / s⌋`, as one offset.
fn col_offsets(p: &ConvPlan, lay: &Layout) -> Vec<usize> {
    (0..p.kw)
        .map(|kx| {
            let off = kx * p.dw;
            (off % p.sw) * lay.rows * lay.width + off / p.sw
        })
        .collect()
}

/// `V·L` output pixels starting at `x0` of each of the `RW` output rows whose first kernel rows
/// start at scratch offsets `row0`, `row0 + row_gap`, …, into `out[r·out_step + x0..][..V·L]`.
/// `KH × KW` is the kernel: called with constants it unrolls the tap loops and keeps the `V·RW`
/// accumulators in registers, each its own addition chain. A wide row runs `RW = 1` blocks of
/// `V = R` vectors; a plane narrower than `L·R` runs several rows at a time so that it still
/// keeps `R` chains. Every output sums its taps in the same order whatever the block.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn chunk_grid<
    T: Float,
    const L: usize,
    const V: usize,
    const RW: usize,
    const KH: usize,
    const KW: usize,
>(
    row_step: usize,
    row_gap: usize,
    cols: &[usize; KW],
    s: &[T],
    w: &[T; 64],
    bias: T,
    row0: usize,
    x0: usize,
    out: &mut [T],
    out_step: usize,
) {
    let mut acc = [[[bias; L]; V]; RW];
    let base = row0 + x0;
    let far = (RW - 1) * row_gap + (KH - 1) * row_step + cols.iter().max().copied().unwrap_or(0);
    assert!(
        base + far + L * V <= s.len(),
        "depthwise rows: scratch window"
    );
    for ky in 0..KH {
        for kx in 0..KW {
            let wv = w[ky * KW + kx];
            for (r, ar) in acc.iter_mut().enumerate() {
                let off = base + r * row_gap + ky * row_step + cols[kx];
                for (j, a) in ar.iter_mut().enumerate() {
                    // SAFETY: off + j·L + L ≤ base + far + L·V ≤ s.len(), asserted above
                    // (cols[kx] ≤ max(cols), r < RW, ky < KH, j < V).
                    let v = unsafe { load_lanes::<T, L>(s, off + j * L) };
                    for (a, &v) in a.iter_mut().zip(&v) {
                        *a += wv * v;
                    }
                }
            }
        }
    }
    for (r, ar) in acc.iter().enumerate() {
        let o = &mut out[r * out_step + x0..][..L * V];
        for (o, a) in o.chunks_exact_mut(L).zip(ar) {
            o.copy_from_slice(a);
        }
    }
}

/// Rows per block of a narrow plane with `nv` vectors per row: the larger of 4 and 2 rows
/// whose `nv·rows` accumulators fit the level's `r` (at most 4) and that the plane has (`ho`);
/// 1 when neither fits (the plane then runs row by row). Eight accumulators on AVX2 (`r = 8`,
/// for wide rows as well) measured slower than four on the FastDepth planes: LLVM computes the
/// products ahead of their strictly ordered additions and spills them.
fn grid_rows(nv: usize, r: usize, ho: usize) -> usize {
    debug_assert!(r <= 4, "grid! lists the blocks of at most 4 accumulators");
    [4, 2]
        .into_iter()
        .find(|&rw| nv * rw <= r && rw <= ho)
        .unwrap_or(1)
}

/// Applies `act` to a finished output row and writes it to its place `dst` in the output.
#[inline(always)]
fn store_row<T: Float>(act: Activation, row: &mut [T], dst: &mut [MaybeUninit<T>]) {
    act.apply(row);
    crate::ops::write_copy(dst, row);
}

/// One plane with a `KH × KW` kernel known at compile time (at most 64 taps): fill the
/// scratch, then every output row through `row` (`wo_pad` long).
#[inline(always)]
fn plane_fixed<T: Float, const L: usize, const R: usize, const KH: usize, const KW: usize>(
    job: &Plane<'_, T>,
    s: &mut [T],
    row: &mut [T],
    y: &mut [MaybeUninit<T>],
) {
    let Plane {
        p,
        lay,
        cols,
        x,
        w,
        bias,
        act,
    } = *job;
    let cols: &[usize; KW] = cols.try_into().expect("one offset per kernel column");
    let mut wk = [T::ZERO; 64];
    wk[..KH * KW].copy_from_slice(&w[..KH * KW]);
    fill(p, lay, x, s);
    let row_step = p.dh * lay.width;
    let nv = lay.wo_pad / L;
    let rw = grid_rows(nv, R, p.ho);
    if rw > 1 {
        // Narrow planes: blocks of `rw` output rows (see `chunk_grid`), into `rw` row buffers;
        // a last partial block starts at `ho - rw` and recomputes rows already written.
        let (gap, n) = (p.sh * lay.width, lay.wo_pad);
        let mut oh = 0;
        while oh < p.ho {
            let top = oh.min(p.ho - rw);
            let row0 = top * gap;
            macro_rules! grid {
                ($(($v:literal, $r:literal))*) => {
                    match (nv, rw) {
                        $(($v, $r) => chunk_grid::<T, L, $v, $r, KH, KW>(
                            row_step, gap, cols, s, &wk, bias, row0, 0, row, n,
                        ),)*
                        _ => unreachable!("grid_rows picks one of the listed blocks"),
                    }
                };
            }
            grid!((1, 2)(1, 4)(2, 2));
            for r in 0..rw {
                let dst = &mut y[(top + r) * p.wo..][..p.wo];
                store_row(act, &mut row[r * n..][..p.wo], dst);
            }
            oh = top + rw;
        }
        return;
    }
    for oh in 0..p.ho {
        let row0 = oh * p.sh * lay.width;
        let mut x0 = 0;
        while x0 + L * R <= lay.wo_pad {
            chunk_grid::<T, L, R, 1, KH, KW>(row_step, 0, cols, s, &wk, bias, row0, x0, row, 0);
            x0 += L * R;
        }
        // The remaining vectors in one pass, with as many accumulators as vectors.
        macro_rules! tail {
            ($($k:literal)*) => {
                match (lay.wo_pad - x0) / L {
                    0 => {}
                    $($k => chunk_grid::<T, L, $k, 1, KH, KW>(
                        row_step, 0, cols, s, &wk, bias, row0, x0, row, 0,
                    ),)*
                    _ => unreachable!("fewer than R vectors remain"),
                }
            };
        }
        tail!(1 2 3);
        store_row(act, &mut row[..p.wo], &mut y[oh * p.wo..][..p.wo]);
    }
}

/// One plane with any kernel: each tap adds `w · (shifted scratch row)` to the output row.
#[inline(always)]
fn plane_any<T: Float>(job: &Plane<'_, T>, s: &mut [T], row: &mut [T], y: &mut [MaybeUninit<T>]) {
    let Plane {
        p,
        lay,
        cols,
        x,
        w,
        bias,
        act,
    } = *job;
    fill(p, lay, x, s);
    let n = lay.wo_pad;
    for oh in 0..p.ho {
        let row = &mut row[..n];
        row.fill(bias);
        for ky in 0..p.kh {
            let base = (oh * p.sh + ky * p.dh) * lay.width;
            for (kx, &c) in cols.iter().enumerate() {
                let wv = w[ky * p.kw + kx];
                for (o, &v) in row.iter_mut().zip(&s[base + c..][..n]) {
                    *o += wv * v;
                }
            }
        }
        store_row(act, &mut row[..p.wo], &mut y[oh * p.wo..][..p.wo]);
    }
}

fn forward_lanes<T: Float, const L: usize, const R: usize>(
    p: &ConvPlan,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
    y: &mut [MaybeUninit<T>],
) {
    let (c_in, c_out, m) = (p.c_in(), p.c_out(), p.cog);
    let (hw, howo, taps) = (p.h * p.w, p.ho * p.wo, p.kh * p.kw);
    let lay = Layout::new(p, L);
    let cols = col_offsets(p, &lay);
    // Planes per task: enough work (≥ 16k output pixels) to amortise a task's overhead.
    let per_task = (16_384 / howo.max(1)).clamp(1, 64);
    y.par_chunks_mut(howo * per_task)
        .enumerate()
        .for_each(|(t, ys)| {
            with_scratch(lay.len() + R * lay.wo_pad, |buf: &mut [T]| {
                let (s, row) = buf.split_at_mut(lay.len());
                s.fill(T::ZERO);
                dispatch(
                    #[inline(always)]
                    || {
                        for (j, yp) in ys.chunks_mut(howo).enumerate() {
                            let pi = t * per_task + j;
                            let (ni, oc) = (pi / c_out, pi % c_out);
                            let job = Plane {
                                p,
                                lay: &lay,
                                cols: &cols,
                                x: &x[(ni * c_in + oc / m) * hw..][..hw],
                                w: &w[oc * taps..][..taps],
                                bias: bias.map_or(T::ZERO, |b| b[oc]),
                                act,
                            };
                            match (p.kh, p.kw) {
                                (3, 3) => plane_fixed::<T, L, R, 3, 3>(&job, s, row, yp),
                                (5, 5) => plane_fixed::<T, L, R, 5, 5>(&job, s, row, yp),
                                _ => plane_any(&job, s, row, yp),
                            }
                        }
                    },
                );
            })
        });
}

/// Depthwise forward `y[n][co] = act(bias[co] + x[n][co / m] ⋆ w[co])` on NCHW rows; `y`
/// (`N × C_out × Ho × Wo`) is fully overwritten. Any stride, dilation, padding and multiplier.
pub(crate) fn forward_uninit<T: Float>(
    p: &ConvPlan,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
    y: &mut [MaybeUninit<T>],
) {
    assert_eq!(
        y.len(),
        p.n * p.c_out() * p.ho * p.wo,
        "depthwise rows: output length"
    );
    if p.ho == 0 || p.wo == 0 {
        return;
    }
    // One vector register per `L` lanes: 32 bytes (AVX2), 64 bytes (AVX-512); four of them per
    // chunk keep the accumulators, the weight and the loads in registers.
    let wide = level() == SimdLevel::Avx512;
    match (std::mem::size_of::<T>(), wide) {
        (4, true) => forward_lanes::<T, 16, 4>(p, x, w, bias, act, y),
        (4, false) => forward_lanes::<T, 8, 4>(p, x, w, bias, act, y),
        (_, true) => forward_lanes::<T, 8, 4>(p, x, w, bias, act, y),
        _ => forward_lanes::<T, 4, 4>(p, x, w, bias, act, y),
    }
}
