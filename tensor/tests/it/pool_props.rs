//! Pooling kernels: fast == reference over random geometries, adjoint / scatter / finite-difference
//! checks of the backward kernels, hand-computed PyTorch cases and error messages.

use fathom_tensor::kernels::pool::*;
use fathom_tensor::kernels::pool_reference::*;
use fathom_tensor::{Error, Float, Rng};
use fathom_testkit::{assert_close, config};
use proptest::prelude::*;

#[derive(Clone, Debug)]
struct Case {
    g: Pool2dGeometry,
    seed: u64,
}

fn geometry(max_dilation: usize) -> impl Strategy<Value = Case> {
    (
        (1usize..=2, 1usize..=3, 1usize..=13, 1usize..=13),
        (1usize..=4, 1usize..=4, 1usize..=3, 1usize..=3),
        (
            0usize..=2,
            0usize..=2,
            1usize..=max_dilation,
            1usize..=max_dilation,
        ),
        any::<bool>(),
        any::<u64>(),
    )
        .prop_map(
            |((n, c, h, w), (kh, kw, sh, sw), (ph, pw, dh, dw), ceil_mode, seed)| Case {
                g: Pool2dGeometry {
                    n,
                    c,
                    h,
                    w,
                    kh,
                    kw,
                    stride: (sh, sw),
                    padding: [
                        ph.min(kh / 2),
                        ph.min(kh / 2),
                        pw.min(kw / 2),
                        pw.min(kw / 2),
                    ],
                    dilation: (dh, dw),
                    ceil_mode,
                },
                seed,
            },
        )
        .prop_filter("valid geometry", |c| c.g.validate().is_ok())
}

fn data<T: Float>(len: usize, seed: u64) -> Vec<T> {
    Rng::seed(seed).uniform_vec(len, -2.0, 2.0)
}

