//! Joint augmentations: determinism, geometry, value preservation, intrinsics, fixtures.

use fathom_data::augment::pipelines::{self, GuideDepthData};
use fathom_data::augment::*;
use fathom_data::tensor::{Rng, Tensor};
use fathom_data::{Intrinsics, Sample};

/// The code stored at pixel `(y, x)` of a `h×w` sample: positive and unique.
fn code(y: usize, x: usize, w: usize) -> f32 {
    1.0 + (y * w + x) as f32
}

/// A sample whose depth encodes its pixel coordinates (`code`), raw depth is `2·code`, object
/// mask `3·code`, sparse depth `code` on every 3rd pixel, rgb `(y/h, x/w, 0.5)`.
fn coded(h: usize, w: usize) -> Sample {
    let n = h * w;
    let depth: Vec<f32> = (0..n).map(|i| code(i / w, i % w, w)).collect();
    let mut rgb = Vec::with_capacity(3 * n);
    rgb.extend((0..n).map(|i| (i / w) as f32 / h as f32));
    rgb.extend((0..n).map(|i| (i % w) as f32 / w as f32));
    rgb.extend((0..n).map(|_| 0.5f32));
    let mut s = Sample::new(
        "coded",
        Tensor::from_vec(rgb, &[3, h, w]).unwrap(),
        Tensor::from_vec(depth.clone(), &[1, h, w]).unwrap(),
        Tensor::ones(&[1, h, w]),
    );
    let sparse: Vec<f32> = depth
        .iter()
        .enumerate()
        .map(|(i, &d)| if i % 3 == 0 { d } else { 0.0 })
        .collect();
    s.sparse = Some(Tensor::from_vec(sparse, &[1, h, w]).unwrap());
    s.raw_depth =
        Some(Tensor::from_vec(depth.iter().map(|d| 2.0 * d).collect(), &[1, h, w]).unwrap());
    s.object_mask =
        Some(Tensor::from_vec(depth.iter().map(|d| 3.0 * d).collect(), &[1, h, w]).unwrap());
    s.intrinsics = Some(Intrinsics {
        fx: 50.0,
        fy: 40.0,
        cx: (w as f64 - 1.0) / 2.0,
        cy: (h as f64 - 1.0) / 2.0,
    });
    s
}

/// A sample with random rgb and depth, all optional maps.
fn random(h: usize, w: usize, seed: u64) -> Sample {
    let mut r = Rng::seed(seed);
    let mut s = coded(h, w);
    s.rgb = Tensor::rand_uniform(&[3, h, w], 0.0, 1.0, &mut r);
    s.depth = Tensor::rand_uniform(&[1, h, w], 0.5, 10.0, &mut r);
    s
}

fn maps(s: &Sample) -> Vec<(&'static str, &Tensor<f32>)> {
    let mut v = vec![("rgb", &s.rgb), ("depth", &s.depth), ("mask", &s.mask)];
    if let Some(t) = &s.sparse {
        v.push(("sparse", t));
    }
    if let Some(t) = &s.raw_depth {
        v.push(("raw_depth", t));
    }
    if let Some(t) = &s.object_mask {
        v.push(("object_mask", t));
    }
    v
}

/// Every byte of the sample (all maps and intrinsics).
fn bytes(s: &Sample) -> Vec<u64> {
    let mut out = Vec::new();
    for (_, t) in maps(s) {
        out.extend(t.shape().iter().map(|&d| d as u64));
        out.extend(t.data().iter().map(|v| v.to_bits() as u64));
    }
    if let Some(k) = s.intrinsics {
        out.extend([k.fx, k.fy, k.cx, k.cy].map(f64::to_bits));
    }
    out
}

fn assert_same(a: &Sample, b: &Sample) {
    for ((n, x), (_, y)) in maps(a).into_iter().zip(maps(b)) {
        assert_eq!(x.shape(), y.shape(), "{n} shape");
        assert!(x.data() == y.data(), "{n} differs");
    }
    assert_eq!(a.intrinsics, b.intrinsics);
}

fn at(t: &Tensor<f32>, c: usize, y: usize, x: usize) -> f32 {
    let s = t.shape();
    t.data()[(c * s[1] + y) * s[2] + x]
}

