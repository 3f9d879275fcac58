//! Property tests of the Winograd F(2×2, 3×3) and F(4×4, 3×3) kernels: forced onto random 3×3, stride-1 geometries
//! (odd sizes, asymmetric padding, groups, batch, bias, activation), the forward pass, input gradient
//! and weight gradient agree with the reference loops at the tolerances of `conv_props.rs` (f64
//! ~1e-10); the automatic rule picks Winograd for wide convs (and for the stride-1 transposed conv
//! built on them) and still matches; the f32 error at C_in = 64/128/256 is bounded against f64.

use fathom_tensor::kernels::conv::*;
use fathom_tensor::kernels::conv_reference::*;
use fathom_tensor::kernels::simd::{level, SimdLevel};
use fathom_tensor::{Float, Rng};
use fathom_testkit::{assert_close, config, max_abs};
use proptest::prelude::*;

#[derive(Clone, Debug)]
struct Case {
    g: Conv2dGeometry,
    bias: bool,
    act: Activation,
    seed: u64,
}

/// Random 3×3, stride-1, dilation-1 convs with H, W in 1..=20, padding 0..=2 per side, 1–3 groups of
/// 2–5 input channels (never depthwise) and 1–5 output channels.
fn case() -> impl Strategy<Value = Case> {
    (
        (1usize..=2, 1usize..=3, 2usize..=5, 1usize..=5),
        (0usize..=2, 0usize..=2, 0usize..=2, 0usize..=2),
        (
            1usize..=20,
            1usize..=20,
            any::<bool>(),
            0u8..3,
            any::<u64>(),
        ),
    )
        .prop_map(
            |((n, groups, cig, cog), (pt, pb, pl, pr), (h, w, bias, act, seed))| {
                let g = Conv2dGeometry {
                    n,
                    c_in: groups * cig,
                    h: h.max(3usize.saturating_sub(pt + pb)),
                    w: w.max(3usize.saturating_sub(pl + pr)),
                    c_out: groups * cog,
                    kh: 3,
                    kw: 3,
                    stride: (1, 1),
                    padding: [pt, pb, pl, pr],
                    dilation: (1, 1),
                    groups,
                };
                let act = [Activation::None, Activation::Relu, Activation::Relu6][act as usize];
                Case { g, bias, act, seed }
            },
        )
}

fn to_f64<T: Float>(v: &[T]) -> Vec<f64> {
    v.iter().map(|x| x.to_f64()).collect()
}

/// The tolerances of `conv_props.rs`: relative, plus an absolute part scaled by a bound on the sum
/// of the magnitudes of the terms.
fn tol<T: Float>(terms: usize, ma: f64, mb: f64) -> (f64, f64) {
    let scale = terms as f64 * ma * mb + 1.0;
    if T::NAME == "f64" {
        (1e-10, 1e-12 * scale)
    } else {
        (1e-4, 1e-5 * scale)
    }
}

