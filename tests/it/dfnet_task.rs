//! DFNet as a task: TransCG's preparation feeds it, its loss reaches every layer, its prediction
//! is the de-normalised output, and missing inputs are clear errors.

use fathom::autograd::no_grad;
use fathom::data::{Batch, Intrinsics};
use fathom::experiment::{task_for_model, ModelConfig};
use fathom::nn::named_parameters;
use fathom::tensor::{Rng, Tensor};
use fathom::train::Task;

fn dfnet(h: usize, w: usize) -> Box<dyn Task> {
    let model = ModelConfig {
        name: "dfnet".into(),
        ..ModelConfig::default()
    };
    task_for_model(&model, h, w).unwrap()
}

/// A tabletop-like batch: ground truth in 0.4–0.9 m, the raw depth equal to it with a fifth of
/// the pixels missing and the missing ones on the "objects" (the left third of each image).
pub fn transparent_batch(n: usize, h: usize, w: usize, seed: u64) -> Batch {
    let mut rng = Rng::seed(seed);
    let depth = Tensor::rand_uniform(&[n, 1, h, w], 0.4, 0.9, &mut rng);
    let rgb = Tensor::rand_uniform(&[n, 3, h, w], 0.0, 1.0, &mut rng);
    let holes = Tensor::<f32>::rand_uniform(&[n, 1, h, w], 0.0, 1.0, &mut rng);
    let mut b = Batch::from_maps(rgb, depth.clone(), Tensor::ones(&[n, 1, h, w])).unwrap();
    let objects: Vec<f32> = (0..n * h * w)
        .map(|i| ((i % w) < w / 3) as u8 as f32)
        .collect();
    let raw: Vec<f32> = depth
        .data()
        .iter()
        .zip(holes.data())
        .zip(&objects)
        .map(|((&d, &u), &o)| if o != 0.0 && u < 0.6 { 0.0 } else { d })
        .collect();
    b.raw_depth = Some(Tensor::from_vec(raw, &[n, 1, h, w]).unwrap());
    b.object_mask = Some(Tensor::from_vec(objects, &[n, 1, h, w]).unwrap());
    let k = Intrinsics {
        fx: 0.9 * w as f64,
        fy: 0.9 * w as f64,
        cx: (w as f64 - 1.0) / 2.0,
        cy: (h as f64 - 1.0) / 2.0,
    };
    b.intrinsics = vec![Some(k); n];
    b
}

#[test]
fn loss_reaches_every_layer_and_reports_its_two_terms() {
    let mut task = dfnet(32, 48);
    let b = transparent_batch(2, 32, 48, 1);
    let out = task.loss(&b).unwrap();
    let names: Vec<&str> = out.parts.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["mse", "normal"]);
    let (mse, normal) = (out.parts[0].1, out.parts[1].1);
    assert!(mse > 0.0 && normal > 0.0 && normal <= 2.0, "{mse} {normal}");
    let total = out.loss.value().item().unwrap() as f64;
    assert!(
        (total - (mse + 0.001 * normal)).abs() <= 1e-6 * total,
        "{total}"
    );
    let grads = out.loss.backward().unwrap();
    for (name, p) in named_parameters(task.module()) {
        if name.ends_with(".weight") && (name.starts_with("first.") || name.starts_with("final.")) {
            let g = grads
                .get(&p.var())
                .unwrap_or_else(|| panic!("no gradient for {name}"));
            assert!(g.data().iter().any(|v| *v != 0.0), "{name}: zero gradient");
        }
    }
}

#[test]
fn prediction_is_the_output_read_back_in_metres() {
    let task = dfnet(32, 48);
    task.module().set_training(false);
    let b = transparent_batch(2, 32, 48, 2);
    let pred = no_grad(|| task.predict(&b)).unwrap();
    assert_eq!(pred.shape(), &[2, 1, 32, 48]);
    // The same weights on the same raw depth scaled by 1.2 and shifted by −0.1 m (still inside 0.3–1 m): the input
    // normalisation removes the affine change, so the metres follow it exactly.
    let mut moved = b.clone();
    moved.raw_depth =
        Some(
            b.raw_depth
                .as_ref()
                .unwrap()
                .map(|d| if d > 0.0 { 1.2 * d - 0.1 } else { 0.0 }),
        );
    let pred2 = no_grad(|| task.predict(&moved)).unwrap();
    for (a, c) in pred.data().iter().zip(pred2.data()) {
        assert!((1.2 * a - 0.1 - c).abs() < 2e-4, "{a} → {c}");
    }
}

