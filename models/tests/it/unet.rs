//! fastai's Dynamic U-Net against fastai 2.8.12 (tools/fixtures/make_unet_fixtures.py):
//! parameter counts, state_dict keys and order, eval-mode outputs (even and odd input sizes) and
//! gradients, and a training-mode forward with spectral norm's power iteration, on
//! formula-filled weights.

use std::collections::HashMap;

use fathom_autograd::Var;
use fathom_models::resnet::ResNetDepth;
use fathom_models::unet::{skips_for, DynamicUnet, Skip, UnetNorm, UnetOptions};
use fathom_nn::{named_parameters, parameter_count, Forward, Module};
use fathom_tensor::{Rng, Tensor};

use super::parity::{assert_close, det, fill, Fixture};

const SIZE: (usize, usize) = (64, 96);

/// The fixture's two configurations.
fn options(cfg: &str) -> UnetOptions {
    match cfg {
        "sa" => UnetOptions {
            n_out: 3,
            self_attention: true,
            ..UnetOptions::default()
        },
        "wn" => UnetOptions {
            n_out: 1,
            blur: true,
            y_range: Some((0.0, 80.0)),
            norm: UnetNorm::Weight,
            ..UnetOptions::default()
        },
        _ => unreachable!(),
    }
}

/// The counts of docs/models/unet.md (`sum(p.numel() for p in model.parameters())` of
/// fastai's `create_unet_model`; the fixture's `counts` were produced by fastai itself).
#[test]
fn parameter_counts_are_fastai_s() {
    let fx = Fixture::open("unet.safetensors");
    let counts: HashMap<String, usize> = serde_json::from_str(&fx.meta("counts")).unwrap();
    let mut rng = Rng::seed(0);
    for (key, n_out, sa, want) in [
        ("r34_out3_sa", 3, true, 41_405_589),
        ("r34_out1_sa", 1, true, 41_405_389),
        ("r34_out1", 1, false, 41_221_068),
    ] {
        let o = UnetOptions {
            n_out,
            self_attention: sa,
            ..UnetOptions::default()
        };
        let m = DynamicUnet::new(ResNetDepth::R34, SIZE, o, &mut rng).unwrap();
        assert_eq!(parameter_count(&m), want, "{key}");
        assert_eq!(counts[key], want, "{key}: fastai's own count");
    }
}

/// ResNet-50's 342 M-parameter U-Net: the count and fastai's state_dict keys in order.
#[test]
fn resnet50_unet_count_and_keys() {
    let fx = Fixture::open("unet.safetensors");
    let o = UnetOptions {
        self_attention: true,
        ..UnetOptions::default()
    };
    let m = DynamicUnet::new(ResNetDepth::R50, SIZE, o, &mut Rng::seed(0)).unwrap();
    assert_eq!(parameter_count(&m), 342_018_829);
    let mut keys = vec![];
    m.visit("", &mut |name, _| keys.push(name.to_string()));
    assert_eq!(keys, fx.keys("r50_out1_sa.keys"));
}

/// fastai's three layer groups (`_resnet_split`) for every parameter.
#[test]
fn layer_groups_are_fastai_s() {
    let fx = Fixture::open("unet.safetensors");
    let want: Vec<(String, usize)> = serde_json::from_str(&fx.meta("sa.groups")).unwrap();
    let m = DynamicUnet::new(ResNetDepth::R34, SIZE, options("sa"), &mut Rng::seed(0)).unwrap();
    let got: Vec<(String, usize)> = named_parameters(&m)
        .into_iter()
        .map(|(n, _)| {
            let g = DynamicUnet::layer_group(&n);
            (n, g)
        })
        .collect();
    assert_eq!(got, want);
}

