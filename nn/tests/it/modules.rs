//! Modules: PyTorch state_dict names, loading a real PyTorch state_dict strictly, checkpoint round
//! trips and their error reports, BatchNorm running statistics, freezing, initialiser bounds.

use std::path::PathBuf;

use fathom_autograd::Var;
use fathom_nn::checkpoint::{self, DiskDtype};
use fathom_nn::layers::{Activation, BatchNorm2d, Conv2d, Linear, Sequential};
use fathom_nn::{init, named_parameters, parameter_count, set_trainable, Forward, Module};
use fathom_tensor::ops::nn::Conv2dOptions;
use fathom_tensor::{Rng, Tensor};

/// The fathom twin of the Sequential in tools/fixtures/make_nn_fixtures.py.
fn model(rng: &mut Rng) -> Sequential<f32> {
    Sequential::new()
        .push(Conv2d::new(
            3,
            4,
            3,
            Conv2dOptions::new().padding(1),
            true,
            rng,
        ))
        .push(BatchNorm2d::new(4))
        .push(Activation::Relu)
        .push(Conv2d::new(4, 2, 1, Conv2dOptions::new(), false, rng))
}

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn keys(m: &dyn Module<f32>) -> Vec<String> {
    let mut k = vec![];
    m.visit("", &mut |n, _| k.push(n.to_string()));
    k
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fathom-nn-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn names_follow_the_pytorch_state_dict() {
    let m = model(&mut Rng::seed(0));
    assert_eq!(
        keys(&m),
        [
            "0.weight",
            "0.bias",
            "1.weight",
            "1.bias",
            "1.running_mean",
            "1.running_var",
            "1.num_batches_tracked",
            "3.weight"
        ]
    );
    assert_eq!(parameter_count(&m), 4 * 3 * 9 + 4 + 4 + 4 + 2 * 4);
}

#[test]
fn a_pytorch_state_dict_loads_strictly_and_reproduces_the_output() {
    let m = model(&mut Rng::seed(0));
    let report = checkpoint::load(&m, &fixture("sequential_state_dict.safetensors"), true).unwrap();
    assert!(report.is_clean() && report.loaded == 8, "{report}");
    let bn_count = {
        let mut c = 0;
        m.visit("", &mut |n, e| {
            if let (true, fathom_nn::Entry::Counter(k)) = (n == "1.num_batches_tracked", e) {
                c = k.get();
            }
        });
        c
    };
    assert_eq!(bn_count, 2, "num_batches_tracked comes from the file");
    m.set_training(false);
    let io = std::fs::read(fixture("sequential_io.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&io).unwrap();
    let get = |n: &str| {
        let t = st.tensor(n).unwrap();
        let v: Vec<f32> = t
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        Tensor::from_vec(v, t.shape()).unwrap()
    };
    let y = m.forward(&Var::constant(get("x"))).unwrap();
    assert!(
        y.value().all_close(&get("y"), 1e-5, 1e-5),
        "eval-mode output differs from PyTorch: {:?} vs {:?}",
        y.value(),
        get("y")
    );
}

#[test]
fn checkpoints_round_trip_and_report_mismatches() {
    let dir = tmpdir("ckpt");
    let a = model(&mut Rng::seed(1));
    let path = dir.join("w.safetensors");
    checkpoint::save(&a, &path, DiskDtype::F32).unwrap();
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(
        leftovers.is_empty(),
        "the atomic write leaves no temporary file"
    );
    let b = model(&mut Rng::seed(2));
    checkpoint::load(&b, &path, true).unwrap();
    for ((na, pa), (_, pb)) in named_parameters(&a).iter().zip(named_parameters(&b).iter()) {
        assert_eq!(pa.value(), pb.value(), "{na} round-trips exactly in f32");
    }
    // f16 on disk: values round to half precision.
    checkpoint::save(&a, &path, DiskDtype::F16).unwrap();
    checkpoint::load(&b, &path, true).unwrap();
    let (wa, wb) = (
        named_parameters(&a)[0].1.value(),
        named_parameters(&b)[0].1.value(),
    );
    assert!(wa.all_close(&wb, 1e-3, 1e-4) && wa != wb);
    // A different architecture: strict fails naming every problem; non-strict loads the rest.
    let other = Sequential::<f32>::new()
        .push(Conv2d::new(
            3,
            4,
            3,
            Conv2dOptions::new().padding(1),
            true,
            &mut Rng::seed(3),
        ))
        .push(BatchNorm2d::new(5))
        .push(Activation::Relu)
        .push(Linear::new(4, 2, true, &mut Rng::seed(3)));
    let e = checkpoint::load(&other, &path, true)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("w.safetensors")
            && e.contains("missing keys: 3.bias")
            && e.contains("shape mismatch for 1.weight"),
        "{e}"
    );
    let r = checkpoint::load(&other, &path, false).unwrap();
    assert!(
        r.missing == ["3.bias"]
            && r.mismatched.len() == 5
            && r.unexpected.is_empty()
            && r.loaded == 3,
        "{r}"
    );
    // A corrupt file names the file.
    std::fs::write(&path, b"not a safetensors file").unwrap();
    let e = checkpoint::load(&b, &path, true).unwrap_err().to_string();
    assert!(
        e.contains("w.safetensors") && e.contains("not a readable safetensors file"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// The safetensors file `bytes` without the tensors whose names end with one of `drop`.
fn without_keys(bytes: &[u8], drop: &[&str]) -> Vec<u8> {
    let st = safetensors::SafeTensors::deserialize(bytes).unwrap();
    let kept: Vec<_> = st
        .tensors()
        .into_iter()
        .filter(|(n, _)| !drop.iter().any(|d| n.ends_with(d)))
        .collect();
    assert!(kept.len() < st.len(), "nothing dropped");
    safetensors::serialize(kept, None).unwrap()
}

#[test]
fn a_state_dict_without_num_batches_tracked_loads_strictly_as_in_pytorch() {
    let dir = tmpdir("nbt");
    let a = model(&mut Rng::seed(1));
    let path = dir.join("w.safetensors");
    checkpoint::save(&a, &path, DiskDtype::F32).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let b = model(&mut Rng::seed(2));
    let mut counter = None;
    b.visit("", &mut |n, e| {
        if let (true, fathom_nn::Entry::Counter(c)) = (n == "1.num_batches_tracked", e) {
            counter = Some(c.clone());
        }
    });
    let counter = counter.expect("the BatchNorm's counter");
    counter.set(7);
    let r = checkpoint::load_bytes(
        &b,
        &without_keys(&bytes, &["num_batches_tracked"]),
        "f",
        true,
    )
    .unwrap();
    assert_eq!(r.counters_kept, ["1.num_batches_tracked"], "{r}");
    assert!(
        r.missing.is_empty() && r.to_string().contains("kept at their value"),
        "{r}"
    );
    assert_eq!(counter.get(), 7, "the counter keeps its value");
    for ((n, pa), (_, pb)) in named_parameters(&a).iter().zip(named_parameters(&b).iter()) {
        assert_eq!(pa.value(), pb.value(), "{n} loaded");
    }
    // Any other missing key is still an error under strict loading.
    let e = checkpoint::load_bytes(&b, &without_keys(&bytes, &["running_mean"]), "f", true)
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing keys: 1.running_mean"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn batch_norm_running_statistics_match_pytorch() {
    let fx = fathom_testkit::fixtures::Fixture::load("batch_norm");
    for case in fx.cases.keys() {
        let x: Tensor<f32> = fx.get(case, "x");
        let bn = BatchNorm2d::<f32>::new(x.shape()[1]);
        bn.weight.set(fx.get(case, "weight")).unwrap();
        bn.bias.set(fx.get(case, "bias")).unwrap();
        bn.running_mean
            .set(fx.get(case, "running_mean_in"))
            .unwrap();
        bn.running_var.set(fx.get(case, "running_var_in")).unwrap();
        let y = bn.forward(&Var::constant(x)).unwrap();
        assert!(
            y.value().all_close(&fx.want(case, "y"), 1e-5, 1e-5),
            "{case}: y"
        );
        assert!(
            bn.running_mean
                .value()
                .all_close(&fx.want(case, "running_mean_out"), 1e-5, 1e-6),
            "{case}: running_mean"
        );
        assert!(
            bn.running_var
                .value()
                .all_close(&fx.want(case, "running_var_out"), 1e-5, 1e-6),
            "{case}: running_var"
        );
        assert_eq!(bn.num_batches_tracked.get(), 1);
    }
}

#[test]
fn frozen_parameters_receive_no_gradient() {
    let m = model(&mut Rng::seed(4));
    assert_eq!(set_trainable(&m, "0.", false), 2);
    let x = Var::constant(Tensor::rand_uniform(
        &[2, 3, 5, 5],
        -1.0,
        1.0,
        &mut Rng::seed(5),
    ));
    let g = m.forward(&x).unwrap().mean_all().backward().unwrap();
    let ps = named_parameters(&m);
    for (name, p) in &ps {
        assert_eq!(p.grad(&g).is_some(), !name.starts_with("0."), "{name}");
    }
}

#[test]
fn default_initialisers_follow_pytorch_bounds() {
    let mut rng = Rng::seed(6);
    let w: Tensor<f64> = init::torch_default_weight(&[64, 32, 3, 3], &mut rng);
    let bound = 1.0 / (32.0f64 * 9.0).sqrt();
    assert!(w.data().iter().all(|v| v.abs() <= bound));
    let var = w.var(&[], 0, false).unwrap().item().unwrap();
    assert!(
        (var - bound * bound / 3.0).abs() < 0.05 * bound * bound / 3.0,
        "variance {var}"
    );
    let k: Tensor<f64> =
        init::kaiming_normal(&[256, 128, 3, 3], 0.0, init::FanMode::FanOut, &mut rng);
    let std = k.var(&[], 0, false).unwrap().item().unwrap().sqrt();
    assert!(
        (std - (2.0f64 / (256.0 * 9.0)).sqrt()).abs() < 0.01 * std,
        "kaiming std {std}"
    );
    assert_eq!(init::fans(&[8, 4, 3, 5]), (60, 120));
}

#[test]
fn icnr_gives_each_subpixel_group_one_kernel() {
    let w: Tensor<f64> = init::icnr(&[12, 5, 3, 3], 2, &mut Rng::seed(9));
    let k = 5 * 9;
    for c in 0..3 {
        for i in 1..4 {
            assert_eq!(
                w.data()[(c * 4) * k..(c * 4 + 1) * k],
                w.data()[(c * 4 + i) * k..(c * 4 + i + 1) * k]
            );
        }
    }
    assert_ne!(
        w.data()[..k],
        w.data()[4 * k..5 * k],
        "groups differ from each other"
    );
}

#[test]
fn dropout_keeps_the_expected_fraction_and_is_identity_in_eval() {
    use fathom_nn::layers::Dropout;
    let d = Dropout::new(0.25, 3);
    let x = Var::constant(Tensor::<f64>::ones(&[100_000]));
    let y = Forward::<f64>::forward(&d, &x).unwrap();
    let kept = y.value().data().iter().filter(|&&v| v != 0.0).count() as f64 / 1e5;
    assert!((kept - 0.75).abs() < 0.01, "kept {kept}");
    assert!(y
        .value()
        .data()
        .iter()
        .all(|&v| v == 0.0 || (v - 1.0 / 0.75).abs() < 1e-12));
    Module::<f64>::set_training(&d, false);
    assert_eq!(Forward::<f64>::forward(&d, &x).unwrap().value(), x.value());
}

/// BatchNorm with random affine parameters and running statistics.
fn random_bn(c: usize, rng: &mut Rng) -> BatchNorm2d<f64> {
    let bn = BatchNorm2d::<f64>::new(c);
    bn.weight
        .set(Tensor::rand_uniform(&[c], 0.5, 1.5, rng))
        .unwrap();
    bn.bias
        .set(Tensor::rand_uniform(&[c], -0.5, 0.5, rng))
        .unwrap();
    bn.running_mean
        .set(Tensor::rand_uniform(&[c], -0.5, 0.5, rng))
        .unwrap();
    bn.running_var
        .set(Tensor::rand_uniform(&[c], 0.2, 2.0, rng))
        .unwrap();
    bn.set_training(false);
    bn
}

fn max_abs_diff(a: &Tensor<f64>, b: &Tensor<f64>) -> f64 {
    a.data()
        .iter()
        .zip(b.data())
        .fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

#[test]
fn conv_bn_act_folds_at_inference_with_the_values_of_the_plain_layers() {
    use fathom_autograd::no_grad;
    use fathom_autograd::profile::profile;
    use fathom_nn::layers::{conv_bn_act, unfused};
    use fathom_tensor::kernels::conv::Activation as Fused;
    let mut rng = Rng::seed(21);
    // (c_in, c_out, k, stride, padding, groups, conv bias, activation)
    let cases = [
        (3, 8, 3, 2, 1, 1, false, Fused::Relu),
        (6, 6, 3, 1, 1, 6, false, Fused::Relu6),
        (4, 8, 5, 2, 2, 4, true, Fused::None),
        (8, 5, 1, 1, 0, 1, true, Fused::Relu6),
        (6, 4, 3, 1, 0, 2, true, Fused::Relu),
    ];
    for (i, &(c_in, c_out, k, stride, pad, groups, bias, act)) in cases.iter().enumerate() {
        let o = Conv2dOptions::new()
            .stride(stride)
            .padding(pad)
            .groups(groups);
        let conv = Conv2d::<f64>::new(c_in, c_out, k, o, bias, &mut rng);
        let bn = random_bn(c_out, &mut rng);
        let x = Var::constant(Tensor::rand_uniform(&[2, c_in, 11, 9], -2.0, 2.0, &mut rng));
        let plain = unfused(|| no_grad(|| conv_bn_act(&conv, &bn, &x, act))).unwrap();
        let (folded, p) = profile(|| no_grad(|| conv_bn_act(&conv, &bn, &x, act)));
        let folded = folded.unwrap();
        assert_eq!(folded.shape(), plain.shape(), "case {i}");
        assert!(
            p.ops.iter().all(|r| r.op.ends_with("+bn")),
            "case {i}: not folded"
        );
        let d = max_abs_diff(folded.value(), plain.value());
        assert!(d <= 1e-12, "case {i}: folded vs plain differ by {d:e}");
        // A new running mean, γ and conv weight are each seen by the cached fold.
        bn.running_mean
            .set(Tensor::rand_uniform(&[c_out], -1.0, 1.0, &mut rng))
            .unwrap();
        bn.weight
            .set(Tensor::rand_uniform(&[c_out], 0.5, 1.5, &mut rng))
            .unwrap();
        let w = conv.weight.shape();
        conv.weight
            .set(Tensor::rand_uniform(&w, -0.5, 0.5, &mut rng))
            .unwrap();
        let plain2 = unfused(|| no_grad(|| conv_bn_act(&conv, &bn, &x, act))).unwrap();
        let folded2 = no_grad(|| conv_bn_act(&conv, &bn, &x, act)).unwrap();
        assert!(
            max_abs_diff(plain2.value(), plain.value()) > 1e-3,
            "case {i}: no change"
        );
        let d = max_abs_diff(folded2.value(), plain2.value());
        assert!(
            d <= 1e-12,
            "case {i}: after new values, folded vs plain differ by {d:e}"
        );
    }
}

#[test]
fn conv_bn_act_keeps_the_graph_when_recording_or_training() {
    use fathom_nn::layers::conv_bn_act;
    use fathom_tensor::kernels::conv::Activation as Fused;
    let mut rng = Rng::seed(4);
    let conv = Conv2d::<f64>::new(3, 4, 3, Conv2dOptions::new().padding(1), false, &mut rng);
    let bn = random_bn(4, &mut rng);
    let x = Var::constant(Tensor::rand_uniform(&[1, 3, 6, 6], -1.0, 1.0, &mut rng));
    // Evaluation mode with a graph (fine-tuning with frozen statistics): gradients reach the conv.
    let y = conv_bn_act(&conv, &bn, &x, Fused::Relu).unwrap();
    let g = y.sum_all().backward().unwrap();
    assert!(conv.weight.grad(&g).is_some() && bn.weight.grad(&g).is_some());
    // Training mode: batch statistics, and the running ones move.
    bn.set_training(true);
    let before = bn.running_mean.value();
    conv_bn_act(&conv, &bn, &x, Fused::Relu).unwrap();
    assert!(max_abs_diff(&bn.running_mean.value(), &before) > 0.0);
}

#[test]
fn sequential_folds_conv_batch_norm_and_activation_at_inference() {
    use fathom_autograd::no_grad;
    use fathom_autograd::profile::profile;
    use fathom_nn::layers::unfused;
    let mut rng = Rng::seed(8);
    let seq = Sequential::<f64>::new()
        .push(Conv2d::new(
            3,
            6,
            3,
            Conv2dOptions::new().padding(1),
            false,
            &mut rng,
        ))
        .push(random_bn(6, &mut rng))
        .push(Activation::Relu6)
        .push(Conv2d::new(6, 4, 1, Conv2dOptions::new(), true, &mut rng))
        .push(random_bn(4, &mut rng));
    seq.set_training(false);
    let x = Var::constant(Tensor::rand_uniform(&[2, 3, 8, 8], -1.0, 1.0, &mut rng));
    let plain = unfused(|| no_grad(|| seq.forward(&x))).unwrap();
    let (y, p) = profile(|| no_grad(|| seq.forward(&x)));
    let ops: Vec<&str> = p.ops.iter().map(|r| r.op).collect();
    assert_eq!(
        p.get("conv2d+bn").map(|r| r.forward.calls),
        Some(1),
        "{ops:?}"
    );
    assert_eq!(
        p.get("conv2d(1x1)+bn").map(|r| r.forward.calls),
        Some(1),
        "{ops:?}"
    );
    assert_eq!(ops.len(), 2, "{ops:?}");
    assert!(max_abs_diff(y.unwrap().value(), plain.value()) <= 1e-12);
}

#[test]
fn conv_forward_act_fuses_every_activation_at_inference() {
    use fathom_autograd::no_grad;
    use fathom_autograd::profile::profile;
    use fathom_nn::layers::unfused;
    let mut rng = Rng::seed(12);
    let acts = [
        Activation::None,
        Activation::Relu,
        Activation::Relu6,
        Activation::LeakyRelu(0.2),
        Activation::Elu(1.0),
        Activation::Gelu,
        Activation::Sigmoid,
        Activation::Tanh,
        Activation::Softplus,
    ];
    for (i, act) in acts.into_iter().enumerate() {
        // (k, groups, bias) cycle through a 3×3, a grouped 3×3 without bias and a 1×1.
        let (k, groups, bias) = [(3, 1, true), (3, 2, false), (1, 1, true)][i % 3];
        let o = Conv2dOptions::new().padding(k / 2).groups(groups);
        let conv = Conv2d::<f64>::new(4, 6, k, o, bias, &mut rng);
        let x = Var::constant(Tensor::rand_uniform(&[2, 4, 7, 9], -3.0, 3.0, &mut rng));
        let plain = unfused(|| no_grad(|| conv.forward_act(&x, act))).unwrap();
        let want = fathom_nn::layers::activate(&conv.forward(&x).unwrap(), act);
        assert!(max_abs_diff(plain.value(), want.value()) == 0.0, "{act:?}");
        let (fused, p) = profile(|| no_grad(|| conv.forward_act(&x, act)));
        let ops: Vec<&str> = p.ops.iter().map(|r| r.op).collect();
        assert!(
            ops.len() == 1 && ops[0].ends_with("+act"),
            "{act:?}: {ops:?}"
        );
        let d = max_abs_diff(fused.unwrap().value(), plain.value());
        assert!(d <= 1e-12, "{act:?}: fused vs plain differ by {d:e}");
        // With a graph the conv and the activation stay separate ops, and gradients flow.
        let y = conv.forward_act(&x, act).unwrap();
        let g = y.sum_all().backward().unwrap();
        assert!(conv.weight.grad(&g).is_some(), "{act:?}");
    }
    // A `Sequential` runs a conv and the ReLU after it as one convolution at inference.
    let seq = Sequential::<f64>::new()
        .push(Conv2d::new(
            3,
            5,
            3,
            Conv2dOptions::new().padding(1),
            true,
            &mut rng,
        ))
        .push(Activation::Relu);
    let x = Var::constant(Tensor::rand_uniform(&[1, 3, 6, 6], -1.0, 1.0, &mut rng));
    let plain = unfused(|| no_grad(|| seq.forward(&x))).unwrap();
    let (y, p) = profile(|| no_grad(|| seq.forward(&x)));
    let ops: Vec<&str> = p.ops.iter().map(|r| r.op).collect();
    assert_eq!(ops, ["conv2d+act"]);
    assert!(max_abs_diff(y.unwrap().value(), plain.value()) <= 1e-12);
}

#[test]
fn a_boxed_layer_is_a_layer() {
    use fathom_nn::layers::{BatchNorm2d, Sequential};
    use fathom_nn::{named_parameters, training_modes, Forward};
    // A Box<dyn Forward> pushed like any layer: the same names, modes and output as unboxed.
    let boxed: Box<dyn Forward> = Box::new(BatchNorm2d::new(3));
    let s = Sequential::new().push(boxed).push(BatchNorm2d::new(3));
    let names: Vec<String> = named_parameters(&s).into_iter().map(|(n, _)| n).collect();
    assert_eq!(names, ["0.weight", "0.bias", "1.weight", "1.bias"]);
    s.set_training(false);
    assert_eq!(
        training_modes(&s),
        vec![("0.".to_string(), false), ("1.".to_string(), false)]
    );
    let x = fathom_autograd::Var::constant(fathom_tensor::Tensor::<f32>::ones(&[1, 3, 2, 2]));
    let y = s.forward(&x).unwrap();
    // Two evaluation-mode BatchNorms with fresh statistics: x / (1 + eps).
    let want = 1.0 / (1.0 + 1e-5f64);
    assert_eq!(y.value().shape(), &[1, 3, 2, 2]);
    assert!(y
        .value()
        .data()
        .iter()
        .all(|&v| (v as f64 - want).abs() < 1e-6));
}

#[test]
fn one_activation_type_for_layers_and_kernels() {
    use fathom_nn::layers::{activate, conv_bn_act, Activation, BatchNorm2d, Conv2d, Sequential};
    use fathom_nn::Forward;
    use fathom_tensor::ops::nn::Conv2dOptions;
    let mut rng = fathom_tensor::Rng::seed(3);
    let x = fathom_autograd::Var::constant(fathom_tensor::Tensor::<f32>::rand_uniform(
        &[2, 3, 6, 6],
        -1.0,
        1.0,
        &mut rng,
    ));
    let conv = Conv2d::new(3, 4, 3, Conv2dOptions::new().padding(1), true, &mut rng);
    let bn = BatchNorm2d::new(4);
    for act in [
        Activation::Gelu,
        Activation::LeakyRelu(0.2),
        Activation::Relu6,
    ] {
        for training in [true, false] {
            bn.set_training(training);
            // conv → BN → act as one call (folded at inference) against the three layers.
            let fused = fathom_autograd::no_grad(|| conv_bn_act(&conv, &bn, &x, act)).unwrap();
            bn.set_training(training);
            let plain = activate(&bn.forward(&conv.forward(&x).unwrap()).unwrap(), act);
            let (f, p) = (fused.value(), plain.value());
            for (a, b) in f.data().iter().zip(p.data()) {
                assert!(
                    (a - b).abs() <= 1e-5 * (1.0 + b.abs()),
                    "{act:?} training={training}: {a} vs {b}"
                );
            }
        }
    }
    // The same value is a Sequential layer.
    let s = Sequential::new().push(Activation::Gelu);
    let y = s.forward(&x).unwrap();
    assert_eq!(
        y.value().data()[0],
        Activation::Gelu.of(x.value().data()[0])
    );
    // A kernel that cannot fuse an activation says so instead of computing something else.
    let e = fathom_tensor::kernels::batch_norm::batch_norm_forward_act(
        &[0.0f32; 8],
        2,
        1,
        4,
        &[0.0],
        &[1.0],
        None,
        None,
        1e-5,
        Activation::Gelu,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("Gelu"), "{e}");
}
