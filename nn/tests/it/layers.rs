//! Layers against PyTorch (fixtures from tools/fixtures/make_layer_fixtures.py): each case loads
//! the PyTorch module's state_dict by name, runs the forward and compares the output and the input
//! gradient of Σ y·gy in f32.

use fathom_autograd::Var;
use fathom_nn::layers::Conv2d;
use fathom_nn::layers::{
    ConvTranspose2d, GroupNorm, InstanceNorm2d, LayerNorm, MultiheadAttention, PRelu,
    SpectralNormConv2d, TransformerEncoderLayer,
};
use fathom_nn::{Entry, Forward, Module};
use fathom_tensor::ops::nn::{Conv2dOptions, ConvTranspose2dOptions};
use fathom_tensor::{Result, Rng, Tensor};
use fathom_testkit::fixtures::Fixture;

fn fixture() -> Fixture {
    Fixture::load_path(
        &std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/layers.safetensors"),
        "layers",
    )
}

/// Sets every parameter and buffer of `m` from `<case>.sd.<name>`; every name must exist.
fn load(fx: &Fixture, case: &str, m: &dyn Module<f32>) {
    m.visit("", &mut |name, e| {
        if matches!(e, Entry::Rng(_)) {
            return; // generators are training state, not part of a state_dict
        }
        let role = format!("sd.{name}");
        assert!(
            fx.has(case, &role),
            "{case}: PyTorch's state_dict has no {name}"
        );
        let t: Tensor<f32> = fx.get(case, &role);
        match e {
            Entry::Param(p) => p.set(t).unwrap_or_else(|e| panic!("{case}/{name}: {e}")),
            Entry::Buffer(b) => b.set(t).unwrap_or_else(|e| panic!("{case}/{name}: {e}")),
            Entry::Counter(_) | Entry::Rng(_) => {}
        }
    });
}

fn check(fx: &Fixture, case: &str, forward: impl Fn(&Var<f32>) -> Result<Var<f32>>) {
    let x = Var::param(fx.get::<f32>(case, "x"));
    let y = forward(&x).unwrap();
    let want: Tensor<f32> = fx.get(case, "y");
    assert!(
        y.value().all_close(&want, 1e-5, 1e-5),
        "{case}: output differs\n got {:?}\nwant {want:?}",
        y.value()
    );
    let g = y.backward_with(fx.get(case, "gy")).unwrap();
    let gx = g.get(&x).unwrap();
    let want: Tensor<f32> = fx.get(case, "gx");
    assert!(
        gx.all_close(&want, 1e-4, 1e-5),
        "{case}: input gradient differs\n got {gx:?}\nwant {want:?}"
    );
}

#[test]
fn norm_layers_match_pytorch() {
    let fx = fixture();
    let m = InstanceNorm2d::<f32>::new(3, true);
    load(&fx, "instance_norm", &m);
    check(&fx, "instance_norm", |x| m.forward(x));
    let m = InstanceNorm2d::<f32>::new(2, false);
    check(&fx, "instance_norm_plain", |x| m.forward(x));
    let m = LayerNorm::<f32>::new(&[4, 5]);
    load(&fx, "layer_norm", &m);
    check(&fx, "layer_norm", |x| m.forward(x));
    let m = GroupNorm::<f32>::new(2, 6);
    load(&fx, "group_norm", &m);
    check(&fx, "group_norm", |x| m.forward(x));
}

#[test]
fn prelu_and_conv_transpose_match_pytorch() {
    let fx = fixture();
    let m = PRelu::<f32>::new(3);
    load(&fx, "prelu", &m);
    check(&fx, "prelu", |x| m.forward(x));
    let m = ConvTranspose2d::<f32>::new(
        4,
        3,
        3,
        ConvTranspose2dOptions::new()
            .stride(2)
            .padding(1)
            .output_padding(1),
        true,
        &mut Rng::seed(0),
    );
    load(&fx, "conv_transpose", &m);
    check(&fx, "conv_transpose", |x| m.forward(x));
}

