//! Winograd F(4×4, 3×3) convolution (Lavin & Gray 2015, interpolation points 0, ±1, ±2, ∞) for
//! 3×3, stride-1, dilation-1 convs: forward and weight gradient.
//!
//! The output plane is cut into 4×4 tiles; tile `(ty, tx)` reads the 6×6 input patch starting at
//! row `4·ty - pt`, column `4·tx - pl` (zero outside the input). With
//!
//! ```text
//!      ⎡4  0 -5  0  1  0⎤        ⎡ 1/4     0     0 ⎤
//!      ⎢0 -4 -4  1  1  0⎥        ⎢-1/6  -1/6  -1/6 ⎥        ⎡1  1  1  1  1  0⎤
//! Bᵀ = ⎢0  4 -4 -1  1  0⎥    G = ⎢-1/6   1/6  -1/6 ⎥   Aᵀ = ⎢0  1 -1  2 -2  0⎥
//!      ⎢0 -2 -1  2  1  0⎥        ⎢1/24  1/12   1/6 ⎥        ⎢0  1  1  4  4  0⎥
//!      ⎢0  2 -1 -2  1  0⎥        ⎢1/24 -1/12   1/6 ⎥        ⎣0  1 -1  8 -8  1⎦
//!      ⎣0  4  0 -5  0  1⎦        ⎣   0     0     1 ⎦
//! ```
//!
//! a tile of one output channel is `Aᵀ [Σ_ci (G g Gᵀ) ⊙ (Bᵀ d B)] A`: 36 multiplies per input
//! channel and tile of 16 outputs instead of 144 (F(2×2, 3×3) in `winograd`: 64). Over all
//! channels the 36 elements of the transformed domain are 36 independent GEMMs
//! `M_e (C_out/g × tiles) = U_e (C_out/g × C_in/g) · V_e (C_in/g × tiles)`. Per output the input
//! and output transforms also touch fewer values than F(2×2, 3×3)'s (2.25 transformed values per
//! output instead of 4), which is what makes it pay on the narrow, wide-plane convs of the
//! decoders, whose time goes into the transforms.
//!
//! The shared driver (`winograd_driver`, through [`F4`]) runs the forward (which also serves the
//! stride-1 input gradient, run by `conv` as a forward conv of `dy`) and the weight gradient, the
//! adjoint: `Ū_e = Σ_tiles (A dY Aᵀ)_e · V_eᵀ` and `dW = Gᵀ Ū G`. This module holds the
//! transforms and the rule.
//!
//! The coefficients are not dyadic, so the f32 result carries several times F(2×2, 3×3)'s
//! rounding error (bounded in `tests/it/winograd_props.rs`); in f64 the property tests hold it
//! to the reference loops within 1e-10 like the other kernels.

use rayon::prelude::*;

use super::conv::{Activation, ConvPlan, SendPtr};
use super::winograd_driver::Variant;
use crate::Float;

/// Elements of the transformed domain: a 6×6 tile.
const E: usize = 36;

/// Elements per step of the row transforms. With six input and up to six output rows a plain
/// loop over slices does not vectorise (LLVM gives up on the runtime alias checks between twelve
/// pointers), so the rows are read into fixed-size local arrays, transformed there and stored.
const LANES: usize = 8;

