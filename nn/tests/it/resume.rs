//! A run interrupted at a checkpoint and resumed reproduces the loss sequence of an uninterrupted
//! run exactly (weights, AdamW moments, BatchNorm statistics, dropout generator, data generator).

use fathom_autograd::Var;
use fathom_nn::layers::{Activation, BatchNorm2d, Conv2d, Dropout, Sequential};
use fathom_nn::optim::{Adam, AdamConfig, Optimizer};
use fathom_nn::train_state::{load_training, save_training, Progress};
use fathom_nn::{named_parameters, Forward, Module};
use fathom_tensor::ops::nn::Conv2dOptions;
use fathom_tensor::{Rng, Tensor};

fn net() -> Sequential<f32> {
    let mut rng = Rng::seed(11);
    Sequential::new()
        .push(Conv2d::new(
            2,
            4,
            3,
            Conv2dOptions::new().padding(1),
            true,
            &mut rng,
        ))
        .push(BatchNorm2d::new(4))
        .push(Activation::Relu)
        .push(Dropout::new_2d(0.3, 99))
        .push(Conv2d::new(4, 1, 1, Conv2dOptions::new(), true, &mut rng))
}

fn optimizer(m: &Sequential<f32>) -> Adam<f32> {
    Adam::new(
        named_parameters(m).into_iter().map(|(_, p)| p).collect(),
        AdamConfig::adamw(1e-2),
    )
}

/// One step on a batch drawn from `rng`; returns the loss.
fn step(m: &Sequential<f32>, opt: &mut Adam<f32>, rng: &mut Rng) -> f32 {
    let x = Tensor::rand_uniform(&[3, 2, 6, 6], -1.0, 1.0, rng);
    let target = x.narrow(1, 0, 1).unwrap().mul_scalar(0.5);
    let y = m.forward(&Var::constant(x)).unwrap();
    let loss = y.sub(&Var::constant(target)).unwrap().square().mean_all();
    let g = loss.backward().unwrap();
    opt.step(&g).unwrap();
    loss.value().item().unwrap()
}

