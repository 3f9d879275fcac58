//! Winograd F(2×2, 3×3) convolution (Lavin & Gray 2015) for 3×3, stride-1, dilation-1 convs.
//!
//! The output plane is cut into 2×2 tiles; tile `(ty, tx)` reads the 4×4 input patch starting at
//! row `2·ty - pt`, column `2·tx - pl` (zero outside the input). With
//!
//! ```text
//!      ⎡1  0 -1  0⎤        ⎡1   0   0 ⎤
//! Bᵀ = ⎢0  1  1  0⎥    G = ⎢½   ½   ½ ⎥    Aᵀ = ⎡1  1  1  0⎤
//!      ⎢0 -1  1  0⎥        ⎢½  -½   ½ ⎥         ⎣0  1 -1 -1⎦
//!      ⎣0  1  0 -1⎦        ⎣0   0   1 ⎦
//! ```
//!
//! a tile of one output channel is `Aᵀ [Σ_ci (G g Gᵀ) ⊙ (Bᵀ d B)] A`: 16 multiplies per input
//! channel and tile instead of 36. Over all channels the 16 elements of the transformed domain are
//! 16 independent GEMMs `M_e (C_out/g × tiles) = U_e (C_out/g × C_in/g) · V_e (C_in/g × tiles)`.
//!
//! * Forward: the weight transform `U` is computed once per call. A rayon task takes one image, one
//!   group and a block of whole tile rows sized so that `V` and `M` stay in L2 (~1 MiB), transforms
//!   the input into `V`, runs the 16 GEMMs and transforms `M` back, cropping the partial tiles at
//!   the bottom and right edges and applying bias and activation on the way out.
//! * Input gradient (stride 1): the caller runs it as the forward conv of `dy` with the flipped,
//!   transposed weight (see `conv::backward_input_as_forward`), which lands here.
//! * Weight gradient: the adjoint of the forward. With `M̄_e = A dY Aᵀ` (the 2×2 output-gradient
//!   tile, zero beyond the output, lifted to 4×4), `Ū_e += M̄_e · V_eᵀ` over all tiles (per-task
//!   accumulators, summed at the end), and `dW = Gᵀ Ū G`.
//!
//! The transforms only add, subtract and halve, so F(2×2, 3×3) loses little accuracy; F(4×4, 3×3)
//! (larger, non-dyadic transform coefficients) was not used for that reason.

use rayon::prelude::*;

use super::conv::{Activation, ConvPlan, SendPtr};
use super::im2col::with_scratch;
use crate::{Float, MatLayout};

/// Smallest `C_in/g` and `C_out/g` for which the automatic choice picks Winograd: below it the
/// transforms, not the GEMMs, dominate and im2col is as fast.
pub(crate) const MIN_CHANNELS: usize = 16;

/// Bytes of `V` and `M` one task aims to keep in cache.
const BLOCK_BYTES: usize = 1024 * 1024;

/// True when the kernel can run the conv: 3×3, stride 1, dilation 1 (any padding and groups).
pub(crate) fn applicable(p: &ConvPlan) -> bool {
    p.kh == 3 && p.kw == 3 && p.sh == 1 && p.sw == 1 && p.dh == 1 && p.dw == 1
}

/// The automatic rule: applicable, at least [`MIN_CHANNELS`] input and output channels per group
/// and an output of at least 4×4 (otherwise most tiles are partial).
pub(crate) fn preferred(p: &ConvPlan) -> bool {
    applicable(p) && p.cig >= MIN_CHANNELS && p.cog >= MIN_CHANNELS && p.ho >= 4 && p.wo >= 4
}

