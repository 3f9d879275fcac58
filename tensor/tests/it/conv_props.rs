//! Property tests of the convolution kernels: the fast kernels (tiled im2col + GEMM, 1×1 fast path,
//! direct depthwise) agree with the reference loops in f64 and f32 over random geometries, the
//! transposed convolution agrees with its own scatter-based reference, and the forward, input
//! gradient and weight gradient are adjoint to one another (checked without any reference).

use fathom_tensor::kernels::conv::*;
use fathom_tensor::kernels::conv_reference::*;
use fathom_tensor::{Float, Rng};
use fathom_testkit::{assert_close, config, max_abs};
use proptest::prelude::*;

/// One random conv2d problem.
#[derive(Clone, Debug)]
struct ConvCase {
    g: Conv2dGeometry,
    bias: bool,
    act: Activation,
    seed: u64,
}

fn conv_case() -> impl Strategy<Value = ConvCase> {
    conv_case_sized(1, 12)
}

/// Random conv2d problems with input height and width in `lo..=hi`.
fn conv_case_sized(lo: usize, hi: usize) -> impl Strategy<Value = ConvCase> {
    // mode 0: depthwise, 1: depthwise with multiplier 2, 2: pointwise (1×1, stride 1, no padding),
    // 3..: general grouped conv.
    let shape = (1usize..=3, 1usize..=3, 1usize..=3, 1usize..=3, 0u8..6);
    let kernel = (
        1usize..=5,
        1usize..=5,
        1usize..=3,
        1usize..=3,
        1usize..=3,
        1usize..=3,
    );
    let rest = (
        0usize..=3,
        0usize..=3,
        0usize..=3,
        0usize..=3,
        lo..=hi,
        lo..=hi,
        any::<bool>(),
        0u8..3,
        any::<u64>(),
    );
    (shape, kernel, rest).prop_map(
        |(
            (n, groups, cig, cog, mode),
            (kh, kw, sh, sw, dh, dw),
            (pt, pb, pl, pr, h, w, bias, act, seed),
        )| {
            let (groups, cig, cog) = match mode {
                0 => (groups * 2, 1, 1),
                1 => (groups + 1, 1, 2),
                _ => (groups, cig, cog),
            };
            let (kh, kw, sh, sw, pt, pb, pl, pr) = if mode == 2 {
                (1, 1, 1, 1, 0, 0, 0, 0)
            } else {
                (kh, kw, sh, sw, pt, pb, pl, pr)
            };
            // Grow the input so that the dilated kernel fits the padded input.
            let h = h.max((dh * (kh - 1) + 1).saturating_sub(pt + pb));
            let w = w.max((dw * (kw - 1) + 1).saturating_sub(pl + pr));
            let g = Conv2dGeometry {
                n,
                c_in: groups * cig,
                h,
                w,
                c_out: groups * cog,
                kh,
                kw,
                stride: (sh, sw),
                padding: [pt, pb, pl, pr],
                dilation: (dh, dw),
                groups,
            };
            let act = [Activation::None, Activation::Relu, Activation::Relu6][act as usize];
            ConvCase { g, bias, act, seed }
        },
    )
}

/// One random conv_transpose2d problem.
#[derive(Clone, Debug)]
struct TransCase {
    g: ConvTranspose2dGeometry,
    bias: bool,
    seed: u64,
}

fn trans_case() -> impl Strategy<Value = TransCase> {
    trans_case_sized(1, 8)
}