/// Forward, input gradient and weight gradient with `algo` against the f64 reference.
fn check<T: Float>(c: &Case, algo: ConvAlgo) {
    let g = &c.g;
    let mut rng = Rng::seed(c.seed);
    let x: Vec<T> = rng.uniform_vec(g.input_len(), -1.0, 1.0);
    let w: Vec<T> = rng.uniform_vec(g.weight_len(), -1.0, 1.0);
    let b: Vec<T> = rng.uniform_vec(g.c_out, -1.0, 1.0);
    let dy: Vec<T> = rng.uniform_vec(g.output_len(), -1.0, 1.0);
    let (xd, wd, bd, dyd) = (to_f64(&x), to_f64(&w), to_f64(&b), to_f64(&dy));
    let (ho, wo) = g.out_hw();
    let (cig, cog) = (g.c_in / g.groups, g.c_out / g.groups);
    let what = format!("{} {algo:?} {c:?}", T::NAME);
    let (mx, mw, mb, mdy) = (max_abs(&x), max_abs(&w), max_abs(&b), max_abs(&dy));

    let y = conv2d_forward_with_algo(g, &x, &w, c.bias.then_some(&b[..]), c.act, algo).unwrap();
    let mut want = conv2d_forward_ref(g, &xd, &wd, c.bias.then_some(&bd[..]));
    c.act.apply(&mut want);
    let (rt, at) = tol::<T>(cig * 9, mx, mw + mb);
    assert_close(&to_f64(&y), &want, rt, at, &format!("forward {what}"));

    let dx = conv2d_backward_input_with_algo(g, &dy, &w, algo).unwrap();
    let want = conv2d_backward_input_ref(g, &dyd, &wd);
    let (rt, at) = tol::<T>(cog * 9, mdy, mw);
    assert_close(
        &to_f64(&dx),
        &want,
        rt,
        at,
        &format!("backward_input {what}"),
    );

    let dw = conv2d_backward_weight_with_algo(g, &x, &dy, algo).unwrap();
    let want = conv2d_backward_weight_ref(g, &xd, &dyd);
    let (rt, at) = tol::<T>(g.n * ho * wo, mx, mdy);
    assert_close(
        &to_f64(&dw),
        &want,
        rt,
        at,
        &format!("backward_weight {what}"),
    );
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn forced_winograd_matches_reference_f64(c in case()) {
        prop_assert!(c.g.validate().is_ok());
        prop_assert!(c.g.uses_winograd(ConvAlgo::Winograd), "{:?}", c.g);
        prop_assert!(!c.g.uses_winograd(ConvAlgo::Im2col));
        check::<f64>(&c, ConvAlgo::Winograd);
    }

    #[test]
    fn forced_winograd_matches_reference_f32(c in case()) {
        prop_assert!(c.g.uses_winograd(ConvAlgo::Winograd), "{:?}", c.g);
        check::<f32>(&c, ConvAlgo::Winograd);
    }

    #[test]
    fn forced_winograd4_matches_reference_f64(c in case()) {
        prop_assert_eq!(c.g.forward_kernel(ConvAlgo::Winograd4), ConvKernel::WinogradF4);
        check::<f64>(&c, ConvAlgo::Winograd4);
    }

    #[test]
    fn forced_winograd4_matches_reference_f32(c in case()) {
        prop_assert_eq!(c.g.forward_kernel(ConvAlgo::Winograd4), ConvKernel::WinogradF4);
        check::<f32>(&c, ConvAlgo::Winograd4);
    }

    /// Winograd and im2col agree with each other on the same data, to f64 rounding.
    #[test]
    fn winograd_agrees_with_im2col_f64(c in case()) {
        let g = &c.g;
        let mut rng = Rng::seed(c.seed);
        let x: Vec<f64> = rng.uniform_vec(g.input_len(), -1.0, 1.0);
        let w: Vec<f64> = rng.uniform_vec(g.weight_len(), -1.0, 1.0);
        let dy: Vec<f64> = rng.uniform_vec(g.output_len(), -1.0, 1.0);
        for (a, b, what) in [
            (
                conv2d_forward_with_algo(g, &x, &w, None, Activation::None, ConvAlgo::Winograd).unwrap(),
                conv2d_forward_with_algo(g, &x, &w, None, Activation::None, ConvAlgo::Im2col).unwrap(),
                "forward",
            ),
            (
                conv2d_backward_input_with_algo(g, &dy, &w, ConvAlgo::Winograd).unwrap(),
                conv2d_backward_input_with_algo(g, &dy, &w, ConvAlgo::Im2col).unwrap(),
                "backward_input",
            ),
            (
                conv2d_backward_weight_with_algo(g, &x, &dy, ConvAlgo::Winograd).unwrap(),
                conv2d_backward_weight_with_algo(g, &x, &dy, ConvAlgo::Im2col).unwrap(),
                "backward_weight",
            ),
        ] {
            let scale = 1e-12 * (g.n * g.h * g.w * g.c_in.max(g.c_out) * 9) as f64;
            assert_close(&a, &b, 1e-10, scale, &format!("{what} {g:?}"));
        }
    }
}