/// Splits one padded row into its four column phases: `ph[r][k] = row[4k + r]` where
/// `row[j] = src[j - pl]` (zero outside `src`), for `k` in `0..n4`; `ph` is `4 × n4`.
#[inline(always)]
fn deinterleave4<T: Float>(src: &[T], pl: usize, n4: usize, ph: &mut [T]) {
    let w = src.len();
    let (p0, rest) = ph.split_at_mut(n4);
    let (p1, rest) = rest.split_at_mut(n4);
    let (p2, p3) = rest.split_at_mut(n4);
    let p3 = &mut p3[..n4];
    // Whole quads: 0 <= 4k - pl and 4k - pl + 3 < w.
    let klo = pl.div_ceil(4).min(n4);
    let khi = if w + pl >= 4 {
        ((w + pl - 4) / 4 + 1).min(n4).max(klo)
    } else {
        klo
    };
    let at = |j: isize| -> T {
        if j >= 0 && (j as usize) < w {
            src[j as usize]
        } else {
            T::ZERO
        }
    };
    for k in (0..klo).chain(khi..n4) {
        let j = 4 * k as isize - pl as isize;
        p0[k] = at(j);
        p1[k] = at(j + 1);
        p2[k] = at(j + 2);
        p3[k] = at(j + 3);
    }
    let cnt = khi - klo;
    if cnt == 0 {
        return;
    }
    let s = &src[4 * klo - pl..][..4 * cnt];
    let mut ps = [
        &mut p0[klo..khi],
        &mut p1[klo..khi],
        &mut p2[klo..khi],
        &mut p3[klo..khi],
    ];
    if cnt >= LANES {
        for k0 in chunk_starts(cnt) {
            let a: [T; 4 * LANES] = s[4 * k0..][..4 * LANES].try_into().unwrap();
            for (r, pr) in ps.iter_mut().enumerate() {
                let mut v = [T::ZERO; LANES];
                for (l, vl) in v.iter_mut().enumerate() {
                    *vl = a[4 * l + r];
                }
                pr[k0..k0 + LANES].copy_from_slice(&v);
            }
        }
    } else {
        for (k, quad) in s.chunks_exact(4).enumerate() {
            for (pr, &q) in ps.iter_mut().zip(quad) {
                pr[k] = q;
            }
        }
    }
}

/// Starts of the [`LANES`]-wide chunks that cover `0..n` (`n >= LANES`): every multiple of
/// `LANES` below `n - LANES`, then `n - LANES`, so that the last chunk overlaps the one before
/// instead of leaving a tail. Only for passes whose outputs do not alias their inputs, where
/// computing an element twice writes the same value twice.
#[inline(always)]
fn chunk_starts(n: usize) -> impl Iterator<Item = usize> {
    debug_assert!(n >= LANES);
    (0..n - LANES)
        .step_by(LANES)
        .chain(std::iter::once(n - LANES))
}

/// `Bᵀ d` for one column `d` of six values.
#[inline(always)]
fn bt_col<T: Float>(d: [T; 6]) -> [T; 6] {
    let (two, four, five) = (T::from_f64(2.0), T::from_f64(4.0), T::from_f64(5.0));
    let [d0, d1, d2, d3, d4, d5] = d;
    [
        four * d0 - five * d2 + d4,
        d3 + d4 - four * (d1 + d2),
        d4 - d3 + four * (d1 - d2),
        d4 - d2 + two * (d3 - d1),
        d4 - d2 - two * (d3 - d1),
        four * d1 - five * d3 + d5,
    ]
}

/// `Aᵀ m + bias` for one column `m` of six values.
#[inline(always)]
fn at_col<T: Float>(m: [T; 6], bias: T) -> [T; 4] {
    let (two, four, eight) = (T::from_f64(2.0), T::from_f64(4.0), T::from_f64(8.0));
    let (a, b) = (m[1] + m[2], m[1] - m[2]);
    let (c, d) = (m[3] + m[4], m[3] - m[4]);
    [
        m[0] + a + c + bias,
        b + two * d + bias,
        a + four * c + bias,
        b + eight * d + m[5] + bias,
    ]
}

/// `o[k][j] = f(i[0][j], …, i[I-1][j])[k]` for `j` in `0..n`: `I` input rows, `K` output rows
/// (none aliasing an input), [`LANES`] elements at a time through local arrays (see
/// [`chunk_starts`]); rows shorter than `LANES` one element at a time.
#[inline(always)]
fn rows_map<T: Float, const I: usize, const K: usize>(
    i: [&[T]; I],
    o: [&mut [T]; K],
    n: usize,
    f: impl Fn([T; I]) -> [T; K],
) {
    let mut o = o;
    if n < LANES {
        for j in 0..n {
            let mut col = [T::ZERO; I];
            for (c, r) in col.iter_mut().zip(&i) {
                *c = r[j];
            }
            for (ok, vk) in o.iter_mut().zip(f(col)) {
                ok[j] = vk;
            }
        }
        return;
    }
    for j in chunk_starts(n) {
        let mut a = [[T::ZERO; LANES]; I];
        for (ar, r) in a.iter_mut().zip(&i) {
            ar.copy_from_slice(&r[j..j + LANES]);
        }
        let mut r = [[T::ZERO; LANES]; K];
        for l in 0..LANES {
            let mut col = [T::ZERO; I];
            for (c, ar) in col.iter_mut().zip(&a) {
                *c = ar[l];
            }
            for (rk, vk) in r.iter_mut().zip(f(col)) {
                rk[l] = vk;
            }
        }
        for (ok, rk) in o.iter_mut().zip(&r) {
            ok[j..j + LANES].copy_from_slice(rk);
        }
    }
}

