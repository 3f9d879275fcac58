//! The task structure both Winograd kernels share: F(2×2, 3×3) (`winograd`) and F(4×4, 3×3)
//! (`winograd4`) differ only in their tile size and transforms ([`Variant`]), not in how a conv is
//! cut into tasks, how the transformed-domain GEMMs run or how the weight gradient is reduced.
//!
//! * Forward: the weight transform `U` is computed once per call. A rayon task takes one image, one
//!   group and a block of whole tile rows sized so that `V` and `M` stay in cache (~1 MiB),
//!   transforms the input into `V`, runs the `E` GEMMs `M_e = U_e · V_e` and transforms `M` back
//!   (cropping partial tiles, adding bias and applying the activation on the way out).
//! * Weight gradient: one task per thread walks (group, image, tile block) items in group-major
//!   order, accumulating `Ū_e += M̄_e · V_eᵀ` into its own buffer; the buffers are summed and
//!   turned into `dW = Gᵀ Ū G` by the variant.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use super::conv::{Activation, ConvPlan, SendPtr};
use super::im2col::with_scratch;
use super::simd::dispatch;
use crate::{Float, MatLayout};

/// Bytes of `V` and `M` one task aims to keep in cache.
const BLOCK_BYTES: usize = 1024 * 1024;

/// One Winograd algorithm F(m×m, 3×3): its tile geometry and transforms. The transforms are
/// called inside [`dispatch`], so implementations mark them `#[inline(always)]`.
pub(crate) trait Variant {
    /// Side `m` of an output tile.
    const TILE: usize;
    /// Transformed values per channel and tile, `(m + 2)²`.
    const E: usize;

    /// `U[g][e][co][ci] = (G w[g·cog + co][ci] Gᵀ)[e]`, `groups × E × cog × cig`.
    fn transform_weight<T: Float>(p: &ConvPlan, w: &[T]) -> Vec<T>;

    /// Scratch elements of one forward task of `rows` tile rows of `tw` tiles: `V`, `M` and the
    /// row buffers of both transforms.
    fn forward_scratch_len(p: &ConvPlan, rows: usize, tw: usize) -> usize;

    /// Scratch elements of one weight-gradient task: `V`, `M̄` and the row buffers (the forward's
    /// unless the output-gradient transform needs more row scratch).
    fn weight_scratch_len(p: &ConvPlan, rows: usize, tw: usize) -> usize {
        Self::forward_scratch_len(p, rows, tw)
    }

    /// `V[e][ci][t] = (Bᵀ d B)[e]` for the tiles of tile rows `ty0..ty1` of one image and group
    /// (`x_img` is `cig × H × W`, `t = (ty - ty0)·tw + tx`); `rows` is the row scratch.
    fn input_transform<T: Float>(
        p: &ConvPlan,
        x_img: &[T],
        ty0: usize,
        ty1: usize,
        tw: usize,
        v: &mut [T],
        rows: &mut [T],
    );

    /// `y = Aᵀ m A` per tile for tile rows `ty0..ty1` of image `ni`, group `gi`, plus bias, then
    /// the activation, cropped to the output and written through `yp` (`N × C_out × Ho × Wo`);
    /// the task owns those output rows of its image and group.
    #[allow(clippy::too_many_arguments)]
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
    );

    /// `M̄[e][co][t] = (A dY Aᵀ)[e]` for tile rows `ty0..ty1` of one image and group (`dy_img`
    /// is `cog × Ho × Wo`, zero beyond the output).
    #[allow(clippy::too_many_arguments)]
    fn output_grad_transform<T: Float>(
        p: &ConvPlan,
        dy_img: &[T],
        ty0: usize,
        ty1: usize,
        tw: usize,
        dm: &mut [T],
        rows: &mut [T],
    );

    /// `dW = Gᵀ Ū G` of the summed accumulators (`groups × E × cog × cig`), as
    /// `C_out × C_in/g × 3 × 3`.
    fn weight_from_transformed<T: Float>(p: &ConvPlan, du: &[T]) -> Vec<T>;
}

/// Tile rows per task: `V` and `M` of the block within [`BLOCK_BYTES`] (at least one tile row),
/// and at least 4 tasks per thread when the batch allows it. `elem_bytes` is the size of one
/// channel's transformed tile (`E` elements).
fn block_rows(p: &ConvPlan, th: usize, tw: usize, elem_bytes: usize) -> usize {
    let threads = rayon::current_num_threads().max(1);
    let per_tile = (p.cig + p.cog) * elem_bytes;
    let mut rows = (BLOCK_BYTES / per_tile / tw).clamp(1, th);
    while rows > 1 && p.n * p.groups * th.div_ceil(rows) < 4 * threads {
        rows = rows.div_ceil(2);
    }
    // Even out the blocks.
    th.div_ceil(th.div_ceil(rows))
}