fn everything() -> Compose {
    Compose::new()
        .then(RandomScale::new(1.0, 1.5, ImageInterp::Bilinear))
        .then(Rotate::new(10.0))
        .then(RandomCrop::new(20, 24))
        .then(HFlip::new(0.5))
        .then(ColorJitter::new(0.4, 0.4, 0.4, 0.1))
        .then(ChannelGain { lo: 0.8, hi: 1.2 })
        .then(ChannelPermute { p: 0.5 })
        .then(DepthScale { lo: 0.8, hi: 1.2 })
        .then(Resize::new(13, 17, ImageInterp::Bicubic))
        .then(DepthCap::max(12.0))
}

#[test]
fn same_seed_same_bytes_different_seed_differs() {
    let p = everything();
    assert_eq!(p.len(), 10);
    let s = random(24, 30, 1);
    let a = p.apply(s.clone(), &mut Rng::seed(42)).unwrap();
    let b = p.apply(s.clone(), &mut Rng::seed(42)).unwrap();
    assert_eq!(bytes(&a), bytes(&b));
    a.validate().unwrap();
    assert_eq!(a.hw(), (13, 17));
    let c = p.apply(s, &mut Rng::seed(43)).unwrap();
    assert_ne!(bytes(&a), bytes(&c));
}

#[test]
fn flip_twice_is_identity_and_mirrors() {
    let s = coded(5, 7);
    let f = HFlip::new(1.0);
    let mut r = Rng::seed(0);
    let once = f.apply(s.clone(), &mut r).unwrap();
    for (n, t) in maps(&once) {
        if n != "rgb" && n != "mask" && n != "sparse" {
            let k = t.data()[0] / code(0, 6, 7);
            assert_eq!(at(t, 0, 2, 1), k * code(2, 5, 7), "{n}");
        }
    }
    assert_eq!(once.intrinsics.unwrap().cx, 6.0 - s.intrinsics.unwrap().cx);
    let twice = f.apply(once, &mut r).unwrap();
    assert_same(&s, &twice);
    // p = 0 never flips.
    assert_same(&s, &HFlip::new(0.0).apply(s.clone(), &mut r).unwrap());
}

#[test]
fn scale_divides_depth_and_sizes_round() {
    let (h, w) = (10, 14);
    let mut s = coded(h, w);
    s.depth = Tensor::full(&[1, h, w], 3.0);
    for f in [1.0, 1.25, 1.37, 0.6] {
        let t = RandomScale::new(f, f, ImageInterp::Bilinear);
        let o = t.apply(s.clone(), &mut Rng::seed(1)).unwrap();
        let want = (
            (h as f64 * f).round() as usize,
            (w as f64 * f).round() as usize,
        );
        assert_eq!(o.hw(), want, "scale {f}");
        o.validate().unwrap();
        let d = (3.0f64 / f) as f32;
        assert!(o.depth.data().iter().all(|&v| v == d), "scale {f}");
        let k = o.intrinsics.unwrap();
        assert!((k.fx - 50.0 * want.1 as f64 / w as f64).abs() < 1e-9);
    }
}

/// Checks every map of an output is consistent with a source pixel `src(y, x)` of the coded
/// input (or all-zero when `src` is `None`).
fn check_coded(o: &Sample, w_in: usize, src: impl Fn(usize, usize) -> Option<(usize, usize)>) {
    let (h, w) = o.hw();
    for y in 0..h {
        for x in 0..w {
            check_pixel(o, y, x, src(y, x), w_in);
        }
    }
}

#[test]
fn crops_keep_alignment() {
    let (h, w) = (12, 15);
    let s = coded(h, w);
    for seed in 0..5 {
        let o = RandomCrop::new(5, 8)
            .apply(s.clone(), &mut Rng::seed(seed))
            .unwrap();
        let c0 = at(&o.depth, 0, 0, 0) as usize - 1;
        let (top, left) = (c0 / w, c0 % w);
        check_coded(&o, w, |y, x| Some((y + top, x + left)));
        assert_eq!(at(&o.rgb, 1, 2, 3), (3 + left) as f32 / w as f32);
        let k = o.intrinsics.unwrap();
        assert_eq!(k.cx, (w as f64 - 1.0) / 2.0 - left as f64);
        assert_eq!(k.cy, (h as f64 - 1.0) / 2.0 - top as f64);
        // Then a flip: still aligned, mirrored.
        let f = HFlip::new(1.0).apply(o, &mut Rng::seed(0)).unwrap();
        check_coded(&f, w, |y, x| Some((y + top, 7 - x + left)));
    }
    // Centre crop rounds (H − h)/2 half to even as Python: (12−3)/2 = 4.5 → 4, (15−2)/2 = 6.5 → 6.
    let o = CenterCrop::new(3, 2)
        .apply(s.clone(), &mut Rng::seed(0))
        .unwrap();
    check_coded(&o, w, |y, x| Some((y + 4, x + 6)));
    let o = CenterCrop::new(5, 4)
        .apply(s.clone(), &mut Rng::seed(0))
        .unwrap();
    check_coded(&o, w, |y, x| Some((y + 4, x + 6))); // 3.5 → 4, 5.5 → 6
    let o = Crop {
        top: 2,
        left: 3,
        h: 4,
        w: 5,
    }
    .apply(s.clone(), &mut Rng::seed(0))
    .unwrap();
    check_coded(&o, w, |y, x| Some((y + 2, x + 3)));
    let o = KittiBottomCrop { h: 8, w: 10 }
        .apply(s, &mut Rng::seed(0))
        .unwrap();
    check_coded(&o, w, |y, x| Some((y + 4, x + 2)));
}