/// Tile rows per task: `V` and `M` of the block within [`BLOCK_BYTES`] (at least one tile row),
/// and at least 4 tasks per thread when the batch allows it.
fn block_rows(p: &ConvPlan, th: usize, tw: usize, elem: usize) -> usize {
    let threads = rayon::current_num_threads().max(1);
    let per_tile = 16 * (p.cig + p.cog) * elem;
    let bytes = std::env::var("FATHOM_WINO_BLOCK_KB")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .map_or(BLOCK_BYTES, |kb| kb * 1024);
    let mut rows = (bytes / per_tile / tw).clamp(1, th);
    while rows > 1 && p.n * p.groups * th.div_ceil(rows) < 4 * threads {
        rows = rows.div_ceil(2);
    }
    // Even out the blocks.
    th.div_ceil(th.div_ceil(rows))
}

/// `U[g][e][co][ci] = (G w[g·cog + co][ci] Gᵀ)[e]`, `groups × 16 × cog × cig`.
fn transform_weight<T: Float>(p: &ConvPlan, w: &[T]) -> Vec<T> {
    let (cig, cog) = (p.cig, p.cog);
    let half = T::from_f64(0.5);
    let mut u = vec![T::ZERO; p.groups * 16 * cog * cig];
    u.par_chunks_mut(16 * cog * cig)
        .enumerate()
        .for_each(|(gi, ug)| {
            for co in 0..cog {
                for ci in 0..cig {
                    let g = &w[((gi * cog + co) * cig + ci) * 9..][..9];
                    // a = G g (4×3)
                    let mut a = [[T::ZERO; 3]; 4];
                    for j in 0..3 {
                        let (g0, g1, g2) = (g[j], g[3 + j], g[6 + j]);
                        a[0][j] = g0;
                        a[1][j] = (g0 + g1 + g2) * half;
                        a[2][j] = (g0 - g1 + g2) * half;
                        a[3][j] = g2;
                    }
                    for (i, ai) in a.iter().enumerate() {
                        let (g0, g1, g2) = (ai[0], ai[1], ai[2]);
                        let r = [g0, (g0 + g1 + g2) * half, (g0 - g1 + g2) * half, g2];
                        for (j, &rj) in r.iter().enumerate() {
                            ug[((i * 4 + j) * cog + co) * cig + ci] = rj;
                        }
                    }
                }
            }
        });
    u
}

/// Scratch elements of one task: `V`, `M` and the row buffers.
fn scratch_len(p: &ConvPlan, nt: usize, tw: usize) -> usize {
    16 * (p.cig + p.cog) * nt + 8 * (2 * tw + 2)
}

/// `V[e][ci][t] = (Bᵀ d B)[e]` for the tiles of tile rows `ty0..ty1` of one image and group
/// (`x_img` is `cig × H × W`); `v` holds `16 × cig × nt` with `nt = (ty1 - ty0)·tw`, the tile
/// index `t = (ty - ty0)·tw + tx`. `rows` is scratch of `8·(2·tw + 2)` elements.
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
    let wp = 2 * tw + 2;
    let (h, w) = (p.h, p.w);
    let es = p.cig * nt;
    let mut vs: Vec<&mut [T]> = v[..16 * es].chunks_mut(es).collect();
    let (d, t) = rows[..8 * wp].split_at_mut(4 * wp);
    // Columns j of a padded row hold input column j - pl.
    let lo = p.pl.min(wp);
    let hi = (p.pl + w).min(wp);
    for ci in 0..p.cig {
        let plane = &x_img[ci * h * w..][..h * w];
        for ty in ty0..ty1 {
            for (r, dr) in d.chunks_exact_mut(wp).enumerate() {
                let ih = (2 * ty + r) as isize - p.pt as isize;
                if ih < 0 || ih >= h as isize {
                    dr.fill(T::ZERO);
                    continue;
                }
                let src = &plane[ih as usize * w..][..w];
                dr[..lo].fill(T::ZERO);
                dr[lo..hi].copy_from_slice(&src[..hi - lo]);
                dr[hi..].fill(T::ZERO);
            }
            // t = Bᵀ d, row by row.
            {
                let (d0, rest) = d.split_at(wp);
                let (d1, rest) = rest.split_at(wp);
                let (d2, d3) = rest.split_at(wp);
                let (t0, rest) = t.split_at_mut(wp);
                let (t1, rest) = rest.split_at_mut(wp);
                let (t2, t3) = rest.split_at_mut(wp);
                for j in 0..wp {
                    t0[j] = d0[j] - d2[j];
                    t1[j] = d1[j] + d2[j];
                    t2[j] = d2[j] - d1[j];
                    t3[j] = d1[j] - d3[j];
                }
            }
            // v = t B, tile by tile.
            let off = ci * nt + (ty - ty0) * tw;
            for (i, tr) in t.chunks_exact(wp).enumerate() {
                if let [a, b, c, e] = &mut vs[4 * i..4 * i + 4] {
                    let (a, b) = (&mut a[off..off + tw], &mut b[off..off + tw]);
                    let (c, e) = (&mut c[off..off + tw], &mut e[off..off + tw]);
                    for tx in 0..tw {
                        let q = &tr[2 * tx..2 * tx + 4];
                        a[tx] = q[0] - q[2];
                        b[tx] = q[1] + q[2];
                        c[tx] = q[2] - q[1];
                        e[tx] = q[1] - q[3];
                    }
                }
            }
        }
    }
}