/// `o = Bᵀ d` for six input rows `d` and six output rows `o`, element by element over `n`.
#[inline(always)]
fn bt_rows<T: Float>(d: [&[T]; 6], o: [&mut [T]; 6], n: usize) {
    rows_map(d, o, n, bt_col);
}

/// `o = Aᵀ m + bias` for six input rows `m` and four output rows `o`, element by element over
/// `n`.
#[inline(always)]
fn at_rows<T: Float>(m: [&[T]; 6], o: [&mut [T]; 4], n: usize, bias: T) {
    rows_map(m, o, n, |v| at_col(v, bias));
}

/// Four rows of `len` elements of `v` starting at row `r0` (rows `stride` apart), each sliced
/// to `off..off + len`.
#[inline(always)]
fn rows_mut4<T>(v: &mut [T], stride: usize, r0: usize, off: usize, len: usize) -> [&mut [T]; 4] {
    let mut it = v[r0 * stride..(r0 + 4) * stride].chunks_exact_mut(stride);
    let mut next = || &mut it.next().unwrap()[off..off + len];
    [next(), next(), next(), next()]
}

/// Six rows of `len` elements of `v` starting at row `r0` (rows `stride` apart), each sliced
/// to `off..off + len`.
#[inline(always)]
fn rows_mut6<T>(v: &mut [T], stride: usize, r0: usize, off: usize, len: usize) -> [&mut [T]; 6] {
    let mut it = v[r0 * stride..(r0 + 6) * stride].chunks_exact_mut(stride);
    let mut next = || &mut it.next().unwrap()[off..off + len];
    [next(), next(), next(), next(), next(), next()]
}

/// Six rows of `len` elements of `v`, rows `stride` apart, row `k` starting at `(r0 + step·k)`.
#[inline(always)]
fn rows6<T>(v: &[T], stride: usize, r0: usize, step: usize, len: usize) -> [&[T]; 6] {
    let row = |k: usize| &v[(r0 + step * k) * stride..][..len];
    [row(0), row(1), row(2), row(3), row(4), row(5)]
}

/// Scratch elements `input_transform` needs for `rows` tile rows of `tw` tiles.
fn input_rows_len(rows: usize, tw: usize) -> usize {
    (4 * rows + 2 + 6) * 4 * (tw + 1)
}

/// Scratch elements `output_transform` needs for `nt` tiles.
fn output_rows_len(nt: usize) -> usize {
    (24 + 16) * nt
}

/// Scratch elements of one forward task: `V`, `M` and the row buffers.
fn scratch_len(p: &ConvPlan, rows: usize, tw: usize) -> usize {
    E * (p.cig + p.cog) * rows * tw + input_rows_len(rows, tw).max(output_rows_len(rows * tw))
}

/// Scratch elements of one weight-gradient task: `V`, `M̄` and the row buffers.
fn weight_scratch_len(p: &ConvPlan, rows: usize, tw: usize) -> usize {
    E * (p.cig + p.cog) * rows * tw + input_rows_len(rows, tw).max(grad_rows_len(tw))
}

/// `dst[4k + c] = ph[c][k]`, the last partial quad (when `dst.len()` is not a multiple of 4)
/// taken from the first phases of `k = dst.len() / 4`.
#[inline(always)]
fn interleave4<T: Float>(ph: [&[T]; 4], dst: &mut [T]) {
    let nq = dst.len() / 4;
    let (quads, rest) = dst.split_at_mut(4 * nq);
    if nq >= LANES {
        for k0 in chunk_starts(nq) {
            let mut a = [T::ZERO; 4 * LANES];
            for (c, r) in ph.iter().enumerate() {
                for (l, &x) in r[k0..k0 + LANES].iter().enumerate() {
                    a[4 * l + c] = x;
                }
            }
            quads[4 * k0..][..4 * LANES].copy_from_slice(&a);
        }
    } else {
        for (k, q) in quads.chunks_exact_mut(4).enumerate() {
            for (d, r) in q.iter_mut().zip(ph) {
                *d = r[k];
            }
        }
    }
    for (d, r) in rest.iter_mut().zip(ph) {
        *d = r[nq];
    }
}

