//! Depth metrics against numpy references (per image, image mean, pixel pooled), crops and masks.

use crate::loss_fixture;
use fathom_nn::metrics::*;
use fathom_tensor::Tensor;
use fathom_testkit::assert_tensor_close as assert_close;

#[test]
fn metrics_match_numpy_reference() {
    let fx = loss_fixture();
    let mut n = 0;
    for (case, q) in &fx.cases {
        if q["kind"] != "metrics" {
            continue;
        }
        n += 1;
        let names: Vec<String> = q["names"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string())
            .collect();
        // The crop (when the case has one) goes in as a mask here; `crop_option_equals_the_mask`
        // checks the option against the mask.
        let mut o = EvalOptions::kitti()
            .with_thresholds(&[1.05, 1.10])
            .with_crop(Crop::None);
        o.min_depth = q["min_depth"].as_f64().unwrap();
        o.max_depth = q["max_depth"].as_f64().unwrap();
        let pred = fx.get::<f64>(case, "pred");
        let gt = fx.get::<f64>(case, "gt");
        let (k, h, w) = (gt.shape()[0], gt.shape()[1], gt.shape()[2]);
        let crop = (!q["crop"].is_null()).then(|| {
            let c: Vec<usize> = q["crop"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap() as usize)
                .collect();
            assert_eq!(
                garg_crop_bounds(h, w).to_vec(),
                c,
                "{case}: Garg crop bounds"
            );
            garg_crop::<f64>(h, w)
        });
        let mut acc = MetricAccumulator::new(o.clone());
        let per = fx.get::<f64>(case, "per_image");
        for i in 0..k {
            let p = pred.narrow(0, i, 1).unwrap().reshape(&[h, w]).unwrap();
            let g = gt.narrow(0, i, 1).unwrap().reshape(&[h, w]).unwrap();
            let m = acc.add(&p, &g, crop.as_ref()).unwrap().unwrap();
            let got: Vec<f64> = m.named().iter().map(|x| x.1).collect();
            let got_names: Vec<String> = m.named().into_iter().map(|x| x.0).collect();
            assert_eq!(got_names, names);
            let want = per
                .narrow(0, i, 1)
                .unwrap()
                .reshape(&[names.len()])
                .unwrap();
            assert_close(
                &format!("{case} image {i}"),
                &Tensor::from_vec(got, &[names.len()]).unwrap(),
                &want,
                1e-10,
                1e-12,
            );
            // The one-image function agrees with the accumulator.
            assert_eq!(compute(&p, &g, crop.as_ref(), &o).unwrap().unwrap(), m);
        }
        let s = acc.summary();
        assert_eq!((s.images, s.skipped), (k, 0));
        for (role, m) in [
            ("image_mean", s.image_mean.unwrap()),
            ("pixel_pooled", s.pixel_pooled.unwrap()),
        ] {
            let got: Vec<f64> = m.named().iter().map(|x| x.1).collect();
            assert_close(
                &format!("{case} {role}"),
                &Tensor::from_vec(got, &[names.len()]).unwrap(),
                &fx.get::<f64>(case, role),
                1e-10,
                1e-12,
            );
        }
        // add_batch over the [K, H, W] stack gives the same per-image values.
        let mut acc2 = MetricAccumulator::new(o.clone());
        acc2.add_batch(&pred, &gt, crop.as_ref()).unwrap();
        assert_eq!(acc2.per_image(), acc.per_image());
    }
    assert_eq!(n, 2);
}

