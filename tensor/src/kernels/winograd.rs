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
//! The shared driver (`winograd_driver`, through [`F2`]) runs the forward (which also serves the
//! stride-1 input gradient: the caller runs it as the forward conv of `dy` with the flipped,
//! transposed weight, see `conv::backward_input_as_forward`) and the weight gradient, the adjoint:
//! with `M̄_e = A dY Aᵀ` (the 2×2 output-gradient tile, zero beyond the output, lifted to 4×4),
//! `Ū_e = Σ_tiles M̄_e · V_eᵀ` and `dW = Gᵀ Ū G`. This module holds the transforms and the rule.
//!
//! The transforms only add, subtract and halve, so F(2×2, 3×3) loses little accuracy (in f32 its
//! error is of the order of im2col's, see `tests/it/winograd_props.rs`). F(4×4, 3×3), with 2.25× fewer
//! multiplies again but larger, non-dyadic transform coefficients, is module `winograd4`.

use rayon::prelude::*;

use super::conv::{Activation, ConvPlan, SendPtr};
use super::simd::{level, SimdLevel};
use super::winograd_driver::Variant;
use crate::Float;

/// Smallest `C_in/g` and `C_out/g` for which the automatic choice picks Winograd: below it the
/// transforms, not the GEMMs, dominate and im2col is as fast.
pub(crate) const MIN_CHANNELS: usize = 16;

/// True when the kernel can run the conv: 3×3, stride 1, dilation 1 (any padding and groups).
pub(crate) fn applicable(p: &ConvPlan) -> bool {
    p.kh == 3 && p.kw == 3 && p.sh == 1 && p.sw == 1 && p.dh == 1 && p.dw == 1
}

/// Fewest 2×2 output tiles (over the whole batch) for which the automatic choice picks Winograd.
/// The weight transform costs as much as a few tiles' GEMMs, and the sixteen transformed-domain
/// GEMMs are only `C_out × C_in × tiles` each: with 196 tiles or fewer (a 28×28 output at batch 1,
/// 7×8 at batch 8) they ran slower than one im2col GEMM on every conv of the zoo measured, with
/// 224 or more faster (`docs/conv_algorithms.md`).
pub(crate) const MIN_TILES: usize = 200;

/// Most `C_in/g + C_out/g` for which the automatic choice picks Winograd when the kernels run
/// at AVX-512. There faer's GEMM is about twice as fast as at AVX2 while the transforms gain
/// less, and im2col won every wider conv measured (multi-scale network 256→384, 384→384 and
/// 384→256 at 13×18, the ResNet-34 U-Net's 512→512 at 14×14, batch 8), where Winograd won them
/// all at AVX2 (`docs/conv_algorithms.md`). Below AVX-512 there is no such cap.
pub(crate) const MAX_CHANNELS_AVX512: usize = 512;

/// The automatic rule: applicable, at least [`MIN_CHANNELS`] input and output channels per group,
/// an output of at least 4×4 (otherwise most tiles are partial), at least [`MIN_TILES`] tiles, and
/// at AVX-512 at most [`MAX_CHANNELS_AVX512`] input plus output channels per group.
pub(crate) fn preferred(p: &ConvPlan) -> bool {
    let tiles = p.n * p.ho.div_ceil(2) * p.wo.div_ceil(2);
    let wide_ok = level() != SimdLevel::Avx512 || p.cig + p.cog <= MAX_CHANNELS_AVX512;
    applicable(p)
        && p.cig >= MIN_CHANNELS
        && p.cog >= MIN_CHANNELS
        && p.ho >= 4
        && p.wo >= 4
        && tiles >= MIN_TILES
        && wide_ok
}

/// Scratch elements of one task: `V`, `M` and the row buffers.
fn scratch_len(p: &ConvPlan, rows: usize, tw: usize) -> usize {
    16 * (p.cig + p.cog) * rows * tw + input_rows_len(rows, tw)
}