/// Tile rows, tiles per row and tile rows per task of `p` on variant `V` for elements of `T`.
fn tiling<V: Variant, T>(p: &ConvPlan) -> (usize, usize, usize) {
    let (th, tw) = (p.ho.div_ceil(V::TILE), p.wo.div_ceil(V::TILE));
    (
        th,
        tw,
        block_rows(p, th, tw, V::E * std::mem::size_of::<T>()),
    )
}

/// Forward conv on variant `V`: `y = conv(x, w) + bias`, then `act`, into `y`
/// (`N × C_out × Ho × Wo`), every element of which is written and none read. The plan must be a
/// 3×3, stride-1, dilation-1 conv (`winograd::applicable`).
pub(crate) fn forward_uninit<V: Variant, T: Float>(
    p: &ConvPlan,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
    y: &mut [MaybeUninit<T>],
) {
    debug_assert!(super::winograd::applicable(p));
    let (cig, cog, hw) = (p.cig, p.cog, p.hw());
    let (c_in, e_n) = (p.c_in(), V::E);
    assert_eq!(
        y.len(),
        p.n * p.c_out() * p.howo(),
        "winograd forward: output length"
    );
    let (th, tw, rows_per) = tiling::<V, T>(p);
    let u = V::transform_weight(p, w);
    let nblocks = th.div_ceil(rows_per);
    let items = p.n * p.groups * nblocks;
    let yp = SendPtr(y.as_mut_ptr().cast::<T>());
    (0..items).into_par_iter().for_each(|it| {
        let b = it % nblocks;
        let ng = it / nblocks;
        let (ni, gi) = (ng / p.groups, ng % p.groups);
        let ty0 = b * rows_per;
        let ty1 = (ty0 + rows_per).min(th);
        let nt = (ty1 - ty0) * tw;
        with_scratch(
            V::forward_scratch_len(p, rows_per, tw),
            |buf: &mut [T]| {
                let (v, rest) = buf.split_at_mut(e_n * cig * nt);
                let (m, rows) = rest.split_at_mut(e_n * cog * nt);
                let x_img = &x[(ni * c_in + gi * cig) * hw..][..cig * hw];
                dispatch(
                    #[inline(always)]
                    || V::input_transform(p, x_img, ty0, ty1, tw, v, rows),
                );
                let ug = &u[gi * e_n * cog * cig..][..e_n * cog * cig];
                for e in 0..e_n {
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
                dispatch(
                    #[inline(always)]
                    || V::output_transform(p, m, ty0, ty1, tw, ni, gi, bias, act, yp, rows),
                );
            },
        )
    });
}

/// Weight gradient on variant `V` (the adjoint of [`forward_uninit`]): `dW` as
/// `C_out × C_in/g × 3 × 3`. The plan must be as for [`forward_uninit`].
pub(crate) fn backward_weight<V: Variant, T: Float>(p: &ConvPlan, x: &[T], dy: &[T]) -> Vec<T> {
    debug_assert!(super::winograd::applicable(p));
    let (cig, cog, hw, ho, wo) = (p.cig, p.cog, p.hw(), p.ho, p.wo);
    let (c_in, c_out, e_n) = (p.c_in(), p.c_out(), V::E);
    let (th, tw, rows_per) = tiling::<V, T>(p);
    let threads = rayon::current_num_threads().max(1);
    let nblocks = th.div_ceil(rows_per);
    let items = p.n * p.groups * nblocks;
    let parts = threads.min(items).max(1);
    let per = items.div_ceil(parts);
    let ulen = p.groups * e_n * cog * cig;
    let scratch = V::weight_scratch_len(p, rows_per, tw);
    let bufs: Vec<Vec<T>> = (0..parts)
        .into_par_iter()
        .map(|pi| {
            let mut acc = vec![T::ZERO; ulen];
            with_scratch(scratch, |buf: &mut [T]| {
                for it in (pi * per).min(items)..((pi + 1) * per).min(items) {
                    // Group-major order keeps one group's accumulator hot.
                    let gi = it / (p.n * nblocks);
                    let ni = (it / nblocks) % p.n;
                    let b = it % nblocks;
                    let ty0 = b * rows_per;
                    let ty1 = (ty0 + rows_per).min(th);
                    let nt = (ty1 - ty0) * tw;
                    let (v, rest) = buf.split_at_mut(e_n * cig * nt);
                    let (dm, rows) = rest.split_at_mut(e_n * cog * nt);
                    let x_img = &x[(ni * c_in + gi * cig) * hw..][..cig * hw];
                    let dy_img = &dy[(ni * c_out + gi * cog) * ho * wo..][..cog * ho * wo];
                    dispatch(
                        #[inline(always)]
                        || {
                            V::input_transform(p, x_img, ty0, ty1, tw, v, rows);
                            V::output_grad_transform(p, dy_img, ty0, ty1, tw, dm, rows);
                        },
                    );
                    let ag = &mut acc[gi * e_n * cog * cig..][..e_n * cog * cig];
                    for e in 0..e_n {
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
    V::weight_from_transformed(p, &super::conv::sum_buffers(bufs, ulen))
}
