//! torchvision's ResNet-34 and ResNet-50 against PyTorch (tools/fixtures/make_resnet_fixtures.py):
//! parameter counts, state_dict keys and order, eval-mode stage outputs, logits and gradients,
//! and a training-mode forward and the head's gradients, all on formula-filled weights.

use std::collections::HashMap;

use fathom_autograd::Var;
use fathom_models::resnet::{ResNet, ResNetDepth};
use fathom_nn::{named_parameters, parameter_count, Forward, Module};
use fathom_tensor::{Rng, Tensor};

use super::param_counts::count_prefix;
use super::parity::{assert_close, det, every, fill, Fixture};

fn input() -> Var<f32> {
    Var::param(det(&[2, 3, 64, 96], 0.613, 0.2, 0.45, 0.5))
}

/// torchvision's sizes with the 1000-class `fc` (`sum(p.numel() for p in resnet34().parameters())`)
/// and the bodies fastai keeps (`cut=-2`, no `fc`), as docs/models/resnet.md lists them.
#[test]
fn parameter_counts_are_torchvision_s() {
    let mut rng = Rng::seed(0);
    for (depth, full, body) in [
        (ResNetDepth::R34, 21_797_672, 21_284_672),
        (ResNetDepth::R50, 25_557_032, 23_508_032),
    ] {
        let m = ResNet::new(depth, 1000, &mut rng);
        assert_eq!(parameter_count(&m), full, "{depth:?}");
        assert_eq!(
            parameter_count(&m) - count_prefix(&m, "fc."),
            body,
            "{depth:?}"
        );
    }
}

fn case(name: &str, depth: ResNetDepth) {
    let fx = Fixture::open("resnet.safetensors");
    let m = ResNet::new(depth, 10, &mut Rng::seed(1));
    let keys = fill(&m);
    assert_eq!(keys, fx.keys(name), "{name}: state_dict keys and order");
    let close = |what: &str, got: &Tensor<f32>, key: &str, rel: f32| {
        assert_close(
            &format!("{name} {what}"),
            got,
            &fx.get(&format!("{name}.{key}")),
            rel,
        )
    };

    // Evaluation mode, against PyTorch's float64 results: the stages, the logits, and the
    // gradients of sum(logits · g) for every listed key.
    m.set_training(false);
    let x = input();
    let f = m.features(&x).unwrap();
    let y = m.head(&f).unwrap();
    close("layer2", &every(f.layers[1].value(), 2), "layer2", 1e-4);
    close("layer4", f.layers[3].value(), "layer4", 1e-4);
    close("logits", y.value(), "logits", 1e-4);
    let g = Var::constant(det(y.shape(), 0.41, 0.3, 1.0, 0.0));
    let params: HashMap<String, _> = named_parameters(&m).into_iter().collect();
    // The gradients of sum(y · g) of the metadata's `list` against `<mode>.grad.<key>`.
    let close_grads = |mode: &str, y: &Var<f32>, list: &str, rel: f32| {
        let grads = y.mul(&g).unwrap().sum_all().backward().unwrap();
        for k in fx.keys(list) {
            let got = params[&k].grad(&grads).unwrap();
            close(
                &format!("{mode} grad {k}"),
                got,
                &format!("{mode}.grad.{k}"),
                rel,
            );
        }
    };
    close_grads("eval", &y, "grads", 1e-4);

    // Training mode: the logits and only the head's gradients, since batch statistics over the
    // few pixels per channel of layer4 make the earlier ones ill-conditioned (the fixture
    // script says why).
    m.set_training(true);
    let y = m.forward(&x).unwrap();
    close("train logits", y.value(), "train.logits", 5e-4);
    close_grads("train", &y, "train_grads", 1e-3);
}

#[test]
fn resnet34_matches_torchvision() {
    case("resnet34", ResNetDepth::R34);
}

#[test]
fn resnet50_matches_torchvision() {
    case("resnet50", ResNetDepth::R50);
}

/// A grey image is a clear error naming the model and the channel count.
#[test]
fn wrong_channel_count_is_an_error() {
    let m = ResNet::new(ResNetDepth::R34, 10, &mut Rng::seed(2));
    let x = Var::constant(det(&[1, 1, 32, 32], 0.1, 0.0, 1.0, 0.0));
    let e = m.forward(&x).map(|_| ()).expect_err("an error").to_string();
    assert!(e.contains("resnet34") && e.contains('3'), "{e}");
}