#[test]
fn a_resumed_run_reproduces_the_uninterrupted_losses_exactly() {
    let m = net();
    let (mut opt, mut rng) = (optimizer(&m), Rng::seed(5));
    let straight: Vec<f32> = (0..8).map(|_| step(&m, &mut opt, &mut rng)).collect();

    let dir = std::env::temp_dir().join(format!("fathom-resume-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let ckpt = dir.join("state.safetensors");
    let first = net();
    let mut o1 = optimizer(&first);
    let mut r1 = Rng::seed(5);
    let mut resumed: Vec<f32> = (0..5).map(|_| step(&first, &mut o1, &mut r1)).collect();
    save_training(
        &ckpt,
        &first,
        &o1,
        &Progress {
            epoch: 0,
            step: 5,
            rng: r1,
        },
    )
    .unwrap();
    drop((first, o1));

    // A fresh process would build the model from another seed; loading must overwrite everything.
    let second = net();
    for (_, p) in named_parameters(&second) {
        p.set(p.value().map(|v| v + 1.0)).unwrap();
    }
    let mut o2 = optimizer(&second);
    let progress = load_training(&ckpt, &second, &mut o2).unwrap();
    assert_eq!(progress.step, 5);
    let mut r2 = progress.rng;
    resumed.extend((0..3).map(|_| step(&second, &mut o2, &mut r2)));
    assert_eq!(resumed, straight, "loss sequence after resume");
    assert!(
        straight.last().unwrap() < straight.first().unwrap(),
        "the loss falls: {straight:?}"
    );

    // A checkpoint of another architecture is refused, naming the key and the file.
    let bad = Sequential::<f32>::new().push(Conv2d::new(
        2,
        8,
        3,
        Conv2dOptions::new(),
        true,
        &mut Rng::seed(0),
    ));
    let mut o4 = optimizer(&bad);
    let e = load_training(&ckpt, &bad, &mut o4).unwrap_err().to_string();
    assert!(
        e.contains("model.0.weight") && e.contains("state.safetensors"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Rewrites the checkpoint at `path` with tensor `key` replaced by `(dtype, shape, bytes)`,
/// keeping every other tensor and the metadata.
fn replace_entry(
    path: &std::path::Path,
    key: &str,
    dtype: safetensors::Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
) {
    let data = std::fs::read(path).unwrap();
    let (_, meta) = safetensors::SafeTensors::read_metadata(&data).unwrap();
    let st = safetensors::SafeTensors::deserialize(&data).unwrap();
    let mut owned: Vec<(String, safetensors::Dtype, Vec<usize>, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .map(|(n, t)| (n, t.dtype(), t.shape().to_vec(), t.data().to_vec()))
        .collect();
    let slot = owned
        .iter_mut()
        .find(|e| e.0 == key)
        .unwrap_or_else(|| panic!("no {key}"));
    *slot = (key.to_string(), dtype, shape, bytes);
    let views: Vec<(String, safetensors::tensor::TensorView)> = owned
        .iter()
        .map(|(n, d, s, b)| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(*d, s.clone(), b).unwrap(),
            )
        })
        .collect();
    std::fs::write(
        path,
        safetensors::serialize(views, meta.metadata().clone()).unwrap(),
    )
    .unwrap();
}

#[test]
fn counters_and_generator_states_are_read_with_dtype_and_shape_checks() {
    use safetensors::Dtype;
    let dir = std::env::temp_dir().join(format!("fathom-resume-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let m = net();
    let opt = optimizer(&m);
    let progress = Progress {
        epoch: 1,
        step: 3,
        rng: Rng::seed(2),
    };
    let mut counter = None;
    let mut generator = None;
    m.visit("", &mut |name, e| match e {
        fathom_nn::Entry::Counter(_) => counter = Some(format!("model.{name}")),
        fathom_nn::Entry::Rng(_) => generator = Some(format!("rng.{name}")),
        _ => {}
    });
    let (counter, generator) = (
        counter.expect("a BatchNorm counter"),
        generator.expect("a dropout generator"),
    );
    // (what, tensor name, dtype, shape, bytes)
    type Case<'a> = (&'a str, &'a String, Dtype, Vec<usize>, Vec<u8>);
    let cases: Vec<Case> = vec![
        (
            "counter as F32",
            &counter,
            Dtype::F32,
            vec![],
            3.0f32.to_le_bytes().to_vec(),
        ),
        (
            "counter of two",
            &counter,
            Dtype::I64,
            vec![2],
            [0u8; 16].to_vec(),
        ),
        (
            "generator as F32",
            &generator,
            Dtype::F32,
            vec![12],
            [0u8; 48].to_vec(),
        ),
        (
            "generator too short",
            &generator,
            Dtype::U8,
            vec![40],
            [0u8; 40].to_vec(),
        ),
    ];
    for (what, key, dtype, shape, bytes) in cases {
        let ckpt = dir.join("state.safetensors");
        save_training(&ckpt, &m, &opt, &progress).unwrap();
        replace_entry(&ckpt, key, dtype, shape, bytes);
        let fresh = net();
        let mut o = optimizer(&fresh);
        let e = load_training(&ckpt, &fresh, &mut o)
            .err()
            .unwrap_or_else(|| panic!("{what}: a bad entry must not load"))
            .to_string();
        assert!(
            e.contains(key.as_str()) && e.contains("state.safetensors"),
            "{what}: {e}"
        );
    }
    // The untouched checkpoint loads, and the counter keeps its value.
    let ckpt = dir.join("state.safetensors");
    save_training(&ckpt, &m, &opt, &progress).unwrap();
    let fresh = net();
    let mut o = optimizer(&fresh);
    assert_eq!(load_training(&ckpt, &fresh, &mut o).unwrap().step, 3);
    std::fs::remove_dir_all(&dir).ok();
}