#[test]
fn kitti_bottom_crop_default_geometry() {
    let s = coded(375, 1242);
    let o = KittiBottomCrop::default()
        .apply(s, &mut Rng::seed(0))
        .unwrap();
    assert_eq!(o.hw(), (352, 1216));
    assert_eq!(at(&o.depth, 0, 0, 0), code(23, 13, 1242));
}

#[test]
fn rotation_by_zero_is_identity_and_by_90_is_rot90() {
    let s = random(9, 11, 3);
    for mode in [ImageInterp::Bilinear, ImageInterp::Nearest] {
        assert_same(&s, &rotate_sample(s.clone(), 0.0, mode).unwrap());
    }
    let z = Rotate {
        lo: 0.0,
        hi: 0.0,
        mode: ImageInterp::Bilinear,
    };
    assert_same(&s, &z.apply(s.clone(), &mut Rng::seed(5)).unwrap());
    // 90° counter-clockwise on a square image is numpy's rot90: out[y][x] = in[x][n−1−y].
    let n = 7;
    let o = rotate_sample(coded(n, n), 90.0, ImageInterp::Nearest).unwrap();
    check_coded(&o, n, |y, x| Some((x, n - 1 - y)));
}

#[test]
fn rotation_nearest_keeps_maps_aligned_and_fills_invalid() {
    let (h, w) = (16, 21);
    let s = coded(h, w);
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    for deg in [-5.0f64, 3.3, 17.0, 30.0] {
        let o = rotate_sample(s.clone(), deg, ImageInterp::Bilinear).unwrap();
        let (sin, cos) = deg.to_radians().sin_cos();
        let mut invalid = 0;
        for y in 0..h {
            for x in 0..w {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                let (ex, ey) = (cx + dx * cos - dy * sin, cy + dx * sin + dy * cos);
                let d = at(&o.depth, 0, y, x);
                let inside = ex > -0.5 && ey > -0.5 && ex < w as f64 - 0.5 && ey < h as f64 - 0.5;
                if d == 0.0 {
                    invalid += 1;
                    assert!(!inside, "{deg}°: hole at {y},{x}");
                    check_pixel(&o, y, x, None, w);
                } else {
                    let c = d as usize - 1;
                    let (sy, sx) = (c / w, c % w);
                    assert!((sx as f64 - ex).abs() <= 0.5 + 1e-9, "{deg}° x at {y},{x}");
                    assert!((sy as f64 - ey).abs() <= 0.5 + 1e-9, "{deg}° y at {y},{x}");
                    check_pixel(&o, y, x, Some((sy, sx)), w);
                }
            }
        }
        assert!(invalid > 0, "{deg}° leaves corners invalid");
        assert_eq!(o.intrinsics, s.intrinsics);
    }
}

fn check_pixel(o: &Sample, y: usize, x: usize, src: Option<(usize, usize)>, w_in: usize) {
    let got = (
        at(&o.depth, 0, y, x),
        at(o.raw_depth.as_ref().unwrap(), 0, y, x),
        at(o.object_mask.as_ref().unwrap(), 0, y, x),
        at(&o.mask, 0, y, x),
    );
    match src {
        Some((sy, sx)) => {
            let c = code(sy, sx, w_in);
            assert_eq!(got, (c, 2.0 * c, 3.0 * c, 1.0), "at {y},{x}");
            let sp = at(o.sparse.as_ref().unwrap(), 0, y, x);
            assert!(sp == 0.0 || sp == c, "sparse at {y},{x}");
        }
        None => {
            assert_eq!(got, (0.0, 0.0, 0.0, 0.0), "at {y},{x}");
            assert_eq!(at(o.sparse.as_ref().unwrap(), 0, y, x), 0.0);
        }
    }
}

