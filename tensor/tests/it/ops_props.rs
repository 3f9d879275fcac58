//! Property tests of the tensor ops against obvious reference implementations written here, index
//! by index, and tests of the error messages.

use fathom_tensor::ops::matmul::matmul_t;
use fathom_tensor::ops::movement::scatter_axes;
use fathom_tensor::{Indices, PadMode, Rng, Tensor};
use fathom_testkit::{assert_close, config};
use proptest::prelude::*;

fn rand_t(shape: &[usize], seed: u64) -> Tensor<f64> {
    Tensor::rand_uniform(shape, -2.0, 2.0, &mut Rng::seed(seed))
}

/// Row-major multi-index of flat position `k` in `shape`.
fn unravel(mut k: usize, shape: &[usize]) -> Vec<usize> {
    let mut idx = vec![0; shape.len()];
    for d in (0..shape.len()).rev() {
        idx[d] = k % shape[d];
        k /= shape[d];
    }
    idx
}

fn ravel(idx: &[usize], shape: &[usize]) -> usize {
    idx.iter().zip(shape).fold(0, |acc, (&i, &n)| acc * n + i)
}

/// Two shapes that broadcast: a random base shape, each operand dropping leading dims or setting
/// some to 1.
fn broadcast_pair() -> impl Strategy<Value = (Vec<usize>, Vec<usize>)> {
    (prop::collection::vec(1usize..4, 0..4), any::<u64>()).prop_map(|(base, bits)| {
        let mk = |salt: u32| {
            let drop = ((bits >> salt) & 3) as usize % (base.len() + 1);
            base[drop..]
                .iter()
                .enumerate()
                .map(|(i, &d)| {
                    if (bits >> (salt + 8 + i as u32)) & 1 == 1 {
                        1
                    } else {
                        d
                    }
                })
                .collect::<Vec<_>>()
        };
        (mk(0), mk(20))
    })
}

