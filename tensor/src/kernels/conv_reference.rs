//! Reference convolutions: the definitions written as obvious nested loops, the source of truth the
//! fast kernels of [`super::conv`] are tested against. Slow; no tiling, no threads, no shortcuts.
//!
//! The transposed convolution is written directly from its definition (every input pixel scatters
//! `x · w` into the output), not through the conv2d reference, so the two are checked independently.
//!
//! # Panics
//! Every function assumes a valid geometry and slices of the right length, and panics otherwise.

use super::conv::{Conv2dGeometry, ConvTranspose2dGeometry};
use crate::Float;

/// The input coordinate `o·s + k·d - p`, if it lies in `0..len`.
fn tap(o: usize, s: usize, k: usize, d: usize, p: usize, len: usize) -> Option<usize> {
    let i = (o * s + k * d) as isize - p as isize;
    (i >= 0 && (i as usize) < len).then_some(i as usize)
}

/// Reference conv2d forward: `y[n][co][oh][ow] = b[co] + Σ x[n][ci][ih][iw] · w[co][ci'][ky][kx]`.
pub fn conv2d_forward_ref<T: Float>(
    g: &Conv2dGeometry,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
) -> Vec<T> {
    let (ho, wo) = g.out_hw();
    let (cig, cog) = (g.c_in / g.groups, g.c_out / g.groups);
    let [pt, _, pl, _] = g.padding;
    let mut y = vec![T::ZERO; g.output_len()];
    for n in 0..g.n {
        for co in 0..g.c_out {
            let grp = co / cog;
            for oh in 0..ho {
                for ow in 0..wo {
                    let mut acc = bias.map_or(T::ZERO, |b| b[co]);
                    for cl in 0..cig {
                        let ci = grp * cig + cl;
                        for ky in 0..g.kh {
                            let Some(ih) = tap(oh, g.stride.0, ky, g.dilation.0, pt, g.h) else {
                                continue;
                            };
                            for kx in 0..g.kw {
                                let Some(iw) = tap(ow, g.stride.1, kx, g.dilation.1, pl, g.w)
                                else {
                                    continue;
                                };
                                acc += x[((n * g.c_in + ci) * g.h + ih) * g.w + iw]
                                    * w[((co * cig + cl) * g.kh + ky) * g.kw + kx];
                            }
                        }
                    }
                    y[((n * g.c_out + co) * ho + oh) * wo + ow] = acc;
                }
            }
        }
    }
    y
}

/// Reference conv2d input gradient: `dx[n][ci][ih][iw] = Σ dy[n][co][oh][ow] · w[co][ci'][ky][kx]` over
/// every `(co, oh, ow, ky, kx)` whose tap reads `(ih, iw)`.
pub fn conv2d_backward_input_ref<T: Float>(g: &Conv2dGeometry, dy: &[T], w: &[T]) -> Vec<T> {
    let (ho, wo) = g.out_hw();
    let (cig, cog) = (g.c_in / g.groups, g.c_out / g.groups);
    let [pt, _, pl, _] = g.padding;
    let mut dx = vec![T::ZERO; g.input_len()];
    for n in 0..g.n {
        for co in 0..g.c_out {
            let grp = co / cog;
            for oh in 0..ho {
                for ow in 0..wo {
                    let d = dy[((n * g.c_out + co) * ho + oh) * wo + ow];
                    for cl in 0..cig {
                        let ci = grp * cig + cl;
                        for ky in 0..g.kh {
                            let Some(ih) = tap(oh, g.stride.0, ky, g.dilation.0, pt, g.h) else {
                                continue;
                            };
                            for kx in 0..g.kw {
                                let Some(iw) = tap(ow, g.stride.1, kx, g.dilation.1, pl, g.w)
                                else {
                                    continue;
                                };
                                dx[((n * g.c_in + ci) * g.h + ih) * g.w + iw] +=
                                    d * w[((co * cig + cl) * g.kh + ky) * g.kw + kx];
                            }
                        }
                    }
                }
            }
        }
    }
    dx
}

/// Reference conv2d weight gradient: `dw[co][ci'][ky][kx] = Σ_(n,oh,ow) dy[n][co][oh][ow] · x[n][ci][ih][iw]`.
pub fn conv2d_backward_weight_ref<T: Float>(g: &Conv2dGeometry, x: &[T], dy: &[T]) -> Vec<T> {
    let (ho, wo) = g.out_hw();
    let (cig, cog) = (g.c_in / g.groups, g.c_out / g.groups);
    let [pt, _, pl, _] = g.padding;
    let mut dw = vec![T::ZERO; g.weight_len()];
    for n in 0..g.n {
        for co in 0..g.c_out {
            let grp = co / cog;
            for oh in 0..ho {
                for ow in 0..wo {
                    let d = dy[((n * g.c_out + co) * ho + oh) * wo + ow];
                    for cl in 0..cig {
                        let ci = grp * cig + cl;
                        for ky in 0..g.kh {
                            let Some(ih) = tap(oh, g.stride.0, ky, g.dilation.0, pt, g.h) else {
                                continue;
                            };
                            for kx in 0..g.kw {
                                let Some(iw) = tap(ow, g.stride.1, kx, g.dilation.1, pl, g.w)
                                else {
                                    continue;
                                };
                                dw[((co * cig + cl) * g.kh + ky) * g.kw + kx] +=
                                    d * x[((n * g.c_in + ci) * g.h + ih) * g.w + iw];
                            }
                        }
                    }
                }
            }
        }
    }
    dw
}