/// `A y` for one column `y` of four values (`A = (Aᵀ)ᵀ`, 6×4): the adjoint of [`at_col`].
#[inline(always)]
fn a_col<T: Float>(y: [T; 4]) -> [T; 6] {
    let (two, four, eight) = (T::from_f64(2.0), T::from_f64(4.0), T::from_f64(8.0));
    let [y0, y1, y2, y3] = y;
    let (e, o) = (y0 + four * y2, two * y1 + eight * y3);
    [y0, y0 + y1 + y2 + y3, y0 - y1 + y2 - y3, e + o, e - o, y3]
}

/// `Gᵀ u` for one column `u` of six values (3×6): the adjoint of the weight transform's `G`.
#[inline(always)]
fn gt_col<T: Float>(u: [T; 6]) -> [T; 3] {
    let c = |v: f64| T::from_f64(v);
    let (q, s, t, twelfth) = (c(0.25), c(1.0 / 6.0), c(1.0 / 24.0), c(1.0 / 12.0));
    let [u0, u1, u2, u3, u4, u5] = u;
    [
        u0 * q - (u1 + u2) * s + (u3 + u4) * t,
        (u2 - u1) * s + (u3 - u4) * twelfth,
        (u3 + u4 - u1 - u2) * s + u5,
    ]
}

/// Scratch elements `output_grad_transform` needs for `tw` tiles.
fn grad_rows_len(tw: usize) -> usize {
    (16 + 24) * tw
}

/// Most `C_in/g + C_out/g` for which the automatic choice runs a weight gradient here.
pub(crate) const MAX_WEIGHT_GRAD_CHANNELS: usize = 384;

/// Whether the automatic choice runs the weight gradient of a conv whose forward
/// [`preferred`] puts here on this kernel too: at least 8 tiles per tile row and at most
/// [`MAX_WEIGHT_GRAD_CHANNELS`] channels. Narrower outputs or wider channels leave so few tiles
/// per cache block that the accumulation into the 36 `C_out × C_in` accumulators, not the GEMMs,
/// dominates (`docs/conv_algorithms.md`).
pub(crate) fn preferred_weight_grad(p: &ConvPlan) -> bool {
    preferred(p) && p.wo.div_ceil(4) >= 8 && p.cig + p.cog <= MAX_WEIGHT_GRAD_CHANNELS
}

/// Fewest 4×4 output tiles (over the whole batch) for which the automatic choice picks
/// F(4×4, 3×3) over F(2×2, 3×3) (`docs/conv_algorithms.md`).
pub(crate) const MIN_TILES: usize = 64;

/// Most `C_in/g + C_out/g` for which the automatic choice picks F(4×4, 3×3): wider convs keep
/// so few tiles per cache block (36 transformed values per channel and tile) that its GEMMs run
/// on 8–16 columns and lose to F(2×2, 3×3)'s.
pub(crate) const MAX_CHANNELS: usize = 512;

/// The automatic rule: where F(2×2, 3×3)'s rule ([`super::winograd::preferred`]) holds, with at
/// least [`MIN_TILES`] 4×4 tiles and at most [`MAX_CHANNELS`] input plus output channels per
/// group.
pub(crate) fn preferred(p: &ConvPlan) -> bool {
    let tiles = p.n * p.ho.div_ceil(4) * p.wo.div_ceil(4);
    super::winograd::preferred(p) && tiles >= MIN_TILES && p.cig + p.cog <= MAX_CHANNELS
}

/// F(4×4, 3×3) as a [`Variant`] of the shared Winograd driver.
pub(crate) struct F4;

impl Variant for F4 {
    const TILE: usize = 4;
    const E: usize = 36;

