//! Channels-last (NHWC) inference: the depthwise and 1×1 kernels against the NCHW kernels and
//! the f64 reference over random geometries, nearest resampling and element-wise ops on
//! channels-last storage, and the storage itself (every reader sees NCHW values; writers,
//! reshapes and equality behave as on row-major storage).

use fathom_tensor::kernels::channels_last::{nchw_to_nhwc, nhwc_to_nchw};
use fathom_tensor::kernels::conv::*;
use fathom_tensor::kernels::conv_reference::conv2d_forward_ref;
use fathom_tensor::ops::nn::{Conv2dOptions, InterpMode, InterpTarget};
use fathom_tensor::{Float, Rng, Tensor};
use fathom_testkit::{assert_close, config, max_abs};
use proptest::prelude::*;

/// One random convolution a channels-last kernel runs.
#[derive(Clone, Debug)]
struct Case {
    g: Conv2dGeometry,
    bias: bool,
    act: Activation,
    seed: u64,
}

/// Depthwise convs (multiplier 1) with kernel sizes up to 5×5, strides up to 3, dilations up
/// to 2 and paddings up to 3; channel counts that exercise the 16-, 8- and 1-lane blocks and,
/// from 64 on, the split into channel chunks (and of 1×1 convs into output-channel blocks) that
/// small planes get; and 1×1 convs.
fn case() -> impl Strategy<Value = Case> {
    let channels = || prop_oneof![3 => 1usize..=40, 1 => 64usize..=160];
    let geo = (
        1usize..=2,
        channels(),
        channels(),
        1usize..=18,
        1usize..=18,
        any::<bool>(),
    );
    let kernel = (
        1usize..=5,
        1usize..=5,
        1usize..=3,
        1usize..=3,
        1usize..=2,
        1usize..=2,
    );
    let pad = (0usize..=3, 0usize..=3, 0usize..=3, 0usize..=3);
    let rest = (any::<bool>(), 0u8..4, any::<u64>());
    (geo, kernel, pad, rest).prop_map(
        |(
            (n, c, c_out, h, w, depthwise),
            (kh, kw, sh, sw, dh, dw),
            (pt, pb, pl, pr),
            (bias, act, seed),
        )| {
            let g = if depthwise {
                Conv2dGeometry {
                    n,
                    c_in: c,
                    h: h.max((dh * (kh - 1) + 1).saturating_sub(pt + pb)),
                    w: w.max((dw * (kw - 1) + 1).saturating_sub(pl + pr)),
                    c_out: c,
                    kh,
                    kw,
                    stride: (sh, sw),
                    padding: [pt, pb, pl, pr],
                    dilation: (dh, dw),
                    groups: c,
                }
            } else {
                Conv2dGeometry {
                    n,
                    c_in: c,
                    h,
                    w,
                    c_out,
                    kh: 1,
                    kw: 1,
                    stride: (1, 1),
                    padding: [0; 4],
                    dilation: (1, 1),
                    groups: 1,
                }
            };
            let act = [
                Activation::None,
                Activation::Relu,
                Activation::Relu6,
                Activation::Elu(1.0),
            ][act as usize];
            Case { g, bias, act, seed }
        },
    )
}

fn to_f64<T: Float>(v: &[T]) -> Vec<f64> {
    v.iter().map(|x| x.to_f64()).collect()
}

