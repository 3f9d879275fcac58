//! Pix2Pix's generator and discriminator and CycleGAN's generator against PyTorch networks
//! written after the original repository's `models/networks.py`
//! (tools/fixtures/make_gan_fixtures.py): state keys and
//! order, parameter counts of the full-size networks, eval- and training-mode outputs, and
//! gradients, weights from the shared formula on both sides.

use fathom_autograd::Var;
use fathom_models::cyclegan::ResnetGenerator;
use fathom_models::pix2pix::{GanNorm, NLayerDiscriminator, UnetGenerator};
use fathom_nn::{parameter_count, Forward, Module};
use fathom_tensor::{Rng, Tensor};

use super::param_counts::keys;
use super::parity::{det, network_case, Fixture};

fn fixture() -> Fixture {
    Fixture::open("gan_nets.safetensors")
}

#[test]
fn full_size_networks_have_the_original_counts_and_keys() {
    let fx = fixture();
    let mut rng = Rng::seed(0);
    let cases: [(&str, Box<dyn Module>); 6] = [
        (
            "unet_256_3_3",
            Box::new(UnetGenerator::unet_256(3, 3, &mut rng)),
        ),
        (
            "unet_256_3_1",
            Box::new(UnetGenerator::unet_256(3, 1, &mut rng)),
        ),
        (
            "patch_gan_6_batch",
            Box::new(NLayerDiscriminator::patch_gan(6, GanNorm::Batch, &mut rng)),
        ),
        (
            "patch_gan_3_instance",
            Box::new(NLayerDiscriminator::patch_gan(
                3,
                GanNorm::Instance,
                &mut rng,
            )),
        ),
        (
            "resnet_9blocks_3_3",
            Box::new(ResnetGenerator::resnet_9blocks(3, 3, &mut rng)),
        ),
        (
            "resnet_9blocks_3_1",
            Box::new(ResnetGenerator::resnet_9blocks(3, 1, &mut rng)),
        ),
    ];
    for (name, m) in &cases {
        assert_eq!(
            parameter_count(m.as_ref()).to_string(),
            fx.meta(&format!("{name}.count")),
            "{name}"
        );
        assert_eq!(keys(m.as_ref()), fx.keys(&format!("{name}.keys")), "{name}");
    }
    // The spec's counts (docs/models/gan_nets.md), independent of the fixture.
    let counts: Vec<usize> = cases
        .iter()
        .map(|(_, m)| parameter_count(m.as_ref()))
        .collect();
    assert_eq!(
        counts,
        [54_413_955, 54_409_857, 2_768_705, 2_764_737, 11_378_179, 11_371_905]
    );
}

/// One case of the fixture (see [`network_case`]).
fn case(name: &str, m: &dyn Forward, x: Tensor<f32>) {
    network_case(&fixture(), name, m, x);
}

fn small_generator(norm: GanNorm) -> UnetGenerator {
    UnetGenerator::new(3, 1, 5, 8, norm, false, &mut Rng::seed(1)).unwrap()
}

fn generator_input() -> Tensor<f32> {
    det(&[2, 3, 32, 32], 0.613, 0.2, 0.9, 0.0)
}

fn discriminator_input() -> Tensor<f32> {
    det(&[2, 6, 64, 64], 0.29, 0.7, 0.9, 0.0)
}

#[test]
fn the_unet_generator_matches_pytorch() {
    case("g", &small_generator(GanNorm::Batch), generator_input());
}

#[test]
fn the_unet_generator_with_instance_norm_matches_pytorch() {
    case("gi", &small_generator(GanNorm::Instance), generator_input());
}

#[test]
fn the_patch_gan_matches_pytorch() {
    let d = NLayerDiscriminator::new(6, 8, 3, GanNorm::Batch, &mut Rng::seed(2));
    case("d", &d, discriminator_input());
}

#[test]
fn the_patch_gan_with_instance_norm_matches_pytorch() {
    let d = NLayerDiscriminator::new(3, 8, 3, GanNorm::Instance, &mut Rng::seed(2));
    let x = discriminator_input().narrow(1, 0, 3).unwrap();
    case("di", &d, x);
}

fn small_resnet_generator(norm: GanNorm) -> ResnetGenerator {
    ResnetGenerator::new(3, 1, 8, norm, false, 2, &mut Rng::seed(3))
}

#[test]
fn the_resnet_generator_matches_pytorch() {
    case(
        "c",
        &small_resnet_generator(GanNorm::Instance),
        generator_input(),
    );
}

#[test]
fn the_resnet_generator_with_batch_norm_matches_pytorch() {
    case(
        "cb",
        &small_resnet_generator(GanNorm::Batch),
        generator_input(),
    );
}

/// Output sizes, the generators' size rules as errors, too few levels refused.
#[test]
fn shapes_and_bad_input() {
    let g = small_generator(GanNorm::Batch);
    g.set_training(false);
    let y = g
        .forward(&Var::constant(Tensor::zeros(&[1, 3, 64, 96])))
        .unwrap();
    assert_eq!(y.shape(), [1, 1, 64, 96]);
    let e = g
        .forward(&Var::constant(Tensor::zeros(&[1, 3, 48, 64])))
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(e.contains("multiples of 32") && e.contains("48"), "{e}");
    let d = NLayerDiscriminator::patch_gan(6, GanNorm::Batch, &mut Rng::seed(0));
    d.set_training(false);
    let y = d
        .forward(&Var::constant(Tensor::zeros(&[1, 6, 256, 256])))
        .unwrap();
    assert_eq!(
        y.shape(),
        [1, 1, 30, 30],
        "70×70 patches: 30×30 logits at 256²"
    );
    assert!(UnetGenerator::new(3, 1, 4, 8, GanNorm::Batch, false, &mut Rng::seed(0)).is_err());
    let c = small_resnet_generator(GanNorm::Instance);
    let y = c
        .forward(&Var::constant(Tensor::zeros(&[1, 3, 40, 24])))
        .unwrap();
    assert_eq!(y.shape(), [1, 1, 40, 24]);
    for bad in [[1, 3, 42, 24], [1, 3, 4, 8]] {
        let e = c
            .forward(&Var::constant(Tensor::zeros(&bad)))
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(e.contains("multiples of 4 and at least 8"), "{e}");
    }
}
