//! PyTorch parity of GuideDepth, GuideDepth-S and UwDepth (fixture written by
//! tools/fixtures/make_kd_model_fixtures.py). Weights come from a formula of the state_dict key
//! and element index on both sides, so the fixture holds only inputs, outputs and key lists.

use std::collections::HashMap;
use std::path::PathBuf;

use fathom_autograd::{no_grad, Var};
use fathom_models::guidedepth::GuideDepth;
use fathom_models::uwdepth::{prior_from_points, PriorPoint, UwDepth};
use fathom_nn::{Entry, Forward, Module};
use fathom_tensor::{Rng, Tensor};
use safetensors::SafeTensors;

pub(crate) struct Fixture {
    bytes: Vec<u8>,
    meta: HashMap<String, String>,
}

impl Fixture {
    fn load() -> Fixture {
        Fixture::open("kd_models.safetensors")
    }
    /// `tests/fixtures/<file>` with its metadata.
    pub(crate) fn open(file: &str) -> Fixture {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(file);
        let bytes = std::fs::read(&path).expect("fixture");
        let (_, m) = SafeTensors::read_metadata(&bytes).unwrap();
        let meta = m.metadata().clone().expect("metadata");
        Fixture { bytes, meta }
    }
    pub(crate) fn get(&self, name: &str) -> Tensor<f32> {
        let st = SafeTensors::deserialize(&self.bytes).unwrap();
        let t = st.tensor(name).unwrap_or_else(|_| panic!("no {name}"));
        let v: Vec<f32> = t
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        Tensor::from_vec(v, t.shape()).unwrap()
    }
    pub(crate) fn keys(&self, case: &str) -> Vec<String> {
        serde_json::from_str(&self.meta[case]).unwrap()
    }
    /// The key list `case`, if the fixture has one.
    pub(crate) fn try_keys(&self, case: &str) -> Option<Vec<String>> {
        self.meta
            .get(case)
            .map(|s| serde_json::from_str(s).unwrap())
    }
    /// Whether the fixture holds tensor `name`.
    pub(crate) fn has(&self, name: &str) -> bool {
        SafeTensors::deserialize(&self.bytes)
            .unwrap()
            .names()
            .contains(&name)
    }
    /// The metadata entry `key`.
    pub(crate) fn meta(&self, key: &str) -> String {
        self.meta[key].clone()
    }
}

/// The fixture script's `formula_weight`.
pub(crate) fn formula(name: &str, shape: &[usize]) -> Tensor<f32> {
    let k = name
        .bytes()
        .enumerate()
        .map(|(j, b)| (j + 1) * b as usize)
        .sum::<usize>()
        % 1009;
    let n: usize = shape.iter().product();
    let fan_in = if shape.is_empty() { 1 } else { n / shape[0] };
    let v: Vec<f32> = (0..n as u64)
        .map(|i| {
            let phase = (i * i + 7 * i + k as u64) % 997;
            let s = (phase as f64 * 0.37 + k as f64 * 0.61).sin();
            let v = if name.ends_with("running_var") {
                1.0 + 0.5 * s
            } else if name.ends_with("running_mean") {
                0.1 * s
            } else if shape.len() == 1 && name.ends_with("weight") {
                1.0 + 0.2 * s
            } else if name.ends_with("bias") {
                0.05 * s
            } else {
                1.5 / (fan_in as f64).sqrt() * s
            };
            v as f32
        })
        .collect();
    Tensor::from_vec(v, shape).unwrap()
}

/// The fixture script's `det_tensor`: `offset + amp·sin(a·i + b)` over the flat index.
pub(crate) fn det(shape: &[usize], a: f64, b: f64, amp: f64, offset: f64) -> Tensor<f32> {
    let n: usize = shape.iter().product();
    let v = (0..n)
        .map(|i| (offset + amp * (i as f64 * a + b).sin()) as f32)
        .collect();
    Tensor::from_vec(v, shape).unwrap()
}

fn gd_input() -> Tensor<f32> {
    det(&[1, 3, 96, 128], 0.731, 0.7, 0.45, 0.5)
}

fn uw_input() -> Tensor<f32> {
    det(&[1, 3, 224, 288], 0.917, 0.3, 0.45, 0.5)
}