fn geo(n: usize, c_in: usize, hw: (usize, usize), c_out: usize, groups: usize) -> Conv2dGeometry {
    Conv2dGeometry {
        n,
        c_in,
        h: hw.0,
        w: hw.1,
        c_out,
        kh: 3,
        kw: 3,
        stride: (1, 1),
        padding: [1, 1, 1, 1],
        dilation: (1, 1),
        groups,
    }
}

/// The automatic rule: Winograd for wide 3×3 stride-1 convs, im2col for narrow, strided, dilated,
/// non-3×3 and depthwise ones, and for tiny outputs or batches with few 2×2 tiles.
#[test]
fn auto_rule_picks_winograd_for_wide_3x3_stride_1() {
    let a = ConvAlgo::Auto;
    assert!(geo(8, 64, (56, 56), 64, 1).uses_winograd(a));
    assert!(geo(1, 96, (28, 32), 96, 1).uses_winograd(a));
    // 200 tiles of 2×2 over the batch at least: 4×5 tiles at batch 10 is 200, at batch 9 180.
    assert!(geo(10, 32, (7, 9), 48, 2).uses_winograd(a));
    assert!(!geo(9, 32, (7, 9), 48, 2).uses_winograd(a));
    // Too few tiles: 14×14 at batch 1, 4×4 at batch 8 and at batch 1.
    assert!(!geo(1, 64, (28, 28), 64, 1).uses_winograd(a));
    assert!(!geo(8, 384, (7, 8), 384, 1).uses_winograd(a));
    assert!(!geo(1, 384, (7, 8), 384, 1).uses_winograd(a));
    assert!(!geo(1, 8, (56, 56), 8, 1).uses_winograd(a));
    assert!(!geo(1, 64, (3, 3), 64, 1).uses_winograd(a));
    assert!(!geo(1, 64, (56, 56), 64, 64).uses_winograd(a));
    assert!(!geo(1, 64, (56, 56), 64, 64).uses_winograd(ConvAlgo::Winograd));
    let mut g = geo(1, 64, (56, 56), 64, 1);
    g.stride = (2, 2);
    assert!(!g.uses_winograd(a) && !g.uses_winograd(ConvAlgo::Winograd));
    let mut g = geo(1, 64, (56, 56), 64, 1);
    g.dilation = (1, 2);
    assert!(!g.uses_winograd(ConvAlgo::Winograd));
    let mut g = geo(1, 64, (56, 56), 64, 1);
    g.kw = 5;
    assert!(!g.uses_winograd(ConvAlgo::Winograd));
    assert!(!geo(8, 64, (56, 56), 64, 1).uses_winograd(ConvAlgo::Im2col));
}

/// Among the convs on Winograd, the automatic rule runs the forward on F(4×4, 3×3) with at least
/// 64 4×4 tiles and at most 512 input plus output channels per group, else on F(2×2, 3×3); the
/// At AVX-512 the automatic rule keeps convs of more than 512 input plus output channels on
/// im2col (the multi-scale network's 13×18 convs, the U-Net's 512→512 at 14×14, batch 8); below
/// it they run on F(2×2, 3×3). 512 channels stay on Winograd at every level.
#[test]
fn auto_rule_caps_winograd_channels_at_avx512() {
    let a = ConvAlgo::Auto;
    let k = |g: Conv2dGeometry| g.forward_kernel(a);
    let at512 = level() == SimdLevel::Avx512;
    for g in [
        geo(8, 256, (13, 18), 384, 1),
        geo(8, 384, (13, 18), 384, 1),
        geo(8, 512, (14, 14), 512, 1),
        geo(8, 2 * 384, (13, 18), 2 * 384, 2),
    ] {
        let want = if at512 {
            ConvKernel::Im2col
        } else {
            ConvKernel::WinogradF2
        };
        assert_eq!(k(g), want, "{}", g.describe());
    }
    assert!(geo(8, 256, (13, 18), 256, 1).uses_winograd(a));
    assert_eq!(k(geo(8, 256, (56, 56), 256, 1)), ConvKernel::WinogradF4);
}