/// Forward conv through F(2×2, 3×3): `y = conv(x, w) + bias`, then `act`. The plan must satisfy
/// [`applicable`].
pub(crate) fn forward<T: Float>(
    p: &ConvPlan,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
) -> Vec<T> {
    debug_assert!(applicable(p));
    let (cig, cog, hw, ho, wo) = (p.cig, p.cog, p.hw(), p.ho, p.wo);
    let (c_in, c_out) = (p.c_in(), p.c_out());
    let (th, tw) = (ho.div_ceil(2), wo.div_ceil(2));
    let u = transform_weight(p, w);
    let rows_per = block_rows(p, th, tw, std::mem::size_of::<T>());
    let nblocks = th.div_ceil(rows_per);
    let items = p.n * p.groups * nblocks;
    let mut y = vec![T::ZERO; p.n * c_out * ho * wo];
    let yp = SendPtr(y.as_mut_ptr());
    let max_nt = rows_per * tw;
    (0..items).into_par_iter().for_each(|it| {
        let b = it % nblocks;
        let ng = it / nblocks;
        let (ni, gi) = (ng / p.groups, ng % p.groups);
        let ty0 = b * rows_per;
        let ty1 = (ty0 + rows_per).min(th);
        let nt = (ty1 - ty0) * tw;
        with_scratch(scratch_len(p, max_nt, tw), |buf: &mut [T]| {
            let (v, rest) = buf.split_at_mut(16 * cig * nt);
            let (m, rows) = rest.split_at_mut(16 * cog * nt);
            let x_img = &x[(ni * c_in + gi * cig) * hw..][..cig * hw];
            input_transform(p, x_img, ty0, ty1, tw, v, rows);
            let ug = &u[gi * 16 * cog * cig..][..16 * cog * cig];
            for e in 0..16 {
                T::gemm(
                    &mut m[e * cog * nt..][..cog * nt],
                    MatLayout::row_major(cog, nt),
                    &ug[e * cog * cig..][..cog * cig],
                    MatLayout::row_major(cog, cig),
                    &v[e * cig * nt..][..cig * nt],
                    MatLayout::row_major(cig, nt),
                    T::ONE,
                    false,
                    false,
                );
            }
            // y = Aᵀ m A per tile, cropped to the output.
            let es = cog * nt;
            let (r0, r1) = rows[..4 * tw].split_at_mut(2 * tw);
            for co in 0..cog {
                let ms: [&[T]; 16] = std::array::from_fn(|e| &m[e * es + co * nt..][..nt]);
                let bv = bias.map_or(T::ZERO, |b| b[gi * cog + co]);
                let ch = ni * c_out + gi * cog + co;
                for ty in ty0..ty1 {
                    let base = (ty - ty0) * tw;
                    for tx in 0..tw {
                        let k = base + tx;
                        let mut s0 = [T::ZERO; 4];
                        let mut s1 = [T::ZERO; 4];
                        for j in 0..4 {
                            let (a, b, c, d) = (ms[j][k], ms[4 + j][k], ms[8 + j][k], ms[12 + j][k]);
                            s0[j] = a + b + c;
                            s1[j] = b - c - d;
                        }
                        r0[2 * tx] = s0[0] + s0[1] + s0[2] + bv;
                        r0[2 * tx + 1] = s0[1] - s0[2] - s0[3] + bv;
                        r1[2 * tx] = s1[0] + s1[1] + s1[2] + bv;
                        r1[2 * tx + 1] = s1[1] - s1[2] - s1[3] + bv;
                    }
                    for (i, r) in [&mut *r0, &mut *r1].into_iter().enumerate() {
                        let oh = 2 * ty + i;
                        if oh >= ho {
                            break;
                        }
                        let row = &mut r[..wo];
                        act.apply(row);
                        let dst = ((ch * ho + oh) * wo) as isize;
                        // SAFETY: `y` has n·c_out·ho·wo elements, `ch < n·c_out`, `oh < ho`, so the
                        // row is in bounds. Each (image, group, tile block) task writes the output
                        // rows 2·ty0..2·ty1 of its own image and group's channels only, so no two
                        // tasks write the same element, and `y` is not otherwise accessed until
                        // the parallel loop has finished.
                        unsafe {
                            std::ptr::copy_nonoverlapping(row.as_ptr(), yp.get().offset(dst), wo)
                        };
                    }
                }
            }
        })
    });
    y
}

