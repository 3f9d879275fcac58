//! Every differentiable op of the core (elementwise, reductions, movement, indexing, matmul)
//! checked against central differences in f64 over random shapes and parameters.

use fathom_autograd::Var;
use fathom_tensor::{Indices, PadMode, Rng};
use fathom_testkit::{check, config, distinct, rand};
use proptest::prelude::*;

/// Two shapes that broadcast together.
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
    #![proptest_config(config(24))]

    #[test]
    fn binary_ops_with_broadcasting((sa, sb) in broadcast_pair(), op in 0usize..7, seed in any::<u64>()) {
        let a = rand(&sa, 0.5, 2.0, seed);
        let b = if op >= 5 { distinct(&sb, seed ^ 1).map(|v| v + 1.0) } else { rand(&sb, 0.5, 2.0, seed ^ 1) };
        let f = move |v: &[Var<f64>]| match op {
            0 => v[0].add(&v[1]),
            1 => v[0].sub(&v[1]),
            2 => v[0].mul(&v[1]),
            3 => v[0].div(&v[1]),
            4 => v[0].pow(&v[1]),
            5 => v[0].maximum(&v[1]),
            _ => v[0].minimum(&v[1]),
        };
        check(&format!("binary op {op} {sa:?} {sb:?}"), f, &[a, b]);
    }

    #[test]
    fn unary_ops(shape in prop::collection::vec(1usize..5, 0..3), op in 0usize..20, seed in any::<u64>()) {
        // Inputs kept away from kinks (0 for relu/abs, 6 for relu6, the clamp bounds) by more than eps.
        let x = rand(&shape, 0.05, 2.0, seed).mul(&rand(&shape, 0.0, 1.0, seed ^ 2).map(|v| if v < 0.5 { -1.0 } else { 1.0 })).unwrap();
        let f = move |v: &[Var<f64>]| Ok(match op {
            0 => v[0].neg(),
            1 => v[0].abs(),
            2 => v[0].exp(),
            3 => v[0].abs().ln(),
            4 => v[0].abs().sqrt(),
            5 => v[0].abs().rsqrt(),
            6 => v[0].sigmoid(),
            7 => v[0].tanh(),
            8 => v[0].relu(),
            9 => v[0].mul_scalar(4.0).relu6(),
            10 => v[0].leaky_relu(0.1),
            11 => v[0].elu(1.3),
            12 => v[0].gelu(),
            13 => v[0].softplus(1.0, 20.0),
            14 => v[0].softplus(2.0, 1.0),
            15 => v[0].clamp(Some(-1.02), Some(0.97)),
            16 => v[0].square(),
            17 => v[0].abs().powf(1.7),
            18 => v[0].add_scalar(3.0).mul_scalar(-0.5),
            _ => v[0].recip_via_div()?,
        });
        check(&format!("unary op {op}"), f, &[x]);
    }

    /// The fused weight norm against central differences, and its values against the composed
    /// `g · v / ‖v‖`.
    #[test]
    fn weight_norm(c in 1usize..4, rest in prop::collection::vec(1usize..4, 1..4), seed in any::<u64>()) {
        let mut shape = vec![c];
        shape.extend(&rest);
        let v = rand(&shape, 0.5, 2.0, seed);
        let mut gs = vec![1; shape.len()];
        gs[0] = c;
        let g = rand(&gs, 0.5, 2.0, seed ^ 3);
        check(&format!("weight_norm {shape:?}"), |x: &[Var<f64>]| x[0].weight_norm(&x[1]), &[v.clone(), g.clone()]);
        let (vv, gv) = (Var::constant(v), Var::constant(g));
        let axes: Vec<usize> = (1..shape.len()).collect();
        let composed = gv.mul(&vv.div(&vv.square().sum(&axes, true).unwrap().sqrt()).unwrap()).unwrap();
        let fused = vv.weight_norm(&gv).unwrap();
        let d = fused.value().data().iter().zip(composed.value().data()).fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
        prop_assert!(d <= 1e-12, "fused and composed differ by {d}");
    }

    #[test]
    fn add_relu_is_add_then_relu(shape in prop::collection::vec(1usize..5, 1..4), broadcast in any::<bool>(), seed in any::<u64>()) {
        // Sums kept away from the kink at 0: `a` is ±[0.05, 2], `b` within ±0.01.
        let a = rand(&shape, 0.05, 2.0, seed).mul(&rand(&shape, 0.0, 1.0, seed ^ 2).map(|v| if v < 0.5 { -1.0 } else { 1.0 })).unwrap();
        let b_shape: Vec<usize> = if broadcast { shape.iter().enumerate().map(|(i, &d)| if i == 0 { d } else { 1 }).collect() } else { shape.clone() };
        let b = rand(&b_shape, -0.01, 0.01, seed ^ 3);
        check("add_relu", |v| v[0].add_relu(&v[1]), &[a.clone(), b.clone()]);
        // The same values and gradients, bit for bit, as the two ops it replaces.
        let (va, vb) = (Var::param(a.clone()), Var::param(b.clone()));
        let fused = va.add_relu(&vb).unwrap();
        let (wa, wb) = (Var::param(a), Var::param(b));
        let plain = wa.add(&wb).unwrap().relu();
        prop_assert_eq!(fused.value().data(), plain.value().data());
        let gf = fused.mul(&fused).unwrap().sum_all().backward().unwrap();
        let gp = plain.mul(&plain).unwrap().sum_all().backward().unwrap();
        prop_assert_eq!(gf.get(&va).unwrap().data(), gp.get(&wa).unwrap().data());
        prop_assert_eq!(gf.get(&vb).unwrap().data(), gp.get(&wb).unwrap().data());
    }

    #[test]
    fn reductions(shape in prop::collection::vec(1usize..4, 1..4), mask in any::<u8>(), keep in any::<bool>(), op in 0usize..5, seed in any::<u64>()) {
        let axes: Vec<usize> = (0..shape.len()).filter(|&d| (mask >> d) & 1 == 1).collect();
        let n: usize = if axes.is_empty() { shape.iter().product() } else { axes.iter().map(|&a| shape[a]).product() };
        prop_assume!(op != 4 || n > 1);
        let x = if op == 2 || op == 3 { distinct(&shape, seed) } else { rand(&shape, -2.0, 2.0, seed) };
        let axes2 = axes.clone();
        let f = move |v: &[Var<f64>]| match op {
            0 => v[0].sum(&axes2, keep),
            1 => v[0].mean(&axes2, keep),
            2 => v[0].max(&axes2, keep),
            3 => v[0].min(&axes2, keep),
            _ => v[0].var(&axes2, 1, keep),
        };
        check(&format!("reduction {op} over {axes:?} of {shape:?}"), f, &[x]);
    }

    #[test]
    fn max_with_ties_splits_evenly(n in 2usize..6) {
        // Not a finite-difference case: at a tie the function is not differentiable; PyTorch's amax
        // gives each tied position g / (number of ties).
        let x = Var::param(fathom_tensor::Tensor::<f64>::full(&[n], 1.5));
        let g = x.max(&[], false).unwrap().backward().unwrap();
        prop_assert!(g.get(&x).unwrap().data().iter().all(|&v| (v - 1.0 / n as f64).abs() < 1e-15));
    }

    #[test]
    fn softmax_log_softmax(shape in prop::collection::vec(1usize..5, 1..4), axis in any::<usize>(), log in any::<bool>(), seed in any::<u64>()) {
        let axis = axis % shape.len();
        let x = rand(&shape, -3.0, 3.0, seed);
        check("softmax", move |v| if log { v[0].log_softmax(axis) } else { v[0].softmax(axis) }, &[x]);
    }

    #[test]
    fn movement_ops(d0 in 1usize..4, d1 in 1usize..4, d2 in 1usize..5, op in 0usize..10, seed in any::<u64>()) {
        let shape = vec![d0, d1, d2];
        let x = rand(&shape, -2.0, 2.0, seed);
        let mut r = Rng::seed(seed);
        let (p0, p1) = (r.below(3) as usize, r.below(3) as usize);
        let start = r.below(d2 as u64) as usize;
        let f = move |v: &[Var<f64>]| match op {
            0 => v[0].reshape(&[d2, d0 * d1]),
            1 => v[0].permute(&[2, 0, 1]),
            2 => v[0].narrow(2, start, d2 - start),
            3 => v[0].slice(2, start, d2, 2),
            4 => v[0].pad(&[(p0, p1), (p1, p0)], PadMode::Constant(0.7)),
            5 => v[0].pad(&[(p0.min(d1 - 1), p1.min(d1 - 1)), (p1.min(d2 - 1), p0.min(d2 - 1))], PadMode::Reflect),
            6 => v[0].pad(&[(p0, p1), (p1, p0)], PadMode::Replicate),
            7 => v[0].flip(&[0, 2]),
            8 => {
                let s = v[0].split(2, &[start, d2 - start])?;
                Var::concat(&[&s[1].mul_scalar(2.0), &s[0]], 2)
            }
            _ => Var::stack(&[&v[0], &v[0].square()], 1),
        };
        check(&format!("movement op {op}"), f, &[x]);
    }

    #[test]
    fn broadcast_to_and_indexing(d0 in 1usize..4, d1 in 1usize..4, dim in 0usize..2, seed in any::<u64>()) {
        let x = rand(&[d0, 1, d1], -1.0, 1.0, seed);
        check("broadcast_to", |v| v[0].broadcast_to(&[2, d0, 3, d1]), std::slice::from_ref(&x));
        let shape = [d0, d1];
        let mut r = Rng::seed(seed);
        let idx: Vec<usize> = (0..5).map(|_| r.below(shape[dim] as u64) as usize).collect();
        let y = rand(&shape, -1.0, 1.0, seed ^ 3);
        let i2 = idx.clone();
        check("index_select", move |v| v[0].index_select(dim, &i2), std::slice::from_ref(&y));
        let mut ishape = shape.to_vec();
        ishape[dim] = 3;
        let n: usize = ishape.iter().product();
        let gidx = Indices::new((0..n).map(|k| idx[k % idx.len()]).collect(), &ishape).unwrap();
        check("gather", move |v| v[0].gather(dim, &gidx), &[y]);
    }

    #[test]
    fn matmul_batched_and_vector(m in 1usize..5, k in 1usize..5, n in 1usize..5, case in 0usize..4, seed in any::<u64>()) {
        let (sa, sb): (Vec<usize>, Vec<usize>) = match case {
            0 => (vec![m, k], vec![k, n]),
            1 => (vec![2, m, k], vec![k, n]),
            2 => (vec![3, 1, m, k], vec![2, k, n]),
            _ => (vec![k], vec![2, k, n]),
        };
        let (a, b) = (rand(&sa, -1.0, 1.0, seed), rand(&sb, -1.0, 1.0, seed ^ 1));
        check(&format!("matmul {sa:?} {sb:?}"), |v| v[0].matmul(&v[1]), &[a, b]);
    }

    /// `x·Wᵀ` with W read transposed in place: the same values as `matmul` of the copied
    /// transpose, and gradients checked numerically, for x of rank 1 to 3.
    #[test]
    fn matmul_nt_is_matmul_of_the_transpose(m in 1usize..5, k in 1usize..5, n in 1usize..5, rank in 1usize..4, seed in any::<u64>()) {
        let sx: Vec<usize> = match rank {
            1 => vec![k],
            2 => vec![m, k],
            _ => vec![2, m, k],
        };
        let (x, w) = (rand(&sx, -1.0, 1.0, seed), rand(&[n, k], -1.0, 1.0, seed ^ 1));
        let (vx, vw) = (Var::constant(x.clone()), Var::constant(w.clone()));
        let want = vx.matmul(&vw.transpose(0, 1).unwrap()).unwrap();
        let got = vx.matmul_nt(&vw).unwrap();
        prop_assert_eq!(got.shape(), want.shape());
        for (a, b) in got.value().data().iter().zip(want.value().data()) {
            prop_assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{} vs {}", a, b);
        }
        check(&format!("matmul_nt {sx:?} [{n}, {k}]"), |v| v[0].matmul_nt(&v[1]), &[x, w]);
    }
}