fn case(cfg: &str) {
    let fx = Fixture::open("unet.safetensors");
    let m = DynamicUnet::new(ResNetDepth::R34, SIZE, options(cfg), &mut Rng::seed(1)).unwrap();
    assert_eq!(
        fill(&m),
        fx.keys(&format!("{cfg}.keys")),
        "{cfg}: keys and order"
    );
    assert_eq!(
        parameter_count(&m).to_string(),
        fx.meta(&format!("{cfg}.count"))
    );
    let close = |what: &str, got: &Tensor<f32>, key: &str, rel: f32| {
        assert_close(
            &format!("{cfg} {what}"),
            got,
            &fx.get(&format!("{cfg}.{key}")),
            rel,
        )
    };

    m.set_training(false);
    let x = Var::constant(det(&[2, 3, 64, 96], 0.613, 0.2, 0.45, 0.5));
    let y = m.forward(&x).unwrap();
    close("eval output", y.value(), "eval.y", 1e-4);
    let g = Var::constant(det(y.shape(), 0.41, 0.3, 1.0, 0.0));
    let params: HashMap<String, _> = named_parameters(&m).into_iter().collect();
    let grads = y.mul(&g).unwrap().sum_all().backward().unwrap();
    // Against float64, within 1e-4 or three times the largest error of PyTorch's own float32
    // runs where that is larger (up to a few per cent deep in the network, where one ReLU
    // whose input float32 rounding moves across zero changes a gradient sum; the fixture
    // script measures it). A missing or wrong gradient path is off by O(1).
    let f32_error: HashMap<String, f32> =
        serde_json::from_str(&fx.meta(&format!("{cfg}.grad_f32_error"))).unwrap();
    for k in fx.keys(&format!("{cfg}.grads")) {
        let got = params[&k].grad(&grads).unwrap();
        let rel = (3.0 * f32_error[&k]).max(1e-4);
        close(
            &format!("eval grad {k}"),
            got,
            &format!("eval.grad.{k}"),
            rel,
        );
    }
    let odd = Var::constant(det(&[1, 3, 50, 70], 0.37, 0.1, 0.45, 0.5));
    let y_odd = m.forward(&odd).unwrap();
    close("eval output 50×70", y_odd.value(), "eval.y_odd", 1e-4);

    m.set_training(true);
    let y = m.forward(&x).unwrap();
    close("train output", y.value(), "train.y", 5e-4);
    if cfg == "sa" {
        let q = &m.blocks[1].0.conv2.attention.as_ref().unwrap().query;
        close("power-iterated u", &q.norm.u.value(), "train.u", 1e-4);
        close("power-iterated v", &q.norm.v.value(), "train.v", 1e-4);
    }
}

#[test]
fn self_attention_unet_matches_fastai() {
    case("sa");
}

#[test]
fn weight_norm_blur_unet_matches_fastai() {
    case("wn");
}

/// The hooks fastai finds: relu, layer1, layer2, layer3 for ordinary sizes; fewer when the
/// deepest stages stop halving (a width of 16 ends at 1 pixel after layer3).
#[test]
fn skips_follow_the_size_changes() {
    use Skip::*;
    assert_eq!(skips_for(96), vec![Layer(2), Layer(1), Layer(0), Stem]);
    assert_eq!(skips_for(16), vec![Layer(1), Layer(0), Stem]);
}

/// A grey image is an error naming the encoder and the channel count; self-attention on an
/// image too small for three size changes is refused at construction.
#[test]
fn bad_inputs_are_errors() {
    let m = DynamicUnet::new(
        ResNetDepth::R34,
        (32, 32),
        UnetOptions::default(),
        &mut Rng::seed(2),
    )
    .unwrap();
    let x = Var::constant(det(&[1, 1, 32, 32], 0.1, 0.0, 1.0, 0.0));
    let e = m.forward(&x).map(|_| ()).expect_err("an error").to_string();
    assert!(e.contains("resnet34") && e.contains('3'), "{e}");
    let o = UnetOptions {
        self_attention: true,
        ..UnetOptions::default()
    };
    let e = DynamicUnet::new(ResNetDepth::R34, (2, 2), o, &mut Rng::seed(2))
        .map(|_| ())
        .expect_err("an error")
        .to_string();
    assert!(e.contains("2×2"), "{e}");
}