/// The channels-last kernel against the NCHW kernel (bit for bit for the depthwise conv, whose
/// taps are summed in the same order; to rounding for the 1×1 GEMM) and against the f64
/// reference.
fn check<T: Float>(c: &Case) {
    let g = &c.g;
    let kernel = g.channels_last_kernel().expect("the case is channels-last");
    let mut rng = Rng::seed(c.seed);
    let x: Vec<T> = rng.uniform_vec(g.input_len(), -3.0, 3.0);
    let w: Vec<T> = rng.uniform_vec(g.weight_len(), -1.0, 1.0);
    let b: Vec<T> = rng.uniform_vec(g.c_out, -1.0, 1.0);
    let bias = c.bias.then_some(&b[..]);
    let (ho, wo) = g.out_hw();
    let what = format!("{} {c:?}", T::NAME);

    let x_nhwc = nchw_to_nhwc(&x, g.n, g.c_in, g.h * g.w);
    let y_nhwc = conv2d_forward_channels_last(g, &x_nhwc, false, &w, bias, c.act).unwrap();
    let y = nhwc_to_nchw(&y_nhwc, g.n, g.c_out, ho * wo);
    let nchw = conv2d_forward_fused(g, &x, &w, bias, c.act).unwrap();
    if kernel == ChannelsLastKernel::Depthwise {
        let same = |a: &[T], b: &[T]| {
            a.iter()
                .zip(b)
                .all(|(a, b)| a == b || (a.is_nan() && b.is_nan()))
        };
        assert!(
            same(&y, &nchw),
            "depthwise differs from the NCHW kernel: {what}"
        );
        // The same from the NCHW input, transposed as the bands are read.
        let from_nchw = conv2d_forward_channels_last(g, &x, true, &w, bias, c.act).unwrap();
        assert!(
            same(&from_nchw, &y_nhwc),
            "depthwise from NCHW differs: {what}"
        );
    } else {
        assert!(conv2d_forward_channels_last(g, &x, true, &w, bias, c.act).is_err());
    }
    let mut want = conv2d_forward_ref(
        g,
        &to_f64(&x),
        &to_f64(&w),
        c.bias.then(|| to_f64(&b)).as_deref(),
    );
    c.act.apply(&mut want);
    let terms = (g.c_in / g.groups) * g.kh * g.kw;
    let scale = terms as f64 * max_abs(&x) * (max_abs(&w) + max_abs(&b)) + 1.0;
    let (rt, at) = if T::NAME == "f64" {
        (1e-10, 1e-12 * scale)
    } else {
        (1e-4, 1e-5 * scale)
    };
    assert_close(&to_f64(&y), &want, rt, at, &format!("channels-last {what}"));
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn channels_last_convs_match_nchw_and_reference_f32(c in case()) {
        prop_assume!(c.g.validate().is_ok());
        check::<f32>(&c);
    }

    #[test]
    fn channels_last_convs_match_nchw_and_reference_f64(c in case()) {
        prop_assume!(c.g.validate().is_ok());
        check::<f64>(&c);
    }

    #[test]
    fn transposes_invert_each_other(n in 1usize..=3, c in 1usize..=40, hw in 1usize..=300, seed in any::<u64>()) {
        let x: Vec<f32> = Rng::seed(seed).uniform_vec(n * c * hw, -1.0, 1.0);
        let t = nchw_to_nhwc(&x, n, c, hw);
        for ni in 0..n {
            for ci in 0..c {
                for p in 0..hw {
                    prop_assert_eq!(t[(ni * hw + p) * c + ci], x[(ni * c + ci) * hw + p]);
                }
            }
        }
        prop_assert_eq!(nhwc_to_nchw(&t, n, c, hw), x);
    }

    #[test]
    fn channels_last_tensors_read_as_nchw(
        n in 1usize..=2, c in 1usize..=20, h in 1usize..=9, w in 1usize..=9,
        oh in 1usize..=20, ow in 1usize..=20, seed in any::<u64>(),
    ) {
        let mut rng = Rng::seed(seed);
        let a = Tensor::<f32>::rand_uniform(&[n, c, h, w], -1.0, 1.0, &mut rng);
        let b = Tensor::<f32>::rand_uniform(&[n, c, h, w], -1.0, 1.0, &mut rng);
        let (ac, bc) = (a.to_channels_last().unwrap(), b.to_channels_last().unwrap());
        prop_assert_eq!(ac.channels_last_data().is_some(), c > 1 && h * w > 1);
        prop_assert_eq!(ac.data(), a.data());
        prop_assert!(ac == a);
        // Element-wise ops of two channels-last operands stay channels-last; mixed ones read NCHW.
        let s = ac.add(&bc).unwrap();
        prop_assert_eq!(s.channels_last_data().is_some(), ac.channels_last_data().is_some());
        prop_assert_eq!(s.to_vec(), a.add(&b).unwrap().to_vec());
        prop_assert_eq!(ac.mul(&b).unwrap().to_vec(), a.mul(&b).unwrap().to_vec());
        // Nearest resampling keeps the layout and PyTorch's source indices.
        let t = InterpTarget::Size(oh, ow);
        let r = ac.interpolate(t, InterpMode::Nearest).unwrap();
        prop_assert_eq!(r.to_vec(), a.interpolate(t, InterpMode::Nearest).unwrap().to_vec());
        // Reshape, writes and into_vec see the NCHW order.
        prop_assert_eq!(ac.reshape(&[n * c, h * w]).unwrap().to_vec(), a.to_vec());
        let mut m = ac.clone();
        m.data_mut()[0] = 7.0;
        prop_assert_eq!(m.data()[0], 7.0);
        prop_assert_eq!(ac.data(), a.data());
        prop_assert_eq!(ac.clone().into_vec(), a.to_vec());
        prop_assert_eq!(ac.nhwc_data().unwrap().into_owned(), nchw_to_nhwc(a.data(), n, c, h * w));
    }
}

#[test]
fn inference_convs_choose_channels_last_for_depthwise_and_keep_it_through_1x1() {
    with_channels_last(true, inference_layouts);
    // Switched off, every inference conv is the NCHW one.
    with_channels_last(false, || {
        let x = Tensor::<f32>::ones(&[1, 4, 3, 3]);
        let w = Tensor::<f32>::ones(&[4, 1, 3, 3]);
        let o = Conv2dOptions {
            padding: [1; 4],
            groups: 4,
            ..Default::default()
        };
        let y = x.conv2d_inference(&w, None, &o, Activation::None).unwrap();
        assert!(y.channels_last_data().is_none());
    });
}