/// forced choices run their own kernel wherever Winograd applies.
#[test]
fn auto_rule_picks_winograd4_for_many_tiles_and_moderate_channels() {
    let a = ConvAlgo::Auto;
    let k = |g: Conv2dGeometry, algo| g.forward_kernel(algo);
    assert_eq!(k(geo(1, 32, (56, 56), 32, 1), a), ConvKernel::WinogradF4);
    assert_eq!(k(geo(8, 64, (28, 28), 64, 1), a), ConvKernel::WinogradF4);
    assert_eq!(k(geo(8, 192, (14, 16), 192, 1), a), ConvKernel::WinogradF4);
    // 7×8 4×4 tiles at batch 1 (56) is too few, 14×16 tiles of 2×2 (224) enough for
    // F(2×2, 3×3).
    assert_eq!(k(geo(1, 226, (28, 32), 96, 1), a), ConvKernel::WinogradF2);
    assert_eq!(k(geo(1, 32, (32, 32), 32, 1), a), ConvKernel::WinogradF4);
    // 450 + 192 channels: F(2×2, 3×3) even with 128 4×4 tiles — below AVX-512; at AVX-512 more
    // than 512 channels leave Winograd for im2col.
    let wide = if level() == SimdLevel::Avx512 {
        ConvKernel::Im2col
    } else {
        ConvKernel::WinogradF2
    };
    assert_eq!(k(geo(8, 450, (14, 16), 192, 1), a), wide);
    assert_eq!(k(geo(8, 256, (14, 16), 256, 1), a), ConvKernel::WinogradF4);
    assert_eq!(k(geo(8, 257, (14, 16), 256, 1), a), wide);
    // Below F(2×2, 3×3)'s own rule neither runs.
    assert_eq!(k(geo(1, 64, (28, 28), 64, 1), a), ConvKernel::Im2col);
    assert_eq!(k(geo(1, 8, (56, 56), 8, 1), a), ConvKernel::Im2col);
    // Forced.
    assert_eq!(
        k(geo(1, 8, (5, 5), 8, 1), ConvAlgo::Winograd4),
        ConvKernel::WinogradF4
    );
    assert_eq!(
        k(geo(1, 32, (56, 56), 32, 1), ConvAlgo::Winograd),
        ConvKernel::WinogradF2
    );
    assert_eq!(
        k(geo(1, 32, (56, 56), 32, 1), ConvAlgo::Im2col),
        ConvKernel::Im2col
    );
    assert_eq!(
        k(geo(1, 64, (56, 56), 64, 64), ConvAlgo::Winograd4),
        ConvKernel::Im2col
    );
    assert!(geo(1, 32, (56, 56), 32, 1).uses_winograd(a));
}