/// Random conv_transpose2d problems with input height and width in `lo..=hi`.
fn trans_case_sized(lo: usize, hi: usize) -> impl Strategy<Value = TransCase> {
    let shape = (1usize..=3, 1usize..=3, 1usize..=3, 1usize..=3, 0u8..5);
    let kernel = (
        1usize..=5,
        1usize..=5,
        1usize..=3,
        1usize..=3,
        1usize..=3,
        1usize..=3,
    );
    let rest = (
        0usize..=3,
        0usize..=3,
        0usize..=2,
        0usize..=2,
        lo..=hi,
        lo..=hi,
        any::<bool>(),
        any::<u64>(),
    );
    (shape, kernel, rest).prop_map(
        |(
            (n, groups, cig, cog, mode),
            (kh, kw, sh, sw, dh, dw),
            (ph, pw, oph, opw, h, w, bias, seed),
        )| {
            let (groups, cig, cog) = match mode {
                0 => (groups * 2, 1, 1),
                1 => (groups + 1, 2, 1),
                _ => (groups, cig, cog),
            };
            let oph = oph % sh.max(dh);
            let opw = opw % sw.max(dw);
            // Shrink the padding until the output is non-empty.
            let full_h = (h - 1) * sh + dh * (kh - 1) + oph + 1;
            let full_w = (w - 1) * sw + dw * (kw - 1) + opw + 1;
            let ph = ph.min((full_h - 1) / 2);
            let pw = pw.min((full_w - 1) / 2);
            let g = ConvTranspose2dGeometry {
                n,
                c_in: groups * cig,
                h,
                w,
                c_out: groups * cog,
                kh,
                kw,
                stride: (sh, sw),
                padding: [ph, ph, pw, pw],
                output_padding: (oph, opw),
                dilation: (dh, dw),
                groups,
            };
            TransCase { g, bias, seed }
        },
    )
}