#[test]
fn missing_inputs_are_errors_naming_them() {
    let task = dfnet(32, 48);
    task.module().set_training(false);
    let mut b = transparent_batch(2, 32, 48, 3);
    b.raw_depth = None;
    let e = no_grad(|| task.predict(&b)).unwrap_err().to_string();
    assert!(e.contains("raw_depth"), "{e}");

    let mut b = transparent_batch(2, 32, 48, 3);
    let mut raw = b.raw_depth.clone().unwrap();
    let plane = 32 * 48;
    let mut data = raw.data().to_vec();
    data[plane..].iter_mut().for_each(|v| *v = 0.0);
    raw = Tensor::from_vec(data, raw.shape()).unwrap();
    b.raw_depth = Some(raw);
    // An image with nothing to complete from gets TransCG's answer, about 0 m; the other is
    // unaffected.
    let p = no_grad(|| task.predict(&b)).unwrap();
    assert!(
        p.data()[plane..].iter().all(|v| v.abs() <= 1e-5),
        "{:?}",
        &p.data()[plane..plane + 4]
    );
    assert!(p.data()[..plane]
        .iter()
        .all(|v| v.is_finite() && v.abs() > 1e-3));

    let mut task = dfnet(32, 48);
    let mut b = transparent_batch(2, 32, 48, 3);
    b.intrinsics[1] = None;
    let e = task.loss(&b).err().expect("no intrinsics").to_string();
    assert!(e.contains(&b.names[1]) && e.contains("intrinsics"), "{e}");

    // Intrinsics of the native 1280×720 image left unscaled on a 32×48 one.
    let mut b = transparent_batch(2, 32, 48, 3);
    b.intrinsics[0] = Some(Intrinsics {
        fx: 910.0,
        fy: 910.0,
        cx: 640.0,
        cy: 360.0,
    });
    let e = task.loss(&b).err().expect("native intrinsics").to_string();
    assert!(e.contains(&b.names[0]) && e.contains("32×48"), "{e}");

    let mut b = transparent_batch(2, 32, 48, 3);
    b.object_mask = None;
    let e = task.loss(&b).err().expect("no object mask").to_string();
    assert!(e.contains("object_mask"), "{e}");

    let model = ModelConfig {
        name: "dfnet".into(),
        ..ModelConfig::default()
    };
    let e = task_for_model(&model, 30, 48)
        .err()
        .expect("30 rows")
        .to_string();
    assert!(e.contains("16"), "{e}");
}

#[test]
fn model_refine_refines_the_prediction_with_the_raw_depth() {
    use fathom::experiment::refined::refine_batch;
    let (h, w) = (32, 48);
    let refined = task_for_model(
        &ModelConfig {
            name: "dfnet".into(),
            refine: true,
            ..ModelConfig::default()
        },
        h,
        w,
    )
    .unwrap();
    let plain = task_for_model(
        &ModelConfig {
            name: "dfnet".into(),
            ..ModelConfig::default()
        },
        h,
        w,
    )
    .unwrap();
    let b = transparent_batch(2, h, w, 4);
    for t in [&refined, &plain] {
        t.module().set_training(false);
    }
    let p = no_grad(|| plain.predict(&b)).unwrap();
    let r = no_grad(|| refined.predict(&b)).unwrap();
    let want = refine_batch(&b, &p, &Default::default(), &Default::default()).unwrap();
    assert_eq!(r.shape(), p.shape());
    assert_eq!(r.data(), want.data());
    assert!(r
        .data()
        .iter()
        .zip(p.data())
        .any(|(a, b)| (a - b).abs() > 1e-4));
    // The loss is the wrapped task's, on the unrefined network.
    let mut refined = refined;
    assert!(refined.loss(&b).is_ok());
    let mut no_raw = b.clone();
    no_raw.raw_depth = None;
    let e = refine_batch(&no_raw, &p, &Default::default(), &Default::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("raw depth"), "{e}");
}
