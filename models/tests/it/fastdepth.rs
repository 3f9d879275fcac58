//! FastDepth: parameter count and state_dict names, PyTorch parity (tools/fixtures/
//! make_fastdepth_fixtures.py), the inference engine (BatchNorm folded, activations fused, buffers
//! reused) against the unfused evaluation-mode autograd forward, input-size errors, and one
//! training-mode backward.

use std::path::PathBuf;

use fathom_autograd::profile::profile;
use fathom_autograd::{no_grad, Var};
use fathom_models::fastdepth::{FastDepth, FASTDEPTH_PARAMETERS};
use fathom_nn::layers::unfused;
use fathom_nn::{named_parameters, parameter_count, Entry, Forward, Module};
use fathom_tensor::kernels::conv::with_channels_last;
use fathom_tensor::{Rng, Tensor};
use safetensors::SafeTensors;

fn model(seed: u64) -> FastDepth {
    FastDepth::new(&mut Rng::seed(seed)).unwrap()
}

/// Every state_dict key of the model, in visiting order.
fn keys(m: &FastDepth) -> Vec<String> {
    let mut v = vec![];
    m.visit("", &mut |n, _| v.push(n.to_string()));
    v
}

/// `max |a − b| / max |b|`.
fn rel_err(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    let d = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() as f64)
        .fold(0.0, f64::max);
    let s = b.iter().map(|y| y.abs() as f64).fold(0.0, f64::max);
    d / s.max(1e-30)
}

/// The plain evaluation-mode forward: conv, BatchNorm (elementwise ops) and activation one by one.
fn eval_forward(m: &FastDepth, x: &Tensor<f32>) -> Tensor<f32> {
    unfused(|| inference(m, x))
}

/// The inference path: evaluation mode under `no_grad`, every BatchNorm folded into its conv and
/// the activation in the conv's epilogue.
fn inference(m: &FastDepth, x: &Tensor<f32>) -> Tensor<f32> {
    m.set_training(false);
    let y = no_grad(|| m.forward(&Var::constant(x.clone())).unwrap());
    y.value().clone()
}

/// Non-trivial BatchNorm state everywhere: γ ∈ [0.5, 1.5], β ∈ [−0.2, 0.2], running mean in
/// [−0.2, 0.2], running variance in [0.5, 2].
fn randomise_bn(m: &FastDepth, rng: &mut Rng) {
    m.visit("", &mut |name, e| {
        let (lo, hi) = if name.ends_with("running_var") {
            (0.5, 2.0)
        } else if name.ends_with("running_mean") || name.ends_with("bias") {
            (-0.2, 0.2)
        } else {
            (0.5, 1.5)
        };
        match e {
            Entry::Param(p) if p.shape().len() == 1 => {
                let t = Tensor::from_vec(rng.uniform_vec(p.numel(), lo, hi), &p.shape()).unwrap();
                p.set(t).unwrap();
            }
            Entry::Buffer(b) => {
                let s = b.value().shape().to_vec();
                b.set(Tensor::from_vec(rng.uniform_vec(s[0], lo, hi), &s).unwrap())
                    .unwrap();
            }
            _ => {}
        }
    });
}

/// The fixture's deterministic weights (see tools/fixtures/make_fastdepth_fixtures.py): the k-th
/// float entry gets `b_i = sin(0.37·i + 1.3·k)` mapped per kind of tensor.
fn formula_weights(m: &FastDepth) {
    let mut k = 0usize;
    m.visit("", &mut |name, e| {
        let shape = match &e {
            Entry::Param(p) => p.shape(),
            Entry::Buffer(b) => b.value().shape().to_vec(),
            _ => return,
        };
        let n: usize = shape.iter().product();
        let b = (0..n).map(|i| (0.37 * i as f64 + 1.3 * k as f64).sin());
        let v: Vec<f32> = if name.ends_with("running_var") {
            b.map(|b| (1.0 + 0.5 * b) as f32).collect()
        } else if name.ends_with("running_mean") {
            b.map(|b| (0.1 * b) as f32).collect()
        } else if shape.len() == 1 && name.ends_with("weight") {
            b.map(|b| (1.0 + 0.25 * b) as f32).collect()
        } else if shape.len() == 1 && name.ends_with("bias") {
            b.map(|b| (0.1 * b) as f32).collect()
        } else {
            let scale = 2.0 / ((n / shape[0]) as f64).sqrt();
            b.map(|b| (b * scale) as f32).collect()
        };
        let t = Tensor::from_vec(v, &shape).unwrap();
        match e {
            Entry::Param(p) => p.set(t).unwrap(),
            Entry::Buffer(buf) => buf.set(t).unwrap(),
            _ => unreachable!(),
        }
        k += 1;
    });
    assert_eq!(k, 190, "float state_dict entries");
}