#[test]
fn nearest_maps_never_invent_values() {
    let s = random(13, 17, 9);
    let set = |t: &Tensor<f32>| {
        let mut v: Vec<u32> = t.data().iter().map(|x| x.to_bits()).collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let depth_in = set(&s.depth);
    let raw_in = set(s.raw_depth.as_ref().unwrap());
    let steps: Vec<Box<dyn Transform>> = vec![
        Box::new(Resize::new(9, 23, ImageInterp::Bicubic)),
        Box::new(Resize::new(31, 7, ImageInterp::Bilinear)),
        Box::new(ResizeBy {
            factor: 0.77,
            mode: ImageInterp::Bilinear,
        }),
        Box::new(Rotate::new(40.0)),
        Box::new(RandomCrop::new(6, 6)),
    ];
    for t in steps {
        for seed in 0..3 {
            let o = t.apply(s.clone(), &mut Rng::seed(seed)).unwrap();
            for (v, want) in [
                (&o.depth, &depth_in),
                (o.raw_depth.as_ref().unwrap(), &raw_in),
            ] {
                for x in v.data() {
                    assert!(
                        *x == 0.0 || want.binary_search(&x.to_bits()).is_ok(),
                        "{}: invented {x}",
                        t.name()
                    );
                }
            }
            assert!(
                o.mask.data().iter().all(|&m| m == 0.0 || m == 1.0),
                "{}",
                t.name()
            );
        }
    }
}

fn nonzero(t: &Tensor<f32>) -> Vec<f32> {
    let mut v: Vec<f32> = t.data().iter().copied().filter(|&x| x != 0.0).collect();
    v.sort_by(f32::total_cmp);
    v
}

#[test]
fn sparse_resize_keeps_points_when_upsampling_and_nearest_wins() {
    let (h, w) = (7, 9);
    let mut r = Rng::seed(4);
    let sp: Vec<f32> = (0..h * w)
        .map(|_| {
            if r.next_f64() < 0.4 {
                r.uniform(0.5, 20.0) as f32
            } else {
                0.0
            }
        })
        .collect();
    let t = Tensor::from_vec(sp, &[1, h, w]).unwrap();
    for (oh, ow) in [(7, 9), (8, 10), (15, 20), (21, 27), (7, 30)] {
        let o = resize_sparse(&t, oh, ow).unwrap();
        assert_eq!(nonzero(&o), nonzero(&t), "{oh}×{ow}");
    }
    // Through the transform too (sparse of `coded`: every 3rd pixel).
    let s = coded(6, 8);
    let o = Resize::new(13, 19, ImageInterp::Bilinear)
        .apply(s.clone(), &mut Rng::seed(0))
        .unwrap();
    assert_eq!(
        nonzero(o.sparse.as_ref().unwrap()),
        nonzero(s.sparse.as_ref().unwrap())
    );
    // Downsampling 4×4 → 2×2: the block's points collide; the smallest depth wins.
    let mut d = vec![0.0f32; 16];
    d[0] = 5.0;
    d[5] = 2.0; // same 2×2 block as d[0]
    d[3] = 7.0;
    d[15] = 1.5;
    let o = resize_sparse(&Tensor::from_vec(d, &[1, 4, 4]).unwrap(), 2, 2).unwrap();
    assert_eq!(o.data(), &[2.0, 7.0, 0.0, 1.5]);
    // Nearest (dense) resize of the same map would lose points or pick arbitrary ones.
    let n = resize_nearest(&t, 3, 4).unwrap();
    assert!(nonzero(&n).len() < nonzero(&t).len());
}

/// Projects camera point `p` with `k` to the nearest pixel `(row, col)`.
fn project(k: &Intrinsics, p: [f64; 3]) -> (usize, usize) {
    let u = k.fx * p[0] / p[2] + k.cx;
    let v = k.fy * p[1] / p[2] + k.cy;
    ((v + 0.5).floor() as usize, (u + 0.5).floor() as usize)
}

#[test]
fn intrinsics_follow_crop_resize_flip() {
    let (h, w) = (12, 16);
    let mut s = coded(h, w);
    s.intrinsics = Some(Intrinsics {
        fx: 20.0,
        fy: 18.0,
        cx: 7.0,
        cy: 5.0,
    });
    // Points projecting onto pixel centres of the input.
    let pts: Vec<[f64; 3]> = [(3usize, 4usize), (6, 9), (8, 11), (5, 7)]
        .iter()
        .map(|&(v, u)| {
            let z = 2.0 + v as f64 * 0.1;
            [(u as f64 - 7.0) * z / 20.0, (v as f64 - 5.0) * z / 18.0, z]
        })
        .collect();
    let k0 = s.intrinsics.unwrap();
    let content = |s: &Sample, k: &Intrinsics, p: [f64; 3]| {
        let (v, u) = project(k, p);
        at(&s.depth, 0, v, u)
    };
    let pipelines: Vec<Compose> = vec![
        Compose::new().then(Crop {
            top: 2,
            left: 3,
            h: 8,
            w: 10,
        }),
        Compose::new().then(Resize::new(24, 32, ImageInterp::Bilinear)),
        Compose::new().then(Resize::new(36, 48, ImageInterp::Nearest)),
        Compose::new()
            .then(Crop {
                top: 1,
                left: 2,
                h: 10,
                w: 12,
            })
            .then(Resize::new(30, 24, ImageInterp::Bicubic))
            .then(CenterCrop::new(20, 20)),
    ];
    for p in pipelines {
        let o = p.apply(s.clone(), &mut Rng::seed(0)).unwrap();
        let k = o.intrinsics.unwrap();
        for &pt in &pts {
            assert_eq!(
                content(&o, &k, pt),
                content(&s, &k0, pt),
                "{:?} {pt:?}",
                p.names()
            );
        }
    }
    // A flip mirrors the world: the mirrored point lands on the same content.
    let o = HFlip::new(1.0).apply(s.clone(), &mut Rng::seed(0)).unwrap();
    let k = o.intrinsics.unwrap();
    for &pt in &pts {
        // The flipped camera sees the world mirrored about its principal ray: x → −x.
        let m = [-pt[0], pt[1], pt[2]];
        assert_eq!(content(&o, &k, m), content(&s, &k0, pt));
    }
}

#[test]
fn jitter_zero_strength_is_identity() {
    let s = random(8, 9, 2);
    let o = ColorJitter::new(0.0, 0.0, 0.0, 0.0)
        .apply(s.clone(), &mut Rng::seed(1))
        .unwrap();
    assert_same(&s, &o);
    // A vanishing hue shift goes through HSV and back: identity up to rounding.
    let o = ColorJitter::new(0.0, 0.0, 0.0, 1e-9)
        .apply(s.clone(), &mut Rng::seed(1))
        .unwrap();
    assert!(o.rgb.all_close(&s.rgb, 0.0, 2e-6));
    // Jitter only touches rgb, stays in [0, 1] and is seeded.
    let j = ColorJitter::new(0.4, 0.4, 0.4, 0.1);
    let a = j.apply(s.clone(), &mut Rng::seed(3)).unwrap();
    let b = j.apply(s.clone(), &mut Rng::seed(3)).unwrap();
    assert_eq!(bytes(&a), bytes(&b));
    assert!(a.rgb.data().iter().all(|v| (0.0..=1.0).contains(v)));
    assert!(a.rgb != s.rgb);
    assert_eq!(a.depth, s.depth);
}

#[test]
fn brightness_and_saturation_semantics() {
    // Brightness-only jitter multiplies by one factor in [0.5, 1.5).
    let mut s = random(4, 5, 6);
    s.rgb = s.rgb.map(|v| v * 0.5);
    let o = ColorJitter::new(0.5, 0.0, 0.0, 0.0)
        .apply(s.clone(), &mut Rng::seed(8))
        .unwrap();
    let f = o.rgb.data()[0] / s.rgb.data()[0];
    assert!((0.5..1.5).contains(&f));
    for (a, b) in o.rgb.data().iter().zip(s.rgb.data()) {
        assert!((a - (b * f).min(1.0)).abs() < 1e-5);
    }
    // Gray pixels are fixed points of saturation and hue.
    let mut g = random(4, 5, 7);
    let plane: Vec<f32> = g.rgb.data()[..20].to_vec();
    g.rgb = Tensor::from_vec([plane.clone(), plane.clone(), plane].concat(), &[3, 4, 5]).unwrap();
    let o = ColorJitter::new(0.0, 0.0, 0.9, 0.4)
        .apply(g.clone(), &mut Rng::seed(2))
        .unwrap();
    assert!(o.rgb.all_close(&g.rgb, 0.0, 1e-5));
}

#[test]
fn channel_permute_and_gain() {
    let s = random(3, 4, 11);
    let n = 12;
    let planes: Vec<&[f32]> = s.rgb.data().chunks(n).collect();
    let mut seen = std::collections::BTreeSet::new();
    for seed in 0..40 {
        let o = ChannelPermute { p: 1.0 }
            .apply(s.clone(), &mut Rng::seed(seed))
            .unwrap();
        let perm: Vec<usize> = o
            .rgb
            .data()
            .chunks(n)
            .map(|c| planes.iter().position(|p| *p == c).unwrap())
            .collect();
        seen.insert(perm);
        assert_eq!(o.depth, s.depth);
    }
    assert_eq!(seen.len(), 6);
    let o = ChannelPermute { p: 0.0 }
        .apply(s.clone(), &mut Rng::seed(0))
        .unwrap();
    assert_same(&s, &o);
    let o = ChannelGain { lo: 0.5, hi: 0.9 }
        .apply(s.clone(), &mut Rng::seed(0))
        .unwrap();
    for (c, (a, b)) in o
        .rgb
        .data()
        .chunks(n)
        .zip(s.rgb.data().chunks(n))
        .enumerate()
    {
        let g = a[0] / b[0];
        assert!((0.5..0.9).contains(&g), "channel {c} gain {g}");
        assert!(a.iter().zip(b).all(|(x, y)| (x - y * g).abs() < 1e-6));
    }
}

#[test]
fn depth_cap_clamp_and_scale() {
    let mut s = coded(4, 5); // depth 1..=20
    let o = DepthCap {
        min: 3.0,
        max: 12.0,
    }
    .apply(s.clone(), &mut Rng::seed(0))
    .unwrap();
    for (i, (&d, &m)) in o.depth.data().iter().zip(o.mask.data()).enumerate() {
        let c = i as f32 + 1.0;
        let ok = (3.0..=12.0).contains(&c);
        assert_eq!((d, m), if ok { (c, 1.0) } else { (0.0, 0.0) });
    }
    assert!(o
        .raw_depth
        .unwrap()
        .data()
        .iter()
        .all(|&v| v == 0.0 || (3.0..=12.0).contains(&v)));
    s.depth.data_mut()[0] = 0.0;
    let o = DepthClamp {
        min: 2.5,
        max: 10.0,
    }
    .apply(s.clone(), &mut Rng::seed(0))
    .unwrap();
    assert_eq!(&o.depth.data()[..4], &[0.0, 2.5, 3.0, 4.0]);
    assert_eq!(o.depth.data()[19], 10.0);
    let o = DepthScale { lo: 0.8, hi: 1.2 }
        .apply(s.clone(), &mut Rng::seed(0))
        .unwrap();
    let k = o.depth.data()[1] / s.depth.data()[1];
    assert!((0.8..1.2).contains(&k));
    assert!((o.sparse.unwrap().data()[3] - k * 4.0).abs() < 1e-5);
    assert_eq!(o.rgb, s.rgb);
}

#[test]
fn normalise_round_trip() {
    let s = random(5, 6, 12);
    let n = imagenet_normalize(&s.rgb).unwrap();
    assert!((n.data()[0] - (s.rgb.data()[0] - 0.485) / 0.229).abs() < 1e-6);
    assert!((n.data()[30] - (s.rgb.data()[30] - 0.456) / 0.224).abs() < 1e-6);
    let back = imagenet_denormalize(&n).unwrap();
    assert!(back.all_close(&s.rgb, 0.0, 1e-6));
    // Batched N×3×H×W works; a 1-channel map is an error naming the op.
    let b = s.rgb.reshape(&[1, 3, 5, 6]).unwrap();
    assert!(imagenet_denormalize(&imagenet_normalize(&b).unwrap())
        .unwrap()
        .all_close(&b, 0.0, 1e-6));
    let e = imagenet_normalize(&s.depth).unwrap_err().to_string();
    assert!(e.contains("imagenet_normalize"), "{e}");
}

#[test]
fn garg_and_eigen_crop_bounds() {
    // monodepth2 on KITTI's 375×1242 ground truth.
    assert_eq!(EvalCropKind::Garg.bounds(375, 1242), (153, 371, 44, 1197));
    assert_eq!(EvalCropKind::Eigen.bounds(375, 1242), (124, 342, 44, 1197));
    // numpy truncation, not the rounded numbers in monodepth2's comment ("[-218, -3, 44, 1180]"
    // on 370×1224): 0.99189189·370 = 366.99999 → 366, 0.03594771·1224 = 43.99999 → 43.
    assert_eq!(EvalCropKind::Garg.bounds(370, 1224), (151, 366, 43, 1180));
    let s = coded(40, 60);
    for (t, kind) in [
        (EvalCrop::garg(), EvalCropKind::Garg),
        (EvalCrop::eigen(), EvalCropKind::Eigen),
    ] {
        let (r0, r1, c0, c1) = kind.bounds(40, 60);
        let o = t.apply(s.clone(), &mut Rng::seed(0)).unwrap();
        assert_eq!(o.hw(), (40, 60));
        for y in 0..40 {
            for x in 0..60 {
                let inside = (r0..r1).contains(&y) && (c0..c1).contains(&x);
                assert_eq!(
                    at(&o.mask, 0, y, x),
                    inside as u8 as f32,
                    "{} {y},{x}",
                    t.name()
                );
                let want = if inside { code(y, x, 60) } else { 0.0 };
                assert_eq!(at(&o.depth, 0, y, x), want);
            }
        }
        assert_eq!(o.rgb, s.rgb);
    }
}

#[test]
fn shape_errors_name_transform_and_sample() {
    let s = coded(10, 12);
    let e = CenterCrop::new(11, 4)
        .apply(s.clone(), &mut Rng::seed(0))
        .unwrap_err()
        .to_string();
    assert!(e.contains("CenterCrop") && e.contains("coded"), "{e}");
    let e = RandomCrop::new(4, 13)
        .apply(s.clone(), &mut Rng::seed(0))
        .unwrap_err()
        .to_string();
    assert!(e.contains("RandomCrop") && e.contains("coded"), "{e}");
    let mut bad = s.clone();
    bad.sparse = Some(Tensor::zeros(&[1, 9, 12]));
    for t in [
        Box::new(HFlip::new(1.0)) as Box<dyn Transform>,
        Box::new(Rotate::new(3.0)),
        Box::new(Resize::new(5, 5, ImageInterp::Bicubic)),
        Box::new(ColorJitter::new(0.1, 0.1, 0.1, 0.1)),
        Box::new(EvalCrop::garg()),
    ] {
        let e = t
            .apply(bad.clone(), &mut Rng::seed(0))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(t.name()) && e.contains("coded") && e.contains("sparse"),
            "{e}"
        );
    }
}