/// `t[:, :, ::k, ::k]`.
pub(crate) fn every(t: &Tensor<f32>, k: usize) -> Tensor<f32> {
    let s = t.shape();
    let (n, c, h, w) = (s[0], s[1], s[2], s[3]);
    let (oh, ow) = (h.div_ceil(k), w.div_ceil(k));
    let d = t.data();
    let mut v = Vec::with_capacity(n * c * oh * ow);
    for p in 0..n * c {
        for i in 0..oh {
            for j in 0..ow {
                v.push(d[p * h * w + k * i * w + k * j]);
            }
        }
    }
    Tensor::from_vec(v, &[n, c, oh, ow]).unwrap()
}

/// Fills every parameter and buffer by the formula and returns the state keys in visiting order.
pub(crate) fn fill(m: &dyn Module) -> Vec<String> {
    let mut keys = vec![];
    m.visit("", &mut |name, e| match e {
        Entry::Param(p) => {
            p.set(formula(name, &p.shape())).unwrap();
            keys.push(name.to_string());
        }
        Entry::Buffer(b) => {
            b.set(formula(name, b.value().shape())).unwrap();
            keys.push(name.to_string());
        }
        Entry::Counter(_) => keys.push(name.to_string()),
        Entry::Rng(_) => {}
    });
    keys
}

/// One network case of a fixture file: the state keys in order, the eval output, the gradients
/// of `sum(y · r)` in eval mode for the keys the fixture lists under `<name>.grads` (if any), and
/// the training-mode output where the fixture holds one (`<name>.train.y`).
pub(crate) fn network_case(fx: &Fixture, name: &str, m: &dyn Forward, x: Tensor<f32>) {
    assert_eq!(fill(m), fx.keys(&format!("{name}.keys")), "{name}: keys");
    m.set_training(false);
    let x = Var::constant(x);
    let y = m.forward(&x).unwrap();
    let want = fx.get(&format!("{name}.eval.y"));
    assert_close(&format!("{name} eval"), y.value(), &want, 1e-4);
    if let Some(grads) = fx.try_keys(&format!("{name}.grads")) {
        let r = Var::constant(det(y.shape(), 0.41, 0.3, 1.0, 0.0));
        let g = y.mul(&r).unwrap().sum_all().backward().unwrap();
        let params: HashMap<String, _> = fathom_nn::named_parameters(m).into_iter().collect();
        for k in grads {
            let got = params[&k].grad(&g).unwrap();
            let want = fx.get(&format!("{name}.eval.grad.{k}"));
            assert_close(&format!("{name} grad {k}"), got, &want, 1e-4);
        }
    }
    let train = format!("{name}.train.y");
    if fx.has(&train) {
        m.set_training(true);
        let y = m.forward(&x).unwrap();
        assert_close(&format!("{name} train"), y.value(), &fx.get(&train), 1e-4);
    }
}

pub(crate) fn assert_close(what: &str, got: &Tensor<f32>, want: &Tensor<f32>, rel: f32) {
    assert_eq!(got.shape(), want.shape(), "{what}: shape");
    let scale = want
        .data()
        .iter()
        .fold(0f32, |a, v| a.max(v.abs()))
        .max(1e-6);
    let err = got
        .data()
        .iter()
        .zip(want.data())
        .fold(0f32, |a, (g, w)| a.max((g - w).abs()));
    println!("{what}: max |Δ| = {err:.3e} (max |y| = {scale:.3e})");
    assert!(err <= rel * scale, "{what}: max |Δ| {err} > {rel}·{scale}");
}

fn guidedepth_case(case: &str, m: GuideDepth) {
    let fx = Fixture::load();
    let keys = fill(&m);
    assert_eq!(keys, fx.keys(case), "{case}: state_dict keys and order");
    m.set_training(false);
    let y = no_grad(|| m.forward(&Var::constant(gd_input())).unwrap());
    assert_close(case, y.value(), &fx.get(&format!("{case}.y")), 1e-4);
}

#[test]
fn guidedepth_s_matches_pytorch() {
    guidedepth_case("guidedepth_s", GuideDepth::small(&mut Rng::seed(0)));
}

#[test]
fn guidedepth_matches_pytorch() {
    guidedepth_case("guidedepth", GuideDepth::new(&mut Rng::seed(0)));
}