fn fixture() -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/fastdepth.safetensors");
    std::fs::read(&p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()))
}

fn st_tensor(st: &SafeTensors, name: &str) -> Tensor<f32> {
    let t = st.tensor(name).unwrap();
    let v: Vec<f32> = t
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    Tensor::from_vec(v, t.shape()).unwrap()
}

#[test]
fn parameter_count_matches_the_original() {
    let m = model(0);
    assert_eq!(parameter_count(&m), FASTDEPTH_PARAMETERS);
    assert_eq!(parameter_count(&m), 3_960_930);
    // Conv weights alone: 3,933,088 (the paper's "3.93 M").
    let conv: usize = named_parameters(&m)
        .iter()
        .filter(|(_, p)| p.shape().len() == 4)
        .map(|(_, p)| p.numel())
        .sum();
    assert_eq!(conv, 3_933_088);
}

#[test]
fn state_dict_names_follow_mobilenet_skip_add() {
    let k = keys(&model(0));
    let bn = |p: &str| {
        [
            "weight",
            "bias",
            "running_mean",
            "running_var",
            "num_batches_tracked",
        ]
        .iter()
        .map(|s| format!("{p}.{s}"))
        .collect::<Vec<_>>()
    };
    // The key list, written out: conv0 (conv_bn), convI (conv_dw: dw at 0/1, pw at 3/4, the
    // ReLU6s at 2 and 5), decode_convI (Sequential(depthwise, pointwise)), decode_conv6 (pointwise).
    let mut want = vec!["conv0.0.weight".to_string()];
    want.extend(bn("conv0.1"));
    for i in 1..=13 {
        want.push(format!("conv{i}.0.weight"));
        want.extend(bn(&format!("conv{i}.1")));
        want.push(format!("conv{i}.3.weight"));
        want.extend(bn(&format!("conv{i}.4")));
    }
    for i in 1..=5 {
        want.push(format!("decode_conv{i}.0.0.weight"));
        want.extend(bn(&format!("decode_conv{i}.0.1")));
        want.push(format!("decode_conv{i}.1.0.weight"));
        want.extend(bn(&format!("decode_conv{i}.1.1")));
    }
    want.push("decode_conv6.0.weight".to_string());
    want.extend(bn("decode_conv6.1"));
    assert_eq!(k, want);
    assert_eq!(k.len(), 228);
    assert_eq!(
        &k[..7],
        &[
            "conv0.0.weight",
            "conv0.1.weight",
            "conv0.1.bias",
            "conv0.1.running_mean",
            "conv0.1.running_var",
            "conv0.1.num_batches_tracked",
            "conv1.0.weight",
        ]
    );
    assert_eq!(k[k.len() - 6], "decode_conv6.0.weight");
    // And exactly the keys (in order) of the PyTorch re-implementation's state_dict.
    let bytes = fixture();
    let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
    let torch_keys: Vec<String> = meta.metadata().as_ref().unwrap()["keys"]
        .split(',')
        .map(String::from)
        .collect();
    assert_eq!(k, torch_keys);
}

#[test]
fn eval_forward_matches_pytorch() {
    let bytes = fixture();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let (x, y) = (st_tensor(&st, "x"), st_tensor(&st, "y"));
    let m = model(1);
    formula_weights(&m);
    let got = eval_forward(&m, &x);
    assert_eq!(got.shape(), &[1, 1, 64, 64]);
    let e = rel_err(got.data(), y.data());
    eprintln!("autograd eval forward vs PyTorch: relative error {e:e}");
    assert!(
        e <= 1e-4,
        "autograd eval forward vs PyTorch: relative error {e:e}"
    );
    // The inference path (BatchNorm folded into the convs) as well.
    let fused = inference(&m, &x);
    let e = rel_err(fused.data(), y.data());
    eprintln!("inference path vs PyTorch: relative error {e:e}");
    assert!(e <= 1e-4, "inference path vs PyTorch: relative error {e:e}");
}

#[test]
fn folded_inference_matches_unfused_eval_forward() {
    let m = model(3);
    let mut rng = Rng::seed(11);
    for round in 0..2 {
        // New BatchNorm values each round: the cached folds must follow them.
        randomise_bn(&m, &mut rng);
        for (n, h, w) in [(1, 64, 64), (2, 96, 128), (1, 64, 160)] {
            let x =
                Tensor::from_vec(rng.uniform_vec(n * 3 * h * w, 0.0, 1.0), &[n, 3, h, w]).unwrap();
            let want = eval_forward(&m, &x);
            let got = inference(&m, &x);
            assert_eq!(got.shape(), &[n, 1, h, w]);
            let max = want.data().iter().fold(0.0f32, |a, &b| a.max(b));
            let pos = want.data().iter().filter(|&&v| v > 0.0).count();
            assert!(
                max > 0.0 && pos * 20 > want.numel(),
                "degenerate test output ({pos} positive)"
            );
            let e = rel_err(got.data(), want.data());
            eprintln!("round {round}, {n}x3x{h}x{w}: folded vs unfused relative error {e:e}");
            assert!(
                e <= 1e-5,
                "round {round}, {n}x3x{h}x{w}: folded vs unfused relative error {e:e}"
            );
        }
    }
}

