//! Interpolation and pixel-shuffle kernels: fast == per-element reference, adjoint backward checks,
//! hand-computed PyTorch index cases and error messages.

use fathom_tensor::kernels::interp::*;
use fathom_tensor::kernels::interp_reference::*;
use fathom_tensor::kernels::pixel_shuffle::*;
use fathom_tensor::{Float, Rng};
use fathom_testkit::{assert_close, config};
use proptest::prelude::*;

fn data<T: Float>(len: usize, seed: u64) -> Vec<T> {
    Rng::seed(seed).uniform_vec(len, -2.0, 2.0)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// A geometry given either by output size or by scale factors (the two PyTorch call forms).
fn geometry() -> impl Strategy<Value = (InterpGeometry, u64)> {
    (
        (1usize..=2, 1usize..=3, 1usize..=13, 1usize..=13),
        (1usize..=27, 1usize..=27),
        prop_oneof![Just(None), (0.3f64..3.2, 0.3f64..3.2).prop_map(Some)],
        any::<u64>(),
    )
        .prop_filter_map(
            "output size ≥ 1",
            |((n, c, h, w), (oh, ow), scale, seed)| {
                let g = match scale {
                    None => InterpGeometry::with_size(n, c, h, w, oh, ow),
                    Some((sh, sw)) => InterpGeometry::with_scale(n, c, h, w, sh, sw).ok()?,
                };
                Some((g, seed))
            },
        )
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn nearest_matches_reference_and_adjoint((g, seed) in geometry()) {
        let x: Vec<f64> = data(g.input_len(), seed);
        let y = upsample_nearest2d_forward(&g, &x).unwrap();
        prop_assert_eq!(&y, &upsample_nearest2d_forward_ref(&g, &x));
        let xf: Vec<f32> = data(g.input_len(), seed);
        prop_assert_eq!(upsample_nearest2d_forward(&g, &xf).unwrap(), upsample_nearest2d_forward_ref(&g, &xf));
        let dy: Vec<f64> = data(g.output_len(), seed ^ 1);
        let lhs = dot(&y, &dy);
        let rhs = dot(&x, &upsample_nearest2d_backward(&g, &dy).unwrap());
        prop_assert!((lhs - rhs).abs() <= 1e-12 * (1.0 + lhs.abs()), "{} vs {}", lhs, rhs);
    }

    #[test]
    fn nearest_integer_upscales_match_reference(
        (n, c, h, w) in (1usize..=2, 1usize..=3, 1usize..=9, 1usize..=9),
        (fh, fw) in (1usize..=4, 1usize..=4),
        by_scale in any::<bool>(),
        seed in any::<u64>(),
    ) {
        // The whole-row copies and the per-column runs of an integer upscale (the ×2 of the
        // decoders), given as an output size or as a scale factor.
        let g = if by_scale {
            InterpGeometry::with_scale(n, c, h, w, fh as f64, fw as f64).unwrap()
        } else {
            InterpGeometry::with_size(n, c, h, w, h * fh, w * fw)
        };
        let x: Vec<f32> = data(g.input_len(), seed);
        prop_assert_eq!(upsample_nearest2d_forward(&g, &x).unwrap(), upsample_nearest2d_forward_ref(&g, &x));
        // The backward against a plain scatter in output order (the kernel's order, so equal bits).
        let dy: Vec<f32> = data(g.output_len(), seed ^ 1);
        let rows = nearest_row(g.h, g.out_h, g.scale_h);
        let cols = nearest_row(g.w, g.out_w, g.scale_w);
        let mut want = vec![0f32; g.input_len()];
        for p in 0..g.n * g.c {
            for (oh, &ih) in rows.iter().enumerate() {
                for (ow, &iw) in cols.iter().enumerate() {
                    want[(p * g.h + ih) * g.w + iw] += dy[(p * g.out_h + oh) * g.out_w + ow];
                }
            }
        }
        prop_assert_eq!(upsample_nearest2d_backward(&g, &dy).unwrap(), want);
    }

    #[test]
    fn bilinear_matches_reference_and_adjoint((g, seed) in geometry(), align in any::<bool>()) {
        let x: Vec<f64> = data(g.input_len(), seed);
        let y = upsample_bilinear2d_forward(&g, &x, align).unwrap();
        assert_close(&y, &upsample_bilinear2d_forward_ref(&g, &x, align), 1e-12, 1e-12, "bilinear f64");
        let xf: Vec<f32> = data(g.input_len(), seed);
        let yf = upsample_bilinear2d_forward(&g, &xf, align).unwrap();
        assert_close(&yf, &upsample_bilinear2d_forward_ref(&g, &xf, align), 1e-5, 1e-6, "bilinear f32");
        let dy: Vec<f64> = data(g.output_len(), seed ^ 2);
        let lhs = dot(&y, &dy);
        let rhs = dot(&x, &upsample_bilinear2d_backward(&g, &dy, align).unwrap());
        prop_assert!((lhs - rhs).abs() <= 1e-12 * (1.0 + lhs.abs()), "{} vs {}", lhs, rhs);
        // Interpolation weights sum to one: constants are preserved.
        let ones = vec![1.0f64; g.input_len()];
        let yc = upsample_bilinear2d_forward(&g, &ones, align).unwrap();
        prop_assert!(yc.iter().all(|&v| (v - 1.0).abs() < 1e-12));
    }

    #[test]
    fn pixel_shuffle_round_trips_and_is_adjoint(
        (n, k, h, w, r) in (1usize..=2, 1usize..=3, 1usize..=7, 1usize..=7, 1usize..=3),
        seed in any::<u64>(),
    ) {
        let c = k * r * r;
        let x: Vec<f64> = data(n * c * h * w, seed);
        let y = pixel_shuffle(&PixelShuffleGeometry::new(n, c, h, w, r), &x).unwrap();
        // The defining rule, element by element.
        let (oh, ow) = (h * r, w * r);
        for ni in 0..n {
            for kc in 0..k {
                for i in 0..oh {
                    for j in 0..ow {
                        let src = ((ni * c + kc * r * r + (i % r) * r + j % r) * h + i / r) * w + j / r;
                        prop_assert_eq!(y[((ni * k + kc) * oh + i) * ow + j], x[src]);
                    }
                }
            }
        }
        prop_assert_eq!(&pixel_unshuffle(&PixelShuffleGeometry::new(n, k, oh, ow, r), &y).unwrap(), &x);
        let dy: Vec<f64> = data(y.len(), seed ^ 3);
        let dx = pixel_shuffle_backward(&PixelShuffleGeometry::new(n, c, h, w, r), &dy).unwrap();
        prop_assert!((dot(&y, &dy) - dot(&x, &dx)).abs() < 1e-12 * (1.0 + dot(&y, &dy).abs()));
        // Unshuffle's backward is shuffle, again an adjoint pair.
        let z = pixel_unshuffle(&PixelShuffleGeometry::new(n, c, h, w, 1), &x).unwrap();
        prop_assert_eq!(&z, &x);
        let u: Vec<f64> = data(n * k * oh * ow, seed ^ 4);
        let uy = pixel_unshuffle(&PixelShuffleGeometry::new(n, k, oh, ow, r), &u).unwrap();
        let du: Vec<f64> = data(uy.len(), seed ^ 5);
        let dub = pixel_unshuffle_backward(&PixelShuffleGeometry::new(n, k, oh, ow, r), &du).unwrap();
        prop_assert!((dot(&uy, &du) - dot(&u, &dub)).abs() < 1e-12 * (1.0 + dot(&uy, &du).abs()));
    }
}

fn nearest_row(input: usize, output: usize, scale: Option<f64>) -> Vec<usize> {
    (0..output)
        .map(|d| nearest_source_index(d, input, output, scale))
        .collect()
}

#[test]
fn nearest_indices_pytorch_cases() {
    // size 5 → 3: scale 5/3 in f32: floor(0), floor(1.67), floor(3.33).
    assert_eq!(nearest_row(5, 3, None), vec![0, 1, 3]);
    // size 3 → 5: scale 0.6.
    assert_eq!(nearest_row(3, 5, None), vec![0, 0, 1, 1, 2]);
    // Exactly ×2: dst >> 1.
    assert_eq!(nearest_row(4, 8, None), vec![0, 0, 1, 1, 2, 2, 3, 3]);
    // Same size: identity.
    assert_eq!(nearest_row(3, 3, Some(1.0)), vec![0, 1, 2]);
    // scale_factor 1.15 on 10 → 11 outputs: with the scale factor the coordinates use 1/1.15, with
    // the size they use 10/11, and the last two indices differ.
    assert_eq!(output_size_from_scale(10, 1.15), 11);
    assert_eq!(
        nearest_row(10, 11, Some(1.15)),
        vec![0, 0, 1, 2, 3, 4, 5, 6, 6, 7, 8]
    );
    assert_eq!(
        nearest_row(10, 11, None),
        vec![0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
    );
    // Forward through the kernel: 1×1×1×5 → 1×1×1×3.
    let g = InterpGeometry::with_size(1, 1, 1, 5, 1, 3);
    let y = upsample_nearest2d_forward(&g, &[10.0f32, 11.0, 12.0, 13.0, 14.0]).unwrap();
    assert_eq!(y, vec![10.0, 11.0, 13.0]);
    // Backward: 3 → 5 scatters two gradients onto inputs 0 and 1.
    let g = InterpGeometry::with_size(1, 1, 1, 3, 1, 5);
    let dx = upsample_nearest2d_backward(&g, &[1.0f64, 2.0, 3.0, 4.0, 5.0]).unwrap();
    assert_eq!(dx, vec![3.0, 7.0, 5.0]);
}

#[test]
fn bilinear_pytorch_cases() {
    let x = [0.0f64, 1.0, 2.0];
    // ×2, align_corners=False: [0, .25, .75, 1.25, 1.75, 2].
    let g = InterpGeometry::with_scale(1, 1, 1, 3, 1.0, 2.0).unwrap();
    assert_eq!((g.out_h, g.out_w), (1, 6));
    let y = upsample_bilinear2d_forward(&g, &x, false).unwrap();
    assert_close(
        &y,
        &[0.0, 0.25, 0.75, 1.25, 1.75, 2.0],
        0.0,
        1e-15,
        "bilinear x2",
    );
    // 3 → 5, align_corners=True: [0, .5, 1, 1.5, 2].
    let g = InterpGeometry::with_size(1, 1, 1, 3, 1, 5);
    let y = upsample_bilinear2d_forward(&g, &x, true).unwrap();
    assert_close(
        &y,
        &[0.0, 0.5, 1.0, 1.5, 2.0],
        0.0,
        1e-15,
        "bilinear align 3→5",
    );
    // 1-pixel output: align_corners=True takes in[0]; False samples src = 4·0.5 - 0.5 = 1.5.
    let x4 = [0.0f64, 1.0, 2.0, 3.0];
    let g = InterpGeometry::with_size(1, 1, 1, 4, 1, 1);
    assert_eq!(
        upsample_bilinear2d_forward(&g, &x4, true).unwrap(),
        vec![0.0]
    );
    assert_eq!(
        upsample_bilinear2d_forward(&g, &x4, false).unwrap(),
        vec![1.5]
    );
    // 2-D: 2×2 → 3×3 align_corners=True gives the midpoints.
    let g = InterpGeometry::with_size(1, 1, 2, 2, 3, 3);
    let y = upsample_bilinear2d_forward(&g, &[0.0f64, 1.0, 2.0, 3.0], true).unwrap();
    assert_close(
        &y,
        &[0.0, 0.5, 1.0, 1.0, 1.5, 2.0, 2.0, 2.5, 3.0],
        0.0,
        1e-15,
        "bilinear 2x2→3x3",
    );
    // Tap table: ×2 align_corners=False at the right border clamps i1 to the last pixel.
    let t = linear_tap::<f32>(5, 3, 6, false, Some(2.0));
    assert_eq!((t.i0, t.i1, t.l0, t.l1), (2, 2, 0.75, 0.25));
}

#[test]
fn interp_and_shuffle_errors() {
    let g = InterpGeometry::with_size(1, 1, 2, 2, 4, 4);
    let e = upsample_bilinear2d_forward(&g, &[0.0f32; 3], false)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("upsample_bilinear2d") && e.contains("input") && e.contains('4'),
        "{e}"
    );
    let e = upsample_nearest2d_backward(&g, &[0.0f32; 4])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("upsample_nearest2d_backward") && e.contains("grad_output"),
        "{e}"
    );
    let bad = InterpGeometry::with_size(1, 1, 2, 2, 0, 4);
    let e = upsample_nearest2d_forward(&bad, &[0.0f32; 4])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("upsample_nearest2d") && e.contains("output size"),
        "{e}"
    );
    let e = InterpGeometry::with_scale(1, 1, 2, 2, -1.0, 2.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("scale_factor"), "{e}");
    let e = InterpGeometry::with_scale(1, 1, 2, 2, 0.4, 2.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("output size"), "{e}");
    let e = pixel_shuffle(&PixelShuffleGeometry::new(1, 3, 2, 2, 2), &[0.0f32; 12])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("pixel_shuffle") && e.contains("divisible"),
        "{e}"
    );
    let e = pixel_shuffle(&PixelShuffleGeometry::new(1, 4, 2, 2, 2), &[0.0f32; 15])
        .unwrap_err()
        .to_string();
    assert!(e.contains("pixel_shuffle") && e.contains("16"), "{e}");
    let e = pixel_unshuffle(&PixelShuffleGeometry::new(1, 1, 2, 3, 2), &[0.0f32; 6])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("pixel_unshuffle") && e.contains("divisible"),
        "{e}"
    );
    let e = pixel_shuffle(&PixelShuffleGeometry::new(1, 1, 2, 2, 0), &[0.0f32; 4])
        .unwrap_err()
        .to_string();
    assert!(e.contains("upscale_factor"), "{e}");
}

#[test]
fn bilinear_x2_decoder_shape_runs_fast() {
    // 8×64×56×56 → ×2, align_corners=False. Loose bound only: test machines are shared.
    let g = InterpGeometry::with_scale(8, 64, 56, 56, 2.0, 2.0).unwrap();
    let x: Vec<f32> = data(g.input_len(), 3);
    let t = std::time::Instant::now();
    let y = upsample_bilinear2d_forward(&g, &x, false).unwrap();
    let dt = t.elapsed();
    assert_eq!(y.len(), 8 * 64 * 112 * 112);
    eprintln!("bilinear x2 8x64x56x56: {dt:?}");
    assert!(dt.as_secs_f64() < 2.0, "bilinear took {dt:?}");
}
