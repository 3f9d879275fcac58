//! Tests of the colour maps, colourised depth, panels and grids.

use fathom_data::tensor::Tensor;
use fathom_data::viz::{
    colorize_depth, depth_panel, magma, save_panel, tile_grid, turbo, ColorMap,
};

fn lum(c: [f32; 3]) -> f32 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

#[test]
fn magma_endpoints_and_monotone_luminance() {
    let a = magma(0.0);
    assert!(a.iter().all(|v| *v < 0.02), "{a:?}");
    let b = magma(1.0);
    for (got, want) in b.iter().zip([0.987, 0.991, 0.749]) {
        assert!((got - want).abs() < 0.03, "{b:?}");
    }
    let mut last = -1.0;
    for i in 0..=100 {
        let l = lum(magma(i as f32 / 100.0));
        assert!(l >= last - 1e-3, "luminance drops at {i}");
        last = l;
    }
}

#[test]
fn turbo_runs_blue_green_red() {
    let lo = turbo(0.15);
    assert!(lo[2] > lo[0] && lo[2] > 0.7, "{lo:?}");
    let mid = turbo(0.5);
    assert!(mid[1] > 0.8, "{mid:?}");
    let hi = turbo(0.9);
    assert!(hi[0] > hi[1] && hi[0] > hi[2] && hi[0] > 0.7, "{hi:?}");
    assert!(lum(turbo(0.0)) < 0.2 && lum(turbo(1.0)) < 0.3);
    assert_eq!(ColorMap::Turbo.color(f32::NAN), turbo(0.0));
    assert_eq!(ColorMap::Magma.color(2.0), magma(1.0));
}

#[test]
fn colorize_depth_blacks_out_invalid_pixels() {
    let depth = Tensor::from_vec(vec![1.0, 2.0, 0.0, 4.0], &[1, 2, 2]).unwrap();
    let mask = Tensor::from_vec(vec![1.0, 1.0, 1.0, 0.0], &[1, 2, 2]).unwrap();
    let img = colorize_depth(&depth, Some(&mask), None, ColorMap::Magma).unwrap();
    assert_eq!(img.shape(), [3, 2, 2]);
    let d = img.data();
    for c in 0..3 {
        assert_eq!(d[c * 4 + 2], 0.0);
        assert_eq!(d[c * 4 + 3], 0.0);
    }
    // Near (1 m) is the bright end, far (2 m, the range maximum) the dark end.
    let px = |i: usize| [d[i], d[4 + i], d[8 + i]];
    assert_eq!(px(0), magma(1.0));
    assert_eq!(px(1), magma(0.0));
    let bad = Tensor::from_vec(vec![1.0; 6], &[2, 3]).unwrap();
    assert!(colorize_depth(&bad, Some(&mask), None, ColorMap::Turbo).is_err());
    let three = Tensor::from_vec(vec![1.0; 12], &[3, 2, 2]).unwrap();
    assert!(colorize_depth(&three, None, None, ColorMap::Turbo).is_err());
}

#[test]
fn panel_and_grid_layout() {
    let (h, w) = (4, 5);
    let rgb = Tensor::from_vec(
        (0..3 * h * w).map(|i| i as f32 / 60.0).collect(),
        &[3, h, w],
    )
    .unwrap();
    let gt = Tensor::from_vec((0..h * w).map(|i| 1.0 + i as f32).collect(), &[1, h, w]).unwrap();
    let pred = Tensor::from_vec(vec![5.0; h * w], &[1, h, w]).unwrap();
    let panel = depth_panel(&rgb, &pred, &gt, None).unwrap();
    assert_eq!(panel.shape(), [3, h, 4 * w]);
    let p = panel.data();
    for c in 0..3 {
        for y in 0..h {
            for x in 0..w {
                assert_eq!(p[(c * h + y) * 4 * w + x], rgb.data()[(c * h + y) * w + x]);
            }
        }
    }
    // The error tile: zero error where gt = 5 (pixel 4) is magma(0).
    let e = |c: usize, i: usize| p[(c * h + i / w) * 4 * w + 3 * w + i % w];
    assert_eq!([e(0, 4), e(1, 4), e(2, 4)], magma(0.0));
    let grid = tile_grid(&[rgb.clone(), rgb.clone(), rgb.clone()], 2, 1, 0.5).unwrap();
    assert_eq!(grid.shape(), [3, 2 * h + 3, 2 * w + 3]);
    assert_eq!(grid.data()[0], 0.5);
    assert_eq!(grid.data()[(2 * w + 3) + 1], rgb.data()[0]);
    let small = Tensor::from_vec(vec![0.0; 3], &[3, 1, 1]).unwrap();
    assert!(tile_grid(&[rgb.clone(), small], 2, 0, 0.0).is_err());
    assert!(tile_grid(&[], 2, 0, 0.0).is_err());

    let dir = std::env::temp_dir().join(format!("fathom_viz_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("panel.png");
    save_panel(&path, &rgb, &pred, &gt, None).unwrap();
    let back = fathom_data::io::read_rgb_png(&path).unwrap();
    assert_eq!(back.shape(), [3, h, 4 * w]);
    std::fs::remove_dir_all(&dir).unwrap();
}