/// `1/x` written as a division by a constant-free path, to exercise div's second operand.
trait RecipViaDiv {
    fn recip_via_div(&self) -> fathom_tensor::Result<Var<f64>>;
}
impl RecipViaDiv for Var<f64> {
    fn recip_via_div(&self) -> fathom_tensor::Result<Var<f64>> {
        Var::constant(fathom_tensor::Tensor::scalar(1.0)).div(&self.abs().add_scalar(0.5))
    }
}

#[test]
fn where_routes_gradients_by_mask() {
    let a = rand(&[2, 3], -1.0, 1.0, 1);
    let b = rand(&[3], -1.0, 1.0, 2);
    let mask =
        fathom_tensor::Tensor::from_vec(vec![1.0, 0.0, 1.0, 0.0, 0.0, 1.0], &[2, 3]).unwrap();
    check(
        "where",
        move |v| fathom_autograd::where_(&mask, &v[0], &v[1]),
        &[a, b],
    );
}

proptest! {
    #![proptest_config(config(24))]

    /// The fused gated activation against its composition (`narrow`, `elu`, `sigmoid`, `mul`):
    /// equal values and input gradients in f32, bit for bit (the same vector functions, the same
    /// products in the same order), over odd sizes and a few block lengths; and its gradient in
    /// f64 by finite differences.
    #[test]
    fn gated_elu_is_its_composition_and_passes_gradcheck(n in 1usize..3, c in 1usize..4, hw in 1usize..1500, alpha in 0.5f64..1.5, seed in 0u64..1_000_000) {
        let shape = [n, 2 * c, hw];
        let x = Var::param(fathom_tensor::Tensor::<f32>::rand_uniform(&shape, -4.0, 4.0, &mut Rng::seed(seed)));
        let r = fathom_tensor::Tensor::<f32>::rand_uniform(&[n, c, hw], -1.0, 1.0, &mut Rng::seed(seed + 1));
        let a = alpha as f32;
        let fused = x.gated_elu(a).unwrap();
        let plain = x.narrow(1, 0, c).unwrap().elu(a)
            .mul(&x.narrow(1, c, c).unwrap().sigmoid()).unwrap();
        prop_assert_eq!(fused.shape(), plain.shape());
        prop_assert_eq!(fused.value().data(), plain.value().data());
        let gf = fused.mul(&Var::constant(r.clone())).unwrap().sum_all().backward().unwrap();
        let gp = plain.mul(&Var::constant(r)).unwrap().sum_all().backward().unwrap();
        prop_assert_eq!(gf.get(&x).unwrap().data(), gp.get(&x).unwrap().data());
        // f64, small: away from ELU's kink at 0 (for α ≠ 1 its slope jumps there).
        let x64 = rand(&[n, 2 * c, 1 + hw % 7], -3.0, 3.0, seed).map(|v| if v.abs() < 0.05 { v + 0.1 } else { v });
        check("gated_elu", |v| v[0].gated_elu(alpha), std::slice::from_ref(&x64));
    }
}

#[test]
fn gated_elu_names_the_shape_it_needs() {
    let x = Var::constant(fathom_tensor::Tensor::<f32>::zeros(&[1, 3, 4, 4]));
    let e = x.gated_elu(1.0).unwrap_err().to_string();
    assert!(e.contains("gated_elu") && e.contains("[1, 3, 4, 4]"), "{e}");
}
