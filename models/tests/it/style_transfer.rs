//! Seed 002's style-transfer CNN: the layer table's parameter count (docs/models/style_transfer.md),
//! the sizes through the encoder and the decoder (up to twice the size, then back by the stride-2
//! conv), and size errors.

use fathom_autograd::Var;
use fathom_models::style_transfer::StyleTransferNet;
use fathom_nn::{parameter_count, Forward, Module};
use fathom_tensor::{Rng, Tensor};

use crate::param_counts::count_prefix;

#[test]
fn count_of_the_layer_table() {
    let m = StyleTransferNet::new(&mut Rng::seed(0));
    // Four convs 3×3 without bias + their BatchNorms: 864 + 18,432 + 73,728 + 294,912 and
    // 2·(32 + 64 + 128 + 256); two residual blocks of two 256→256 convs and BatchNorms.
    assert_eq!(
        count_prefix(&m, "encoder."),
        388_896 + 2 * 2 * (589_824 + 512)
    );
    // ConvT 256→128, 128→64, 64→32 (no bias) + BatchNorms; ConvT 32→16, 16→16 and conv 16→1
    // with bias.
    let decoder = (524_288 + 256) + (131_072 + 128) + (32_768 + 64) + 8_208 + 4_112 + 145;
    assert_eq!(count_prefix(&m, "decoder."), decoder);
    assert_eq!(parameter_count(&m), 3_451_281);
}

#[test]
fn sizes_through_the_network_and_bad_inputs() {
    let m = StyleTransferNet::new(&mut Rng::seed(1));
    m.set_training(false);
    let x = Var::constant(Tensor::rand_uniform(
        &[2, 3, 64, 96],
        -1.0,
        1.0,
        &mut Rng::seed(2),
    ));
    let f = m.encode(&x).unwrap();
    assert_eq!(f.shape(), [2, 256, 4, 6], "the middle layer at H/16");
    let y = m.decode(&f).unwrap();
    assert_eq!(y.shape(), [2, 1, 64, 96], "one channel at the input's size");
    assert_eq!(m.forward(&x).unwrap().value().data(), y.value().data());
    for bad in [[1, 3, 48, 40], [1, 3, 16, 64], [1, 1, 64, 64]] {
        let e = m
            .forward(&Var::constant(Tensor::zeros(&bad)))
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(e.contains("StyleTransferNet"), "{bad:?}: {e}");
    }
}