#[test]
fn paper_pipelines_produce_their_sizes() {
    let mut r = Rng::seed(0);
    let nyu = random(480, 640, 1);
    let o = pipelines::fastdepth_nyu_train(None)
        .apply(nyu.clone(), &mut r)
        .unwrap();
    assert_eq!(o.hw(), (224, 224));
    o.validate().unwrap();
    assert_eq!(
        pipelines::fastdepth_nyu_val(Some((112, 112)))
            .apply(nyu, &mut r)
            .unwrap()
            .hw(),
        (112, 112)
    );
    let kitti = random(375, 1242, 2);
    let o = pipelines::fastdepth_kitti_train(None)
        .apply(kitti.clone(), &mut r)
        .unwrap();
    assert_eq!(o.hw(), (228, 912));
    let o = pipelines::fastdepth_kitti_val(Some((57, 228)))
        .apply(kitti, &mut r)
        .unwrap();
    assert_eq!(o.hw(), (57, 228));
    let small = random(30, 40, 3);
    for data in [GuideDepthData::Nyu, GuideDepthData::Kitti] {
        let o = pipelines::guidedepth_train(data, Some((24, 32)))
            .apply(small.clone(), &mut r)
            .unwrap();
        assert_eq!(o.hw(), (24, 32));
        let o = pipelines::guidedepth_val(data, Some((12, 16)))
            .apply(small.clone(), &mut r)
            .unwrap();
        assert_eq!(o.hw(), (12, 16));
    }
    assert_eq!(
        pipelines::guidedepth_val(GuideDepthData::Kitti, None).names(),
        ["Resize"]
    );
    let o = pipelines::uwdepth_train(Some((24, 32)))
        .apply(small.clone(), &mut r)
        .unwrap();
    assert_eq!(o.hw(), (24, 32));
    assert!(o.rgb.data().iter().all(|v| (0.0..=1.0).contains(v)));
    assert_eq!(
        pipelines::uwdepth_val(None)
            .apply(small, &mut r)
            .unwrap()
            .hw(),
        (240, 320)
    );
    // The distillation student's pipeline keeps the metric scale: at the same size, every seed
    // leaves the depth values a subset of the input's (nearest resize, flip), never scaled.
    assert_eq!(
        pipelines::kd_student_train(None).names(),
        ["Resize", "ColorJitter", "HFlip"]
    );
    let same = random(24, 32, 4);
    let input: std::collections::HashSet<u32> =
        same.depth.data().iter().map(|v| v.to_bits()).collect();
    for seed in 0..8 {
        let o = pipelines::kd_student_train(Some((24, 32)))
            .apply(same.clone(), &mut Rng::seed(seed))
            .unwrap();
        assert!(o.depth.data().iter().all(|v| input.contains(&v.to_bits())));
    }
    // The U-Net thesis's: the network size out, depth divided by the zoom s ∈ [1, 1.05) (a
    // constant-depth scene stays within [d/1.05, d]), colours within [0, 1].
    assert_eq!(
        pipelines::unet_kitti_train(None).names(),
        [
            "Resize",
            "RandomScale",
            "RandomCrop",
            "ChannelGain",
            "HFlip"
        ]
    );
    let mut flat = random(40, 60, 5);
    flat.depth = flat.depth.map(|_| 20.0);
    for seed in 0..8 {
        let o = pipelines::unet_kitti_train(Some((24, 32)))
            .apply(flat.clone(), &mut Rng::seed(seed))
            .unwrap();
        assert_eq!(o.hw(), (24, 32));
        assert!(o
            .depth
            .data()
            .iter()
            .all(|&d| (20.0 / 1.05..=20.0).contains(&d)));
        assert!(o.rgb.data().iter().all(|v| (0.0..=1.0).contains(v)));
    }
    assert_eq!(
        pipelines::unet_kitti_val(Some((24, 32)))
            .apply(flat, &mut r)
            .unwrap()
            .hw(),
        (24, 32)
    );
    assert_eq!(
        pipelines::fastdepth_nyu_train(None).names(),
        [
            "ResizeBy",
            "Rotate",
            "RandomScale",
            "CenterCrop",
            "HFlip",
            "Resize",
            "ColorJitter"
        ]
    );
}