/// Distinct values (a shuffled ramp, 0.05 apart) so that no window has a tie.
fn distinct(len: usize, seed: u64) -> Vec<f64> {
    let mut rng = Rng::seed(seed);
    let mut v: Vec<f64> = (0..len).map(|i| i as f64 * 0.05 - 1.0).collect();
    for i in (1..len).rev() {
        let j = rng.below(i as u64 + 1) as usize;
        v.swap(i, j);
    }
    v
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `<dy, y>` over the finite outputs (windows without an in-bounds tap give ±inf, a constant).
fn finite_dot(dy: &[f64], y: &[f64]) -> f64 {
    dy.iter()
        .zip(y)
        .filter(|(_, v)| v.is_finite())
        .map(|(d, v)| d * v)
        .sum()
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn max_pool_matches_reference(case in geometry(2)) {
        let g = case.g;
        let x: Vec<f64> = data(g.input_len(), case.seed);
        let (y, i) = max_pool2d_forward(&g, &x).unwrap();
        let (yr, ir) = max_pool2d_forward_ref(&g, &x);
        prop_assert_eq!(&y, &yr);
        prop_assert_eq!(&i, &ir);
        let xf: Vec<f32> = data(g.input_len(), case.seed);
        let (yf, ifa) = max_pool2d_forward(&g, &xf).unwrap();
        let (yfr, ifr) = max_pool2d_forward_ref(&g, &xf);
        prop_assert_eq!(&yf, &yfr);
        prop_assert_eq!(&ifa, &ifr);
        // Every value is the input at its index (never padding).
        let hw = g.h * g.w;
        let (oh, ow) = g.out_hw();
        for (k, (&v, &id)) in y.iter().zip(&i).enumerate() {
            // -inf only for a window without any in-bounds tap (dilation), whose index PyTorch
            // reports past the plane.
            if v != f64::NEG_INFINITY {
                let plane = k / (oh * ow);
                prop_assert_eq!(v, x[plane * hw + id as usize]);
            }
        }
    }

    #[test]
    fn max_pool_with_ties_and_nans_matches_reference(case in geometry(2)) {
        let g = case.g;
        // Few distinct values (many ties), some NaNs and -inf.
        let mut rng = Rng::seed(case.seed);
        let x: Vec<f64> = (0..g.input_len())
            .map(|_| match rng.below(8) {
                0 => f64::NAN,
                1 => f64::NEG_INFINITY,
                k => (k % 3) as f64,
            })
            .collect();
        let (y, i) = max_pool2d_forward(&g, &x).unwrap();
        let (yr, ir) = max_pool2d_forward_ref(&g, &x);
        prop_assert_eq!(&i, &ir);
        for (a, b) in y.iter().zip(&yr) {
            prop_assert!(a == b || (a.is_nan() && b.is_nan()), "{} vs {}", a, b);
        }
        let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
        let (yf, ifa) = max_pool2d_forward(&g, &xf).unwrap();
        prop_assert_eq!(&ifa, &ir);
        for (a, b) in yf.iter().zip(&yr) {
            prop_assert!(*a as f64 == *b || (a.is_nan() && b.is_nan()), "{} vs {}", a, b);
        }
    }

    #[test]
    fn max_pool_backward_is_scatter_and_derivative(case in geometry(2)) {
        let g = case.g;
        let x = distinct(g.input_len(), case.seed);
        let (y, idx) = max_pool2d_forward(&g, &x).unwrap();
        let dy: Vec<f64> = data(g.output_len(), case.seed ^ 1);
        let dx = max_pool2d_backward(&g, &dy, &idx).unwrap();
        // Scatter written out independently.
        let (oh, ow) = g.out_hw();
        let hw = g.h * g.w;
        let mut want = vec![0.0; g.input_len()];
        for (k, (&d, &id)) in dy.iter().zip(&idx).enumerate() {
            // Windows without an in-bounds tap (output -inf) carry no gradient.
            if y[k] != f64::NEG_INFINITY {
                want[(k / (oh * ow)) * hw + id as usize] += d;
            }
        }
        assert_close(&dx, &want, 1e-12, 1e-12, "max_pool2d_backward scatter");
        // Central differences of L = <dy, maxpool(x)>; ties are impossible (values 0.05 apart).
        let loss = |x: &[f64]| finite_dot(&dy, &max_pool2d_forward(&g, x).unwrap().0);
        let eps = 1e-4;
        let mut xp = x.clone();
        for k in 0..x.len() {
            xp[k] = x[k] + eps;
            let lp = loss(&xp);
            xp[k] = x[k] - eps;
            let lm = loss(&xp);
            xp[k] = x[k];
            let fd = (lp - lm) / (2.0 * eps);
            prop_assert!((fd - dx[k]).abs() < 1e-8, "element {}: fd {} vs dx {}", k, fd, dx[k]);
        }
    }

    #[test]
    fn min_pool_is_window_minimum(case in geometry(2)) {
        let g = case.g;
        let x = distinct(g.input_len(), case.seed);
        let (y, idx) = min_pool2d_forward(&g, &x).unwrap();
        let (oh, ow) = g.out_hw();
        let hw = g.h * g.w;
        for (k, (&v, &id)) in y.iter().zip(&idx).enumerate() {
            let (p, i, j) = (k / (oh * ow), (k / ow) % oh, k % ow);
            let mut m = f64::INFINITY;
            for ki in 0..g.kh {
                for kj in 0..g.kw {
                    let ih = (i * g.stride.0 + ki * g.dilation.0) as i64 - g.padding[0] as i64;
                    let iw = (j * g.stride.1 + kj * g.dilation.1) as i64 - g.padding[2] as i64;
                    if ih >= 0 && iw >= 0 && (ih as usize) < g.h && (iw as usize) < g.w {
                        m = m.min(x[p * hw + ih as usize * g.w + iw as usize]);
                    }
                }
            }
            prop_assert_eq!(v, m);
            if m != f64::INFINITY {
                prop_assert_eq!(x[p * hw + id as usize], m);
            }
        }
        let dy: Vec<f64> = data(g.output_len(), case.seed ^ 2);
        let dx = min_pool2d_backward(&g, &dy, &idx).unwrap();
        let eps = 1e-4;
        let loss = |x: &[f64]| finite_dot(&dy, &min_pool2d_forward(&g, x).unwrap().0);
        let mut xp = x.clone();
        for k in 0..x.len() {
            xp[k] = x[k] + eps;
            let lp = loss(&xp);
            xp[k] = x[k] - eps;
            let lm = loss(&xp);
            xp[k] = x[k];
            prop_assert!(((lp - lm) / (2.0 * eps) - dx[k]).abs() < 1e-8);
        }
    }

    #[test]
    fn avg_pool_matches_reference(case in geometry(1), cip in any::<bool>()) {
        let g = case.g;
        let x: Vec<f64> = data(g.input_len(), case.seed);
        let y = avg_pool2d_forward(&g, &x, cip).unwrap();
        assert_close(&y, &avg_pool2d_forward_ref(&g, &x, cip), 1e-12, 1e-12, "avg_pool2d f64");
        let xf: Vec<f32> = data(g.input_len(), case.seed);
        let yf = avg_pool2d_forward(&g, &xf, cip).unwrap();
        assert_close(&yf, &avg_pool2d_forward_ref(&g, &xf, cip), 1e-5, 1e-6, "avg_pool2d f32");
    }

    #[test]
    fn avg_pool_backward_is_adjoint(case in geometry(1), cip in any::<bool>()) {
        let g = case.g;
        let x: Vec<f64> = data(g.input_len(), case.seed);
        let dy: Vec<f64> = data(g.output_len(), case.seed ^ 3);
        let lhs = dot(&avg_pool2d_forward(&g, &x, cip).unwrap(), &dy);
        let rhs = dot(&x, &avg_pool2d_backward(&g, &dy, cip).unwrap());
        prop_assert!((lhs - rhs).abs() <= 1e-12 * (1.0 + lhs.abs()), "{} vs {}", lhs, rhs);
    }

    #[test]
    fn adaptive_avg_pool_matches_reference_and_adjoint(
        (n, c, h, w) in (1usize..=2, 1usize..=3, 1usize..=13, 1usize..=13),
        (oh, ow) in (1usize..=15, 1usize..=15),
        seed in any::<u64>(),
    ) {
        let x: Vec<f64> = data(n * c * h * w, seed);
        let y = adaptive_avg_pool2d_forward(&AdaptivePool2dGeometry::new(n, c, h, w, oh, ow), &x).unwrap();
        assert_close(&y, &adaptive_avg_pool2d_forward_ref(&AdaptivePool2dGeometry::new(n, c, h, w, oh, ow), &x), 1e-12, 1e-12, "adaptive f64");
        let xf: Vec<f32> = data(n * c * h * w, seed);
        let yf = adaptive_avg_pool2d_forward(&AdaptivePool2dGeometry::new(n, c, h, w, oh, ow), &xf).unwrap();
        assert_close(&yf, &adaptive_avg_pool2d_forward_ref(&AdaptivePool2dGeometry::new(n, c, h, w, oh, ow), &xf), 1e-5, 1e-6, "adaptive f32");
        let dy: Vec<f64> = data(n * c * oh * ow, seed ^ 4);
        let lhs = dot(&y, &dy);
        let rhs = dot(&x, &adaptive_avg_pool2d_backward(&AdaptivePool2dGeometry::new(n, c, h, w, oh, ow), &dy).unwrap());
        prop_assert!((lhs - rhs).abs() <= 1e-12 * (1.0 + lhs.abs()), "{} vs {}", lhs, rhs);
    }

    #[test]
    fn global_avg_pool_is_adaptive_1x1(
        (n, c, h, w) in (1usize..=2, 1usize..=3, 1usize..=13, 1usize..=13),
        seed in any::<u64>(),
    ) {
        let x: Vec<f64> = data(n * c * h * w, seed);
        let y = global_avg_pool2d_forward(&AdaptivePool2dGeometry::global(n, c, h, w), &x).unwrap();
        assert_close(&y, &adaptive_avg_pool2d_forward_ref(&AdaptivePool2dGeometry::new(n, c, h, w, 1, 1), &x), 1e-12, 1e-12, "global f64");
        let dy: Vec<f64> = data(n * c, seed ^ 5);
        let dx = global_avg_pool2d_backward(&AdaptivePool2dGeometry::global(n, c, h, w), &dy).unwrap();
        let want = adaptive_avg_pool2d_backward(&AdaptivePool2dGeometry::new(n, c, h, w, 1, 1), &dy).unwrap();
        assert_close(&dx, &want, 1e-12, 1e-15, "global backward");
        let lhs = dot(&y, &dy);
        prop_assert!((lhs - dot(&x, &dx)).abs() <= 1e-12 * (1.0 + lhs.abs()));
    }
}

fn geom(h: usize, w: usize, k: usize, s: usize, p: usize, ceil_mode: bool) -> Pool2dGeometry {
    Pool2dGeometry {
        stride: (s, s),
        padding: [p, p, p, p],
        ceil_mode,
        ..Pool2dGeometry::new(1, 1, h, w, k, k)
    }
}

#[test]
fn ceil_mode_output_sizes() {
    // H=5, k=2, s=2: floor 2, ceil 3.
    assert_eq!(geom(5, 5, 2, 2, 0, false).out_hw(), (2, 2));
    assert_eq!(geom(5, 5, 2, 2, 0, true).out_hw(), (3, 3));
    // H=5, k=2, s=2, p=1, ceil: (5+2-1-1+1)/2+1 = 4, but the 4th window would start at
    // (4-1)·2 = 6 >= H + p = 6 (entirely in the right padding), so it is dropped: 3 (floor: 3 too).
    assert_eq!(pooling_output_size(5, 2, 2, 1, 1, true), 3);
    assert_eq!(pooling_output_size(5, 2, 2, 1, 1, false), 3);
    // H=6, k=3, s=2, p=1: floor 3, ceil 4 (the last window starts at 5 < H + p = 7, kept).
    assert_eq!(pooling_output_size(6, 3, 2, 1, 1, false), 3);
    assert_eq!(pooling_output_size(6, 3, 2, 1, 1, true), 4);
    // H=112, k=3, s=2, p=1 (ResNet stem): 56 either way.
    assert_eq!(pooling_output_size(112, 3, 2, 1, 1, false), 56);
    // ceil_mode: (112 + 2 - 2 - 1 + 1) / 2 + 1 = 57, and the 57th window starts at 112 - 1 = 111,
    // inside the input, so it stays.
    assert_eq!(pooling_output_size(112, 3, 2, 1, 1, true), 57);
    // Dilation: H=7, k=3, d=2, s=1: 7 - 4 - 1 + 1 = 3.
    assert_eq!(pooling_output_size(7, 3, 1, 0, 2, false), 3);
    // Kernel larger than the padded input: non-positive (rejected by validate).
    assert!(pooling_output_size(2, 4, 1, 0, 1, false) <= 0);
}

#[test]
fn avg_pool_divisors_at_borders() {
    // ones(1,1,4,4), k=3, s=2, p=1, ceil_mode: output 3×3.
    let g = geom(4, 4, 3, 2, 1, true);
    assert_eq!(g.out_hw(), (3, 3));
    let x = vec![1.0f64; 16];
    let y = avg_pool2d_forward(&g, &x, true).unwrap();
    // (0,0): rows [-1,2) → pool 3, clamped 2; divisor 9, sum 4.
    assert!((y[0] - 4.0 / 9.0).abs() < 1e-15, "{}", y[0]);
    // (0,2): rows pool 3 clamp 2, cols [3,5) pool 2 clamp 1 → sum 2 / 6.
    assert!((y[2] - 2.0 / 6.0).abs() < 1e-15, "{}", y[2]);
    // (2,2): rows and cols [3,5) pool 2 clamp 1 → 1 / 4.
    assert!((y[8] - 0.25).abs() < 1e-15, "{}", y[8]);
    // (1,1): fully inside → 1.
    assert!((y[4] - 1.0).abs() < 1e-15);
    // count_include_pad = false: all ones.
    let y = avg_pool2d_forward(&g, &x, false).unwrap();
    assert!(y.iter().all(|&v| (v - 1.0).abs() < 1e-15), "{y:?}");
    // No padding, ceil_mode window overhanging the input: ones(4,4), k=3, s=2 → the overhang
    // past H + p is not counted even with count_include_pad (pool size 2·2 = 4, sum 4 → 1).
    let g = geom(4, 4, 3, 2, 0, true);
    assert_eq!(g.out_hw(), (2, 2));
    let y = avg_pool2d_forward(&g, &x, true).unwrap();
    assert!(y.iter().all(|&v| (v - 1.0).abs() < 1e-15), "{y:?}");
    // 3×3 ramp, k=3, s=1, p=1, include pad: corner (0,0) = (0+1+3+4)/9.
    let g = geom(3, 3, 3, 1, 1, false);
    let x: Vec<f64> = (0..9).map(|v| v as f64).collect();
    let y = avg_pool2d_forward(&g, &x, true).unwrap();
    assert!((y[0] - 8.0 / 9.0).abs() < 1e-15);
    let y = avg_pool2d_forward(&g, &x, false).unwrap();
    assert!((y[0] - 2.0).abs() < 1e-15);
    assert!((y[1] - (0.0 + 1.0 + 2.0 + 3.0 + 4.0 + 5.0) / 6.0).abs() < 1e-15);
}

#[test]
fn max_pool_padding_ties_and_nan() {
    // All-negative input with padding: padding is never the max.
    let g = geom(3, 3, 3, 1, 1, false);
    let x = vec![-5.0f32; 9];
    let (y, i) = max_pool2d_forward(&g, &x).unwrap();
    assert!(y.iter().all(|&v| v == -5.0));
    // Ties: first maximum in row-major scan order.
    assert_eq!(i[0], 0);
    assert_eq!(i[4], 0);
    assert_eq!(i[8], 4);
    // NaN propagates; the index is the last NaN in scan order.
    let mut x = vec![0.0f64; 9];
    x[1] = f64::NAN;
    x[3] = f64::NAN;
    x[8] = 7.0;
    let (y, i) = max_pool2d_forward(&geom(3, 3, 3, 3, 0, false), &x).unwrap();
    assert!(y[0].is_nan());
    assert_eq!(i[0], 3);
    // A window of -inf reports its first in-bounds position.
    let x = vec![f64::NEG_INFINITY; 4];
    let (y, i) = max_pool2d_forward(&geom(2, 2, 2, 1, 1, false), &x).unwrap();
    assert_eq!(y.len(), 9);
    assert!(y.iter().all(|&v| v == f64::NEG_INFINITY));
    assert_eq!(i, vec![0, 0, 1, 0, 0, 1, 2, 2, 3]);
}

#[test]
fn max_pool_window_without_in_bounds_taps() {
    // w = 1, kw = 2, pw = 1, dw = 2: the one window per row has taps at -1 and 1, both outside.
    // PyTorch returns -inf with the index of the first tap advanced past the padding (row·w + 1),
    // which for rows above the last aliases a real element; the backward drops these gradients.
    let g = Pool2dGeometry {
        padding: [0, 0, 1, 1],
        dilation: (1, 2),
        stride: (1, 1),
        ..Pool2dGeometry::new(1, 1, 3, 1, 1, 2)
    };
    assert_eq!(g.out_hw(), (3, 1));
    let (y, i) = max_pool2d_forward(&g, &[1.0f64, 2.0, 3.0]).unwrap();
    assert_eq!(y, vec![f64::NEG_INFINITY; 3]);
    assert_eq!(i, vec![1, 2, 3]);
    assert_eq!(
        max_pool2d_backward(&g, &[1.0, 1.0, 1.0], &i).unwrap(),
        vec![0.0; 3]
    );
}

fn msg(e: Error) -> String {
    e.to_string()
}

#[test]
fn errors_name_op_and_parameter() {
    let g = geom(5, 5, 3, 1, 1, false);
    let e = msg(max_pool2d_forward(&g, &[0.0f32; 24]).unwrap_err());
    assert!(
        e.contains("max_pool2d") && e.contains("input") && e.contains("25"),
        "{e}"
    );
    let e = msg(max_pool2d_forward(&geom(5, 5, 3, 1, 2, false), &[0.0f32; 25]).unwrap_err());
    assert!(e.contains("max_pool2d") && e.contains("padding"), "{e}");
    let e = msg(max_pool2d_forward(&geom(5, 5, 3, 0, 0, false), &[0.0f32; 25]).unwrap_err());
    assert!(e.contains("stride"), "{e}");
    let e = msg(max_pool2d_forward(&geom(5, 5, 0, 1, 0, false), &[0.0f32; 25]).unwrap_err());
    assert!(e.contains("kernel_size"), "{e}");
    let e = msg(max_pool2d_forward(&geom(2, 2, 4, 1, 0, false), &[0.0f32; 4]).unwrap_err());
    assert!(e.contains("output size is too small"), "{e}");
    let gd = Pool2dGeometry {
        dilation: (2, 1),
        ..geom(5, 5, 3, 1, 1, false)
    };
    let e = msg(avg_pool2d_forward(&gd, &[0.0f32; 25], true).unwrap_err());
    assert!(e.contains("avg_pool2d") && e.contains("dilation"), "{e}");
    let e = msg(avg_pool2d_backward(&g, &[0.0f32; 3], true).unwrap_err());
    assert!(
        e.contains("avg_pool2d_backward") && e.contains("grad_output"),
        "{e}"
    );
    let e = msg(max_pool2d_backward(&g, &[0.0f32; 25], &[99u32; 25]).unwrap_err());
    assert!(e.contains("max_pool2d_backward") && e.contains("99"), "{e}");
    let e = msg(max_pool2d_backward(&g, &[0.0f32; 25], &[0u32; 2]).unwrap_err());
    assert!(e.contains("indices"), "{e}");
    let e = msg(adaptive_avg_pool2d_forward(
        &AdaptivePool2dGeometry::new(1, 1, 5, 5, 0, 2),
        &[0.0f32; 25],
    )
    .unwrap_err());
    assert!(
        e.contains("adaptive_avg_pool2d") && e.contains("output_size"),
        "{e}"
    );
    let e = msg(global_avg_pool2d_forward(
        &AdaptivePool2dGeometry::global(1, 1, 5, 5),
        &[0.0f32; 24],
    )
    .unwrap_err());
    assert!(
        e.contains("global_avg_pool2d") && e.contains("input"),
        "{e}"
    );
}

#[test]
fn max_pool_resnet_stem_shape_runs_fast() {
    // 8×64×112×112, k3 s2 p1 (PyTorch: ~5–10 ms). Only a loose bound here: test machines are shared.
    let g = Pool2dGeometry {
        stride: (2, 2),
        padding: [1, 1, 1, 1],
        ..Pool2dGeometry::new(8, 64, 112, 112, 3, 3)
    };
    let x: Vec<f32> = data(g.input_len(), 9);
    let t = std::time::Instant::now();
    let (y, _) = max_pool2d_forward(&g, &x).unwrap();
    let dt = t.elapsed();
    assert_eq!(y.len(), 8 * 64 * 56 * 56);
    eprintln!("max_pool2d 8x64x112x112 k3s2p1: {dt:?}");
    assert!(dt.as_secs_f64() < 2.0, "max_pool2d took {dt:?}");
}

#[test]
fn empty_batch_gives_empty_outputs() {
    let g = Pool2dGeometry {
        stride: (2, 2),
        padding: [1, 1, 1, 1],
        ..Pool2dGeometry::new(0, 3, 5, 5, 3, 3)
    };
    let (y, i) = max_pool2d_forward::<f32>(&g, &[]).unwrap();
    assert!(y.is_empty() && i.is_empty());
    assert!(max_pool2d_backward::<f32>(&g, &[], &[]).unwrap().is_empty());
    assert!(avg_pool2d_forward::<f32>(&g, &[], false)
        .unwrap()
        .is_empty());
    assert!(avg_pool2d_backward::<f32>(&g, &[], true)
        .unwrap()
        .is_empty());
    assert!(adaptive_avg_pool2d_forward::<f32>(
        &AdaptivePool2dGeometry::new(0, 3, 5, 5, 2, 2),
        &[]
    )
    .unwrap()
    .is_empty());
    assert!(
        global_avg_pool2d_forward::<f32>(&AdaptivePool2dGeometry::global(2, 0, 5, 5), &[])
            .unwrap()
            .is_empty()
    );
}

#[test]
fn one_padding_type_and_pooling_and_transposed_conv_refuse_uneven_sides() {
    use fathom_tensor::kernels::conv::ConvTranspose2dGeometry;
    let mut g = Pool2dGeometry::new(1, 1, 6, 6, 3, 3);
    g.padding = [1, 0, 1, 1];
    let e = max_pool2d_forward(&g, &[0.0f32; 36])
        .unwrap_err()
        .to_string();
    assert!(e.contains("[1, 0, 1, 1]"), "{e}");
    g.padding = [1, 1, 0, 0];
    assert!(max_pool2d_forward(&g, &[0.0f32; 36]).is_ok());
    let t = ConvTranspose2dGeometry {
        n: 1,
        c_in: 1,
        h: 4,
        w: 4,
        c_out: 1,
        kh: 3,
        kw: 3,
        stride: (2, 2),
        padding: [1, 1, 0, 1],
        output_padding: (0, 0),
        dilation: (1, 1),
        groups: 1,
    };
    let e = t.validate().unwrap_err().to_string();
    assert!(e.contains("[1, 1, 0, 1]"), "{e}");
}