/// The default entry points (automatic rule) on convs that take the Winograd path, including several
/// tile blocks per image, odd sizes and groups.
#[test]
fn auto_winograd_matches_reference() {
    for (i, (g, act)) in [
        (geo(2, 16, (21, 19), 16, 1), Activation::Relu),
        (geo(1, 32, (33, 40), 32, 2), Activation::None),
        (geo(1, 24, (64, 13), 20, 1), Activation::Relu6),
    ]
    .into_iter()
    .enumerate()
    {
        assert!(g.uses_winograd(ConvAlgo::Auto) || ConvAlgo::from_env() != ConvAlgo::Auto);
        let c = Case {
            g,
            bias: true,
            act,
            seed: i as u64,
        };
        check::<f64>(&c, ConvAlgo::Auto);
        check::<f32>(&c, ConvAlgo::Auto);
        // The default entry points use the same rule unless FATHOM_CONV_ALGO says otherwise.
        let mut rng = Rng::seed(9);
        let x: Vec<f64> = rng.uniform_vec(g.input_len(), -1.0, 1.0);
        let w: Vec<f64> = rng.uniform_vec(g.weight_len(), -1.0, 1.0);
        let y = conv2d_forward(&g, &x, &w, None).unwrap();
        let want = conv2d_forward_ref(&g, &x, &w, None);
        assert_close(&y, &want, 1e-10, 1e-9, &format!("default forward {g:?}"));
    }
}

/// A stride-1 3×3 transposed conv with wide channels: its forward (conv2d's input gradient), input
/// gradient (a conv2d forward) and weight gradient all reach the Winograd kernels under the default
/// rule.
#[test]
fn stride_1_transposed_conv_matches_reference() {
    let g = ConvTranspose2dGeometry {
        n: 5,
        c_in: 24,
        h: 11,
        w: 14,
        c_out: 16,
        kh: 3,
        kw: 3,
        stride: (1, 1),
        padding: [1, 1, 0, 0],
        output_padding: (0, 0),
        dilation: (1, 1),
        groups: 1,
    };
    g.validate().unwrap();
    assert!(g.as_conv().uses_winograd(ConvAlgo::Auto));
    let mut rng = Rng::seed(5);
    let x: Vec<f64> = rng.uniform_vec(g.input_len(), -1.0, 1.0);
    let w: Vec<f64> = rng.uniform_vec(g.weight_len(), -1.0, 1.0);
    let b: Vec<f64> = rng.uniform_vec(g.c_out, -1.0, 1.0);
    let dy: Vec<f64> = rng.uniform_vec(g.output_len(), -1.0, 1.0);
    let y = conv_transpose2d_forward(&g, &x, &w, Some(&b)).unwrap();
    let want = conv_transpose2d_forward_ref(&g, &x, &w, Some(&b));
    assert_close(&y, &want, 1e-10, 1e-9, "transpose forward");
    let dx = conv_transpose2d_backward_input(&g, &dy, &w).unwrap();
    let want = conv_transpose2d_backward_input_ref(&g, &dy, &w);
    assert_close(&dx, &want, 1e-10, 1e-9, "transpose backward_input");
    let dw = conv_transpose2d_backward_weight(&g, &x, &dy).unwrap();
    let want = conv_transpose2d_backward_weight_ref(&g, &x, &dy);
    assert_close(&dw, &want, 1e-10, 1e-9, "transpose backward_weight");
}

/// Largest `|got - want| / max|want|` and largest elementwise `|got - want| / (|want| + 1e-3·max|want|)`.
fn rel_errors(got: &[f32], want: &[f64]) -> (f64, f64) {
    let m = want.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let mut norm = 0.0f64;
    let mut elem = 0.0f64;
    for (&g, &w) in got.iter().zip(want) {
        let d = (g as f64 - w).abs();
        norm = norm.max(d / m);
        elem = elem.max(d / (w.abs() + 1e-3 * m));
    }
    (norm, elem)
}

