//! `conv2d_forward_into` (the forward conv into a caller-provided buffer) against the allocating
//! entry point and the reference loops, on every kernel family (depthwise, pointwise GEMM,
//! im2col GEMM, Winograd) with and without a fused activation. The output buffer starts out
//! filled with NaN, so any element the kernel fails to write shows up.

use fathom_tensor::kernels::conv::*;
use fathom_tensor::kernels::conv_reference::conv2d_forward_ref;
use fathom_tensor::Rng;

#[allow(clippy::too_many_arguments)]
fn geo(
    c_in: usize,
    c_out: usize,
    h: usize,
    w: usize,
    k: usize,
    s: usize,
    p: usize,
    groups: usize,
) -> Conv2dGeometry {
    Conv2dGeometry {
        n: 2,
        c_in,
        h,
        w,
        c_out,
        kh: k,
        kw: k,
        stride: (s, s),
        padding: [p; 4],
        dilation: (1, 1),
        groups,
    }
}

fn rand(n: usize, rng: &mut Rng) -> Vec<f32> {
    rng.uniform_vec(n, -1.0, 1.0)
}

fn relu6(v: &mut [f32]) {
    Activation::Relu6.apply(v);
}

#[test]
fn forward_into_matches_allocating_forward_and_reference() {
    let cases = [
        ("depthwise 3x3 s1", geo(32, 32, 13, 11, 3, 1, 1, 32)),
        ("depthwise 3x3 s2", geo(20, 20, 14, 9, 3, 2, 1, 20)),
        ("depthwise 5x5 s1", geo(48, 48, 7, 12, 5, 1, 2, 48)),
        ("pointwise", geo(24, 40, 9, 10, 1, 1, 0, 1)),
        ("im2col 3x3 s2", geo(3, 16, 17, 15, 3, 2, 1, 1)),
        ("winograd 3x3", geo(16, 16, 12, 12, 3, 1, 1, 1)),
    ];
    let mut rng = Rng::seed(7);
    for (name, g) in cases {
        let x = rand(g.input_len(), &mut rng);
        let w = rand(g.weight_len(), &mut rng);
        let b = rand(g.c_out, &mut rng);
        for act in [
            Activation::None,
            Activation::Relu,
            Activation::Relu6,
            Activation::LeakyRelu(0.1),
            Activation::Gelu,
            Activation::Sigmoid,
        ] {
            for algo in [ConvAlgo::Auto, ConvAlgo::Im2col, ConvAlgo::Winograd] {
                let want = conv2d_forward_with_algo(&g, &x, &w, Some(&b), act, algo).unwrap();
                let mut got = vec![f32::NAN; g.output_len()];
                conv2d_forward_into(&g, &x, &w, Some(&b), act, algo, &mut got).unwrap();
                assert_eq!(
                    got, want,
                    "{name} {act:?} {algo:?}: into differs from allocating"
                );
                // Run again into the now-dirty buffer: the result must not depend on it.
                conv2d_forward_into(&g, &x, &w, Some(&b), act, algo, &mut got).unwrap();
                assert_eq!(got, want, "{name} {act:?} {algo:?}: second call differs");
            }
            let mut r = conv2d_forward_ref(&g, &x, &w, Some(&b));
            match act {
                Activation::None => {}
                Activation::Relu => Activation::Relu.apply(&mut r),
                Activation::Relu6 => relu6(&mut r),
                // The other activations in the epilogue are each value's function.
                other => r.iter_mut().for_each(|v| *v = other.of(*v)),
            }
            let mut got = vec![f32::NAN; g.output_len()];
            conv2d_forward_into(&g, &x, &w, Some(&b), act, ConvAlgo::Auto, &mut got).unwrap();
            for (i, (a, e)) in got.iter().zip(&r).enumerate() {
                assert!(
                    (a - e).abs() <= 1e-4 * (1.0 + e.abs()),
                    "{name} {act:?}: element {i}: {a} vs reference {e}"
                );
            }
        }
    }
}

#[test]
fn forward_into_rejects_a_wrong_output_length() {
    let g = geo(8, 8, 6, 6, 3, 1, 1, 8);
    let (x, w) = (vec![0.0f32; g.input_len()], vec![0.0f32; g.weight_len()]);
    let mut y = vec![0.0f32; g.output_len() - 1];
    let e = conv2d_forward_into(&g, &x, &w, None, Activation::None, ConvAlgo::Auto, &mut y)
        .unwrap_err()
        .to_string();
    assert!(e.contains("y has"), "{e}");
}

#[test]
fn direct_pointwise_matches_reference() {
    use fathom_tensor::kernels::pointwise::pointwise_forward_into;
    let mut rng = Rng::seed(9);
    // Channel counts around the 4-row register tile, pixel counts around the 16/64-pixel tiles
    // and the 1024-pixel cache tile.
    for (n, c_in, c_out, h, w) in [
        (1, 3, 1, 5, 7),
        (2, 32, 64, 9, 13),
        (1, 17, 6, 40, 41),
        (2, 64, 33, 16, 16),
        (1, 5, 9, 37, 31),
    ] {
        let g = geo(c_in, c_out, h, w, 1, 1, 0, 1);
        let g = Conv2dGeometry { n, ..g };
        let x = rand(g.input_len(), &mut rng);
        let wt = rand(g.weight_len(), &mut rng);
        let b = rand(c_out, &mut rng);
        for act in [Activation::None, Activation::Relu, Activation::Relu6] {
            let mut r = conv2d_forward_ref(&g, &x, &wt, Some(&b));
            act.apply(&mut r);
            let mut got = vec![f32::NAN; g.output_len()];
            pointwise_forward_into(n, c_in, c_out, h * w, &x, &wt, Some(&b), act, &mut got)
                .unwrap();
            for (i, (a, e)) in got.iter().zip(&r).enumerate() {
                assert!(
                    (a - e).abs() <= 1e-5 * (1.0 + e.abs()),
                    "{n}x{c_in}->{c_out} {h}x{w} {act:?}: element {i}: {a} vs reference {e}"
                );
            }
        }
        let mut got = vec![f32::NAN; g.output_len()];
        pointwise_forward_into(
            n,
            c_in,
            c_out,
            h * w,
            &x,
            &wt,
            None,
            Activation::None,
            &mut got,
        )
        .unwrap();
        let r = conv2d_forward_ref(&g, &x, &wt, None);
        assert!(got
            .iter()
            .zip(&r)
            .all(|(a, e)| (a - e).abs() <= 1e-5 * (1.0 + e.abs())));
    }
    let mut y = vec![0.0f32; 3];
    let e = pointwise_forward_into(
        1,
        2,
        3,
        2,
        &[0.0; 4],
        &[0.0; 6],
        None,
        Activation::None,
        &mut y,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("y has 3 elements, expected 6"), "{e}");
}