#[test]
fn channels_last_inference_matches_unfused_eval_forward() {
    // The depthwise-separable chain kept channels-last (depthwise and 1×1 kernels over NHWC,
    // nearest upsampling and skip additions on NHWC storage) computes the same network.
    let m = model(5);
    let mut rng = Rng::seed(12);
    randomise_bn(&m, &mut rng);
    let x = Tensor::from_vec(rng.uniform_vec(2 * 3 * 64 * 96, 0.0, 1.0), &[2, 3, 64, 96]).unwrap();
    let want = eval_forward(&m, &x);
    let (got, block_out) = with_channels_last(true, || {
        let b = Tensor::<f32>::ones(&[1, 32, 16, 16]);
        let block = no_grad(|| m.blocks[0].forward(&Var::constant(b)).unwrap());
        (inference(&m, &x), block.value().clone())
    });
    // The first block's depthwise conv went channels-last and its 1×1 conv stayed so.
    assert!(block_out.channels_last_data().is_some());
    let e = rel_err(got.data(), want.data());
    assert!(e <= 1e-5, "channels-last vs unfused relative error {e:e}");
    let nchw = with_channels_last(false, || inference(&m, &x));
    assert!(rel_err(nchw.data(), got.data()) <= 1e-5);
}

#[test]
fn inference_runs_every_conv_with_its_batch_norm_folded() {
    let m = model(0);
    m.set_training(false);
    let x = Var::constant(Tensor::<f32>::ones(&[1, 3, 64, 64]));
    let (y, p) = profile(|| no_grad(|| m.forward(&x)));
    y.unwrap();
    let calls = |op: &str| p.get(op).map_or(0, |r| r.forward.calls);
    // All 38 conv + BN pairs: conv0, 13 × (dw, pw) in the encoder, 5 × (dw, pw) in the decoder
    // and the decode_conv6 head; no BatchNorm runs on its own and no conv without its BN.
    assert_eq!(calls("conv2d+bn"), 1);
    assert_eq!(calls("conv2d(depthwise)+bn"), 13 + 5);
    assert_eq!(calls("conv2d(1x1)+bn"), 13 + 5 + 1);
    let ops: Vec<&str> = p.ops.iter().map(|r| r.op).collect();
    assert!(
        ops.iter()
            .all(|op| !op.starts_with("batch_norm") && !op.starts_with("relu")),
        "{ops:?}"
    );
    assert!(
        !ops.iter()
            .any(|op| op.starts_with("conv") && !op.ends_with("+bn")),
        "{ops:?}"
    );
}

#[test]
fn sizes_not_divisible_by_32_are_rejected() {
    let m = model(0);
    let x = Tensor::<f32>::zeros(&[1, 3, 48, 64]);
    let e = m
        .forward(&Var::constant(x.clone()))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("FastDepth") && e.contains("multiples of 32") && e.contains("48×64"),
        "{e}"
    );
}

#[test]
fn training_backward_gives_finite_gradients_for_every_parameter() {
    let m = model(5);
    m.set_training(true);
    let mut rng = Rng::seed(2);
    let x = Var::constant(
        Tensor::from_vec(rng.uniform_vec(2 * 3 * 32 * 32, 0.0, 1.0), &[2, 3, 32, 32]).unwrap(),
    );
    let y = m.forward(&x).unwrap();
    assert_eq!(y.shape(), &[2, 1, 32, 32]);
    let grads = y.mul(&y).unwrap().sum_all().backward().unwrap();
    let params = named_parameters(&m);
    assert_eq!(params.len(), 38 * 3);
    let mut nonzero = 0;
    for (name, p) in &params {
        let g = p
            .grad(&grads)
            .unwrap_or_else(|| panic!("{name}: no gradient"));
        assert_eq!(g.shape(), p.shape().as_slice(), "{name}");
        assert!(
            g.data().iter().all(|v| v.is_finite()),
            "{name}: non-finite gradient"
        );
        if g.data().iter().any(|&v| v != 0.0) {
            nonzero += 1;
        }
    }
    assert!(
        nonzero > params.len() / 2,
        "only {nonzero} parameters got a non-zero gradient"
    );
    // Training mode updated the running statistics once.
    let mut tracked = vec![];
    m.visit("", &mut |n, e| {
        if let Entry::Counter(c) = e {
            tracked.push((n.to_string(), c.get()));
        }
    });
    assert!(tracked.iter().all(|(_, c)| *c == 1), "{tracked:?}");
}
