//! The colorization fill against a plain dense re-implementation of the NYU toolbox's system
//! (written from `fill_depth_colorization.m`'s loops, column-major as the original, solved by
//! Gaussian elimination), and its behaviour: constants stay constant, holes fill from their own
//! region across a grey-level edge, and bad input is a clear error.

use fathom_data::fill::{fill_depth_colorization, FillOptions};
use fathom_tensor::{Rng, Tensor};
use proptest::prelude::*;

/// The toolbox's matrix `A + G` and right-hand side, dense, from its loops as written (1-based
/// MATLAB indices become 0-based; the pixel order is column-major, `p = j·H + i`).
pub(crate) fn toolbox_system(
    gray: &[f64],
    known: &[bool],
    depth: &[f64],
    h: usize,
    w: usize,
    alpha: f64,
) -> (Vec<Vec<f64>>, Vec<f64>) {
    let n = h * w;
    let idx = |i: usize, j: usize| j * h + i; // column-major
    let at = |i: usize, j: usize| gray[i * w + j]; // our row-major grey image
    let mut a = vec![vec![0.0; n]; n];
    let mut b = vec![0.0; n];
    for j in 0..w {
        for i in 0..h {
            let p = idx(i, j);
            let mut cols = vec![];
            let mut gvals = vec![];
            for ii in i.saturating_sub(1)..=(i + 1).min(h - 1) {
                for jj in j.saturating_sub(1)..=(j + 1).min(w - 1) {
                    if ii == i && jj == j {
                        continue;
                    }
                    cols.push(idx(ii, jj));
                    gvals.push(at(ii, jj));
                }
            }
            let cur = at(i, j);
            let mut all = gvals.clone();
            all.push(cur);
            let mean = all.iter().sum::<f64>() / all.len() as f64;
            let c_var = all.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / all.len() as f64;
            let mut csig = c_var * 0.6;
            let mgv = gvals
                .iter()
                .map(|v| (v - cur) * (v - cur))
                .fold(f64::INFINITY, f64::min);
            if csig < -mgv / 0.01f64.ln() {
                csig = -mgv / 0.01f64.ln();
            }
            if csig < 0.000002 {
                csig = 0.000002;
            }
            let e: Vec<f64> = gvals
                .iter()
                .map(|v| (-(v - cur) * (v - cur) / csig).exp())
                .collect();
            let s: f64 = e.iter().sum();
            for (c, v) in cols.iter().zip(&e) {
                a[p][*c] -= v / s;
            }
            a[p][p] += 1.0;
            let r = i * w + j;
            if known[r] {
                a[p][p] += alpha;
                b[p] = alpha * depth[r];
            }
        }
    }
    (a, b)
}

/// Gaussian elimination with partial pivoting.
pub(crate) fn dense_solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Vec<f64> {
    let n = b.len();
    for k in 0..n {
        let piv = (k..n)
            .max_by(|&x, &y| a[x][k].abs().total_cmp(&a[y][k].abs()))
            .unwrap();
        a.swap(k, piv);
        b.swap(k, piv);
        let pivot = a[k].clone();
        for r in k + 1..n {
            let f = a[r][k] / pivot[k];
            if f != 0.0 {
                for (x, p) in a[r][k..].iter_mut().zip(&pivot[k..]) {
                    *x -= f * p;
                }
                b[r] -= f * b[k];
            }
        }
    }
    let mut x = vec![0.0; n];
    for k in (0..n).rev() {
        let s: f64 = (k + 1..n).map(|c| a[k][c] * x[c]).sum();
        x[k] = (b[k] - s) / a[k][k];
    }
    x
}

/// MATLAB's `rgb2gray` of a `3×H×W` image, row-major.
pub(crate) fn reference_gray(rgb: &Tensor<f32>) -> Vec<f64> {
    let plane = rgb.shape()[1] * rgb.shape()[2];
    let c = rgb.data();
    (0..plane)
        .map(|i| {
            0.2989 * c[i] as f64 + 0.5870 * c[plane + i] as f64 + 0.1140 * c[2 * plane + i] as f64
        })
        .collect()
}

/// The toolbox's fill by the dense reference: normalise by the measured maximum, solve, scale
/// back; row-major `1×H×W` like the fill's output.
fn reference_fill(rgb: &Tensor<f32>, depth: &Tensor<f32>, alpha: f64) -> Vec<f64> {
    let (h, w) = (depth.shape()[1], depth.shape()[2]);
    let plane = h * w;
    let gray = reference_gray(rgb);
    let d = depth.data();
    let known: Vec<bool> = d.iter().map(|&v| v != 0.0).collect();
    let max = d.iter().map(|&v| v as f64).fold(0.0, f64::max);
    let scaled: Vec<f64> = d.iter().map(|&v| (v as f64 / max).min(1.0)).collect();
    let (a, b) = toolbox_system(&gray, &known, &scaled, h, w, alpha);
    let x = dense_solve(a, b);
    (0..plane).map(|r| x[(r % w) * h + r / w] * max).collect()
}