    /// `U[g][e][co][ci] = (G w[g·cog + co][ci] Gᵀ)[e]`, `groups × 36 × cog × cig`.
    fn transform_weight<T: Float>(p: &ConvPlan, w: &[T]) -> Vec<T> {
        let (cig, cog) = (p.cig, p.cog);
        let c = |v: f64| T::from_f64(v);
        let (q, s, t, twelfth) = (c(0.25), c(1.0 / 6.0), c(1.0 / 24.0), c(1.0 / 12.0));
        // G applied to a column (g0, g1, g2).
        let gcol = move |g0: T, g1: T, g2: T| -> [T; 6] {
            [
                g0 * q,
                -(g0 + g1 + g2) * s,
                -(g0 - g1 + g2) * s,
                g0 * t + g1 * twelfth + g2 * s,
                g0 * t - g1 * twelfth + g2 * s,
                g2,
            ]
        };
        let mut u = vec![T::ZERO; p.groups * E * cog * cig];
        let up = SendPtr(u.as_mut_ptr());
        // One task per (group, output channel), as in `winograd::transform_weight`. A chunk of
        // input channels is transformed into `local` first, so that each of the 36 element rows is
        // written as a run of `CHUNK` values rather than one value per row and channel.
        const CHUNK: usize = 16;
        (0..p.groups * cog).into_par_iter().for_each(|gc| {
            let (gi, co) = (gc / cog, gc % cog);
            let mut local = [[T::ZERO; CHUNK]; E];
            for c0 in (0..cig).step_by(CHUNK) {
                let len = CHUNK.min(cig - c0);
                for k in 0..len {
                    let g = &w[((gi * cog + co) * cig + c0 + k) * 9..][..9];
                    // a = G g (6×3), column by column; then each row of a times Gᵀ.
                    let cols: [[T; 6]; 3] = std::array::from_fn(|j| gcol(g[j], g[3 + j], g[6 + j]));
                    for i in 0..6 {
                        let r = gcol(cols[0][i], cols[1][i], cols[2][i]);
                        for (j, &rj) in r.iter().enumerate() {
                            local[6 * i + j][k] = rj;
                        }
                    }
                }
                for (e, le) in local.iter().enumerate() {
                    let at = gi * E * cog * cig + (e * cog + co) * cig + c0;
                    // SAFETY: `at + len <= u.len()`, and the task for (gi, co) is the only one
                    // writing the elements of output channel `co` of group `gi`; `u` is not read
                    // until the loop has finished.
                    unsafe { std::ptr::copy_nonoverlapping(le.as_ptr(), up.get().add(at), len) };
                }
            }
        });
        u
    }

    fn forward_scratch_len(p: &ConvPlan, rows: usize, tw: usize) -> usize {
        scratch_len(p, rows, tw)
    }

    fn weight_scratch_len(p: &ConvPlan, rows: usize, tw: usize) -> usize {
        weight_scratch_len(p, rows, tw)
    }

    /// `V[e][ci][t] = (Bᵀ d B)[e]` for the tiles of tile rows `ty0..ty1` of one image and group
    /// (`x_img` is `cig × H × W`); `v` holds `36 × cig × nt` with `nt = (ty1 - ty0)·tw`, the tile
    /// index `t = (ty - ty0)·tw + tx`. `rows` is scratch of `input_rows_len(ty1 - ty0, tw)` elements.
    ///
    /// The input rows of a channel are first split into their four column phases, so that tile `tx`
    /// reads `(ph0[tx], ph1[tx], ph2[tx], ph3[tx], ph0[tx+1], ph1[tx+1])` and every loop over `tx`
    /// is contiguous.
    #[inline(always)]
    fn input_transform<T: Float>(
        p: &ConvPlan,
        x_img: &[T],
        ty0: usize,
        ty1: usize,
        tw: usize,
        v: &mut [T],
        rows: &mut [T],
    ) {
        let nt = (ty1 - ty0) * tw;
        let n4 = tw + 1;
        let rl = 4 * n4;
        let nrows = 4 * (ty1 - ty0) + 2;
        let (h, w) = (p.h, p.w);
        let es = p.cig * nt;
        let (d, t) = rows[..(nrows + 6) * rl].split_at_mut(nrows * rl);
        for ci in 0..p.cig {
            let plane = &x_img[ci * h * w..][..h * w];
            // d row r: input row 4·ty0 + r - pt, split into its column phases.
            for (r, dr) in d.chunks_exact_mut(rl).enumerate() {
                let ih = (4 * ty0 + r) as isize - p.pt as isize;
                if ih < 0 || ih >= h as isize {
                    dr.fill(T::ZERO);
                } else {
                    deinterleave4(&plane[ih as usize * w..][..w], p.pl, n4, dr);
                }
            }
            for ty in ty0..ty1 {
                let r0 = 4 * (ty - ty0);
                // t = Bᵀ d, row by row (on all phases alike).
                bt_rows(rows6(d, rl, r0, 1, rl), rows_mut6(t, rl, 0, 0, rl), rl);
                // v = t B, tile by tile: row i of t gives elements 6i..6i + 6.
                let off = ci * nt + (ty - ty0) * tw;
                for (i, tr) in t.chunks_exact(rl).enumerate() {
                    let q = |c: usize, from: usize| &tr[c * n4 + from..][..tw];
                    let cols = [q(0, 0), q(1, 0), q(2, 0), q(3, 0), q(0, 1), q(1, 1)];
                    bt_rows(cols, rows_mut6(v, es, 6 * i, off, tw), tw);
                }
            }
        }
    }

