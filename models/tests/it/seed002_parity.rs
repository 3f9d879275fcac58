//! Seed 002's two networks without public code — Eigen et al.'s multi-scale network and the
//! style-transfer CNN — against PyTorch definitions of the same layer tables
//! (tools/fixtures/make_seed002_fixtures.py): state keys and order, eval outputs, gradients and
//! (style transfer) the training-mode output, weights from the shared formula on both sides.

use fathom_models::multiscale::MultiScaleNet;
use fathom_models::style_transfer::StyleTransferNet;
use fathom_nn::Forward;
use fathom_tensor::{Rng, Tensor};

use super::parity::{det, network_case, Fixture};

/// One case of the fixture: keys, eval output, gradients and (style transfer) the
/// training-mode output; a case without gradients would check too little.
fn case(name: &str, m: &dyn Forward, x: Tensor<f32>) {
    let fx = Fixture::open("seed002_nets.safetensors");
    assert!(
        fx.try_keys(&format!("{name}.grads"))
            .is_some_and(|g| !g.is_empty()),
        "{name}: gradients listed"
    );
    network_case(&fx, name, m, x);
}

#[test]
fn the_multiscale_network_matches_its_pytorch_definition() {
    let m = MultiScaleNet::new(64, 96, false, &mut Rng::seed(0)).unwrap();
    case("ms", &m, det(&[2, 3, 64, 96], 0.377, 0.1, 0.45, 0.5));
}

#[test]
fn the_style_transfer_network_matches_its_pytorch_definition() {
    let m = StyleTransferNet::new(&mut Rng::seed(0));
    case("st", &m, det(&[2, 3, 32, 48], 0.613, 0.2, 0.9, 0.0));
}
