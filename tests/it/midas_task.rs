//! MiDaS v2.1 small as a task: its prediction is its relative output aligned per image to the
//! ground truth (seed 003's scoring), and its training target is each image's normalised
//! disparity.

use fathom::autograd::no_grad;
use fathom::data::Batch;
use fathom::experiment::midas_task::normalised_disparity;
use fathom::experiment::{task_for_model, ModelConfig};
use fathom::tensor::{Rng, Tensor};
use fathom::train::Task;

fn midas(h: usize, w: usize) -> Box<dyn Task> {
    let model = ModelConfig {
        name: "midas-small".into(),
        ..ModelConfig::default()
    };
    task_for_model(&model, h, w).unwrap()
}

fn batch(rgb: Tensor<f32>, depth: Tensor<f32>, mask: Tensor<f32>) -> Batch {
    Batch::from_maps(rgb, depth, mask).unwrap()
}

#[test]
fn prediction_is_the_relative_output_aligned_to_the_ground_truth() {
    let task = midas(64, 96);
    task.module().set_training(false);
    let rgb = Tensor::rand_uniform(&[2, 3, 64, 96], 0.0, 1.0, &mut Rng::seed(3));
    let zeros = Tensor::zeros(&[2, 1, 64, 96]);
    let probe = batch(rgb.clone(), zeros.clone(), zeros);
    let r = no_grad(|| task.relative_prediction(&probe))
        .expect("midas-small is relative")
        .unwrap();
    assert_eq!(r.shape(), &[2, 1, 64, 96]);
    // Ground truth whose disparity is exactly affine in the output: 1/d = 0.5·r + 0.2, so
    // d ≤ 5 m; beyond the default protocol's cap (NYU's 10 m) it would be capped.
    let depth = r.map(|v| 1.0 / (0.5 * v + 0.2));
    // Image 1 has no valid pixel: the cap everywhere (MiDaS's s = t = 0).
    let mut mask = Tensor::ones(&[2, 1, 64, 96]);
    let plane = 64 * 96;
    mask.data_mut()[plane..].iter_mut().for_each(|v| *v = 0.0);
    let got = no_grad(|| task.predict(&batch(rgb, depth.clone(), mask))).unwrap();
    let cap = task.eval_options().max_depth as f32;
    for (i, (&g, &d)) in got.data().iter().zip(depth.data()).enumerate() {
        let want = if i < plane { d.min(cap) } else { cap };
        assert!(
            (g - want).abs() <= 1e-3 * want,
            "pixel {i}: predicted {g} m, ground truth {want} m"
        );
    }
}

#[test]
fn the_training_target_is_each_images_normalised_disparity() {
    // Image 0: depths 1, 2, 4, 8 (disparities 1, .5, .25, .125; median .25 (the lower middle, as
    // `torch.median`),
    // mean absolute deviation (.75 + .25 + 0 + .125)/4 = 0.28125); image 1: one invalid pixel.
    let depth = Tensor::from_vec(
        vec![1.0, 2.0, 4.0, 8.0, 2.0, 2.0, 4.0, f32::INFINITY],
        &[2, 1, 2, 2],
    )
    .unwrap();
    let mask = Tensor::ones(&[2, 1, 2, 2]);
    let (t, valid) = normalised_disparity(&depth, &mask).unwrap();
    let s = 0.28125;
    let want0 = [0.75 / s, 0.25 / s, 0.0, -0.125 / s];
    for (i, w) in want0.iter().enumerate() {
        assert!((t.data()[i] as f64 - w).abs() < 1e-6, "image 0 pixel {i}");
    }
    assert_eq!(&valid.data()[4..], &[1.0, 1.0, 1.0, 0.0]);
    assert_eq!(t.data()[7], 0.0, "an invalid pixel's target is 0");
    // Image 1: disparities .5 .5 .25, median .5, deviation (0 + 0 + .25)/3.
    assert!((t.data()[6] as f64 + 0.25 / (0.25 / 3.0)).abs() < 1e-5);
}