/// `M̄[e][co][t] = (A dY Aᵀ)[e]` for tile rows `ty0..ty1` of one image and group (`dy_img` is
/// `cog × Ho × Wo`, zero beyond the output); `dm` holds `16 × cog × nt`, `rows` `4·tw` elements.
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
    let mut ds: Vec<&mut [T]> = dm[..16 * es].chunks_mut(es).collect();
    let (r0, r1) = rows[..4 * tw].split_at_mut(2 * tw);
    for co in 0..p.cog {
        let plane = &dy_img[co * ho * wo..][..ho * wo];
        for ty in ty0..ty1 {
            for (i, r) in [&mut *r0, &mut *r1].into_iter().enumerate() {
                let oh = 2 * ty + i;
                if oh < ho {
                    r[..wo].copy_from_slice(&plane[oh * wo..][..wo]);
                    r[wo..].fill(T::ZERO);
                } else {
                    r.fill(T::ZERO);
                }
            }
            let off = co * nt + (ty - ty0) * tw;
            for tx in 0..tw {
                let (a, b) = (r0[2 * tx], r0[2 * tx + 1]);
                let (c, d) = (r1[2 * tx], r1[2 * tx + 1]);
                // q = A y (4×2), then q Aᵀ per row: (u, v) -> (u, u + v, u - v, -v).
                let q = [(a, b), (a + c, b + d), (a - c, b - d), (-c, -d)];
                for (i, &(u, v)) in q.iter().enumerate() {
                    ds[4 * i][off + tx] = u;
                    ds[4 * i + 1][off + tx] = u + v;
                    ds[4 * i + 2][off + tx] = u - v;
                    ds[4 * i + 3][off + tx] = -v;
                }
            }
        }
    }
}