    /// `y = Aᵀ m A` per tile for tile rows `ty0..ty1` of image `ni`, group `gi`, plus bias, then the
    /// activation, cropped to the output and written through `yp` (`N × C_out × Ho × Wo`). `rows` is
    /// scratch of `output_rows_len(nt)` elements. Both 1-D transforms run over all `nt` tiles of the
    /// block at once, the interleave into output rows per tile row.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn output_transform<T: Float>(
        p: &ConvPlan,
        m: &[T],
        ty0: usize,
        ty1: usize,
        tw: usize,
        ni: usize,
        gi: usize,
        bias: Option<&[T]>,
        act: Activation,
        yp: SendPtr<T>,
        rows: &mut [T],
    ) {
        let (cog, ho, wo) = (p.cog, p.ho, p.wo);
        let c_out = p.c_out();
        let nt = (ty1 - ty0) * tw;
        let es = cog * nt;
        // s[6·i + j]: element (i, j) of Aᵀ m (4×6); yr[4·i + c]: output row i of each tile, column
        // phase c. Each row holds all `nt` tiles of the block.
        let (s, yr) = rows[..output_rows_len(nt)].split_at_mut(24 * nt);
        for co in 0..cog {
            let bv = bias.map_or(T::ZERO, |b| b[gi * cog + co]);
            let ch = ni * c_out + gi * cog + co;
            let mc = &m[co * nt..];
            // Down the columns: column j of m gives column j of s.
            for j in 0..6 {
                let out: [&mut [T]; 4] = {
                    let mut it = s.chunks_exact_mut(nt).skip(j).step_by(6);
                    let mut next = || it.next().unwrap();
                    [next(), next(), next(), next()]
                };
                at_rows(rows6(mc, es, j, 6, nt), out, nt, T::ZERO);
            }
            // Along the rows: row i of s gives output row i of each tile.
            for i in 0..4 {
                at_rows(
                    rows6(s, nt, 6 * i, 1, nt),
                    rows_mut4(yr, nt, 4 * i, 0, nt),
                    nt,
                    bv,
                );
            }
            act.apply(&mut yr[..16 * nt]);
            for ty in ty0..ty1 {
                for i in 0..4 {
                    let oh = 4 * ty + i;
                    if oh >= ho {
                        break;
                    }
                    // SAFETY: `yp` points at n·c_out·ho·wo elements, `ch < n·c_out` and `oh < ho`, so
                    // the row `(ch·ho + oh)·wo .. + wo` is in bounds. Each (image, group, tile block)
                    // task writes the output rows 4·ty0..4·ty1 of its own image and group's channels
                    // only, so no two tasks write the same element, and the output is not otherwise
                    // accessed until the parallel loop has finished.
                    let dst = unsafe {
                        std::slice::from_raw_parts_mut(yp.get().add((ch * ho + oh) * wo), wo)
                    };
                    let t0 = (ty - ty0) * tw;
                    let ph = |c: usize| &yr[(4 * i + c) * nt + t0..][..tw];
                    let ph = [ph(0), ph(1), ph(2), ph(3)];
                    interleave4(ph, dst);
                }
            }
        }
    }

    /// `M̄[e][co][t] = (A dY Aᵀ)[e]` for tile rows `ty0..ty1` of one image and group (`dy_img` is
    /// `cog × Ho × Wo`, zero beyond the output); `dm` holds `36 × cog × nt`, `rows` is scratch of
    /// `grad_rows_len(tw)` elements.
    #[inline(always)]
    fn output_grad_transform<T: Float>(
        p: &ConvPlan,
        dy_img: &[T],
        ty0: usize,
        ty1: usize,
        tw: usize,
        dm: &mut [T],
        rows: &mut [T],
    ) {
        let (ho, wo) = (p.ho, p.wo);
        let nt = (ty1 - ty0) * tw;
        let es = p.cog * nt;
        // ph[4·i + c]: output row i of each tile of the tile row, column phase c; q[4·k + c]: row k
        // of A dY, column phase c.
        let (ph, q) = rows[..grad_rows_len(tw)].split_at_mut(16 * tw);
        for co in 0..p.cog {
            let plane = &dy_img[co * ho * wo..][..ho * wo];
            for ty in ty0..ty1 {
                for (i, r) in ph.chunks_exact_mut(4 * tw).enumerate() {
                    let oh = 4 * ty + i;
                    if oh < ho {
                        deinterleave4(&plane[oh * wo..][..wo], 0, tw, r);
                    } else {
                        r.fill(T::ZERO);
                    }
                }
                // Down the tile's rows, phase by phase: four output rows give six rows of A dY.
                for c in 0..4 {
                    let y = |i: usize| &ph[(4 * i + c) * tw..][..tw];
                    let out: [&mut [T]; 6] = {
                        let mut it = q.chunks_exact_mut(tw).skip(c).step_by(4);
                        let mut next = || it.next().unwrap();
                        [next(), next(), next(), next(), next(), next()]
                    };
                    rows_map([y(0), y(1), y(2), y(3)], out, tw, a_col);
                }
                // Along the columns: the four phases of row k give elements 6k..6k + 6.
                let off = co * nt + (ty - ty0) * tw;
                for k in 0..6 {
                    let phase = |c: usize| &q[(4 * k + c) * tw..][..tw];
                    rows_map(
                        [phase(0), phase(1), phase(2), phase(3)],
                        rows_mut6(dm, es, 6 * k, off, tw),
                        tw,
                        a_col,
                    );
                }
            }
        }
    }

    /// `dW = Gᵀ Ū G` of the summed weight-gradient accumulators `du` (`groups × 36 × cog × cig`), as
    /// `C_out × C_in/g × 3 × 3`.
    fn weight_from_transformed<T: Float>(p: &ConvPlan, du: &[T]) -> Vec<T> {
        let (cig, cog, c_out) = (p.cig, p.cog, p.c_out());
        let mut dw = vec![T::ZERO; c_out * cig * 9];
        dw.par_chunks_mut(cig * 9)
            .enumerate()
            .for_each(|(oc, dwo)| {
                let (gi, co) = (oc / cog, oc % cog);
                let ug = &du[gi * E * cog * cig..][..E * cog * cig];
                for ci in 0..cig {
                    let uv = |e: usize| ug[(e * cog + co) * cig + ci];
                    // cols[j] = Gᵀ applied down column j of Ū (3 values), then Gᵀ along each row.
                    let cols: [[T; 3]; 6] = [0, 1, 2, 3, 4, 5].map(|j| {
                        gt_col([
                            uv(j),
                            uv(6 + j),
                            uv(12 + j),
                            uv(18 + j),
                            uv(24 + j),
                            uv(30 + j),
                        ])
                    });
                    let out = &mut dwo[ci * 9..][..9];
                    for (i, row) in out.chunks_exact_mut(3).enumerate() {
                        row.copy_from_slice(&gt_col([
                            cols[0][i], cols[1][i], cols[2][i], cols[3][i], cols[4][i], cols[5][i],
                        ]));
                    }
                }
            });
        dw
    }
}