#[test]
fn known_values_by_hand() {
    // g = [1, 2, 4], p = [2, 2, 2].
    let g = Tensor::from_vec(vec![1.0f64, 2.0, 4.0], &[3]).unwrap();
    let p = Tensor::from_vec(vec![2.0f64, 2.0, 2.0], &[3]).unwrap();
    let o = EvalOptions::kitti();
    let m = compute(&p, &g, None, &o).unwrap().unwrap();
    assert_eq!(m.pixels, 3);
    assert_eq!(m.delta(1.25), Some(1.0 / 3.0)); // only p = g
    assert_eq!(m.get("delta3"), Some(1.0 / 3.0)); // ratio 2 > 1.953
    assert!((m.abs_rel - (1.0 + 0.0 + 0.5) / 3.0).abs() < 1e-15);
    assert!((m.sq_rel - (1.0 + 0.0 + 1.0) / 3.0).abs() < 1e-15);
    assert!((m.sq_rel_kitti - (1.0 + 0.0 + 0.25) / 3.0).abs() < 1e-15);
    assert!((m.rmse - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
    assert!((m.mae - 1.0).abs() < 1e-15);
    // d = ln g − ln p = [−ln2, 0, ln2]: mean 0, so SILog = 100·rmse_log.
    let l2 = 2f64.ln();
    assert!((m.rmse_log - (2.0 * l2 * l2 / 3.0).sqrt()).abs() < 1e-15);
    assert!((m.silog - 100.0 * m.rmse_log).abs() < 1e-12);
    // iRMSE in 1/km: 1000·[1 − 1/2, 0, 1/4 − 1/2].
    assert!((m.irmse - (1000.0f64.powi(2) * (0.25 + 0.0625) / 3.0).sqrt()).abs() < 1e-9);
    // Capped out: g = 100 m is beyond KITTI's 80 m and skipped; the prediction 500 is clipped.
    let g = Tensor::from_vec(vec![100.0f64, 10.0], &[2]).unwrap();
    let p = Tensor::from_vec(vec![1.0f64, 500.0], &[2]).unwrap();
    let m = compute(&p, &g, None, &o).unwrap().unwrap();
    assert_eq!(m.pixels, 1);
    assert!((m.mae - 70.0).abs() < 1e-12);
}

#[test]
fn image_mean_differs_from_pixel_pooled_and_empty_images_are_skipped() {
    let o = EvalOptions::nyu();
    let mut acc = MetricAccumulator::new(o);
    // Image 1: one pixel, error 1. Image 2: three pixels, error 0.
    acc.add(
        &Tensor::from_vec(vec![2.0f64], &[1]).unwrap(),
        &Tensor::from_vec(vec![1.0], &[1]).unwrap(),
        None,
    )
    .unwrap();
    acc.add(
        &Tensor::from_vec(vec![3.0f64; 3], &[3]).unwrap(),
        &Tensor::from_vec(vec![3.0; 3], &[3]).unwrap(),
        None,
    )
    .unwrap();
    // Image 3: every ground-truth pixel invalid (0) → skipped.
    assert!(acc
        .add(
            &Tensor::from_vec(vec![3.0f64; 2], &[2]).unwrap(),
            &Tensor::zeros(&[2]),
            None
        )
        .unwrap()
        .is_none());
    let s = acc.summary();
    assert_eq!((s.images, s.skipped), (2, 1));
    assert!((s.image_mean.unwrap().mae - 0.5).abs() < 1e-15);
    assert!((s.pixel_pooled.unwrap().mae - 0.25).abs() < 1e-15);
    assert!(MetricAccumulator::new(EvalOptions::nyu())
        .summary()
        .image_mean
        .is_none());
}

#[test]
fn crop_masks() {
    let m = nyu_eigen_crop::<f64>(480, 640);
    assert_eq!(m.sum_all(), (426 * 560) as f64);
    assert_eq!(m.get(&[45, 41]).unwrap(), 1.0);
    assert_eq!(m.get(&[44, 41]).unwrap(), 0.0);
    assert_eq!(m.get(&[470, 600]).unwrap(), 1.0);
    assert_eq!(m.get(&[471, 600]).unwrap(), 0.0);
    assert_eq!(m.get(&[470, 601]).unwrap(), 0.0);
    // KITTI 375×1242: monodepth2's integer bounds.
    assert_eq!(garg_crop_bounds(375, 1242), [153, 371, 44, 1197]);
    assert_eq!(kitti_eigen_crop_bounds(375, 1242), [124, 342, 44, 1197]);
    let g = garg_crop::<f32>(375, 1242);
    assert_eq!(g.sum_all(), ((371 - 153) * (1197 - 44)) as f32);
    let r = depth_range_mask(
        &Tensor::from_vec(vec![0.0f64, 1e-3, 5.0, 80.0, f64::NAN], &[5]).unwrap(),
        1e-3,
        80.0,
    );
    assert_eq!(r.data(), &[0.0, 0.0, 1.0, 0.0, 0.0]);
    assert_eq!(delta_name(1.05), "delta_1.05");
    assert_eq!(delta_name(1.25 * 1.25), "delta2");
}

#[test]
fn crop_option_equals_the_mask() {
    // Random maps of a few sizes: each protocol crop given as an option scores exactly what the
    // same rectangle given as a mask scores, per image of an N×1×H×W batch.
    let mut rng = fathom_tensor::Rng::seed(4);
    for (h, w) in [(375, 1242), (48, 64), (480, 640), (13, 17)] {
        let g = Tensor::<f64>::rand_uniform(&[2, 1, h, w], 0.5, 9.0, &mut rng);
        let p = Tensor::<f64>::rand_uniform(&[2, 1, h, w], 0.5, 9.0, &mut rng);
        for crop in [
            Crop::Garg,
            Crop::KittiEigen,
            Crop::NyuEigen,
            Crop::GuideDepthNyu,
        ] {
            let [r0, r1, c0, c1] = crop.bounds(h, w).unwrap();
            assert!(
                r0 < r1 && r1 <= h && c0 < c1 && c1 <= w,
                "{crop:?} at {h}×{w}"
            );
            let mask = Tensor::from_vec(
                (0..h * w)
                    .map(|i| {
                        let (r, c) = (i / w, i % w);
                        if r >= r0 && r < r1 && c >= c0 && c < c1 {
                            1.0
                        } else {
                            0.0
                        }
                    })
                    .collect(),
                &[h, w],
            )
            .unwrap();
            let base = EvalOptions::nyu().with_crop(Crop::None);
            let mut by_mask = MetricAccumulator::new(base.clone());
            by_mask.add_batch(&p, &g, Some(&mask)).unwrap();
            let mut by_option = MetricAccumulator::new(base.with_crop(crop));
            by_option.add_batch(&p, &g, None).unwrap();
            assert_eq!(
                by_option.per_image(),
                by_mask.per_image(),
                "{crop:?} at {h}×{w}"
            );
            let mut whole = MetricAccumulator::new(EvalOptions::nyu().with_crop(Crop::None));
            whole.add_batch(&p, &g, None).unwrap();
            assert!(whole.per_image()[0].pixels > by_option.per_image()[0].pixels);
        }
    }
    // The fixed crops at their native size.
    assert_eq!(Crop::NyuEigen.bounds(480, 640), Some([45, 471, 41, 601]));
    assert_eq!(
        Crop::GuideDepthNyu.bounds(480, 640),
        Some([20, 460, 24, 616])
    );
    assert_eq!(
        Crop::Garg.bounds(375, 1242),
        Some(garg_crop_bounds(375, 1242))
    );
    assert_eq!(Crop::None.bounds(480, 640), None);
}

#[test]
fn image_median_and_depth_ranges() {
    // Three images of two pixels each, g = [1, 4], with errors chosen per image.
    let g = Tensor::from_vec(vec![1.0f64, 4.0], &[2]).unwrap();
    let preds = [[1.5, 4.0], [1.0, 6.0], [2.0, 4.5]];
    let o = EvalOptions::nyu().with_crop(Crop::None);
    let mut all = MetricAccumulator::new(o.clone());
    let mut near = MetricAccumulator::new(o.clone().below(2.0));
    for p in preds {
        let p = Tensor::from_vec(p.to_vec(), &[2]).unwrap();
        all.add(&p, &g, None).unwrap();
        near.add(&p, &g, None).unwrap();
    }
    // Per-image MAE: (0.5 + 0)/2, (0 + 2)/2, (1 + 0.5)/2 = 0.25, 1, 0.75 → mean 2/3, median 0.75.
    let s = all.summary();
    assert!((s.image_mean.as_ref().unwrap().mae - 2.0 / 3.0).abs() < 1e-15);
    assert!((s.image_median.as_ref().unwrap().mae - 0.75).abs() < 1e-15);
    assert_eq!(s.image_median.unwrap().pixels, 6);
    // Below 2 m only g = 1 is scored: MAE 0.5, 0, 1 → mean 0.5, median 0.5.
    let n = near.summary();
    assert_eq!(n.images, 3);
    assert!((n.image_mean.as_ref().unwrap().mae - 0.5).abs() < 1e-15);
    assert!((n.image_median.as_ref().unwrap().mae - 0.5).abs() < 1e-15);
    assert_eq!(n.pixel_pooled.unwrap().pixels, 3);
    // An even count takes the mean of the middle two; a range keeps the protocol's clipping
    // (a 15 m prediction of 1 m ground truth is clipped to 10 m, not to the 2 m range).
    let mut two = MetricAccumulator::new(o.clone().below(2.0));
    for p in [1.5, 15.0] {
        two.add(
            &Tensor::from_vec(vec![p], &[1]).unwrap(),
            &Tensor::from_vec(vec![1.0f64], &[1]).unwrap(),
            None,
        )
        .unwrap();
    }
    let t = two.summary();
    assert!((t.image_median.unwrap().mae - (0.5 + 9.0) / 2.0).abs() < 1e-12);
    // Ground truth at or above the range is left out; an image with none is skipped.
    let mut none = MetricAccumulator::new(o.below(1.0));
    assert!(none.add(&g, &g, None).unwrap().is_none());
}

#[test]
fn scale_shift_alignment_matches_numpy_reference() {
    let fx = loss_fixture();
    let mut n = 0;
    for (case, q) in &fx.cases {
        if q["kind"] != "align" {
            continue;
        }
        n += 1;
        let cap = q["cap"].as_f64().unwrap();
        let got = align_disparity_to_depth(
            &fx.get::<f64>(case, "disp"),
            &fx.get::<f64>(case, "gt"),
            Some(&fx.get::<f64>(case, "m")),
            cap,
        )
        .unwrap();
        assert_close(case, &got, &fx.get::<f64>(case, "depth"), 1e-10, 1e-12);
    }
    assert_eq!(n, 2, "alignment cases in the fixture");
}

#[test]
fn scale_shift_alignment_recovers_an_affine_disparity_and_caps_it() {
    // disparity = 4·(1/g) − 0.1: the alignment must give g back, except where g is beyond the
    // cap (there the cap), and a NaN must stay NaN.
    let g = Tensor::<f64>::from_vec(vec![1.0, 2.0, 5.0, 10.0, 40.0, 100.0], &[1, 1, 2, 3]).unwrap();
    let mut disp = g.map(|d| 4.0 / d - 0.1);
    let got = align_disparity_to_depth(&disp, &g, None, 50.0).unwrap();
    let want = Tensor::from_vec(vec![1.0, 2.0, 5.0, 10.0, 40.0, 50.0], &[1, 1, 2, 3]).unwrap();
    assert_close("affine", &got, &want, 1e-9, 1e-12);
    disp.data_mut()[0] = f64::NAN;
    let mask = Tensor::from_vec(vec![0.0, 1.0, 1.0, 1.0, 1.0, 1.0], &[1, 1, 2, 3]).unwrap();
    let got = align_disparity_to_depth(&disp, &g, Some(&mask), 50.0).unwrap();
    assert!(got.data()[0].is_nan(), "a NaN prediction stays NaN");
    // Unmasked, the NaN takes no part in the fit: the other pixels are still recovered.
    let got = align_disparity_to_depth(&disp, &g, None, 50.0).unwrap();
    assert!(got.data()[0].is_nan());
    assert!((got.data()[1] - 2.0).abs() < 1e-9, "{:?}", got.data());
    assert!((got.data()[1] - 2.0).abs() < 1e-9);
    assert!(align_disparity_to_depth(&disp, &g, None, 0.0).is_err());
    assert!(
        align_disparity_to_depth(&disp, &g.reshape(&[1, 1, 3, 2]).unwrap(), None, 80.0).is_err()
    );
}
