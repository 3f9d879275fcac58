//! Gradients through the autograd graph against PyTorch's, in f32, for the tricky kernel cases of
//! the committed fixtures (`tensor/tests/fixtures`): conv2d, conv_transpose2d, pools,
//! interpolation, pixel shuffle and training-mode batch norm.

use fathom_autograd::Var;
use fathom_tensor::ops::nn::{ConvTranspose2dOptions, InterpMode, InterpTarget, Pool2dOptions};
use fathom_tensor::{Result, Tensor};
use fathom_testkit::fixtures::{conv2d_options, pair, Fixture};

/// Runs `f` on parameters made from `inputs`, backpropagates `gy` and compares each input's
/// gradient with the fixture role in `roles` (f32, 1e-5 relative + 1e-5 absolute).
fn check(
    fx: &Fixture,
    case: &str,
    inputs: &[&str],
    roles: &[&str],
    f: impl Fn(&[Var<f32>]) -> Result<Var<f32>>,
) {
    let vars: Vec<Var<f32>> = inputs
        .iter()
        .map(|r| Var::param(fx.get::<f32>(case, r)))
        .collect();
    let y = f(&vars).unwrap();
    let want_y: Tensor<f32> = fx.want(case, "y");
    assert!(
        y.value().all_close(&want_y, 1e-5, 1e-5),
        "{}/{case}: forward differs",
        fx.family
    );
    let g = y.backward_with(fx.get::<f32>(case, "gy")).unwrap();
    for (v, role) in vars.iter().zip(roles) {
        let want: Tensor<f32> = fx.want(case, role);
        let got = g
            .get(v)
            .unwrap_or_else(|| panic!("{}/{case}: no gradient for {role}", fx.family));
        assert!(
            got.all_close(&want, 1e-5, 1e-5),
            "{}/{case}: {role} differs: {got:?} vs {want:?}",
            fx.family
        );
    }
}

#[test]
fn conv_gradients_match_pytorch() {
    let fx = Fixture::load("conv2d");
    for (case, p) in &fx.cases {
        let o = conv2d_options(p);
        if p["bias"].as_bool().unwrap() {
            check(&fx, case, &["x", "w", "b"], &["gx", "gw", "gb"], |v| {
                v[0].conv2d(&v[1], Some(&v[2]), &o)
            });
        } else {
            check(&fx, case, &["x", "w"], &["gx", "gw"], |v| {
                v[0].conv2d(&v[1], None, &o)
            });
        }
    }
    let fx = Fixture::load("conv_transpose2d");
    for (case, p) in &fx.cases {
        let o = ConvTranspose2dOptions {
            stride: pair(p, "stride"),
            padding: fathom_testkit::fixtures::padding(p, "padding"),
            output_padding: pair(p, "output_padding"),
            dilation: pair(p, "dilation"),
            groups: p["groups"].as_u64().unwrap() as usize,
        };
        if p["bias"].as_bool().unwrap() {
            check(&fx, case, &["x", "w", "b"], &["gx", "gw", "gb"], |v| {
                v[0].conv_transpose2d(&v[1], Some(&v[2]), &o)
            });
        } else {
            check(&fx, case, &["x", "w"], &["gx", "gw"], |v| {
                v[0].conv_transpose2d(&v[1], None, &o)
            });
        }
    }
}

#[test]
fn pool_gradients_match_pytorch() {
    for family in ["max_pool2d", "avg_pool2d"] {
        let fx = Fixture::load(family);
        for (case, p) in &fx.cases {
            let o = Pool2dOptions {
                kernel: pair(p, "kernel"),
                stride: Some(pair(p, "stride")),
                padding: fathom_testkit::fixtures::padding(p, "padding"),
                dilation: if p.get("dilation").is_some() {
                    pair(p, "dilation")
                } else {
                    (1, 1)
                },
                ceil_mode: p["ceil_mode"].as_bool().unwrap(),
            };
            if family == "max_pool2d" {
                check(&fx, case, &["x"], &["gx"], |v| v[0].max_pool2d(&o));
            } else {
                let cip = p["count_include_pad"].as_bool().unwrap();
                check(&fx, case, &["x"], &["gx"], |v| v[0].avg_pool2d(&o, cip));
            }
        }
    }
    let fx = Fixture::load("adaptive_avg_pool2d");
    for (case, p) in &fx.cases {
        let (oh, ow) = pair(p, "output_size");
        check(&fx, case, &["x"], &["gx"], |v| {
            v[0].adaptive_avg_pool2d(oh, ow)
        });
    }
}

#[test]
fn resampling_gradients_match_pytorch() {
    let fx = Fixture::load("interpolate");
    for (case, p) in &fx.cases {
        let target = if p["size"].is_null() {
            let s = p["scale_factor"].as_array().unwrap();
            InterpTarget::Scale(s[0].as_f64().unwrap(), s[1].as_f64().unwrap())
        } else {
            let (h, w) = pair(p, "size");
            InterpTarget::Size(h, w)
        };
        let mode = if p["mode"] == "nearest" {
            InterpMode::Nearest
        } else {
            InterpMode::Bilinear {
                align_corners: p["align_corners"].as_bool().unwrap(),
            }
        };
        check(&fx, case, &["x"], &["gx"], |v| {
            v[0].interpolate(target, mode)
        });
    }
    let fx = Fixture::load("pixel_shuffle");
    for (case, p) in &fx.cases {
        let r = p["factor"].as_u64().unwrap() as usize;
        let shuffle = p["op"] == "shuffle";
        check(&fx, case, &["x"], &["gx"], |v| {
            if shuffle {
                v[0].pixel_shuffle(r)
            } else {
                v[0].pixel_unshuffle(r)
            }
        });
    }
}

#[test]
fn batch_norm_gradients_match_pytorch() {
    let fx = Fixture::load("batch_norm");
    for (case, p) in &fx.cases {
        let eps = p["eps"].as_f64().unwrap();
        check(
            &fx,
            case,
            &["x", "weight", "bias"],
            &["gx", "gweight", "gbias"],
            |v| Ok(v[0].batch_norm_train(Some((&v[1], &v[2])), eps)?.0),
        );
    }
}
