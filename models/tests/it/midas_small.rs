//! MiDaS v2.1 small against a PyTorch MidasNet_small on timm's `tf_efficientnet_lite3`
//! (tools/fixtures/make_midas_fixtures.py): state keys and order, parameter count, eval output
//! and the gradients of the last layers, with weights from the shared formula on both sides; and
//! the input-size errors. (Why the gradients of earlier layers and the training-mode output are
//! not compared — at these weights they move by far more than float32 rounding under a relative
//! perturbation of 1e-7 — is measured in the fixture script.)

use fathom_autograd::Var;
use fathom_models::midas_small::{MidasSmall, MIDAS_SMALL_PARAMETERS};
use fathom_nn::{parameter_count, Forward};
use fathom_tensor::{Rng, Tensor};

use super::parity::{det, network_case, Fixture};

#[test]
fn midas_small_matches_its_pytorch_definition() {
    let fx = Fixture::open("midas_small.safetensors");
    assert!(
        fx.try_keys("midas.grads").is_some_and(|g| !g.is_empty()),
        "gradients listed"
    );
    let m = MidasSmall::new(&mut Rng::seed(0));
    network_case(
        &fx,
        "midas",
        &m,
        det(&[2, 3, 64, 96], 0.377, 0.1, 0.45, 0.5),
    );
}

#[test]
fn midas_small_has_the_original_parameter_count() {
    let m = MidasSmall::new(&mut Rng::seed(1));
    assert_eq!(parameter_count(&m), MIDAS_SMALL_PARAMETERS);
    let fx = Fixture::open("midas_small.safetensors");
    assert_eq!(
        fx.meta("midas.count"),
        MIDAS_SMALL_PARAMETERS.to_string(),
        "PyTorch's count"
    );
}

#[test]
fn midas_small_refuses_sizes_that_are_not_multiples_of_32() {
    let m = MidasSmall::new(&mut Rng::seed(2));
    let error = |shape: &[usize]| match m.forward(&Var::constant(Tensor::zeros(shape))) {
        Ok(_) => panic!("{shape:?}: accepted"),
        Err(e) => e.to_string(),
    };
    for (h, w) in [(64, 80), (48, 64), (0, 32)] {
        let e = error(&[1, 3, h, w]);
        assert!(e.contains("multiples of 32"), "{h}×{w}: {e}");
    }
    let e = error(&[1, 1, 64, 64]);
    assert!(e.contains("N×3×H×W"), "{e}");
}