/// `data/tests/fixtures/augment_resize.safetensors` (tools/fixtures/make_augment_fixtures.py):
/// PyTorch `F.interpolate` (bicubic / bilinear with align_corners=False, nearest-exact).
#[test]
fn image_resize_matches_pytorch() {
    use safetensors::{Dtype, SafeTensors};
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/augment_resize.safetensors"
    );
    let bytes = std::fs::read(path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let load = |name: &str| {
        let v = st.tensor(name).unwrap();
        assert_eq!(v.dtype(), Dtype::F32, "{name}");
        let data: Vec<f32> = v
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect();
        Tensor::from_vec(data, v.shape()).unwrap()
    };
    let mut cases: Vec<String> = st
        .names()
        .iter()
        .filter_map(|n| n.strip_suffix(".x").map(str::to_string))
        .collect();
    cases.sort();
    assert_eq!(cases.len(), 15);
    for case in cases {
        let x = load(&format!("{case}.x"));
        let y = load(&format!("{case}.y"));
        let mode = match case.split('_').next().unwrap() {
            "nearest" => ImageInterp::Nearest,
            "bilinear" => ImageInterp::Bilinear,
            "bicubic" => ImageInterp::Bicubic,
            m => panic!("unknown mode {m}"),
        };
        let got = resize_image(&x, y.shape()[1], y.shape()[2], mode).unwrap();
        let err = got
            .data()
            .iter()
            .zip(y.data())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(err < 2e-6, "{case}: max error {err}");
        if mode == ImageInterp::Nearest {
            assert_eq!(got, y, "{case}");
        }
    }
}

#[test]
fn bilinear_rotation_keeps_constant_interior() {
    let (h, w) = (15, 19);
    let mut s = coded(h, w);
    s.rgb = Tensor::full(&[3, h, w], 0.7);
    let o = rotate_sample(s, 23.0, ImageInterp::Bilinear).unwrap();
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let (sin, cos) = 23f64.to_radians().sin_cos();
    let mut interior = 0;
    for y in 0..h {
        for x in 0..w {
            let (dx, dy) = (x as f64 - cx, y as f64 - cy);
            let (ex, ey) = (cx + dx * cos - dy * sin, cy + dx * sin + dy * cos);
            let v = at(&o.rgb, 1, y, x);
            if ex >= 0.0 && ey >= 0.0 && ex <= (w - 1) as f64 && ey <= (h - 1) as f64 {
                interior += 1;
                assert!((v - 0.7).abs() < 1e-6, "at {y},{x}: {v}");
            } else {
                assert!((0.0..0.7 + 1e-6).contains(&v), "at {y},{x}: {v}");
            }
        }
    }
    assert!(interior > h * w / 2);
}