/// f32 Winograd against the f64 reference at C_in = 64, 128, 256: the forward, input gradient and
/// weight gradient stay within the f32 tolerances of `conv_props.rs`, and the forward's error relative
/// to the output's magnitude stays within 3× that of im2col (plus f32 rounding).
#[test]
fn f32_error_at_wide_channels_is_bounded() {
    for (c_in, hw) in [(64usize, 14usize), (128, 10), (256, 8)] {
        let g = geo(1, c_in, (hw, hw + 1), 32, 1);
        let mut rng = Rng::seed(c_in as u64);
        let x: Vec<f32> = rng.uniform_vec(g.input_len(), -1.0, 1.0);
        let w: Vec<f32> = rng.uniform_vec(g.weight_len(), -1.0, 1.0);
        let dy: Vec<f32> = rng.uniform_vec(g.output_len(), -1.0, 1.0);
        let (xd, wd, dyd) = (to_f64(&x), to_f64(&w), to_f64(&dy));
        let want = conv2d_forward_ref(&g, &xd, &wd, None);
        let fw = |algo| conv2d_forward_with_algo(&g, &x, &w, None, Activation::None, algo).unwrap();
        let (wino, im2col) = (fw(ConvAlgo::Winograd), fw(ConvAlgo::Im2col));
        let (ew, eew) = rel_errors(&wino, &want);
        let (ei, eei) = rel_errors(&im2col, &want);
        let (rt, at) = tol::<f32>(c_in * 9, 1.0, 1.0);
        assert_close(
            &to_f64(&wino),
            &want,
            rt,
            at,
            &format!("forward C_in {c_in}"),
        );
        assert!(
            ew <= 3.0 * ei + 1e-6,
            "C_in {c_in}: winograd {ew:e} vs im2col {ei:e}"
        );

        let dx = conv2d_backward_input_with_algo(&g, &dy, &w, ConvAlgo::Winograd).unwrap();
        let want_dx = conv2d_backward_input_ref(&g, &dyd, &wd);
        let (edx, _) = rel_errors(&dx, &want_dx);
        let (rt, at) = tol::<f32>(32 * 9, 1.0, 1.0);
        assert_close(
            &to_f64(&dx),
            &want_dx,
            rt,
            at,
            &format!("backward_input C_in {c_in}"),
        );

        let dw = conv2d_backward_weight_with_algo(&g, &x, &dy, ConvAlgo::Winograd).unwrap();
        let want_dw = conv2d_backward_weight_ref(&g, &xd, &dyd);
        let (edw, _) = rel_errors(&dw, &want_dw);
        let (rt, at) = tol::<f32>(hw * (hw + 1), 1.0, 1.0);
        assert_close(
            &to_f64(&dw),
            &want_dw,
            rt,
            at,
            &format!("backward_weight C_in {c_in}"),
        );
        println!(
            "C_in {c_in}: forward max rel err (vs max|y|) winograd {ew:.2e} im2col {ei:.2e}, \
             elementwise {eew:.2e} / {eei:.2e}; dx {edx:.2e}; dw {edw:.2e}"
        );
    }
}