fn to_f64<T: Float>(v: &[T]) -> Vec<f64> {
    v.iter().map(|x| x.to_f64()).collect()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn apply_act(act: Activation, v: &mut [f64]) {
    act.apply(v);
}

/// Relative and absolute tolerance for `T`: the absolute part scales with a bound on the sum of the
/// magnitudes of the terms (`terms · max|a| · max|b|`).
fn tol<T: Float>(terms: usize, ma: f64, mb: f64) -> (f64, f64) {
    let scale = terms as f64 * ma * mb + 1.0;
    if T::NAME == "f64" {
        (1e-10, 1e-12 * scale)
    } else {
        (1e-4, 1e-5 * scale)
    }
}

/// Fast conv2d kernels against the f64 reference, on inputs of type `T`.
fn check_conv<T: Float>(c: &ConvCase) {
    let g = &c.g;
    let mut rng = Rng::seed(c.seed);
    let x: Vec<T> = rng.uniform_vec(g.input_len(), -1.0, 1.0);
    let w: Vec<T> = rng.uniform_vec(g.weight_len(), -1.0, 1.0);
    let b: Vec<T> = rng.uniform_vec(g.c_out, -1.0, 1.0);
    let dy: Vec<T> = rng.uniform_vec(g.output_len(), -1.0, 1.0);
    let bias = c.bias.then_some(&b[..]);
    let (xd, wd, bd, dyd) = (to_f64(&x), to_f64(&w), to_f64(&b), to_f64(&dy));
    let (ho, wo) = g.out_hw();
    let (cig, cog) = (g.c_in / g.groups, g.c_out / g.groups);
    let what = format!("{} {:?}", T::NAME, c);
    let (mx, mw, mb, mdy) = (max_abs(&x), max_abs(&w), max_abs(&b), max_abs(&dy));

    let y = conv2d_forward_fused(g, &x, &w, bias, c.act).unwrap();
    let mut want = conv2d_forward_ref(g, &xd, &wd, c.bias.then_some(&bd[..]));
    apply_act(c.act, &mut want);
    let (rt, at) = tol::<T>(cig * g.kh * g.kw, mx, mw + mb);
    assert_close(&to_f64(&y), &want, rt, at, &format!("forward {what}"));

    let dx = conv2d_backward_input(g, &dy, &w).unwrap();
    let want = conv2d_backward_input_ref(g, &dyd, &wd);
    let (rt, at) = tol::<T>(cog * g.kh * g.kw, mdy, mw);
    assert_close(
        &to_f64(&dx),
        &want,
        rt,
        at,
        &format!("backward_input {what}"),
    );

    let dw = conv2d_backward_weight(g, &x, &dy).unwrap();
    let want = conv2d_backward_weight_ref(g, &xd, &dyd);
    let (rt, at) = tol::<T>(g.n * ho * wo, mx, mdy);
    assert_close(
        &to_f64(&dw),
        &want,
        rt,
        at,
        &format!("backward_weight {what}"),
    );

    let db = conv2d_backward_bias(g, &dy);
    let want: Vec<f64> = (0..g.c_out)
        .map(|co| {
            (0..g.n)
                .map(|n| {
                    dyd[(n * g.c_out + co) * ho * wo..][..ho * wo]
                        .iter()
                        .sum::<f64>()
                })
                .sum()
        })
        .collect();
    let (rt, at) = tol::<T>(g.n * ho * wo, mdy, 1.0);
    assert_close(
        &to_f64(&db),
        &want,
        rt,
        at,
        &format!("backward_bias {what}"),
    );
}

/// Fast transposed-conv kernels against the scatter-based f64 reference.
fn check_trans<T: Float>(c: &TransCase) {
    let g = &c.g;
    let mut rng = Rng::seed(c.seed);
    let x: Vec<T> = rng.uniform_vec(g.input_len(), -1.0, 1.0);
    let w: Vec<T> = rng.uniform_vec(g.weight_len(), -1.0, 1.0);
    let b: Vec<T> = rng.uniform_vec(g.c_out, -1.0, 1.0);
    let dy: Vec<T> = rng.uniform_vec(g.output_len(), -1.0, 1.0);
    let bias = c.bias.then_some(&b[..]);
    let (xd, wd, bd, dyd) = (to_f64(&x), to_f64(&w), to_f64(&b), to_f64(&dy));
    let (ho, wo) = g.out_hw();
    let (cig, cog) = (g.c_in / g.groups, g.c_out / g.groups);
    let what = format!("{} {:?}", T::NAME, c);
    let (mx, mw, mb, mdy) = (max_abs(&x), max_abs(&w), max_abs(&b), max_abs(&dy));

    let y = conv_transpose2d_forward(g, &x, &w, bias).unwrap();
    let want = conv_transpose2d_forward_ref(g, &xd, &wd, c.bias.then_some(&bd[..]));
    let (rt, at) = tol::<T>(cig * g.kh * g.kw, mx, mw + mb);
    assert_close(
        &to_f64(&y),
        &want,
        rt,
        at,
        &format!("transpose forward {what}"),
    );

    let dx = conv_transpose2d_backward_input(g, &dy, &w).unwrap();
    let want = conv_transpose2d_backward_input_ref(g, &dyd, &wd);
    let (rt, at) = tol::<T>(cog * g.kh * g.kw, mdy, mw);
    assert_close(
        &to_f64(&dx),
        &want,
        rt,
        at,
        &format!("transpose backward_input {what}"),
    );

    let dw = conv_transpose2d_backward_weight(g, &x, &dy).unwrap();
    let want = conv_transpose2d_backward_weight_ref(g, &xd, &dyd);
    let (rt, at) = tol::<T>(g.n * g.h * g.w, mx, mdy);
    assert_close(
        &to_f64(&dw),
        &want,
        rt,
        at,
        &format!("transpose backward_weight {what}"),
    );

    let db = conv_transpose2d_backward_bias(g, &dy);
    let want: Vec<f64> = (0..g.c_out)
        .map(|co| {
            (0..g.n)
                .map(|n| {
                    dyd[(n * g.c_out + co) * ho * wo..][..ho * wo]
                        .iter()
                        .sum::<f64>()
                })
                .sum()
        })
        .collect();
    let (rt, at) = tol::<T>(g.n * ho * wo, mdy, 1.0);
    assert_close(
        &to_f64(&db),
        &want,
        rt,
        at,
        &format!("transpose backward_bias {what}"),
    );
}

/// `<fwd(x, w), dy> == <x, bwd_input(dy, w)> == <w, bwd_weight(x, dy)>` in f64, using only the fast
/// kernels: a wrong backward kernel fails this even if a reference shares its bug.
fn check_adjoint(
    seed: u64,
    lens: (usize, usize, usize),
    terms: usize,
    fwd: impl Fn(&[f64], &[f64]) -> Vec<f64>,
    bin: impl Fn(&[f64], &[f64]) -> Vec<f64>,
    bw: impl Fn(&[f64], &[f64]) -> Vec<f64>,
    what: &str,
) {
    let mut rng = Rng::seed(seed);
    let x: Vec<f64> = rng.uniform_vec(lens.0, -1.0, 1.0);
    let w: Vec<f64> = rng.uniform_vec(lens.1, -1.0, 1.0);
    let dy: Vec<f64> = rng.uniform_vec(lens.2, -1.0, 1.0);
    let a = dot(&fwd(&x, &w), &dy);
    let b = dot(&x, &bin(&dy, &w));
    let c = dot(&w, &bw(&x, &dy));
    let t = 1e-12 * (terms as f64 + 1.0);
    assert!(
        (a - b).abs() <= t,
        "{what}: <conv(x,w),dy> = {a} but <x,dx> = {b}"
    );
    assert!(
        (a - c).abs() <= t,
        "{what}: <conv(x,w),dy> = {a} but <w,dw> = {c}"
    );
}

proptest! {
    #![proptest_config(config(512))]

    #[test]
    fn conv2d_matches_reference_f64(c in conv_case()) {
        prop_assume!(c.g.validate().is_ok());
        check_conv::<f64>(&c);
    }

    #[test]
    fn conv2d_matches_reference_f32(c in conv_case()) {
        prop_assume!(c.g.validate().is_ok());
        check_conv::<f32>(&c);
    }

    #[test]
    fn conv2d_is_adjoint(c in conv_case()) {
        prop_assume!(c.g.validate().is_ok());
        let g = c.g;
        let terms = g.output_len() * (g.c_in / g.groups) * g.kh * g.kw;
        check_adjoint(
            c.seed,
            (g.input_len(), g.weight_len(), g.output_len()),
            terms,
            |x, w| conv2d_forward(&g, x, w, None).unwrap(),
            |dy, w| conv2d_backward_input(&g, dy, w).unwrap(),
            |x, dy| conv2d_backward_weight(&g, x, dy).unwrap(),
            &format!("{g:?}"),
        );
    }

    #[test]
    fn conv_transpose2d_matches_reference_f64(c in trans_case()) {
        prop_assume!(c.g.validate().is_ok());
        check_trans::<f64>(&c);
    }

    #[test]
    fn conv_transpose2d_matches_reference_f32(c in trans_case()) {
        prop_assume!(c.g.validate().is_ok());
        check_trans::<f32>(&c);
    }

    #[test]
    fn conv_transpose2d_is_adjoint(c in trans_case()) {
        prop_assume!(c.g.validate().is_ok());
        let g = c.g;
        let terms = g.input_len() * (g.c_out / g.groups) * g.kh * g.kw;
        check_adjoint(
            c.seed,
            (g.input_len(), g.weight_len(), g.output_len()),
            terms,
            |x, w| conv_transpose2d_forward(&g, x, w, None).unwrap(),
            |dy, w| conv_transpose2d_backward_input(&g, dy, w).unwrap(),
            |x, dy| conv_transpose2d_backward_weight(&g, x, dy).unwrap(),
            &format!("{g:?}"),
        );
    }
}

proptest! {
    #![proptest_config(config(12))]

    /// Larger images: several im2col tiles per image, tiles starting and ending mid-row, and the
    /// split of one image's input gradient over private buffers.
    #[test]
    fn conv2d_big_images_match_reference(c in conv_case_sized(20, 44)) {
        prop_assume!(c.g.validate().is_ok());
        check_conv::<f64>(&c);
    }

    #[test]
    fn conv_transpose2d_big_images_match_reference(c in trans_case_sized(12, 24)) {
        prop_assume!(c.g.validate().is_ok());
        check_trans::<f64>(&c);
    }
}

fn geo(
    n: usize,
    c_in: usize,
    hw: (usize, usize),
    c_out: usize,
    k: (usize, usize),
    groups: usize,
) -> Conv2dGeometry {
    Conv2dGeometry {
        n,
        c_in,
        h: hw.0,
        w: hw.1,
        c_out,
        kh: k.0,
        kw: k.1,
        stride: (1, 1),
        padding: [k.0 / 2, k.0 / 2, k.1 / 2, k.1 / 2],
        dilation: (1, 1),
        groups,
    }
}

fn run_conv_case(g: Conv2dGeometry, seed: u64) {
    let c = ConvCase {
        g,
        bias: true,
        act: Activation::Relu,
        seed,
    };
    check_conv::<f64>(&c);
    check_conv::<f32>(&c);
}

/// Images with several im2col tiles per image (and several tiles per thread), including tiles that
/// start and end mid-row, strides and asymmetric padding.
#[test]
fn big_images_with_many_tiles_match_reference() {
    run_conv_case(geo(1, 8, (40, 40), 8, (3, 3), 1), 1);
    run_conv_case(geo(2, 8, (37, 41), 6, (3, 3), 2), 2);
    let mut g = geo(1, 6, (45, 39), 4, (5, 3), 1);
    g.stride = (2, 1);
    g.padding = [2, 0, 1, 3];
    g.dilation = (1, 2);
    run_conv_case(g, 3);
}

/// The 1×1, stride-1, unpadded path (no im2col), with groups, batch 1 (parallel GEMM) and batch > 1.
#[test]
fn pointwise_fast_path_matches_reference() {
    run_conv_case(geo(1, 8, (40, 40), 12, (1, 1), 1), 4);
    run_conv_case(geo(3, 16, (9, 11), 12, (1, 1), 4), 5);
    // 1×1 with stride: takes the im2col path.
    let mut g = geo(2, 4, (9, 8), 6, (1, 1), 1);
    g.stride = (2, 3);
    run_conv_case(g, 6);
}

/// Outputs of one pixel tile at batch 1 split over blocks of output channels (multiples of 8 rows,
/// the last one ragged): 1×1 and 3×3, grouped; the 3×3 tiles' column matrix is built once for
/// all blocks, in slabs of input channels (the last slab ragged for 10 channels).
#[test]
fn small_outputs_split_over_channel_blocks_match_reference() {
    run_conv_case(geo(1, 24, (5, 6), 40, (1, 1), 1), 7);
    run_conv_case(geo(1, 10, (7, 8), 64, (3, 3), 1), 11);
    run_conv_case(geo(1, 20, (4, 4), 72, (3, 3), 1), 8);
    run_conv_case(geo(1, 12, (3, 5), 2 * 36, (3, 3), 2), 9);
    let mut g = geo(1, 9, (7, 8), 33, (3, 3), 1);
    g.stride = (2, 2);
    run_conv_case(g, 10);
}

/// Non-overlapping patches (stride = kernel, unpadded: the patch-embedding im2col): exact and
/// ragged input sizes (rows and columns no patch reads), rectangular patches, groups, batch 2,
/// and images of several im2col tiles, so that tiles start and end mid-row.
#[test]
fn patch_embeddings_match_reference() {
    let patch = |n, c_in, hw, c_out, k: (usize, usize), groups| {
        let mut g = geo(n, c_in, hw, c_out, k, groups);
        g.stride = k;
        g.padding = [0; 4];
        g
    };
    run_conv_case(patch(1, 3, (64, 80), 8, (16, 16), 1), 21);
    run_conv_case(patch(1, 5, (70, 85), 6, (16, 16), 1), 22);
    run_conv_case(patch(2, 4, (31, 20), 6, (3, 2), 2), 23);
    run_conv_case(patch(1, 4, (130, 98), 8, (2, 2), 1), 24);
}

/// Depthwise (multiplier 1 and 3) on a large image, strided and not.
#[test]
fn big_depthwise_matches_reference() {
    run_conv_case(geo(1, 8, (40, 40), 8, (3, 3), 8), 7);
    let mut g = geo(2, 4, (33, 30), 12, (5, 5), 4);
    g.stride = (2, 2);
    g.padding = [2, 1, 0, 2];
    run_conv_case(g, 8);
}

/// A decoder-style 4×4 stride-2 transposed conv on a larger image, grouped and not.
#[test]
fn big_transposed_matches_reference() {
    for (groups, c_out, seed) in [(1, 4, 9), (2, 6, 10), (8, 8, 11)] {
        let g = ConvTranspose2dGeometry {
            n: 1,
            c_in: 8,
            h: 20,
            w: 17,
            c_out,
            kh: 4,
            kw: 4,
            stride: (2, 2),
            padding: [1, 1, 1, 1],
            output_padding: (0, 1),
            dilation: (1, 1),
            groups,
        };
        let c = TransCase {
            g,
            bias: true,
            seed,
        };
        check_trans::<f64>(&c);
        check_trans::<f32>(&c);
    }
}

/// Output padding of at least stride + padding (only possible with dilation > stride): the
/// equivalent conv has more output rows than the transposed input, and the kernels must ignore them.
#[test]
fn transposed_with_large_output_padding() {
    let g = ConvTranspose2dGeometry {
        n: 2,
        c_in: 3,
        h: 4,
        w: 5,
        c_out: 2,
        kh: 2,
        kw: 3,
        stride: (1, 1),
        padding: [0, 0, 0, 0],
        output_padding: (2, 1),
        dilation: (3, 2),
        groups: 1,
    };
    assert!(g.as_conv().out_hw().0 > g.h);
    let c = TransCase {
        g,
        bias: true,
        seed: 12,
    };
    check_trans::<f64>(&c);
}

#[test]
fn relu6_clamps_both_sides() {
    let g = geo(1, 1, (1, 3), 1, (1, 1), 1);
    let y = conv2d_forward_fused(
        &g,
        &[-1.0f64, 2.0, 9.0],
        &[1.0],
        Some(&[0.5]),
        Activation::Relu6,
    )
    .unwrap();
    assert_eq!(y, vec![0.0, 2.5, 6.0]);
    let y = conv2d_forward_fused(&g, &[-1.0f64, 2.0, 9.0], &[1.0], None, Activation::Relu).unwrap();
    assert_eq!(y, vec![0.0, 2.0, 9.0]);
}

fn err_msg(r: fathom_tensor::Result<Vec<f32>>) -> String {
    r.expect_err("expected an error").to_string()
}

#[test]
fn wrong_slice_lengths_are_errors_naming_the_tensor() {
    let g = geo(2, 4, (5, 5), 6, (3, 3), 2);
    let x = vec![0.0f32; g.input_len()];
    let w = vec![0.0f32; g.weight_len()];
    let dy = vec![0.0f32; g.output_len()];
    let e = err_msg(conv2d_forward(&g, &x[1..], &w, None));
    assert!(
        e.contains("conv2d_forward") && e.contains("x has 199 elements, expected 200"),
        "{e}"
    );
    assert!(
        e.contains("groups 2"),
        "message should carry the geometry: {e}"
    );
    let e = err_msg(conv2d_forward(&g, &x, &w[..10], None));
    assert!(e.contains("weight has 10 elements, expected 108"), "{e}");
    let e = err_msg(conv2d_forward(&g, &x, &w, Some(&[1.0; 5])));
    assert!(e.contains("bias has 5 elements, expected 6"), "{e}");
    let e = err_msg(conv2d_backward_input(&g, &dy[2..], &w));
    assert!(
        e.contains("conv2d_backward_input") && e.contains("dy has 298 elements, expected 300"),
        "{e}"
    );
    let e = err_msg(conv2d_backward_weight(&g, &x, &[]));
    assert!(
        e.contains("conv2d_backward_weight") && e.contains("dy has 0 elements"),
        "{e}"
    );

    let t = ConvTranspose2dGeometry {
        n: 1,
        c_in: 4,
        h: 3,
        w: 3,
        c_out: 2,
        kh: 2,
        kw: 2,
        stride: (2, 2),
        padding: [0, 0, 0, 0],
        output_padding: (0, 0),
        dilation: (1, 1),
        groups: 1,
    };
    let e = err_msg(conv_transpose2d_forward(
        &t,
        &vec![0.0; t.input_len()],
        &[0.0; 3],
        None,
    ));
    assert!(
        e.contains("conv_transpose2d_forward") && e.contains("weight has 3 elements, expected 32"),
        "{e}"
    );
    let e = err_msg(conv_transpose2d_backward_input(
        &t,
        &[0.0; 4],
        &vec![0.0; t.weight_len()],
    ));
    assert!(e.contains("dy has 4 elements, expected 72"), "{e}");
}

#[test]
fn bad_geometries_are_errors_naming_the_parameter() {
    let mut g = geo(1, 6, (5, 5), 4, (3, 3), 4);
    let e = err_msg(conv2d_forward(&g, &vec![0.0; 150], &[0.0; 8], None));
    assert!(e.contains("c_in 6 is not divisible by groups 4"), "{e}");
    g.groups = 3;
    let e = g.validate().unwrap_err().to_string();
    assert!(e.contains("c_out 4 is not divisible by groups 3"), "{e}");
    let mut g = geo(1, 2, (4, 4), 2, (3, 3), 1);
    g.dilation = (3, 1);
    g.padding = [0; 4];
    let e = g.validate().unwrap_err().to_string();
    assert!(
        e.contains("dilated kernel height 7 exceeds padded input height 4"),
        "{e}"
    );
    g.dilation = (1, 0);
    assert!(g
        .validate()
        .unwrap_err()
        .to_string()
        .contains("dilation must be at least 1"));
    let mut g = geo(1, 2, (4, 4), 2, (3, 3), 0);
    assert!(g
        .validate()
        .unwrap_err()
        .to_string()
        .contains("groups must be at least 1"));
    g.groups = 1;
    g.h = 0;
    assert!(g
        .validate()
        .unwrap_err()
        .to_string()
        .contains("zero dimension"));

    let t = ConvTranspose2dGeometry {
        n: 1,
        c_in: 4,
        h: 3,
        w: 3,
        c_out: 2,
        kh: 2,
        kw: 2,
        stride: (2, 2),
        padding: [0, 0, 0, 0],
        output_padding: (2, 0),
        dilation: (1, 1),
        groups: 1,
    };
    assert!(t
        .validate()
        .unwrap_err()
        .to_string()
        .contains("output_padding"));
    let t = ConvTranspose2dGeometry {
        output_padding: (0, 0),
        groups: 3,
        ..t
    };
    assert!(t
        .validate()
        .unwrap_err()
        .to_string()
        .contains("c_in 4 is not divisible by groups 3"));
    let t = ConvTranspose2dGeometry {
        groups: 1,
        padding: [3, 3, 0, 0],
        ..t
    };
    assert!(t
        .validate()
        .unwrap_err()
        .to_string()
        .contains("empty output"));
}

/// Random depthwise problems for the channel-blocked kernels: channel counts around and past the
/// 16-lane (f32) and 8-lane (f64) blocks, multipliers 1–3, strides 1–2, dilation, asymmetric
/// padding, and planes from 1×1 up to `hi`.
fn dw_case(hi: usize) -> impl Strategy<Value = ConvCase> {
    let shape = (
        1usize..=2,
        1usize..=40,
        1usize..=3,
        1usize..=hi,
        1usize..=hi,
    );
    let kernel = (
        1usize..=5,
        1usize..=5,
        1usize..=2,
        1usize..=2,
        1usize..=2,
        1usize..=2,
    );
    let rest = (
        [0usize..=3, 0usize..=3, 0usize..=3, 0usize..=3],
        any::<bool>(),
        0u8..3,
        any::<u64>(),
    );
    (shape, kernel, rest).prop_map(
        |((n, c, m, h, w), (kh, kw, sh, sw, dh, dw), (padding, bias, act, seed))| {
            let [pt, pb, pl, pr] = padding;
            let h = h.max((dh * (kh - 1) + 1).saturating_sub(pt + pb));
            let w = w.max((dw * (kw - 1) + 1).saturating_sub(pl + pr));
            let g = Conv2dGeometry {
                n,
                c_in: c,
                h,
                w,
                c_out: c * m,
                kh,
                kw,
                stride: (sh, sw),
                padding,
                dilation: (dh, dw),
                groups: c,
            };
            let act = [Activation::None, Activation::Relu, Activation::Relu6][act as usize];
            ConvCase { g, bias, act, seed }
        },
    )
}

/// [`dw_case`] with short planes of wide rows (40–150 pixels) and, in most cases, a square
/// 3×3 or 5×5 kernel (the sizes the row kernel unrolls).
fn dw_wide_case() -> impl Strategy<Value = ConvCase> {
    (dw_case(6), 40usize..=150, 0usize..4).prop_map(|(mut c, w, k)| {
        let g = &mut c.g;
        if k < 3 {
            (g.kh, g.kw) = ([3, 5, 3][k], [3, 5, 3][k]);
            let [pt, pb, ..] = g.padding;
            g.h =
                g.h.max((g.dilation.0 * (g.kh - 1) + 1).saturating_sub(pt + pb));
        }
        g.w = w;
        c
    })
}

/// Random depthwise transposed convs (`groups == C_in == C_out / m`) with many channels.
fn dw_trans_case() -> impl Strategy<Value = TransCase> {
    (
        (
            1usize..=2,
            1usize..=40,
            1usize..=2,
            1usize..=12,
            1usize..=12,
        ),
        (1usize..=5, 1usize..=5, 1usize..=2, 1usize..=2, 1usize..=2),
        (
            0usize..=2,
            0usize..=2,
            0usize..=1,
            0usize..=1,
            any::<bool>(),
            any::<u64>(),
        ),
    )
        .prop_map(
            |((n, c, m, h, w), (kh, kw, sh, sw, d), (ph, pw, oph, opw, bias, seed))| {
                let oph = oph % sh.max(d);
                let opw = opw % sw.max(d);
                let full_h = (h - 1) * sh + d * (kh - 1) + oph + 1;
                let full_w = (w - 1) * sw + d * (kw - 1) + opw + 1;
                let g = ConvTranspose2dGeometry {
                    n,
                    c_in: c,
                    h,
                    w,
                    c_out: c * m,
                    kh,
                    kw,
                    stride: (sh, sw),
                    padding: {
                        let (ph, pw) = (ph.min((full_h - 1) / 2), pw.min((full_w - 1) / 2));
                        [ph, ph, pw, pw]
                    },
                    output_padding: (oph, opw),
                    dilation: (d, d),
                    groups: c,
                };
                TransCase { g, bias, seed }
            },
        )
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn depthwise_blocked_matches_reference(c in dw_case(14)) {
        prop_assume!(c.g.validate().is_ok());
        check_conv::<f32>(&c);
        check_conv::<f64>(&c);
    }

    #[test]
    fn depthwise_transposed_blocked_matches_reference(c in dw_trans_case()) {
        prop_assume!(c.g.validate().is_ok());
        check_trans::<f32>(&c);
        check_trans::<f64>(&c);
    }
}

proptest! {
    #![proptest_config(config(16))]

    #[test]
    fn depthwise_blocked_large_planes_match_reference(c in dw_case(40)) {
        prop_assume!(c.g.validate().is_ok());
        check_conv::<f32>(&c);
    }

    /// Rows of 40–150 pixels: several full register blocks of the row kernel and each
    /// length of the remaining vectors.
    #[test]
    fn depthwise_wide_rows_match_reference(c in dw_wide_case()) {
        prop_assume!(c.g.validate().is_ok());
        check_conv::<f32>(&c);
        check_conv::<f64>(&c);
    }
}

/// The benchmark shapes (scaled down in batch), 33 channels (two full f32 blocks plus one lane),
/// a multiplier of 2 with an odd channel count, and a stride-2 layer.
#[test]
fn depthwise_blocked_fixed_shapes_match_reference() {
    run_conv_case(geo(1, 33, (28, 28), 33, (3, 3), 33), 21);
    run_conv_case(geo(2, 48, (14, 14), 48, (5, 5), 48), 22);
    run_conv_case(geo(1, 17, (9, 13), 34, (3, 5), 17), 23);
    let mut g = geo(2, 24, (29, 31), 24, (3, 3), 24);
    g.stride = (2, 2);
    g.padding = [1, 0, 0, 1];
    run_conv_case(g, 24);
}