/// Weight gradient through F(2×2, 3×3) (the adjoint of [`forward`]): `dW` as
/// `C_out × C_in/g × 3 × 3`. The plan must satisfy [`applicable`].
pub(crate) fn backward_weight<T: Float>(p: &ConvPlan, x: &[T], dy: &[T]) -> Vec<T> {
    debug_assert!(applicable(p));
    let (cig, cog, hw, ho, wo) = (p.cig, p.cog, p.hw(), p.ho, p.wo);
    let (c_in, c_out) = (p.c_in(), p.c_out());
    let (th, tw) = (ho.div_ceil(2), wo.div_ceil(2));
    let threads = rayon::current_num_threads().max(1);
    let rows_per = block_rows(p, th, tw, std::mem::size_of::<T>());
    let nblocks = th.div_ceil(rows_per);
    let items = p.n * p.groups * nblocks;
    let parts = threads.min(items).max(1);
    let per = items.div_ceil(parts);
    let ulen = p.groups * 16 * cog * cig;
    let max_nt = rows_per * tw;
    let bufs: Vec<Vec<T>> = (0..parts)
        .into_par_iter()
        .map(|pi| {
            let mut acc = vec![T::ZERO; ulen];
            with_scratch(scratch_len(p, max_nt, tw), |buf: &mut [T]| {
                for it in (pi * per).min(items)..((pi + 1) * per).min(items) {
                    // Group-major order keeps one group's accumulator hot.
                    let gi = it / (p.n * nblocks);
                    let ni = (it / nblocks) % p.n;
                    let b = it % nblocks;
                    let ty0 = b * rows_per;
                    let ty1 = (ty0 + rows_per).min(th);
                    let nt = (ty1 - ty0) * tw;
                    let (v, rest) = buf.split_at_mut(16 * cig * nt);
                    let (dm, rows) = rest.split_at_mut(16 * cog * nt);
                    let x_img = &x[(ni * c_in + gi * cig) * hw..][..cig * hw];
                    let dy_img = &dy[(ni * c_out + gi * cog) * ho * wo..][..cog * ho * wo];
                    input_transform(p, x_img, ty0, ty1, tw, v, rows);
                    output_grad_transform(p, dy_img, ty0, ty1, tw, dm, rows);
                    let ag = &mut acc[gi * 16 * cog * cig..][..16 * cog * cig];
                    for e in 0..16 {
                        T::gemm(
                            &mut ag[e * cog * cig..][..cog * cig],
                            MatLayout::row_major(cog, cig),
                            &dm[e * cog * nt..][..cog * nt],
                            MatLayout::row_major(cog, nt),
                            &v[e * cig * nt..][..cig * nt],
                            MatLayout::row_major(cig, nt).t(),
                            T::ONE,
                            true,
                            parts == 1 && threads > 1,
                        );
                    }
                }
            });
            acc
        })
        .collect();
    let mut it = bufs.into_iter();
    let mut du = it.next().unwrap_or_else(|| vec![T::ZERO; ulen]);
    for b in it {
        du.iter_mut().zip(&b).for_each(|(d, &v)| *d += v);
    }
    // dW = Gᵀ Ū G; Gᵀ maps (u0, u1, u2, u3) to (u0 + ½(u1 + u2), ½(u1 - u2), ½(u1 + u2) + u3).
    let half = T::from_f64(0.5);
    let gt = |u: [T; 4]| {
        let s = (u[1] + u[2]) * half;
        [u[0] + s, (u[1] - u[2]) * half, s + u[3]]
    };
    let mut dw = vec![T::ZERO; c_out * cig * 9];
    dw.par_chunks_mut(cig * 9).enumerate().for_each(|(oc, dwo)| {
        let (gi, co) = (oc / cog, oc % cog);
        let ug = &du[gi * 16 * cog * cig..][..16 * cog * cig];
        for ci in 0..cig {
            let uv = |e: usize| ug[(e * cog + co) * cig + ci];
            // Rows: r[j] (3 rows × 4 columns) = Gᵀ applied down each column j.
            let mut r = [[T::ZERO; 4]; 3];
            for j in 0..4 {
                let c = gt([uv(j), uv(4 + j), uv(8 + j), uv(12 + j)]);
                for i in 0..3 {
                    r[i][j] = c[i];
                }
            }
            let out = &mut dwo[ci * 9..][..9];
            for i in 0..3 {
                let c = gt(r[i]);
                out[i * 3..i * 3 + 3].copy_from_slice(&c);
            }
        }
    });
    dw
}
