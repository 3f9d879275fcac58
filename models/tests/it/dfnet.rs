//! DFNet against a PyTorch DFNet written from TransCG's `models/DFNet.py`, `dense.py` and
//! `duc.py` (tools/fixtures/make_dfnet_fixtures.py): state keys and order, parameter count, eval
//! output and gradients down to the first layer, with weights from the shared formula on both
//! sides; and the input-size errors. (Why not the training-mode output: measured in the fixture
//! script.)

use fathom_autograd::Var;
use fathom_models::dfnet::{DfNet, DFNET_PARAMETERS};
use fathom_nn::{parameter_count, Forward};
use fathom_tensor::{Rng, Tensor};

use super::parity::{det, network_case, Fixture};

#[test]
fn dfnet_matches_its_pytorch_definition() {
    let fx = Fixture::open("dfnet.safetensors");
    assert!(fx.try_keys("dfnet.grads").is_some_and(|g| g.len() >= 10));
    let m = DfNet::new(&mut Rng::seed(0)).unwrap();
    network_case(
        &fx,
        "dfnet",
        &m,
        det(&[2, 4, 32, 48], 0.377, 0.1, 0.45, 0.5),
    );
}

#[test]
fn dfnet_has_the_original_parameter_count() {
    let m = DfNet::new(&mut Rng::seed(1)).unwrap();
    assert_eq!(parameter_count(&m), DFNET_PARAMETERS);
    let fx = Fixture::open("dfnet.safetensors");
    assert_eq!(fx.meta("dfnet.count"), DFNET_PARAMETERS.to_string());
}

#[test]
fn dfnet_names_the_input_size_it_needs() {
    let m = DfNet::new(&mut Rng::seed(2)).unwrap();
    let e = m
        .forward(&Var::constant(Tensor::zeros(&[1, 4, 40, 48])))
        .unwrap_err()
        .to_string();
    assert!(e.contains("multiples of 16") && e.contains("40×48"), "{e}");
    let e = m
        .forward(&Var::constant(Tensor::zeros(&[1, 3, 32, 32])))
        .unwrap_err()
        .to_string();
    assert!(e.contains("N×4×H×W"), "{e}");
}