proptest! {
    #![proptest_config(config(64))]

    #[test]
    fn broadcast_binary_matches_index_reference((sa, sb) in broadcast_pair(), seed in any::<u64>()) {
        let (a, b) = (rand_t(&sa, seed), rand_t(&sb, seed ^ 1));
        let got = a.sub(&b).unwrap();
        let out = got.shape().to_vec();
        let nd = out.len();
        for k in 0..got.numel() {
            let idx = unravel(k, &out);
            let pick = |s: &[usize]| -> Vec<usize> {
                let off = nd - s.len();
                s.iter().enumerate().map(|(i, &n)| if n == 1 { 0 } else { idx[off + i] }).collect()
            };
            let want = a.data()[ravel(&pick(&sa), &sa)] - b.data()[ravel(&pick(&sb), &sb)];
            prop_assert_eq!(got.data()[k], want);
        }
    }

    #[test]
    fn where_matches_index_reference((sm, sa) in broadcast_pair(), pick_b in 0usize..3, big in any::<bool>(), seed in any::<u64>()) {
        // Masks with zeros; `b` a single value (the masked fill), the mask's shape or `a`'s.
        let (sm, sa) = if big { (vec![3, 40_000], vec![40_000]) } else { (sm, sa) };
        let sb = [vec![], sm.clone(), sa.clone()][pick_b].clone();
        let m = rand_t(&sm, seed).map(|v| if v > 0.0 { 1.0 } else { 0.0 });
        let (a, b) = (rand_t(&sa, seed ^ 1), rand_t(&sb, seed ^ 2));
        let got = fathom_tensor::where_(&m, &a, &b).unwrap();
        let out = got.shape().to_vec();
        let nd = out.len();
        for k in 0..got.numel() {
            let idx = unravel(k, &out);
            let at = |t: &Tensor<f64>| {
                let s = t.shape();
                let off = nd - s.len();
                let i: Vec<usize> = s.iter().enumerate().map(|(i, &n)| if n == 1 { 0 } else { idx[off + i] }).collect();
                t.data()[ravel(&i, s)]
            };
            let want = if at(&m) != 0.0 { at(&a) } else { at(&b) };
            prop_assert_eq!(got.data()[k], want, "at {:?} of {:?}", idx, out);
        }
    }

    #[test]
    fn broadcast_to_matches_index_reference((sa, sb) in broadcast_pair(), seed in any::<u64>()) {
        let a = rand_t(&sa, seed);
        let out = fathom_tensor::ops::elementwise::broadcast_shape("t", &sa, &sb).unwrap();
        let got = a.broadcast_to(&out).unwrap();
        prop_assert_eq!(got.shape(), &out[..]);
        let off = out.len() - sa.len();
        for k in 0..got.numel() {
            let idx = unravel(k, &out);
            let src: Vec<usize> = sa.iter().enumerate().map(|(i, &n)| if n == 1 { 0 } else { idx[off + i] }).collect();
            prop_assert_eq!(got.data()[k], a.data()[ravel(&src, &sa)]);
        }
    }

    #[test]
    fn sum_to_is_the_adjoint_of_broadcast((sa, sb) in broadcast_pair(), seed in any::<u64>()) {
        // <broadcast(a), g> == <a, sum_to(g)>
        let a = rand_t(&sa, seed);
        let out = fathom_tensor::ops::elementwise::broadcast_shape("t", &sa, &sb).unwrap();
        let g = rand_t(&out, seed ^ 7);
        let lhs = a.broadcast_to(&out).unwrap().mul(&g).unwrap().sum_all();
        let rhs = a.mul(&g.sum_to(&sa).unwrap()).unwrap().sum_all();
        prop_assert!((lhs - rhs).abs() < 1e-10 * (1.0 + lhs.abs()));
    }

    #[test]
    fn permute_matches_index_reference(shape in prop::collection::vec(1usize..5, 1..5), seed in any::<u64>()) {
        let x = rand_t(&shape, seed);
        let mut perm: Vec<usize> = (0..shape.len()).collect();
        let mut r = Rng::seed(seed);
        for i in (1..perm.len()).rev() { perm.swap(i, r.below(i as u64 + 1) as usize); }
        let y = x.permute(&perm).unwrap();
        for k in 0..y.numel() {
            let oi = unravel(k, y.shape());
            let mut ii = vec![0; shape.len()];
            for (o, &p) in perm.iter().enumerate() { ii[p] = oi[o]; }
            prop_assert_eq!(y.data()[k], x.data()[ravel(&ii, &shape)]);
        }
    }

    #[test]
    fn permute_block_paths_match_index_reference(
        shape in prop::collection::vec(1usize..70, 2..4), case in 0usize..4, seed in any::<u64>(),
    ) {
        // Larger dims than above, so the 32×32 transpose tiles and their ragged edges are covered:
        // the last dim kept, a batched transpose, a rotation (a plain transpose after merging),
        // and a reversal (the element-wise fallback for three dims).
        let nd = shape.len();
        let perm: Vec<usize> = match case {
            0 => { let mut p: Vec<usize> = (0..nd).collect(); p.swap(0, nd - 2); p }
            1 => { let mut p: Vec<usize> = (0..nd).collect(); p.swap(nd - 2, nd - 1); p }
            2 => (0..nd).map(|i| (i + nd - 1) % nd).collect(),
            _ => (0..nd).rev().collect(),
        };
        let x = rand_t(&shape, seed);
        let y = x.permute(&perm).unwrap();
        for k in 0..y.numel() {
            let oi = unravel(k, y.shape());
            let mut ii = vec![0; nd];
            for (o, &p) in perm.iter().enumerate() { ii[p] = oi[o]; }
            prop_assert_eq!(y.data()[k], x.data()[ravel(&ii, &shape)]);
        }
    }

    #[test]
    fn pad_matches_formula_and_backward_is_adjoint(
        h in 1usize..6, w in 1usize..6, t in 0usize..4, b in 0usize..4, l in 0usize..4, rr in 0usize..4,
        mode in 0u8..3, seed in any::<u64>(),
    ) {
        let mode = match mode { 0 => PadMode::Constant(0.5), 1 => PadMode::Reflect, _ => PadMode::Replicate };
        let x = rand_t(&[2, h, w], seed);
        let r = x.pad(&[(t, b), (l, rr)], mode);
        if mode == PadMode::Reflect && (t >= h || b >= h || l >= w || rr >= w) {
            prop_assert!(r.is_err());
            return Ok(());
        }
        let y = r.unwrap();
        prop_assert_eq!(y.shape(), &[2, h + t + b, w + l + rr]);
        let src = |i: isize, n: usize| -> Option<usize> {
            let n = n as isize;
            match mode {
                PadMode::Constant(_) => (0..n).contains(&i).then_some(i as usize),
                PadMode::Replicate => Some(i.clamp(0, n - 1) as usize),
                PadMode::Reflect => Some((if i < 0 { -i } else if i >= n { 2 * n - 2 - i } else { i }) as usize),
            }
        };
        for c in 0..2 {
            for i in 0..h + t + b {
                for j in 0..w + l + rr {
                    let want = match (src(i as isize - t as isize, h), src(j as isize - l as isize, w)) {
                        (Some(si), Some(sj)) => x.get(&[c, si, sj]).unwrap(),
                        _ => 0.5,
                    };
                    prop_assert_eq!(y.get(&[c, i, j]).unwrap(), want);
                }
            }
        }
        // Adjoint: <pad(x), g> restricted to non-constant reads == <x, scatter(g)>.
        let maps = fathom_tensor::ops::movement::pad_maps("pad", x.shape(), &[(t, b), (l, rr)], mode).unwrap();
        let g = rand_t(y.shape(), seed ^ 3);
        let zero_fill = if let PadMode::Constant(_) = mode { x.pad(&[(t, b), (l, rr)], PadMode::Constant(0.0)).unwrap() } else { y.clone() };
        let lhs = zero_fill.mul(&g).unwrap().sum_all();
        let back = Tensor::from_vec(scatter_axes(g.data(), x.shape(), &maps), x.shape()).unwrap();
        let rhs = x.mul(&back).unwrap().sum_all();
        prop_assert!((lhs - rhs).abs() < 1e-10 * (1.0 + lhs.abs()));
    }

    #[test]
    fn reductions_match_naive(shape in prop::collection::vec(1usize..5, 1..5), mask in any::<u8>(), keep in any::<bool>(), seed in any::<u64>()) {
        let x = rand_t(&shape, seed);
        let axes: Vec<usize> = (0..shape.len()).filter(|&d| (mask >> d) & 1 == 1).collect();
        let all: Vec<usize> = if axes.is_empty() { (0..shape.len()).collect() } else { axes.clone() };
        let kept: Vec<usize> = shape.iter().enumerate().map(|(d, &n)| if all.contains(&d) { 1 } else { n }).collect();
        let mut sum = vec![0.0; kept.iter().product()];
        let mut cnt = vec![0usize; sum.len()];
        let mut mx = vec![f64::NEG_INFINITY; sum.len()];
        for k in 0..x.numel() {
            let mut idx = unravel(k, &shape);
            for &a in &all { idx[a] = 0; }
            let o = ravel(&idx, &kept);
            sum[o] += x.data()[k];
            cnt[o] += 1;
            mx[o] = mx[o].max(x.data()[k]);
        }
        let s = x.sum(&axes, keep).unwrap();
        assert_close(s.data(), &sum, 1e-12, 1e-12, "sum");
        let m = x.mean(&axes, keep).unwrap();
        let mean: Vec<f64> = sum.iter().zip(&cnt).map(|(s, &c)| s / c as f64).collect();
        assert_close(m.data(), &mean, 1e-12, 1e-12, "mean");
        assert_close(x.max(&axes, keep).unwrap().data(), &mx, 0.0, 0.0, "max");
        let mut ss = vec![0.0; sum.len()];
        for k in 0..x.numel() {
            let mut idx = unravel(k, &shape);
            for &a in &all { idx[a] = 0; }
            let o = ravel(&idx, &kept);
            ss[o] += (x.data()[k] - mean[o]).powi(2);
        }
        let var: Vec<f64> = ss.iter().zip(&cnt).map(|(s, &c)| s / (c as f64 - 1.0)).collect();
        let v = x.var(&axes, 1, keep).unwrap();
        if cnt[0] > 1 { assert_close(v.data(), &var, 1e-10, 1e-12, "var"); }
        let want_shape: Vec<usize> = if keep { kept.clone() } else { shape.iter().enumerate().filter(|(d, _)| !all.contains(d)).map(|(_, &n)| n).collect() };
        prop_assert_eq!(s.shape(), &want_shape[..]);
    }

    #[test]
    fn softmax_and_argmax_along_axis(shape in prop::collection::vec(1usize..5, 1..4), axis_pick in any::<usize>(), seed in any::<u64>()) {
        let x = rand_t(&shape, seed);
        let axis = axis_pick % shape.len();
        let sm = x.softmax(axis).unwrap();
        let lsm = x.log_softmax(axis).unwrap();
        let am = x.argmax(axis, false).unwrap();
        let n = shape[axis];
        let mut other = shape.clone();
        other[axis] = 1;
        for k in 0..other.iter().product::<usize>() {
            let base = unravel(k, &other);
            let at = |i: usize| { let mut b = base.clone(); b[axis] = i; ravel(&b, &shape) };
            let m = (0..n).map(|i| x.data()[at(i)]).fold(f64::NEG_INFINITY, f64::max);
            let z: f64 = (0..n).map(|i| (x.data()[at(i)] - m).exp()).sum();
            let best = (0..n).fold(0, |b, i| if x.data()[at(i)] > x.data()[at(b)] { i } else { b });
            prop_assert_eq!(am.data[k], best);
            for i in 0..n {
                let want = (x.data()[at(i)] - m).exp() / z;
                prop_assert!((sm.data()[at(i)] - want).abs() < 1e-14);
                prop_assert!((lsm.data()[at(i)] - want.ln()).abs() < 1e-12);
            }
        }
    }

    /// Channel softmax of feature maps (N×C×H×W along C): `inner` spans several column tiles of
    /// the fast kernel, and some columns are all −∞ (softmax of masked logits: 0/0 → NaN, as in
    /// PyTorch) or hold a single finite value among −∞.
    #[test]
    fn softmax_over_channels_of_wide_maps(n in 1usize..3, c in 1usize..7, inner in 1usize..700, seed in any::<u64>()) {
        let mut x = rand_t(&[n, c, inner], seed);
        let dead = (seed as usize) % inner;
        for k in 0..n * c {
            let i = k * inner + dead;
            x.data_mut()[i] = f64::NEG_INFINITY;
        }
        for (log, y) in [(false, x.softmax(1).unwrap()), (true, x.log_softmax(1).unwrap())] {
            for o in 0..n {
                for i in 0..inner {
                    let at = |k: usize| (o * c + k) * inner + i;
                    let m = (0..c).map(|k| x.data()[at(k)]).fold(f64::NEG_INFINITY, f64::max);
                    let m = if m.is_finite() { m } else { 0.0 };
                    let z: f64 = (0..c).map(|k| (x.data()[at(k)] - m).exp()).sum();
                    for k in 0..c {
                        let p = (x.data()[at(k)] - m).exp() / z;
                        let want = if log { x.data()[at(k)] - m - z.ln() } else { p };
                        let got = y.data()[at(k)];
                        prop_assert!(
                            (got.is_nan() && want.is_nan()) || got == want || (got - want).abs() < 1e-13,
                            "log={} o={} k={} i={}: {} vs {}", log, o, k, i, got, want
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn matmul_matches_triple_loop(m in 1usize..7, k in 1usize..7, n in 1usize..7, batch_a in 0usize..3, batch_b in 0usize..3, ta in any::<bool>(), tb in any::<bool>(), seed in any::<u64>()) {
        let bshape = |b: usize| match b { 0 => vec![], 1 => vec![3], _ => vec![2, 1] };
        let (ba, bb) = (bshape(batch_a), bshape(batch_b));
        let mut sa = ba.clone(); sa.extend(if ta { [k, m] } else { [m, k] });
        let mut sb = bb.clone(); sb.extend(if tb { [n, k] } else { [k, n] });
        let (a, b) = (rand_t(&sa, seed), rand_t(&sb, seed ^ 5));
        let c = matmul_t(&a, ta, &b, tb).unwrap();
        let batch = fathom_tensor::ops::elementwise::broadcast_shape("t", &ba, &bb).unwrap();
        let nb: usize = batch.iter().product();
        for bi in 0..nb {
            let bidx = unravel(bi, &batch);
            let pick = |s: &[usize]| -> usize {
                let off = bidx.len() - s.len();
                let idx: Vec<usize> = s.iter().enumerate().map(|(i, &d)| if d == 1 { 0 } else { bidx[off + i] }).collect();
                ravel(&idx, s)
            };
            let (oa, ob) = (pick(&ba) * m * k, pick(&bb) * k * n);
            for i in 0..m { for j in 0..n {
                let mut s = 0.0;
                for p in 0..k {
                    let av = if ta { a.data()[oa + p * m + i] } else { a.data()[oa + i * k + p] };
                    let bv = if tb { b.data()[ob + j * k + p] } else { b.data()[ob + p * n + j] };
                    s += av * bv;
                }
                let got = c.data()[bi * m * n + i * n + j];
                prop_assert!((got - s).abs() < 1e-12 * (1.0 + s.abs()), "matmul {} vs {}", got, s);
            }}
        }
    }

    #[test]
    fn gather_scatter_and_index_select_add_are_adjoint(d0 in 1usize..5, d1 in 1usize..5, d2 in 1usize..4, dim in 0usize..3, seed in any::<u64>()) {
        let shape = [d0, d1, d2];
        let x = rand_t(&shape, seed);
        let mut r = Rng::seed(seed ^ 9);
        let mut ishape = shape.to_vec();
        ishape[dim] = 1 + r.below(4) as usize;
        let idx: Vec<usize> = (0..ishape.iter().product::<usize>()).map(|_| r.below(shape[dim] as u64) as usize).collect();
        let index = Indices::new(idx.clone(), &ishape).unwrap();
        let g = x.gather(dim, &index).unwrap();
        let w = rand_t(&ishape, seed ^ 11);
        let lhs = g.mul(&w).unwrap().sum_all();
        let rhs = x.mul(&Tensor::scatter_add(&w, dim, &index, &shape).unwrap()).unwrap().sum_all();
        prop_assert!((lhs - rhs).abs() < 1e-10 * (1.0 + lhs.abs()));
        let sel: Vec<usize> = idx.iter().take(ishape[dim]).copied().collect();
        let s = x.index_select(dim, &sel).unwrap();
        let w2 = rand_t(s.shape(), seed ^ 13);
        let lhs = s.mul(&w2).unwrap().sum_all();
        let rhs = x.mul(&Tensor::index_add(&w2, dim, &sel, &shape).unwrap()).unwrap().sum_all();
        prop_assert!((lhs - rhs).abs() < 1e-10 * (1.0 + lhs.abs()));
    }

    #[test]
    fn concat_split_stack_round_trip(a in 1usize..4, b in 1usize..4, c in 1usize..4, dim in 0usize..3, seed in any::<u64>()) {
        let x = rand_t(&[a, b, c], seed);
        let n = x.shape()[dim];
        let parts = x.split(dim, &[n / 2, n - n / 2]).unwrap();
        let back = Tensor::concat(&parts.iter().collect::<Vec<_>>(), dim).unwrap();
        prop_assert_eq!(&back, &x);
        let st = Tensor::stack(&[&x, &x.neg()], dim).unwrap();
        prop_assert_eq!(st.narrow(dim, 1, 1).unwrap().squeeze(dim).unwrap(), x.neg());
        let f = x.flip(&[dim]).unwrap();
        prop_assert_eq!(f.flip(&[dim]).unwrap(), x.clone());
        prop_assert_eq!(f.narrow(dim, 0, 1).unwrap(), x.narrow(dim, n - 1, 1).unwrap());
        let sl = x.slice(dim, 0, n, 2).unwrap();
        prop_assert_eq!(sl.shape()[dim], n.div_ceil(2));
    }

    #[test]
    fn slices_match_plain_indexing(shape in prop::collection::vec(1usize..6, 1..5), dim in any::<usize>(), a in any::<usize>(), b in any::<usize>(), step in 1usize..4, big in any::<bool>(), seed in any::<u64>()) {
        // `big` scales the last dimension past the parallel threshold.
        let mut shape = shape;
        if big { *shape.last_mut().unwrap() *= 9000; }
        let dim = dim % shape.len();
        let n = shape[dim];
        let (start, end) = { let (x, y) = (a % (n + 1), b % (n + 1)); (x.min(y), x.max(y)) };
        let x = rand_t(&shape, seed);
        let got = x.slice(dim, start, end, step).unwrap();
        // The reference: every output index mapped back by hand.
        let len = if end > start { (end - start).div_ceil(step) } else { 0 };
        let mut want_shape = shape.clone();
        want_shape[dim] = len;
        prop_assert_eq!(got.shape(), &want_shape[..]);
        let outer: usize = shape[..dim].iter().product();
        let inner: usize = shape[dim + 1..].iter().product();
        let mut want = Vec::with_capacity(outer * len * inner);
        for o in 0..outer {
            for k in 0..len {
                let i = start + k * step;
                want.extend_from_slice(&x.data()[(o * n + i) * inner..(o * n + i + 1) * inner]);
            }
        }
        prop_assert_eq!(got.data(), &want[..]);
    }
}

#[test]
fn shape_errors_name_the_op_and_both_shapes() {
    let a = Tensor::<f32>::zeros(&[2, 3]);
    let b = Tensor::<f32>::zeros(&[4, 3]);
    let e = a.add(&b).unwrap_err().to_string();
    assert!(
        e.contains("add") && e.contains("[2, 3]") && e.contains("[4, 3]"),
        "{e}"
    );
    let e = a.matmul(&b).unwrap_err().to_string();
    assert!(
        e.contains("matmul") && e.contains("[2, 3]") && e.contains("[4, 3]"),
        "{e}"
    );
    let e = a.reshape(&[5]).unwrap_err().to_string();
    assert!(
        e.contains("reshape") && e.contains("[2, 3]") && e.contains("[5]"),
        "{e}"
    );
    let e = Tensor::concat(&[&a, &Tensor::zeros(&[2, 4, 1])], 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("concat"), "{e}");
    assert!(a.permute(&[0, 0]).is_err());
    assert!(a.narrow(1, 2, 2).is_err());
    assert!(a.pad(&[(3, 0)], PadMode::Reflect).is_err());
}

#[test]
fn reshape_is_free_and_infers_one_dim() {
    let a = Tensor::<f32>::arange(0.0, 12.0, 1.0).unwrap();
    let b = a.reshape(&[3, usize::MAX]).unwrap();
    assert_eq!(b.shape(), &[3, 4]);
    assert!(a.shares_storage(&b));
    let mut c = b.clone();
    c.data_mut()[0] = 5.0;
    assert_eq!(
        a.data()[0],
        0.0,
        "writing to a shared tensor must copy first"
    );
}

#[test]
fn activations_match_pytorch_definitions() {
    let x =
        Tensor::<f64>::from_vec(vec![-30.0, -2.0, -0.5, 0.0, 0.5, 2.0, 7.0, 30.0], &[8]).unwrap();
    let d = x.data();
    let check = |got: Tensor<f64>, f: &dyn Fn(f64) -> f64, name: &str| {
        let want: Vec<f64> = d.iter().map(|&v| f(v)).collect();
        assert_close(got.data(), &want, 1e-14, 1e-15, name);
    };
    check(x.sigmoid(), &|v| 1.0 / (1.0 + (-v).exp()), "sigmoid");
    check(x.relu6(), &|v: f64| v.clamp(0.0, 6.0), "relu6");
    check(
        x.leaky_relu(0.01),
        &|v| if v > 0.0 { v } else { 0.01 * v },
        "leaky_relu",
    );
    check(
        x.elu(1.0),
        &|v: f64| if v > 0.0 { v } else { v.exp() - 1.0 },
        "elu",
    );
    check(
        x.softplus(1.0, 20.0),
        &|v: f64| if v > 20.0 { v } else { (1.0 + v.exp()).ln() },
        "softplus",
    );
    check(
        x.clamp(Some(-1.0), Some(1.0)),
        &|v: f64| v.clamp(-1.0, 1.0),
        "clamp",
    );
    // GELU reference values: torch.nn.functional.gelu(torch.tensor([-2., -0.5, 0.5, 2.], dtype=float64)).
    let g = Tensor::<f64>::from_vec(vec![-2.0, -0.5, 0.5, 2.0], &[4])
        .unwrap()
        .gelu();
    assert_close(
        g.data(),
        &[
            -0.04550026389635842,
            -0.15426876936299344,
            0.34573123063700656,
            1.9544997361036416,
        ],
        1e-12,
        0.0,
        "gelu",
    );
}

#[test]
fn conversions_round_trip() {
    let x = Tensor::<f32>::from_vec(vec![0.0, 0.5, 1.0, 1.5, -2.25, 65504.0], &[2, 3]).unwrap();
    assert_eq!(
        Tensor::<f32>::from_f16(&x.to_f16(), &[2, 3]).unwrap(),
        x,
        "these values are exact in f16"
    );
    assert_eq!(
        Tensor::<f32>::from_bf16(&x.to_bf16(), &[2, 3])
            .unwrap()
            .data()[..5],
        x.data()[..5]
    );
    let bytes = x.to_le_bytes();
    assert_eq!(Tensor::<f32>::from_le_bytes(&bytes, &[2, 3]).unwrap(), x);
    assert!(Tensor::<f32>::from_le_bytes(&bytes[1..], &[2, 3]).is_err());
    let depth = Tensor::<f32>::from_vec(vec![0.0, 1.0, 80.0, 300.0, f32::NAN], &[5]).unwrap();
    assert_eq!(depth.to_u16(1.0 / 256.0), vec![0, 256, 20480, 65535, 0]);
    let img = Tensor::<f64>::from_u8(&[0, 128, 255], &[3], 1.0 / 255.0).unwrap();
    assert_eq!(img.to_u8(1.0 / 255.0), vec![0, 128, 255]);
    assert_eq!(
        Tensor::<f64>::from_u16(&[256, 512], &[2], 1.0 / 256.0)
            .unwrap()
            .data(),
        &[1.0, 2.0]
    );
    let c: Tensor<f64> = x.cast();
    assert_eq!(c.cast::<f32>(), x);
}

/// Channel softmax of one large image (N = 1, above the parallel threshold): the columns are
/// split into ranges on several threads, the last range partial, and every column still matches
/// the reference; the same for two images and for log-softmax.
#[test]
fn softmax_over_channels_of_one_large_image_splits_columns() {
    for (shape, seed) in [
        ([1usize, 9, 5000], 3u64),
        ([2, 3, 6001], 4),
        ([1, 80, 1000], 5),
    ] {
        let x = rand_t(&shape, seed);
        let [n, c, inner] = shape;
        for (log, y) in [
            (false, x.softmax(1).unwrap()),
            (true, x.log_softmax(1).unwrap()),
        ] {
            for o in 0..n {
                for i in 0..inner {
                    let at = |k: usize| (o * c + k) * inner + i;
                    let m = (0..c)
                        .map(|k| x.data()[at(k)])
                        .fold(f64::NEG_INFINITY, f64::max);
                    let z: f64 = (0..c).map(|k| (x.data()[at(k)] - m).exp()).sum();
                    for k in 0..c {
                        let want = if log {
                            x.data()[at(k)] - m - z.ln()
                        } else {
                            (x.data()[at(k)] - m).exp() / z
                        };
                        let got = y.data()[at(k)];
                        assert!(
                            (got - want).abs() < 1e-13,
                            "{shape:?} log={log} o={o} k={k} i={i}: {got} vs {want}"
                        );
                    }
                }
            }
        }
    }
}
