//! torchvision's ResNet-34 and ResNet-50 against PyTorch (tools/fixtures/make_resnet_fixtures.py):
//! parameter counts, state_dict keys and order, eval-mode stage outputs, logits and gradients,
//! and a training-mode forward and the head's gradients, all on formula-filled weights.

use std::collections::HashMap;

use fathom_autograd::{no_grad, Var};
use fathom_models::resnet::{ResNet, ResNetDepth};
use fathom_nn::{named_parameters, parameter_count, Forward, Module};
use fathom_tensor::Rng;

use super::parity::{assert_close, det, every, fill, Fixture};

fn input() -> Var<f32> {
    Var::param(det(&[2, 3, 64, 96], 0.613, 0.2, 0.45, 0.5))
}

/// torchvision's published sizes (1000 classes): `sum(p.numel() for p in resnet34().parameters())`.
#[test]
fn parameter_counts_are_torchvision_s() {
    let mut rng = Rng::seed(0);
    assert_eq!(
        parameter_count(&ResNet::new(ResNetDepth::R34, 1000, &mut rng)),
        21_797_672
    );
    assert_eq!(
        parameter_count(&ResNet::new(ResNetDepth::R50, 1000, &mut rng)),
        25_557_032
    );
    // The bodies fastai cuts off (`cut=-2`, no `fc`), as docs/models/resnet.md lists them.
    let body = |m: &ResNet| -> usize {
        named_parameters(m)
            .iter()
            .filter(|(n, _)| !n.starts_with("fc."))
            .map(|(_, p)| p.numel())
            .sum()
    };
    assert_eq!(
        body(&ResNet::new(ResNetDepth::R34, 10, &mut rng)),
        21_284_672
    );
    assert_eq!(
        body(&ResNet::new(ResNetDepth::R50, 10, &mut rng)),
        23_508_032
    );
}

fn case(name: &str, depth: ResNetDepth) {
    let fx = Fixture::open("resnet.safetensors");
    let m = ResNet::new(depth, 10, &mut Rng::seed(1));
    let keys = fill(&m);
    assert_eq!(keys, fx.keys(name), "{name}: state_dict keys and order");

    m.set_training(false);
    let x = input();
    let (f, y) = no_grad(|| {
        let f = m.features(&x).unwrap();
        (f, m.forward(&x).unwrap())
    });
    let layer2 = every(f.layers[1].value(), 2);
    assert_close(
        &format!("{name} layer2"),
        &layer2,
        &fx.get(&format!("{name}.layer2")),
        1e-4,
    );
    let layer4 = f.layers[3].value();
    assert_close(
        &format!("{name} layer4"),
        layer4,
        &fx.get(&format!("{name}.layer4")),
        1e-4,
    );
    assert_close(
        &format!("{name} logits"),
        y.value(),
        &fx.get(&format!("{name}.logits")),
        1e-4,
    );

    // Gradients of sum(logits · g) against PyTorch's float64 ones: every listed key in eval
    // mode; only the head in training mode, whose batch statistics over the few pixels per
    // channel of layer4 make the earlier gradients ill-conditioned (the fixture script says why).
    let g = Var::constant(det(y.shape(), 0.41, 0.3, 1.0, 0.0));
    let params: HashMap<String, _> = named_parameters(&m).into_iter().collect();
    let y = m.forward(&x).unwrap();
    let grads = y.mul(&g).unwrap().sum_all().backward().unwrap();
    for k in fx.keys("grads") {
        let got = params[&k].grad(&grads).unwrap();
        let want = fx.get(&format!("{name}.eval.grad.{k}"));
        assert_close(&format!("{name} eval grad {k}"), got, &want, 1e-4);
    }
    m.set_training(true);
    let y = m.forward(&x).unwrap();
    let want = fx.get(&format!("{name}.train.logits"));
    assert_close(&format!("{name} train logits"), y.value(), &want, 5e-4);
    let grads = y.mul(&g).unwrap().sum_all().backward().unwrap();
    for k in fx.keys("train_grads") {
        let got = params[&k].grad(&grads).unwrap();
        let want = fx.get(&format!("{name}.train.grad.{k}"));
        assert_close(&format!("{name} train grad {k}"), got, &want, 1e-3);
    }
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