fn scene(h: usize, w: usize, holes: f64, seed: u64) -> (Tensor<f32>, Tensor<f32>) {
    let mut rng = Rng::seed(seed);
    let rgb = Tensor::rand_uniform(&[3, h, w], 0.0, 1.0, &mut rng);
    let mut depth = Tensor::rand_uniform(&[1, h, w], 0.5, 10.0, &mut rng);
    let u = Tensor::<f32>::rand_uniform(&[1, h, w], 0.0, 1.0, &mut rng);
    for (d, &r) in depth.data_mut().iter_mut().zip(u.data()) {
        if (r as f64) < holes {
            *d = 0.0;
        }
    }
    depth.data_mut()[0] = 3.0; // at least one measurement
    (rgb, depth)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn fill_matches_a_dense_solve_of_the_toolbox_system(
        h in 1usize..8, w in 2usize..9, holes in 0.0f64..0.9, alpha in 0.05f64..2.0, seed in 0u64..1_000_000,
    ) {
        let (rgb, depth) = scene(h, w, holes, seed);
        let opts = FillOptions { alpha, ..FillOptions::default() };
        let got = fill_depth_colorization(&rgb, &depth, &opts, "scene").unwrap();
        prop_assert_eq!(got.shape(), &[1, h, w]);
        let want = reference_fill(&rgb, &depth, alpha);
        for (i, (&g, &r)) in got.data().iter().zip(&want).enumerate() {
            prop_assert!((g as f64 - r).abs() <= 1e-5 * r.abs().max(1.0), "pixel {}: {} vs {}", i, g, r);
        }
    }
}

#[test]
fn a_constant_depth_fills_as_that_constant() {
    let (rgb, mut depth) = scene(12, 17, 0.7, 4);
    for d in depth.data_mut().iter_mut().filter(|d| **d != 0.0) {
        *d = 4.25;
    }
    let got = fill_depth_colorization(&rgb, &depth, &FillOptions::default(), "scene").unwrap();
    for (i, &g) in got.data().iter().enumerate() {
        assert!((g - 4.25).abs() < 1e-4, "pixel {i}: {g}");
    }
}

#[test]
fn holes_fill_from_their_own_side_of_a_grey_edge() {
    // Left half dark at 2 m, right half bright at 8 m, each measured only in its outer column:
    // the affinities across the edge are tiny, so each side fills with its own depth.
    let (h, w) = (10, 16);
    let mut rgb = Tensor::zeros(&[3, h, w]);
    let mut depth = Tensor::zeros(&[1, h, w]);
    for i in 0..h {
        for j in 0..w {
            let bright = j >= w / 2;
            for c in 0..3 {
                rgb.data_mut()[(c * h + i) * w + j] = if bright { 0.9 } else { 0.1 };
            }
            if j == 0 {
                depth.data_mut()[i * w + j] = 2.0;
            }
            if j == w - 1 {
                depth.data_mut()[i * w + j] = 8.0;
            }
        }
    }
    let got = fill_depth_colorization(&rgb, &depth, &FillOptions::default(), "edge").unwrap();
    for i in 0..h {
        for j in 0..w {
            let v = got.data()[i * w + j];
            let want = if j >= w / 2 { 8.0 } else { 2.0 };
            assert!(
                (v - want).abs() < 0.05 * want,
                "({i}, {j}): {v} m, its side is {want} m"
            );
        }
    }
}

#[test]
fn the_toolbox_treats_10_m_as_missing_and_measured_values_can_be_kept() {
    let (rgb, mut depth) = scene(6, 7, 0.3, 8);
    depth.data_mut()[5] = 10.0;
    let plain = fill_depth_colorization(&rgb, &depth, &FillOptions::default(), "s").unwrap();
    let nyu = fill_depth_colorization(&rgb, &depth, &FillOptions::nyu_toolbox(), "s").unwrap();
    // A measurement of 10 m (the largest depth) pulls its pixel up; as a hole it is only its
    // neighbours' weighted mean.
    assert!(
        plain.data()[5] > nyu.data()[5] + 0.1,
        "10 m is a measurement by default ({} m), a hole for the toolbox ({} m)",
        plain.data()[5],
        nyu.data()[5]
    );
    let keep = FillOptions {
        keep_measured: true,
        ..FillOptions::default()
    };
    let kept = fill_depth_colorization(&rgb, &depth, &keep, "s").unwrap();
    for (i, (&k, &d)) in kept.data().iter().zip(depth.data()).enumerate() {
        if d != 0.0 {
            assert_eq!(k, d, "measured pixel {i}");
        } else {
            assert_eq!(k, plain.data()[i], "filled pixel {i}");
        }
    }
}

#[test]
fn bad_input_is_a_clear_error() {
    let (rgb, depth) = scene(6, 7, 0.3, 1);
    let msg = |r: fathom_tensor::Result<Tensor<f32>>| r.unwrap_err().to_string();
    let e = msg(fill_depth_colorization(
        &rgb,
        &Tensor::zeros(&[1, 6, 8]),
        &FillOptions::default(),
        "frame 3",
    ));
    assert!(e.contains("frame 3") && e.contains("differ in size"), "{e}");
    let e = msg(fill_depth_colorization(
        &rgb,
        &Tensor::zeros(&[1, 6, 7]),
        &FillOptions::default(),
        "frame 3",
    ));
    assert!(e.contains("no measured"), "{e}");
    let nan = Tensor::full(&[1, 6, 7], f32::NAN);
    assert!(fill_depth_colorization(&rgb, &nan, &FillOptions::default(), "n").is_err());
    let bad = FillOptions {
        alpha: 0.0,
        ..FillOptions::default()
    };
    assert!(msg(fill_depth_colorization(&rgb, &depth, &bad, "s")).contains("alpha"));
    let e = msg(fill_depth_colorization(
        &Tensor::zeros(&[6, 7]),
        &depth,
        &FillOptions::default(),
        "s",
    ));
    assert!(e.contains("differ in size") || e.contains("3×H×W"), "{e}");
}
