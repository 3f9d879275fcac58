//! Weight normalisation `w = g · v / ‖v‖` per slice of dimension 0 (`torch._weight_norm`,
//! `dim=0`) and its gradients, the slices spread over the threads. The autograd op is
//! `fathom_autograd::Var::weight_norm`; its property test checks these against the composed
//! `g · v / sqrt(sum(v²))`.
//!
//! With `n_i = ‖v_i‖` and `s_i = Σ_j dw_ij · v_ij`: `dg_i = s_i / n_i` and
//! `dv_ij = (g_i / n_i) · dw_ij − (g_i · s_i / n_i³) · v_ij`.

use rayon::prelude::*;

use crate::Float;

/// Slices smaller than this many elements are grouped so that each task has enough work.
const MIN_TASK: usize = 1 << 14;

fn slices_per_task(k: usize) -> usize {
    (MIN_TASK / k.max(1)).max(1)
}

/// `‖s‖` in f64.
fn slice_norm<T: Float>(s: &[T]) -> f64 {
    s.iter()
        .map(|x| x.to_f64() * x.to_f64())
        .sum::<f64>()
        .sqrt()
}

/// The norm of each slice of `k` elements of `v` (the magnitudes at which `w = v`).
pub fn norms<T: Float>(v: &[T], k: usize) -> Vec<T> {
    v.chunks(k.max(1))
        .map(|s| T::from_f64(slice_norm(s)))
        .collect()
}

/// `(w, norms)` for `v` of `norms.len()` slices of `k` elements and magnitudes `g`.
pub fn forward<T: Float>(v: &[T], g: &[T], k: usize) -> (Vec<T>, Vec<T>) {
    let c = g.len();
    let mut w = vec![T::ZERO; v.len()];
    let mut norms = vec![T::ZERO; c];
    let per = slices_per_task(k);
    w.par_chunks_mut(k * per)
        .zip(norms.par_chunks_mut(per))
        .enumerate()
        .for_each(|(t, (wt, nt))| {
            for (j, (ws, n)) in wt.chunks_mut(k).zip(nt.iter_mut()).enumerate() {
                let i = t * per + j;
                let vs = &v[i * k..(i + 1) * k];
                let norm = slice_norm(vs);
                *n = T::from_f64(norm);
                let f = T::from_f64(g[i].to_f64() / norm);
                ws.iter_mut().zip(vs).for_each(|(o, &x)| *o = x * f);
            }
        });
    (w, norms)
}

/// `(dv, dg)` from the output gradient `dw`, `v`, `g` and the forward's `norms`; `dv` only when
/// `need_v`.
pub fn backward<T: Float>(
    dw: &[T],
    v: &[T],
    g: &[T],
    norms: &[T],
    k: usize,
    need_v: bool,
) -> (Option<Vec<T>>, Vec<T>) {
    let c = g.len();
    let per = slices_per_task(k);
    let mut dg = vec![T::ZERO; c];
    let mut dv = if need_v {
        vec![T::ZERO; v.len()]
    } else {
        vec![]
    };
    let slice_grads = |i: usize, dgi: &mut T, dvs: Option<&mut [T]>| {
        let (vs, ws) = (&v[i * k..(i + 1) * k], &dw[i * k..(i + 1) * k]);
        let s = vs
            .iter()
            .zip(ws)
            .fold(0.0f64, |a, (&x, &d)| a + x.to_f64() * d.to_f64());
        let n = norms[i].to_f64();
        *dgi = T::from_f64(s / n);
        if let Some(dvs) = dvs {
            let gi = g[i].to_f64();
            let (a, b) = (T::from_f64(gi / n), T::from_f64(gi * s / (n * n * n)));
            dvs.iter_mut()
                .zip(vs.iter().zip(ws))
                .for_each(|(o, (&x, &d))| *o = a * d - b * x);
        }
    };
    if need_v {
        dg.par_chunks_mut(per)
            .zip(dv.par_chunks_mut(k * per))
            .enumerate()
            .for_each(|(t, (gt, vt))| {
                for (j, (dgi, dvs)) in gt.iter_mut().zip(vt.chunks_mut(k)).enumerate() {
                    slice_grads(t * per + j, dgi, Some(dvs));
                }
            });
        (Some(dv), dg)
    } else {
        dg.par_chunks_mut(per).enumerate().for_each(|(t, gt)| {
            for (j, dgi) in gt.iter_mut().enumerate() {
                slice_grads(t * per + j, dgi, None);
            }
        });
        (None, dg)
    }
}
