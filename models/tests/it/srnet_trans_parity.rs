//! SRNet-Trans against its PyTorch transliteration (tools/fixtures/srnet_trans_net.py, fixture
//! written by tools/fixtures/make_srnet_trans_fixtures.py): the state keys in order, the eval
//! outputs of both stages and the fusion, and gradients from the first layer of stage 1 to the
//! last of stage 2, for the full network (gated spectral-norm convs, SAGAN) and for M5 (plain
//! convs, the guidance map); weights from the shared formula on both sides.

use fathom_autograd::Var;
use fathom_models::srnet_trans::{SrnetTrans, SrnetTransConfig};
use fathom_nn::{parameter_count, Forward, Module};
use fathom_tensor::{Result, Rng, Tensor};

use super::parity::{det, network_case, Fixture};

/// SRNet-Trans on the fixture's packed input `cat(rgb, sparse, rays)`, returning
/// `cat(D₁, D₂, D)`; its state names are the network's own.
struct Packed(SrnetTrans);

impl Module for Packed {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        self.0.children(f)
    }
}

impl Forward for Packed {
    fn forward(&self, x: &Var) -> Result<Var> {
        let x = x.value();
        let rgb = Var::constant(x.narrow(1, 0, 3)?);
        let out = self
            .0
            .forward(&rgb, &x.narrow(1, 3, 1)?, &x.narrow(1, 4, 2)?)?;
        Var::concat(&[&out.semantic, &out.depth_guided, &out.fused], 1)
    }
}

/// The script's camera_rays: `((u − (w−1)/2)/w, (v − (h−1)/2)/w)` in f32.
fn camera_rays(n: usize, h: usize, w: usize) -> Tensor<f32> {
    let (cx, cy, f) = ((w - 1) as f32 / 2.0, (h - 1) as f32 / 2.0, w as f32);
    let mut v = Vec::with_capacity(n * 2 * h * w);
    for _ in 0..n {
        v.extend((0..h * w).map(|i| ((i % w) as f32 - cx) / f));
        v.extend((0..h * w).map(|i| ((i / w) as f32 - cy) / f));
    }
    Tensor::from_vec(v, &[n, 2, h, w]).unwrap()
}

/// The script's packed_input.
fn packed_input() -> Tensor<f32> {
    let (n, h, w) = (2, 64, 64);
    let rgb = det(&[n, 3, h, w], 0.377, 0.1, 0.45, 0.5);
    let depth = det(&[n, 1, h, w], 0.291, 0.4, 0.25, 0.65);
    let holes = det(&[n, 1, h, w], 0.53, 0.2, 1.0, 0.0);
    let sparse = depth
        .data()
        .iter()
        .zip(holes.data())
        .map(|(&d, &u)| if u < -0.4 { 0.0 } else { d })
        .collect();
    let sparse = Tensor::from_vec(sparse, &[n, 1, h, w]).unwrap();
    Tensor::concat(&[&rgb, &sparse, &camera_rays(n, h, w)], 1).unwrap()
}

fn config(attention: bool, guidance: bool) -> SrnetTransConfig {
    SrnetTransConfig {
        base: 2,
        attention,
        guidance,
        ..SrnetTransConfig::default()
    }
}

#[test]
fn srnet_trans_matches_its_pytorch_transliteration() {
    let fx = Fixture::open("srnet_trans.safetensors");
    assert!(fx.try_keys("srnet.grads").is_some_and(|g| g.len() >= 10));
    let m = Packed(SrnetTrans::new(config(true, false), &mut Rng::seed(0)));
    network_case(&fx, "srnet", &m, packed_input());
}

#[test]
fn srnet_trans_m5_matches_its_pytorch_transliteration() {
    let fx = Fixture::open("srnet_trans.safetensors");
    let m = Packed(SrnetTrans::new(config(false, true), &mut Rng::seed(0)));
    network_case(&fx, "srnet_m5", &m, packed_input());
}

#[test]
fn srnet_trans_has_the_transliteration_s_parameter_count() {
    let fx = Fixture::open("srnet_trans.safetensors");
    let m = SrnetTrans::new(SrnetTransConfig::default(), &mut Rng::seed(1));
    assert_eq!(parameter_count(&m).to_string(), fx.meta("srnet.count"));
}