#[test]
fn uwdepth_matches_pytorch() {
    let fx = Fixture::load();
    let m = UwDepth::new(&mut Rng::seed(0));
    let keys = fill(&m);
    assert_eq!(keys, fx.keys("uwdepth"), "state_dict keys and order");
    m.set_training(false);

    let pts = fx.get("uwdepth.points");
    let points: Vec<PriorPoint> = pts
        .data()
        .chunks_exact(3)
        .map(|p| PriorPoint {
            row: p[0],
            col: p[1],
            depth: p[2],
        })
        .collect();
    let want_prior = fx.get("uwdepth.prior");
    let prior = prior_from_points(&points, 112, 144).unwrap();
    assert_close("prior", &prior.unsqueeze(0).unwrap(), &want_prior, 1e-6);

    let out = no_grad(|| {
        m.forward(
            &Var::constant(uw_input()),
            &Var::constant(want_prior.clone()),
        )
        .unwrap()
    });
    assert_close(
        "uwdepth depth",
        out.depth.value(),
        &fx.get("uwdepth.y"),
        1e-4,
    );
    assert_close(
        "uwdepth bin edges",
        out.bin_edges.value(),
        &fx.get("uwdepth.edges"),
        1e-4,
    );
    let r_sub = every(out.range_attention_maps.value(), 4);
    assert_close("uwdepth range maps", &r_sub, &fx.get("uwdepth.r_sub"), 1e-4);

    // Backward in eval mode: L = sum(y·gy) + sum(edges·ge).
    let prior = Var::param(want_prior.clone());
    let out = m.forward(&Var::constant(uw_input()), &prior).unwrap();
    let gy = Var::constant(det(out.depth.shape(), 0.513, 1.1, 1.0, 0.0));
    let ge = Var::constant(det(out.bin_edges.shape(), 0.29, 0.4, 1.0, 0.0));
    let loss = out
        .depth
        .mul(&gy)
        .unwrap()
        .sum_all()
        .add(&out.bin_edges.mul(&ge).unwrap().sum_all())
        .unwrap();
    let grads = loss.backward().unwrap();
    let params: HashMap<String, _> = fathom_nn::named_parameters(&m).into_iter().collect();
    let keys: Vec<String> = serde_json::from_str(&fx.meta["uwdepth_grads"]).unwrap();
    for k in keys {
        let g = params[&k].grad(&grads).unwrap();
        assert_close(
            &format!("uwdepth grad {k}"),
            g,
            &fx.get(&format!("uwdepth.grad.{k}")),
            1e-4,
        );
    }
    let gp = every(grads.get(&prior).unwrap(), 2);
    assert_close(
        "uwdepth grad prior",
        &gp,
        &fx.get("uwdepth.gprior_sub"),
        1e-4,
    );
}

#[test]
fn guidedepth_s_training_step_matches_pytorch() {
    let fx = Fixture::load();
    let m = GuideDepth::small(&mut Rng::seed(0));
    fill(&m);
    m.set_training(true);
    let mut x = det(&[4, 3, 64, 128], 0.731, 0.7, 0.45, 0.5);
    let per = 3 * 64 * 128;
    for (b, s) in [0.3f32, 0.6, 0.8, 1.0].iter().enumerate() {
        x.data_mut()[b * per..(b + 1) * per]
            .iter_mut()
            .for_each(|v| *v *= s);
    }
    let x = Var::param(x);
    let y = m.forward(&x).unwrap();
    assert_close("train y", y.value(), &fx.get("guidedepth_s_train.y"), 3e-4);
    let gy = Var::constant(det(y.shape(), 0.513, 1.1, 1.0, 0.0));
    let grads = y.mul(&gy).unwrap().sum_all().backward().unwrap();
    let gx = every(grads.get(&x).unwrap(), 2);
    // Training-mode BN on 4 images with 1×2 DAPPM maps amplifies rounding: PyTorch's own f32
    // gradients differ from its f64 ones by 4e-3 of the maximum here, hence 2e-2 for gradients.
    assert_close(
        "train dL/dx",
        &gx,
        &fx.get("guidedepth_s_train.gx_sub"),
        2e-2,
    );
    let meta: serde_json::Value = serde_json::from_str(&fx.meta["guidedepth_s_train"]).unwrap();
    let params: HashMap<String, _> = fathom_nn::named_parameters(&m).into_iter().collect();
    for k in meta["grads"].as_array().unwrap() {
        let k = k.as_str().unwrap();
        let g = params[k].grad(&grads).unwrap();
        let want = fx.get(&format!("guidedepth_s_train.grad.{k}"));
        assert_close(&format!("train grad {k}"), g, &want, 2e-2);
    }
    let rm = meta["running_mean"].as_str().unwrap();
    let mut got = None;
    m.visit("", &mut |name, e| {
        if let Entry::Buffer(b) = e {
            if name == rm {
                got = Some(b.value());
            }
        }
    });
    let want = fx.get(&format!("guidedepth_s_train.running_mean.{rm}"));
    assert_close("running_mean after one step", &got.unwrap(), &want, 1e-5);
}