/// The output coordinate `i·s + k·d - p` an input pixel scatters to, if it lies in `0..len`.
fn scatter(i: usize, s: usize, k: usize, d: usize, p: usize, len: usize) -> Option<usize> {
    tap(i, s, k, d, p, len)
}

/// Reference transposed conv forward, from the definition: every input pixel `x[n][ci][ih][iw]` adds
/// `x · w[ci][j][ky][kx]` to `y[n][g·(C_out/g) + j][ih·s + ky·d - p][iw·s + kx·d - p]`; then bias.
pub fn conv_transpose2d_forward_ref<T: Float>(
    g: &ConvTranspose2dGeometry,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
) -> Vec<T> {
    let (ho, wo) = g.out_hw();
    let (cig, cog) = (g.c_in / g.groups, g.c_out / g.groups);
    let mut y = vec![T::ZERO; g.output_len()];
    for n in 0..g.n {
        for ci in 0..g.c_in {
            let grp = ci / cig;
            for ih in 0..g.h {
                for iw in 0..g.w {
                    let v = x[((n * g.c_in + ci) * g.h + ih) * g.w + iw];
                    for j in 0..cog {
                        let co = grp * cog + j;
                        for ky in 0..g.kh {
                            let Some(oh) =
                                scatter(ih, g.stride.0, ky, g.dilation.0, g.padding[0], ho)
                            else {
                                continue;
                            };
                            for kx in 0..g.kw {
                                let Some(ow) =
                                    scatter(iw, g.stride.1, kx, g.dilation.1, g.padding[2], wo)
                                else {
                                    continue;
                                };
                                y[((n * g.c_out + co) * ho + oh) * wo + ow] +=
                                    v * w[((ci * cog + j) * g.kh + ky) * g.kw + kx];
                            }
                        }
                    }
                }
            }
        }
    }
    if let Some(b) = bias {
        for n in 0..g.n {
            for co in 0..g.c_out {
                for v in &mut y[(n * g.c_out + co) * ho * wo..][..ho * wo] {
                    *v += b[co];
                }
            }
        }
    }
    y
}

/// Reference transposed conv input gradient: `dx[n][ci][ih][iw] = Σ dy[n][co][oh][ow] · w[ci][j][ky][kx]`
/// over the output pixels `(oh, ow)` that input pixel scattered to.
pub fn conv_transpose2d_backward_input_ref<T: Float>(
    g: &ConvTranspose2dGeometry,
    dy: &[T],
    w: &[T],
) -> Vec<T> {
    let (ho, wo) = g.out_hw();
    let (cig, cog) = (g.c_in / g.groups, g.c_out / g.groups);
    let mut dx = vec![T::ZERO; g.input_len()];
    for n in 0..g.n {
        for ci in 0..g.c_in {
            let grp = ci / cig;
            for ih in 0..g.h {
                for iw in 0..g.w {
                    let mut acc = T::ZERO;
                    for j in 0..cog {
                        let co = grp * cog + j;
                        for ky in 0..g.kh {
                            let Some(oh) =
                                scatter(ih, g.stride.0, ky, g.dilation.0, g.padding[0], ho)
                            else {
                                continue;
                            };
                            for kx in 0..g.kw {
                                let Some(ow) =
                                    scatter(iw, g.stride.1, kx, g.dilation.1, g.padding[2], wo)
                                else {
                                    continue;
                                };
                                acc += dy[((n * g.c_out + co) * ho + oh) * wo + ow]
                                    * w[((ci * cog + j) * g.kh + ky) * g.kw + kx];
                            }
                        }
                    }
                    dx[((n * g.c_in + ci) * g.h + ih) * g.w + iw] = acc;
                }
            }
        }
    }
    dx
}

/// Reference transposed conv weight gradient: `dw[ci][j][ky][kx] = Σ_(n,ih,iw) x[n][ci][ih][iw] · dy[n][co][oh][ow]`.
pub fn conv_transpose2d_backward_weight_ref<T: Float>(
    g: &ConvTranspose2dGeometry,
    x: &[T],
    dy: &[T],
) -> Vec<T> {
    let (ho, wo) = g.out_hw();
    let (cig, cog) = (g.c_in / g.groups, g.c_out / g.groups);
    let mut dw = vec![T::ZERO; g.weight_len()];
    for n in 0..g.n {
        for ci in 0..g.c_in {
            let grp = ci / cig;
            for ih in 0..g.h {
                for iw in 0..g.w {
                    let v = x[((n * g.c_in + ci) * g.h + ih) * g.w + iw];
                    for j in 0..cog {
                        let co = grp * cog + j;
                        for ky in 0..g.kh {
                            let Some(oh) =
                                scatter(ih, g.stride.0, ky, g.dilation.0, g.padding[0], ho)
                            else {
                                continue;
                            };
                            for kx in 0..g.kw {
                                let Some(ow) =
                                    scatter(iw, g.stride.1, kx, g.dilation.1, g.padding[2], wo)
                                else {
                                    continue;
                                };
                                dw[((ci * cog + j) * g.kh + ky) * g.kw + kx] +=
                                    v * dy[((n * g.c_out + co) * ho + oh) * wo + ow];
                            }
                        }
                    }
                }
            }
        }
    }
    dw
}