#[test]
fn a_training_step_lowers_the_loss_on_a_fixed_batch() {
    let mut task = midas(64, 64);
    let mut rng = Rng::seed(9);
    let rgb = Tensor::rand_uniform(&[2, 3, 64, 64], 0.0, 1.0, &mut rng);
    let depth = Tensor::rand_uniform(&[2, 1, 64, 64], 1.0, 60.0, &mut rng);
    let b = batch(rgb, depth, Tensor::ones(&[2, 1, 64, 64]));
    use fathom::nn::optim::{Adam, AdamConfig, Optimizer};
    let params = fathom::nn::named_parameters(task.module())
        .into_iter()
        .map(|(_, p)| p)
        .collect();
    let mut opt = Adam::new(params, AdamConfig::adam(1e-3));
    let mut losses = vec![];
    for _ in 0..4 {
        let out = task.loss(&b).unwrap();
        losses.push(out.loss.value().item().unwrap());
        let g = out.loss.backward().unwrap();
        opt.step(&g).unwrap();
    }
    assert!(losses.iter().all(|l| l.is_finite()), "{losses:?}");
    assert!(losses[3] < losses[0], "SSI loss did not fall: {losses:?}");
}

#[test]
fn a_metric_model_scored_aligned_gets_an_affine_disparity_back() {
    // model.align on GuideDepth: its metres become disparity, fitted per image to the ground
    // truth's. Ground truth with 1/g = 2/d + 0.05 for GuideDepth's own prediction d (positive:
    // clamp(D/out, D/100, D)) is recovered.
    let model = ModelConfig {
        name: "guidedepth".into(),
        align: true,
        ..ModelConfig::default()
    };
    let task = task_for_model(&model, 64, 64).unwrap();
    task.module().set_training(false);
    let rgb = Tensor::rand_uniform(&[1, 3, 64, 64], 0.0, 1.0, &mut Rng::seed(5));
    let zeros = Tensor::zeros(&[1, 1, 64, 64]);
    let plain = ModelConfig {
        align: false,
        ..model.clone()
    };
    let plain = task_for_model(&plain, 64, 64).unwrap();
    plain.module().set_training(false);
    let d = no_grad(|| plain.predict(&batch(rgb.clone(), zeros.clone(), zeros))).unwrap();
    assert!(
        d.data().iter().all(|&v| v > 0.0),
        "GuideDepth's output is positive"
    );
    let gt = d.map(|v| 1.0 / (2.0 / v + 0.05));
    let got =
        no_grad(|| task.predict(&batch(rgb, gt.clone(), Tensor::ones(&[1, 1, 64, 64])))).unwrap();
    for (i, (&a, &b)) in got.data().iter().zip(gt.data()).enumerate() {
        assert!((a - b).abs() <= 1e-3 * b, "pixel {i}: {a} vs {b}");
    }
}

#[test]
fn an_aligned_task_reports_the_criterion_of_its_own_prediction() {
    // fastai's valid_loss of the U-Net under model.align is its SILog on the unaligned depth.
    let config = |align| ModelConfig {
        name: "unet-resnet34".into(),
        align,
        ..ModelConfig::default()
    };
    let aligned = task_for_model(&config(true), 64, 64).unwrap();
    let plain = task_for_model(&config(false), 64, 64).unwrap();
    aligned.module().set_training(false);
    plain.module().set_training(false);
    let mut rng = Rng::seed(6);
    let rgb = Tensor::rand_uniform(&[2, 3, 64, 64], 0.0, 1.0, &mut rng);
    let depth = Tensor::rand_uniform(&[2, 1, 64, 64], 1.0, 9.0, &mut rng);
    let b = batch(rgb, depth, Tensor::ones(&[2, 1, 64, 64]));
    no_grad(|| {
        let shown = aligned.predict(&b).unwrap();
        let raw = plain.predict(&b).unwrap();
        let got = aligned.val_loss(&b, &shown).unwrap().unwrap();
        let want = plain.val_loss(&b, &raw).unwrap().unwrap();
        assert!((got - want).abs() <= 1e-9 * want.abs(), "{got} vs {want}");
        let on_aligned = plain.val_loss(&b, &shown).unwrap().unwrap();
        assert!(
            (on_aligned - want).abs() > 1e-6,
            "the aligned prediction scores differently"
        );
    });
}