/// f32 Winograd F(4×4, 3×3) against the f64 reference at C_in = 64, 128, 256 and 480 (with 32
/// outputs the widest conv the automatic rule gives it), on planes wide enough for its vector
/// paths: the forward, the input gradient (its forward with the flipped weight) and the weight
/// gradient stay within the f32 tolerances of `conv_props.rs`, and the forward's error relative
/// to the output's magnitude stays below 3e-5 and within 40× that of im2col. Its transform
/// coefficients reach 8 and 1/24 where F(2×2, 3×3)'s are ±1 and ½, so its rounding error is
/// larger: measured 5.1e-6 / 6.6e-6 / 1.1e-5 / 1.3e-5 of max|y| at C_in 64 / 128 / 256 / 480,
/// 9–29× im2col's (`docs/conv_algorithms.md`).
#[test]
fn f32_error_of_winograd4_is_bounded() {
    for (c_in, h, w) in [
        (64usize, 14usize, 37usize),
        (128, 10, 33),
        (256, 8, 41),
        (480, 6, 33),
    ] {
        let g = geo(1, c_in, (h, w), 32, 1);
        assert_eq!(
            g.forward_kernel(ConvAlgo::Winograd4),
            ConvKernel::WinogradF4
        );
        let mut rng = Rng::seed(c_in as u64 + 1);
        let x: Vec<f32> = rng.uniform_vec(g.input_len(), -1.0, 1.0);
        let wt: Vec<f32> = rng.uniform_vec(g.weight_len(), -1.0, 1.0);
        let dy: Vec<f32> = rng.uniform_vec(g.output_len(), -1.0, 1.0);
        let (xd, wd, dyd) = (to_f64(&x), to_f64(&wt), to_f64(&dy));
        let want = conv2d_forward_ref(&g, &xd, &wd, None);
        let fw =
            |algo| conv2d_forward_with_algo(&g, &x, &wt, None, Activation::None, algo).unwrap();
        let (wino, im2col) = (fw(ConvAlgo::Winograd4), fw(ConvAlgo::Im2col));
        let (ew, _) = rel_errors(&wino, &want);
        let (ei, _) = rel_errors(&im2col, &want);
        let (rt, at) = tol::<f32>(c_in * 9, 1.0, 1.0);
        assert_close(
            &to_f64(&wino),
            &want,
            rt,
            at,
            &format!("forward C_in {c_in}"),
        );
        assert!(
            ew <= 3e-5 && ew <= 40.0 * ei,
            "C_in {c_in}: winograd4 {ew:e} vs im2col {ei:e}"
        );
        let dx = conv2d_backward_input_with_algo(&g, &dy, &wt, ConvAlgo::Winograd4).unwrap();
        let want_dx = conv2d_backward_input_ref(&g, &dyd, &wd);
        let (edx, _) = rel_errors(&dx, &want_dx);
        let (rt, at) = tol::<f32>(32 * 9, 1.0, 1.0);
        assert_close(
            &to_f64(&dx),
            &want_dx,
            rt,
            at,
            &format!("backward_input C_in {c_in}"),
        );
        let dw = conv2d_backward_weight_with_algo(&g, &x, &dy, ConvAlgo::Winograd4).unwrap();
        let want_dw = conv2d_backward_weight_ref(&g, &xd, &dyd);
        let (edw, _) = rel_errors(&dw, &want_dw);
        let (rt, at) = tol::<f32>(h * w, 1.0, 1.0);
        assert_close(
            &to_f64(&dw),
            &want_dw,
            rt,
            at,
            &format!("backward_weight C_in {c_in}"),
        );
        println!(
            "C_in {c_in}: forward max rel err (vs max|y|) winograd4 {ew:.2e} im2col {ei:.2e}; \
             dx {edx:.2e}; dw {edw:.2e}"
        );
    }
}

/// Random 3×3 stride-1 convs (2–4 input channels per group, never depthwise) on planes 29–90 wide (so that F(4×4, 3×3)'s chunked row passes,
/// deinterleave and interleave run, with their overlapping last chunk), any padding up to 2.
fn wide_case() -> impl Strategy<Value = Case> {
    (
        (1usize..=2, 2usize..=4, 1usize..=4),
        (0usize..=2, 0usize..=2, 0usize..=2, 0usize..=2),
        (3usize..=9, 29usize..=90, any::<bool>(), any::<u64>()),
    )
        .prop_map(
            |((groups, cig, cog), (pt, pb, pl, pr), (h, w, bias, seed))| Case {
                g: Conv2dGeometry {
                    n: 1,
                    c_in: groups * cig,
                    h,
                    w,
                    c_out: groups * cog,
                    kh: 3,
                    kw: 3,
                    stride: (1, 1),
                    padding: [pt, pb, pl, pr],
                    dilation: (1, 1),
                    groups,
                },
                bias,
                act: Activation::Relu,
                seed,
            },
        )
}

proptest! {
    #![proptest_config(config(64))]

    #[test]
    fn forced_winograd4_matches_reference_on_wide_planes(c in wide_case()) {
        prop_assert_eq!(c.g.forward_kernel(ConvAlgo::Winograd4), ConvKernel::WinogradF4);
        check::<f64>(&c, ConvAlgo::Winograd4);
        check::<f32>(&c, ConvAlgo::Winograd4);
    }
}