/// Splits one padded row into even and odd columns: `e[k] = row[2k]`, `o[k] = row[2k + 1]` where
/// `row[j] = src[j - pl]` (zero outside `src`), for `k` in `0..e.len()`.
#[inline(always)]
fn deinterleave<T: Float>(src: &[T], pl: usize, e: &mut [T], o: &mut [T]) {
    let n2 = e.len();
    let o = &mut o[..n2];
    let w = src.len();
    // Full pairs: 0 <= 2k - pl and 2k - pl + 1 < w.
    let klo = pl.div_ceil(2).min(n2);
    let khi = if w + pl >= 2 {
        ((w + pl - 2) / 2 + 1).min(n2).max(klo)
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
    for k in (0..klo).chain(khi..n2) {
        let j = 2 * k as isize - pl as isize;
        e[k] = at(j);
        o[k] = at(j + 1);
    }
    let cnt = khi - klo;
    if cnt > 0 {
        let s = &src[2 * klo - pl..][..2 * cnt];
        let (e, o) = (&mut e[klo..khi], &mut o[klo..khi]);
        for (k, pair) in s.chunks_exact(2).enumerate() {
            e[k] = pair[0];
            o[k] = pair[1];
        }
    }
}

/// Four consecutive transform-element rows `e0..e0+4` of `v` (each `es` long), each sliced to
/// `off..off + len`.
#[inline(always)]
fn four_mut<T>(v: &mut [T], es: usize, e0: usize, off: usize, len: usize) -> [&mut [T]; 4] {
    let mut it = v[e0 * es..(e0 + 4) * es].chunks_exact_mut(es);
    let mut next = || &mut it.next().unwrap()[off..off + len];
    [next(), next(), next(), next()]
}

/// Scratch elements `input_transform` needs for `rows` tile rows of `tw` tiles.
fn input_rows_len(rows: usize, tw: usize) -> usize {
    (2 * rows + 2 + 4) * 2 * (tw + 1)
}

/// F(2×2, 3×3) as a [`Variant`] of the shared Winograd driver.
pub(crate) struct F2;

impl Variant for F2 {
    const TILE: usize = 2;
    const E: usize = 16;

    /// `U[g][e][co][ci] = (G w[g·cog + co][ci] Gᵀ)[e]`, `groups × 16 × cog × cig`.
    fn transform_weight<T: Float>(p: &ConvPlan, w: &[T]) -> Vec<T> {
        let (cig, cog) = (p.cig, p.cog);
        let half = T::from_f64(0.5);
        let mut u = vec![T::ZERO; p.groups * 16 * cog * cig];
        let up = SendPtr(u.as_mut_ptr());
        // One task per (group, output channel): with one group, splitting by group alone left the
        // whole transform (16/9 of the weights, written with a stride) on one thread.
        (0..p.groups * cog).into_par_iter().for_each(|gc| {
            let (gi, co) = (gc / cog, gc % cog);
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
                        let at = gi * 16 * cog * cig + ((i * 4 + j) * cog + co) * cig + ci;
                        // SAFETY: `at < u.len()`, and the task for (gi, co) is the only one writing
                        // the elements of output channel `co` of group `gi`; `u` is not read until
                        // the loop has finished.
                        unsafe { *up.get().add(at) = rj };
                    }
                }
            }
        });
        u
    }

    fn forward_scratch_len(p: &ConvPlan, rows: usize, tw: usize) -> usize {
        scratch_len(p, rows, tw)
    }

    /// `V[e][ci][t] = (Bᵀ d B)[e]` for the tiles of tile rows `ty0..ty1` of one image and group
    /// (`x_img` is `cig × H × W`); `v` holds `16 × cig × nt` with `nt = (ty1 - ty0)·tw`, the tile
    /// index `t = (ty - ty0)·tw + tx`. `rows` is scratch of `input_rows_len(ty1 - ty0, tw)` elements.
    ///
    /// The input rows of a channel are first split into even and odd (padded) columns, so that tile
    /// `tx` reads columns `(even[tx], odd[tx], even[tx+1], odd[tx+1])` and every loop over `tx` is
    /// contiguous.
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
        let n2 = tw + 1;
        let rl = 2 * n2;
        let nrows = 2 * (ty1 - ty0) + 2;
        let (h, w) = (p.h, p.w);
        let es = p.cig * nt;
        let (d, t) = rows[..(nrows + 4) * rl].split_at_mut(nrows * rl);
        for ci in 0..p.cig {
            let plane = &x_img[ci * h * w..][..h * w];
            // d row r: input row 2·ty0 + r - pt, even columns then odd columns.
            for (r, dr) in d.chunks_exact_mut(rl).enumerate() {
                let ih = (2 * ty0 + r) as isize - p.pt as isize;
                let (de, dd) = dr.split_at_mut(n2);
                if ih < 0 || ih >= h as isize {
                    de.fill(T::ZERO);
                    dd.fill(T::ZERO);
                } else {
                    deinterleave(&plane[ih as usize * w..][..w], p.pl, de, dd);
                }
            }
            for ty in ty0..ty1 {
                let r0 = 2 * (ty - ty0);
                // t = Bᵀ d, row by row (on even and odd halves alike).
                {
                    let d0 = &d[r0 * rl..][..rl];
                    let d1 = &d[(r0 + 1) * rl..][..rl];
                    let d2 = &d[(r0 + 2) * rl..][..rl];
                    let d3 = &d[(r0 + 3) * rl..][..rl];
                    let (t0, rest) = t.split_at_mut(rl);
                    let (t1, rest) = rest.split_at_mut(rl);
                    let (t2, t3) = rest.split_at_mut(rl);
                    let (t0, t1, t2, t3) =
                        (&mut t0[..rl], &mut t1[..rl], &mut t2[..rl], &mut t3[..rl]);
                    for j in 0..rl {
                        t0[j] = d0[j] - d2[j];
                        t1[j] = d1[j] + d2[j];
                        t2[j] = d2[j] - d1[j];
                        t3[j] = d1[j] - d3[j];
                    }
                }
                // v = t B, tile by tile.
                let off = ci * nt + (ty - ty0) * tw;
                for (i, tr) in t.chunks_exact(rl).enumerate() {
                    let (te, to) = tr.split_at(n2);
                    let (e0, e1, o0, o1) = (&te[..tw], &te[1..n2], &to[..tw], &to[1..n2]);
                    let [a, b, c, e] = four_mut(v, es, 4 * i, off, tw);
                    for tx in 0..tw {
                        a[tx] = e0[tx] - e1[tx];
                        b[tx] = o0[tx] + e1[tx];
                        c[tx] = e1[tx] - o0[tx];
                        e[tx] = o0[tx] - o1[tx];
                    }
                }
            }
        }
    }

    /// `y = Aᵀ m A` per tile for tile rows `ty0..ty1` of image `ni`, group `gi`, plus bias, then the
    /// activation, cropped to the output and written through `yp` (`N × C_out × Ho × Wo`).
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
        let mut it = rows[..4 * tw].chunks_exact_mut(tw);
        let mut next = || it.next().unwrap();
        let (y0e, y0o, y1e, y1o) = (next(), next(), next(), next());
        for co in 0..cog {
            let bv = bias.map_or(T::ZERO, |b| b[gi * cog + co]);
            let ch = ni * c_out + gi * cog + co;
            for ty in ty0..ty1 {
                let base = co * nt + (ty - ty0) * tw;
                let mut ms: [&[T]; 16] = [&m[..0]; 16];
                for (e, me) in ms.iter_mut().enumerate() {
                    *me = &m[e * es + base..][..tw];
                }
                for tx in 0..tw {
                    let mut s0 = [T::ZERO; 4];
                    let mut s1 = [T::ZERO; 4];
                    for j in 0..4 {
                        let (a, b, c, d) =
                            (ms[j][tx], ms[4 + j][tx], ms[8 + j][tx], ms[12 + j][tx]);
                        s0[j] = a + b + c;
                        s1[j] = b - c - d;
                    }
                    y0e[tx] = s0[0] + s0[1] + s0[2] + bv;
                    y0o[tx] = s0[1] - s0[2] - s0[3] + bv;
                    y1e[tx] = s1[0] + s1[1] + s1[2] + bv;
                    y1o[tx] = s1[1] - s1[2] - s1[3] + bv;
                }
                for (i, (ye, yo)) in [(&mut *y0e, &mut *y0o), (&mut *y1e, &mut *y1o)]
                    .into_iter()
                    .enumerate()
                {
                    let oh = 2 * ty + i;
                    if oh >= ho {
                        break;
                    }
                    act.apply(ye);
                    act.apply(yo);
                    // SAFETY: `yp` points at n·c_out·ho·wo elements, `ch < n·c_out` and `oh < ho`, so
                    // the row `(ch·ho + oh)·wo .. + wo` is in bounds. Each (image, group, tile block)
                    // task writes the output rows 2·ty0..2·ty1 of its own image and group's channels
                    // only, so no two tasks write the same element, and the output is not otherwise
                    // accessed until the parallel loop has finished.
                    let dst = unsafe {
                        std::slice::from_raw_parts_mut(yp.get().add((ch * ho + oh) * wo), wo)
                    };
                    let mut pairs = dst.chunks_exact_mut(2);
                    for ((d, &e), &o) in (&mut pairs).zip(ye.iter()).zip(yo.iter()) {
                        d[0] = e;
                        d[1] = o;
                    }
                    if let [last] = pairs.into_remainder() {
                        *last = ye[tw - 1];
                    }
                }
            }
        }
    }

    /// `M̄[e][co][t] = (A dY Aᵀ)[e]` for tile rows `ty0..ty1` of one image and group (`dy_img` is
    /// `cog × Ho × Wo`, zero beyond the output); `dm` holds `16 × cog × nt`, `rows` `4·tw` elements.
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
        let mut it = rows[..4 * tw].chunks_exact_mut(tw);
        let mut next = || it.next().unwrap();
        let (r0e, r0o, r1e, r1o) = (next(), next(), next(), next());
        for co in 0..p.cog {
            let plane = &dy_img[co * ho * wo..][..ho * wo];
            for ty in ty0..ty1 {
                for (i, (re, ro)) in [(&mut *r0e, &mut *r0o), (&mut *r1e, &mut *r1o)]
                    .into_iter()
                    .enumerate()
                {
                    let oh = 2 * ty + i;
                    if oh < ho {
                        deinterleave(&plane[oh * wo..][..wo], 0, re, ro);
                    } else {
                        re.fill(T::ZERO);
                        ro.fill(T::ZERO);
                    }
                }
                let off = co * nt + (ty - ty0) * tw;
                let (a, b, c, d) = (&r0e[..tw], &r0o[..tw], &r1e[..tw], &r1o[..tw]);
                // q = A y (4×2) with rows (a, b), (a + c, b + d), (a - c, b - d), (-c, -d); then q Aᵀ
                // per row: (u, v) -> (u, u + v, u - v, -v).
                for i in 0..4 {
                    let [o0, o1, o2, o3] = four_mut(dm, es, 4 * i, off, tw);
                    for tx in 0..tw {
                        let (u, v) = match i {
                            0 => (a[tx], b[tx]),
                            1 => (a[tx] + c[tx], b[tx] + d[tx]),
                            2 => (a[tx] - c[tx], b[tx] - d[tx]),
                            _ => (-c[tx], -d[tx]),
                        };
                        o0[tx] = u;
                        o1[tx] = u + v;
                        o2[tx] = u - v;
                        o3[tx] = -v;
                    }
                }
            }
        }
    }

    /// `dW = Gᵀ Ū G` of the summed weight-gradient accumulators `du` (`groups × 16 × cog × cig`), as
    /// `C_out × C_in/g × 3 × 3`.
    fn weight_from_transformed<T: Float>(p: &ConvPlan, du: &[T]) -> Vec<T> {
        let (cig, cog, c_out) = (p.cig, p.cog, p.c_out());
        // dW = Gᵀ Ū G; Gᵀ maps (u0, u1, u2, u3) to (u0 + ½(u1 + u2), ½(u1 - u2), ½(u1 + u2) + u3).
        let half = T::from_f64(0.5);
        let gt = |u: [T; 4]| {
            let s = (u[1] + u[2]) * half;
            [u[0] + s, (u[1] - u[2]) * half, s + u[3]]
        };
        let mut dw = vec![T::ZERO; c_out * cig * 9];
        dw.par_chunks_mut(cig * 9)
            .enumerate()
            .for_each(|(oc, dwo)| {
                let (gi, co) = (oc / cog, oc % cog);
                let ug = &du[gi * 16 * cog * cig..][..16 * cog * cig];
                for ci in 0..cig {
                    let uv = |e: usize| ug[(e * cog + co) * cig + ci];
                    // cols[j] = Gᵀ applied down column j of Ū (3 values), then Gᵀ along each row.
                    let cols: [[T; 3]; 4] =
                        std::array::from_fn(|j| gt([uv(j), uv(4 + j), uv(8 + j), uv(12 + j)]));
                    let out = &mut dwo[ci * 9..][..9];
                    for (i, row) in out.chunks_exact_mut(3).enumerate() {
                        row.copy_from_slice(&gt([cols[0][i], cols[1][i], cols[2][i], cols[3][i]]));
                    }
                }
            });
        dw
    }
}
