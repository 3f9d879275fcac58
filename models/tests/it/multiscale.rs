//! Eigen et al.'s multi-scale network: the paper's sizes at its NYU crop, the parameter count
//! that follows (docs/models/multiscale.md), the coarse and fine paths, and size errors.

use fathom_autograd::Var;
use fathom_models::multiscale::{MultiScaleGeometry, MultiScaleNet};
use fathom_nn::{named_parameters, parameter_count, Forward, Module};
use fathom_tensor::{Rng, Tensor};

#[test]
fn the_paper_s_sizes_and_count_at_its_nyu_crop() {
    let g = MultiScaleGeometry::new(228, 304).unwrap();
    assert_eq!(g.output, (55, 74), "the paper's 74×55 output");
    assert_eq!(g.coarse5, (6, 8), "8×6 before the fully connected layers");
    let m = MultiScaleNet::new(228, 304, false, &mut Rng::seed(0)).unwrap();
    assert_eq!(parameter_count(&m), 70_877_171);
    let fc: usize = named_parameters(&m)
        .iter()
        .filter(|(n, _)| n.starts_with("coarse6.") || n.starts_with("coarse7."))
        .map(|(_, p)| p.numel())
        .sum();
    assert_eq!(fc, 50_335_744 + 16_674_790);
    // Dropout after the fine convs adds no parameters.
    let d = MultiScaleNet::new(228, 304, true, &mut Rng::seed(0)).unwrap();
    assert_eq!(parameter_count(&d), 70_877_171);
}

#[test]
fn coarse_and_fine_outputs_and_bad_sizes() {
    let m = MultiScaleNet::new(64, 96, false, &mut Rng::seed(1)).unwrap();
    m.set_training(false);
    let x = Var::constant(Tensor::rand_uniform(
        &[2, 3, 64, 96],
        0.0,
        1.0,
        &mut Rng::seed(2),
    ));
    let (oh, ow) = m.geometry().output;
    assert_eq!((oh, ow), (14, 22));
    let c = m.forward_coarse(&x).unwrap();
    assert_eq!(c.shape(), [2, 1, oh, ow]);
    let f = m.forward(&x).unwrap();
    assert_eq!(f.shape(), [2, 1, oh, ow]);
    // The fine network reads the coarse map: another coarse map changes the output.
    let shifted = m.forward_fine(&x, &c.add_scalar(1.0)).unwrap();
    assert_ne!(shifted.value().data(), f.value().data());
    let e = m
        .forward(&Var::constant(Tensor::zeros(&[1, 3, 64, 64])))
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(e.contains("N×3×64×96"), "{e}");
    assert!(MultiScaleNet::new(48, 96, false, &mut Rng::seed(0)).is_err());
}