/// The weight gradient follows the forward onto F(4×4, 3×3) under the automatic rule only where
/// the output is at least 29 wide and there are at most 384 channels; forced, it always does.
#[test]
fn weight_gradient_kernel_follows_the_forward() {
    let a = ConvAlgo::Auto;
    let g = geo(8, 64, (56, 56), 64, 1);
    assert_eq!(g.forward_kernel(a), ConvKernel::WinogradF4);
    assert_eq!(g.weight_kernel(a), ConvKernel::WinogradF4);
    let g = geo(8, 192, (14, 16), 192, 1);
    assert_eq!(g.forward_kernel(a), ConvKernel::WinogradF4);
    assert_eq!(g.weight_kernel(a), ConvKernel::WinogradF2);
    assert_eq!(g.weight_kernel(ConvAlgo::Winograd4), ConvKernel::WinogradF4);
    let g = geo(8, 64, (28, 29), 64, 1);
    assert_eq!(g.weight_kernel(a), ConvKernel::WinogradF4);
    let g = geo(8, 64, (28, 28), 64, 1);
    assert_eq!(g.weight_kernel(a), ConvKernel::WinogradF2);
    // More than 512 channels: im2col at AVX-512 (forward and weight gradient alike).
    let g = geo(8, 450, (14, 16), 192, 1);
    let wide = if level() == SimdLevel::Avx512 {
        ConvKernel::Im2col
    } else {
        ConvKernel::WinogradF2
    };
    assert_eq!(g.weight_kernel(a), wide);
    let g = geo(8, 226, (28, 32), 96, 1);
    assert_eq!(g.weight_kernel(a), ConvKernel::WinogradF4);
    let g = geo(8, 256, (32, 32), 128, 1);
    assert_eq!(g.weight_kernel(a), ConvKernel::WinogradF4);
    let g = geo(8, 256, (32, 32), 129, 1);
    assert_eq!(g.forward_kernel(a), ConvKernel::WinogradF4);
    assert_eq!(g.weight_kernel(a), ConvKernel::WinogradF2);
    let g = geo(1, 64, (28, 28), 64, 1);
    assert_eq!(g.weight_kernel(a), ConvKernel::Im2col);
    assert_eq!(g.weight_kernel(ConvAlgo::Winograd), ConvKernel::WinogradF2);
    assert_eq!(g.weight_kernel(ConvAlgo::Im2col), ConvKernel::Im2col);
}

/// F(4×4, 3×3) forced on geometries at the edges of its vector paths: output widths 29–36 (8–9
/// tiles per row, 7–9 whole quads), 17–38 input channels per group (a partial chunk of the
/// weight transform after a full one), padding up to 3 on each side (a whole zero phase in the
/// deinterleave); forward, input and weight gradient in f64 and f32 against the reference.
#[test]
fn winograd4_at_the_edges_of_its_vector_paths() {
    for (i, wo) in (29usize..=36).enumerate() {
        let (pt, pb, pl, pr) = (i % 4, (i + 1) % 4, 3 - i % 4, i % 3);
        let g = Conv2dGeometry {
            n: 1 + i % 2,
            c_in: 17 + 3 * i,
            h: 6 + i,
            w: wo + 2 - pl - pr,
            c_out: 5 + i,
            kh: 3,
            kw: 3,
            stride: (1, 1),
            padding: [pt, pb, pl, pr],
            dilation: (1, 1),
            groups: 1,
        };
        assert_eq!(g.out_hw().1, wo);
        assert_eq!(
            g.forward_kernel(ConvAlgo::Winograd4),
            ConvKernel::WinogradF4
        );
        let c = Case {
            g,
            bias: true,
            act: Activation::Relu,
            seed: i as u64,
        };
        check::<f64>(&c, ConvAlgo::Winograd4);
        check::<f32>(&c, ConvAlgo::Winograd4);
    }
}
