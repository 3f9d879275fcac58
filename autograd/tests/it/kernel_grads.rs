//! Gradients of the kernel-backed ops (convolutions, pooling, interpolation, pixel shuffle,
//! batch norm) checked against central differences in f64, over random geometries.

use fathom_autograd::Var;
use fathom_tensor::kernels::conv::Activation;
use fathom_tensor::ops::nn::{
    Conv2dOptions, ConvTranspose2dOptions, InterpMode, InterpTarget, Pool2dOptions,
};
use fathom_tensor::Tensor;
use fathom_testkit::{check, config, distinct, rand};
use proptest::prelude::*;

proptest! {
    #![proptest_config(config(16))]

    #[test]
    fn conv2d_gradients(
        n in 1usize..3, cpg in 1usize..3, opg in 1usize..3, groups in 1usize..3, depthwise in any::<bool>(),
        h in 1usize..7, w in 1usize..7, kh in 1usize..4, kw in 1usize..4, sh in 1usize..3, sw in 1usize..3,
        pad in prop::array::uniform4(0usize..3), dh in 1usize..3, dw in 1usize..3, bias in any::<bool>(), seed in any::<u64>(),
    ) {
        let (c_in, c_out, groups) = if depthwise { (3, 3 * opg, 3) } else { (cpg * groups, opg * groups, groups) };
        let o = Conv2dOptions { stride: (sh, sw), padding: pad, dilation: (dh, dw), groups };
        prop_assume!(h + pad[0] + pad[1] > dh * (kh - 1) && w + pad[2] + pad[3] > dw * (kw - 1));
        let x = rand(&[n, c_in, h, w], -1.0, 1.0, seed);
        let wt = rand(&[c_out, c_in / groups, kh, kw], -1.0, 1.0, seed ^ 1);
        let b = rand(&[c_out], -1.0, 1.0, seed ^ 2);
        if bias {
            check("conv2d+bias", |v| v[0].conv2d(&v[1], Some(&v[2]), &o), &[x, wt, b]);
        } else {
            check("conv2d", |v| v[0].conv2d(&v[1], None, &o), &[x, wt]);
        }
    }

    #[test]
    fn conv_transpose2d_gradients(
        n in 1usize..3, cpg in 1usize..3, opg in 1usize..3, groups in 1usize..3,
        h in 1usize..5, w in 1usize..5, k in 1usize..4, s in 1usize..4, p in 0usize..2, d in 1usize..3, op in 0usize..3,
        bias in any::<bool>(), seed in any::<u64>(),
    ) {
        let op = op % s.max(d);
        let (c_in, c_out) = (cpg * groups, opg * groups);
        let o = ConvTranspose2dOptions { stride: (s, s), padding: [p, p, p, p], output_padding: (op, op), dilation: (d, d), groups };
        prop_assume!((h - 1) * s + d * (k - 1) + op + 1 > 2 * p && (w - 1) * s + d * (k - 1) + op + 1 > 2 * p);
        let x = rand(&[n, c_in, h, w], -1.0, 1.0, seed);
        let wt = rand(&[c_in, opg, k, k], -1.0, 1.0, seed ^ 1);
        let b = rand(&[c_out], -1.0, 1.0, seed ^ 2);
        if bias {
            check("conv_transpose2d+bias", |v| v[0].conv_transpose2d(&v[1], Some(&v[2]), &o), &[x, wt, b]);
        } else {
            check("conv_transpose2d", |v| v[0].conv_transpose2d(&v[1], None, &o), &[x, wt]);
        }
    }

    #[test]
    fn pooling_gradients(h in 1usize..8, w in 1usize..8, k in 1usize..4, s in 1usize..3, p in 0usize..2, d in 1usize..3, ceil in any::<bool>(), which in 0usize..5, cip in any::<bool>(), seed in any::<u64>()) {
        let p = p.min(k / 2);
        let d = if which < 2 { d } else { 1 };
        let o = Pool2dOptions { kernel: (k, k), stride: Some((s, s)), padding: [p, p, p, p], dilation: (d, d), ceil_mode: ceil };
        prop_assume!(h + 2 * p > d * (k - 1) && w + 2 * p > d * (k - 1));
        let x = distinct(&[2, 2, h, w], seed);
        match which {
            0 => check("max_pool2d", |v| v[0].max_pool2d(&o), &[x]),
            1 => check("min_pool2d", |v| v[0].min_pool2d(&o), &[x]),
            2 => check("avg_pool2d", |v| v[0].avg_pool2d(&o, cip), &[x]),
            3 => check("adaptive_avg_pool2d", |v| v[0].adaptive_avg_pool2d(k + 1, s + 1), &[x]),
            _ => check("global_avg_pool2d", |v| v[0].global_avg_pool2d(), &[x]),
        }
    }

    #[test]
    fn interpolation_gradients(h in 1usize..6, w in 1usize..6, oh in 1usize..9, ow in 1usize..9, by_scale in any::<bool>(), mode in 0usize..3, seed in any::<u64>()) {
        let x = rand(&[1, 2, h, w], -1.0, 1.0, seed);
        let target = if by_scale { InterpTarget::Scale(oh as f64 / 3.0 + 0.25, ow as f64 / 3.0 + 0.25) } else { InterpTarget::Size(oh, ow) };
        prop_assume!(x.interp_geometry(target).is_ok());
        let mode = match mode { 0 => InterpMode::Nearest, 1 => InterpMode::Bilinear { align_corners: false }, _ => InterpMode::Bilinear { align_corners: true } };
        check("interpolate", |v| v[0].interpolate(target, mode), &[x]);
    }

    #[test]
    fn pixel_shuffle_gradients(c in 1usize..3, h in 1usize..4, w in 1usize..4, r in 1usize..4, seed in any::<u64>()) {
        let x = rand(&[2, c * r * r, h, w], -1.0, 1.0, seed);
        check("pixel_shuffle", |v| v[0].pixel_shuffle(r), &[x]);
        let y = rand(&[1, c, h * r, w * r], -1.0, 1.0, seed ^ 1);
        check("pixel_unshuffle", |v| v[0].pixel_unshuffle(r), &[y]);
    }

    #[test]
    fn batch_norm_training_gradients(n in 1usize..4, c in 1usize..4, hw in 1usize..6, spatial in any::<bool>(), affine in any::<bool>(), seed in any::<u64>()) {
        prop_assume!(n * if spatial { hw } else { 1 } > 1);
        let shape = if spatial { vec![n, c, hw, 2] } else { vec![n * 2, c] };
        let x = rand(&shape, -2.0, 2.0, seed);
        let g = rand(&[c], 0.5, 1.5, seed ^ 1);
        let b = rand(&[c], -1.0, 1.0, seed ^ 2);
        if affine {
            check("batch_norm affine", |v| Ok(v[0].batch_norm_train(Some((&v[1], &v[2])), 1e-5)?.0), &[x, g, b]);
        } else {
            check("batch_norm", |v| Ok(v[0].batch_norm_train(None, 1e-5)?.0), &[x]);
        }
    }

    #[test]
    fn batch_norm_with_fused_activation_gradients(n in 2usize..4, c in 1usize..4, hw in 1usize..6, relu6 in any::<bool>(), eval in any::<bool>(), seed in any::<u64>()) {
        let act = if relu6 { Activation::Relu6 } else { Activation::Relu };
        // γ and β spread the normalised values over both kinks (0 and 6).
        let x = rand(&[n, c, hw, 2], -2.0, 2.0, seed);
        let g = rand(&[c], 0.5, 5.0, seed ^ 1);
        let b = rand(&[c], -1.0, 4.0, seed ^ 2);
        if eval {
            let mean: Vec<f64> = rand(&[c], -0.5, 0.5, seed ^ 3).to_vec();
            let var: Vec<f64> = rand(&[c], 0.3, 2.0, seed ^ 4).to_vec();
            check("batch_norm_eval+act", |v| v[0].batch_norm_eval(&mean, &var, Some((&v[1], &v[2])), 1e-5, act), &[x, g, b]);
        } else {
            check("batch_norm+act", |v| Ok(v[0].batch_norm_train_act(Some((&v[1], &v[2])), 1e-5, act)?.0), &[x, g, b]);
        }
    }
}

#[test]
fn model_code_reads_like_the_paper() {
    // (x.conv2d(w)? + b).relu() with a broadcast bias, and a second use of x.
    let x = Var::constant(rand(&[1, 2, 5, 5], -1.0, 1.0, 1));
    let w = Var::param(rand(&[3, 2, 3, 3], -1.0, 1.0, 2));
    let b = Var::param(Tensor::<f64>::zeros(&[1, 3, 1, 1]));
    let y = (x
        .conv2d(&w, None, &Conv2dOptions::new().padding(1))
        .unwrap()
        + &b)
        .relu();
    assert_eq!(y.shape(), &[1, 3, 5, 5]);
    let g = y.mean_all().backward().unwrap();
    assert_eq!(g.get(&b).unwrap().shape(), &[1, 3, 1, 1]);
    assert!(g.get(&x).is_none());
}