#[test]
fn attention_and_encoder_layer_match_pytorch() {
    let fx = fixture();
    for case in ["mha", "mha_bias"] {
        let m = MultiheadAttention::<f32>::new(8, 2, &mut Rng::seed(0));
        load(&fx, case, &m);
        check(&fx, case, |x| m.forward(x));
    }
    let m = TransformerEncoderLayer::<f32>::new(8, 2, 16, 0.1, &mut Rng::seed(0));
    load(&fx, "encoder_layer", &m);
    m.set_training(false);
    check(&fx, "encoder_layer", |x| m.forward(x));
}

#[test]
fn spectral_norm_matches_pytorch_power_iteration() {
    let fx = fixture();
    let mut rng = Rng::seed(0);
    let m = SpectralNormConv2d::new(
        Conv2d::<f32>::new(3, 4, 3, Conv2dOptions::new().padding(1), true, &mut rng),
        &mut rng,
    );
    load(&fx, "spectral_norm", &m);
    let x = Var::constant(fx.get::<f32>("spectral_norm", "x"));
    let y = m.forward(&x).unwrap();
    assert!(
        y.value()
            .all_close(&fx.get("spectral_norm", "y"), 1e-5, 1e-5),
        "spectral norm output"
    );
    assert!(
        m.norm
            .u
            .value()
            .all_close(&fx.get("spectral_norm", "u_out"), 1e-5, 1e-6),
        "u after one power iteration"
    );
    assert!(
        m.norm
            .v
            .value()
            .all_close(&fx.get("spectral_norm", "v_out"), 1e-5, 1e-6),
        "v after one power iteration"
    );
    let g = y.backward_with(fx.get("spectral_norm", "gy")).unwrap();
    let gw = m.conv.weight.grad(&g).unwrap();
    assert!(
        gw.all_close(&fx.get("spectral_norm", "gw"), 1e-4, 1e-5),
        "gradient through σ(W) to weight_orig"
    );
}

/// The gated convs' one stacked convolution + fused gate against their two branches run
/// separately (`ELU(feature(x)) ⊙ σ(gate(x))`): outputs and every parameter's gradient, for
/// the plain and the spectrally normalised (evaluation mode: fixed u, v) versions, strided and
/// padded.
#[test]
fn gated_convs_equal_their_two_branches() {
    use fathom_nn::layers::{GatedConv2d, SpectralGatedConv2d};
    let mut rng = Rng::seed(17);
    let x = Var::constant(Tensor::<f64>::rand_uniform(
        &[2, 3, 9, 7],
        -1.0,
        1.0,
        &mut rng,
    ));
    let r = Var::constant(Tensor::<f64>::rand_uniform(
        &[2, 4, 5, 4],
        -1.0,
        1.0,
        &mut rng,
    ));
    let o = Conv2dOptions::new().stride(2).padding(1);
    // The layer `m` against its branches run one after the other.
    let compare = |m: &dyn Forward<f64>, feature: &dyn Forward<f64>, gate: &dyn Forward<f64>| {
        let fused = m.forward(&x).unwrap();
        let f = feature.forward(&x).unwrap().elu(1.0);
        let plain = f.mul(&gate.forward(&x).unwrap().sigmoid()).unwrap();
        assert_eq!(fused.shape(), plain.shape());
        assert!(fused.value().all_close(plain.value(), 1e-12, 1e-12));
        let gf = fused.mul(&r).unwrap().sum_all().backward().unwrap();
        let gp = plain.mul(&r).unwrap().sum_all().backward().unwrap();
        for (name, p) in fathom_nn::named_parameters(m) {
            let (a, b) = (p.grad(&gf).unwrap(), p.grad(&gp).unwrap());
            assert!(a.all_close(b, 1e-10, 1e-12), "{name}");
            assert!(a.data().iter().any(|&v| v != 0.0), "{name}: zero gradient");
        }
    };
    let g = GatedConv2d::<f64>::new(3, 4, 3, o, &mut rng);
    compare(&g, &g.feature, &g.gate);
    let s = SpectralGatedConv2d::<f64>::new(3, 4, 3, o, &mut rng);
    s.set_training(false);
    compare(&s, &s.feature, &s.gate);
}
