//! TransCG's sample preparation: the clipping rules on a hand-made image, and its invariants on
//! random batches.

use fathom_data::transcg_prep::TranscgPrep;
use fathom_data::{Batch, SceneMeta};
use fathom_tensor::{Rng, Tensor};
use proptest::prelude::*;

fn batch(raw: Vec<f32>, gt: Vec<f32>, objects: Vec<f32>, shape: &[usize]) -> Batch {
    let mask = gt.iter().map(|&g| (g > 0.0) as u8 as f32).collect();
    let n = shape[0];
    let rgb = Tensor::zeros(&[n, 3, shape[2], shape[3]]);
    let mut b = Batch::from_maps(
        rgb,
        Tensor::from_vec(gt, shape).unwrap(),
        Tensor::from_vec(mask, shape).unwrap(),
    )
    .unwrap();
    b.raw_depth = Some(Tensor::from_vec(raw, shape).unwrap());
    b.object_mask = Some(Tensor::from_vec(objects, shape).unwrap());
    b
}

#[test]
fn clipping_inpainting_and_normalisation_follow_transcg() {
    // 1×1×1×6. Raw: 0.5, 0.6, 0 (hole), 2.0 (beyond 1 m), 0.55, 0.9. The in-range values 0.5,
    // 0.6, 0.55, 0.9 have μ = 0.6375, σ = 0.155624; with c = 1 the window is 0.4819–0.7931, so
    // 0.9 goes too. Holes fill from the nearest kept pixel: [0.5, 0.6, 0.6, 0.55, 0.55, 0.55].
    let b = batch(
        vec![0.5, 0.6, 0.0, 2.0, 0.55, 0.9],
        vec![0.5, 0.6, 0.95, 0.2, 0.55, 0.7],
        vec![0.0, 1.0, 1.0, 1.0, 0.0, 1.0],
        &[1, 1, 1, 6],
    );
    let prep = TranscgPrep {
        raw_sigma: 1.0,
        ..TranscgPrep::default()
    };
    let p = prep.prepare(&b).unwrap();
    let filled = [0.5f64, 0.6, 0.6, 0.55, 0.55, 0.55];
    let mean = filled.iter().sum::<f64>() / 6.0;
    let std = (filled.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / 6.0).sqrt();
    let (lo, hi) = (0.5 - 0.5 * std - 1e-6, 0.6 + 0.5 * std + 1e-6);
    for (got, want) in p.input_depth.data().iter().zip(filled) {
        assert!(
            (*got as f64 - (want - lo) / (hi - lo)).abs() < 1e-6,
            "{got}"
        );
    }
    assert!((p.range[0].0 as f64 - lo).abs() < 1e-7 && (p.range[0].1 as f64 - hi).abs() < 1e-7);
    // Ground truth: 0.95 is out of the raw window, 0.2 below 0.3 m, 0.7 inside both.
    assert_eq!(p.valid.data(), &[1.0, 1.0, 0.0, 0.0, 1.0, 1.0]);
    // Eroded by the cross: a pixel next to an invalid one goes (the image border does not count).
    assert_eq!(p.valid_eroded.data(), &[1.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
    assert_eq!(
        p.loss_mask.as_ref().unwrap().data(),
        &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    );
    assert_eq!(
        p.loss_mask_eroded.as_ref().unwrap().data(),
        &[0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    );
    // The clipped ground truth is inpainted from the nearest kept pixel (0.6 left of the pair).
    assert_eq!(p.target.data(), &[0.5, 0.6, 0.6, 0.55, 0.55, 0.7]);
    assert!(p.empty_inputs.is_empty());
}

#[test]
fn an_isolated_scene_trains_on_every_valid_pixel_and_its_own_c_applies() {
    // The image of the first test with the sample's own c = 1 (its prep says 2.5) and no object
    // anywhere: an isolated scene's loss masks are the valid pixels all the same.
    let mut b = batch(
        vec![0.5, 0.6, 0.0, 2.0, 0.55, 0.9],
        vec![0.5, 0.6, 0.95, 0.2, 0.55, 0.7],
        vec![0.0; 6],
        &[1, 1, 1, 6],
    );
    b.scene = vec![Some(SceneMeta {
        isolated: true,
        raw_sigma: 1.0,
    })];
    let prep = TranscgPrep {
        raw_sigma: 2.5,
        ..TranscgPrep::default()
    };
    let p = prep.prepare(&b).unwrap();
    // With c = 1 the 0.9 reading and the 0.95 ground truth are clipped (c = 2.5 would keep them).
    assert_eq!(p.valid.data(), &[1.0, 1.0, 0.0, 0.0, 1.0, 1.0]);
    assert_eq!(p.loss_mask.as_ref().unwrap().data(), p.valid.data());
    assert_eq!(
        p.loss_mask_eroded.as_ref().unwrap().data(),
        p.valid_eroded.data()
    );
    b.scene = vec![None];
    let p = prep.prepare(&b).unwrap();
    assert_eq!(p.valid.data(), &[1.0, 1.0, 1.0, 0.0, 1.0, 1.0]);
    assert!(p
        .loss_mask
        .as_ref()
        .unwrap()
        .data()
        .iter()
        .all(|&v| v == 0.0));
}

#[test]
fn an_empty_raw_depth_is_reported_and_a_missing_one_is_an_error() {
    let mut b = batch(vec![0.0; 4], vec![0.5; 4], vec![1.0; 4], &[1, 1, 2, 2]);
    let p = TranscgPrep::default().prepare(&b).unwrap();
    assert_eq!(p.empty_inputs, vec![0]);
    assert!(p.input_depth.data().iter().all(|&v| (v - 0.5).abs() < 1e-6));
    b.raw_depth = None;
    let e = TranscgPrep::default().prepare(&b).unwrap_err().to_string();
    assert!(e.contains("raw_depth"), "{e}");
    let mut b = batch(vec![0.5; 4], vec![0.5; 4], vec![1.0; 4], &[1, 1, 2, 2]);
    b.object_mask = Some(Tensor::zeros(&[1, 1, 2, 3]));
    let e = TranscgPrep::default().prepare(&b).unwrap_err().to_string();
    assert!(e.contains("object_mask"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn prepared_maps_keep_their_invariants(seed in 0u64..1_000_000, h in 1usize..9, w in 1usize..9, sigma in 0.5f64..2.5) {
        let mut rng = Rng::seed(seed);
        let shape = [2, 1, h, w];
        let u = |rng: &mut Rng| Tensor::<f32>::rand_uniform(&shape, 0.0, 1.0, rng);
        let (a, bb, c, d) = (u(&mut rng), u(&mut rng), u(&mut rng), u(&mut rng));
        let gt: Vec<f32> = a.data().iter().map(|v| 0.1 + 1.2 * v).collect();
        let raw: Vec<f32> = gt.iter().zip(bb.data()).map(|(&g, &h)| if h < 0.3 { 0.0 } else { g }).collect();
        let gt: Vec<f32> = gt.iter().zip(c.data()).map(|(&g, &m)| if m < 0.1 { 0.0 } else { g }).collect();
        let objects: Vec<f32> = d.data().iter().map(|&v| (v < 0.4) as u8 as f32).collect();
        let b = batch(raw.clone(), gt.clone(), objects.clone(), &shape);
        let prep = TranscgPrep { raw_sigma: sigma, ..TranscgPrep::default() };
        let p = prep.prepare(&b).unwrap();
        let plane = h * w;
        for i in 0..2 {
            let (lo, hi) = p.range[i];
            for j in i * plane..(i + 1) * plane {
                let x = p.input_depth.data()[j];
                prop_assert!((0.0..=1.0).contains(&x), "input {x}");
                let back = x * (hi - lo) + lo;
                let valid = p.valid.data()[j] != 0.0;
                // Read back, the input is a raw depth of the same image inside the range (or 0
                // for an image with none).
                if !p.empty_inputs.contains(&i) {
                    prop_assert!((0.3 - 1e-5..=1.0 + 1e-5).contains(&back), "raw read back {back}");
                    prop_assert!(raw[i * plane..(i + 1) * plane].iter().any(|&r| (r - back).abs() < 1e-5));
                }
                if valid {
                    prop_assert!(gt[j] >= 0.3 && gt[j] <= 1.0);
                    prop_assert_eq!(p.target.data()[j], gt[j]);
                }
                let object = objects[j] != 0.0;
                prop_assert_eq!(p.loss_mask.as_ref().unwrap().data()[j] != 0.0, valid && object);
                let eroded = p.valid_eroded.data()[j] != 0.0;
                prop_assert!(!eroded || valid);
                prop_assert_eq!(p.loss_mask_eroded.as_ref().unwrap().data()[j] != 0.0, eroded && object);
            }
        }
    }
}