fn inference_layouts() {
    let mut rng = Rng::seed(3);
    let x = Tensor::<f32>::rand_uniform(&[1, 8, 6, 6], -1.0, 1.0, &mut rng);
    let wd = Tensor::<f32>::rand_uniform(&[8, 1, 3, 3], -1.0, 1.0, &mut rng);
    let wp = Tensor::<f32>::rand_uniform(&[16, 8, 1, 1], -1.0, 1.0, &mut rng);
    let b = Tensor::<f32>::rand_uniform(&[16], -1.0, 1.0, &mut rng);
    let dw = Conv2dOptions {
        padding: [1; 4],
        groups: 8,
        ..Default::default()
    };
    let pw = Conv2dOptions::default();
    // A 1×1 conv of an NCHW input stays NCHW.
    let y0 = x
        .conv2d_inference(&wp, Some(&b), &pw, Activation::Relu)
        .unwrap();
    assert!(y0.channels_last_data().is_none());
    let y1 = x
        .conv2d_inference(&wd, None, &dw, Activation::Relu6)
        .unwrap();
    assert!(y1.channels_last_data().is_some());
    let y2 = y1
        .conv2d_inference(&wp, Some(&b), &pw, Activation::None)
        .unwrap();
    assert!(y2.channels_last_data().is_some());
    let r1 = x.conv2d_fused(&wd, None, &dw, Activation::Relu6).unwrap();
    let r2 = r1
        .conv2d_fused(&wp, Some(&b), &pw, Activation::None)
        .unwrap();
    assert_eq!(y1.data(), r1.data());
    assert_close(
        y2.data(),
        r2.data(),
        1e-5,
        1e-6,
        "depthwise → 1×1, channels-last",
    );
}

#[test]
fn depthwise_with_a_stride_past_the_input_reads_only_padding() {
    // w = 1, stride 3, left padding 2: the one output column's only tap is in the padding.
    let g = Conv2dGeometry {
        n: 1,
        c_in: 4,
        h: 1,
        w: 1,
        c_out: 4,
        kh: 1,
        kw: 1,
        stride: (3, 3),
        padding: [0, 0, 2, 0],
        dilation: (1, 1),
        groups: 4,
    };
    let b = [0.5f32, -1.0, 2.0, 3.0];
    for nchw in [false, true] {
        let y = conv2d_forward_channels_last(
            &g,
            &[9.0; 4],
            nchw,
            &[1.0; 4],
            Some(&b),
            Activation::None,
        )
        .unwrap();
        assert_eq!(y, b);
        assert_eq!(
            conv2d_forward_fused(&g, &[9.0; 4], &[1.0; 4], Some(&b), Activation::None).unwrap(),
            b
        );
    }
}

#[test]
fn storage_sharing_is_seen_through_either_layout() {
    let x = Tensor::<f32>::rand_uniform(&[1, 3, 4, 5], -1.0, 1.0, &mut Rng::seed(9));
    let cl = x.to_channels_last().unwrap();
    assert!(cl.shares_storage(&cl.clone()));
    assert!(!cl.shares_storage(&x));
    // A reshape reads the row-major copy, which it then shares.
    let flat = cl.flatten();
    assert!(flat.shares_storage(&cl) && cl.shares_storage(&flat));
    assert!(flat.channels_last_data().is_none());
    // Writing to a clone leaves the original untouched, before and after its copy exists.
    let mut m = x.to_channels_last().unwrap();
    let keep = m.clone();
    m.data_mut()[1] = 4.0;
    assert_eq!(keep.data(), x.data());
    assert_eq!(m.data()[1], 4.0);
    let mut u = x.to_channels_last().unwrap();
    assert_eq!(u.data_mut_unshared().map(|d| d.len()), Some(60));
    assert_eq!(u.map(|v| v * 2.0).data()[0], 2.0 * x.data()[0]);
}

#[test]
fn channels_last_conv_rejects_other_geometries_by_name() {
    let g = Conv2dGeometry {
        n: 1,
        c_in: 4,
        h: 5,
        w: 5,
        c_out: 4,
        kh: 3,
        kw: 3,
        stride: (1, 1),
        padding: [1; 4],
        dilation: (1, 1),
        groups: 1,
    };
    let e = conv2d_forward_channels_last::<f32>(
        &g,
        &[0.0; 100],
        false,
        &[0.0; 144],
        None,
        Activation::None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("no channels-last kernel"), "{e}");
    let x = Tensor::<f32>::zeros(&[2, 3]);
    assert!(x
        .to_channels_last()
        .unwrap_err()
        .to_string()
        .contains("[2, 3]"));
}
