//! Backward rules at their special points against PyTorch's gradients
//! (`autograd/tests/fixtures/backward_edges.safetensors`, written by
//! `tools/fixtures/make_backward_edge_fixtures.py`): ties of maximum/minimum, repeated extremes of
//! max/min reductions, clamp at its bounds, relu/leaky_relu/abs/elu at 0, relu6 at 0 and 6,
//! softplus at its threshold. Random inputs almost never land on these points, so the
//! finite-difference checks cannot see how a rule decides them; these cases pin it.

use fathom_autograd::Var;
use fathom_tensor::{Float, Tensor};
use fathom_testkit::fixtures::{tol, Fixture};
use serde_json::Value;

fn fixture() -> Fixture {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/backward_edges.safetensors");
    Fixture::load_path(&path, "backward_edges")
}

fn num<T: Float>(p: &Value, key: &str) -> Option<T> {
    p[key].as_f64().map(T::from_f64)
}

/// The op of case parameters `p` applied to `x` (and `other` for binary ops).
fn apply<T: Float>(p: &Value, x: &Var<T>, other: Option<&Var<T>>) -> Var<T> {
    let op = p["op"].as_str().expect("case without op");
    let dims = || -> Vec<usize> {
        p["dims"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| d.as_u64().unwrap() as usize)
            .collect()
    };
    let keep = || p["keepdim"].as_bool().unwrap();
    match op {
        "maximum" => x.maximum(other.unwrap()).unwrap(),
        "minimum" => x.minimum(other.unwrap()).unwrap(),
        "clamp" => x.clamp(num(p, "lo"), num(p, "hi")),
        "relu" => x.relu(),
        "relu6" => x.relu6(),
        "leaky_relu" => x.leaky_relu(num(p, "slope").unwrap()),
        "abs" => x.abs(),
        "elu" => x.elu(num(p, "alpha").unwrap()),
        "softplus" => x.softplus(num(p, "beta").unwrap(), num(p, "threshold").unwrap()),
        "max" => x.max(&dims(), keep()).unwrap(),
        "min" => x.min(&dims(), keep()).unwrap(),
        other => panic!("backward_edges: unknown op {other}"),
    }
}

fn check_all<T: Float>() {
    let fx = fixture();
    assert!(fx.cases.len() >= 17, "fixture has {} cases", fx.cases.len());
    let (rtol, atol) = tol::<T>();
    for (case, p) in &fx.cases {
        let x = Var::param(fx.get::<T>(case, "x"));
        let other = fx
            .has(case, "other")
            .then(|| Var::param(fx.get::<T>(case, "other")));
        let y = apply(p, &x, other.as_ref());
        let want_y: Tensor<T> = fx.want(case, "y");
        assert_eq!(y.value().shape(), want_y.shape(), "{case}: output shape");
        assert!(
            y.value().all_close(&want_y, rtol, atol),
            "{case} ({}): forward {:?} vs PyTorch {:?}",
            T::NAME,
            y.value(),
            want_y
        );
        let g = y.backward_with(fx.get::<T>(case, "gy")).unwrap();
        let mut roles = vec![(&x, "gx")];
        if let Some(o) = &other {
            roles.push((o, "gother"));
        }
        for (v, role) in roles {
            let want: Tensor<T> = fx.want(case, role);
            let got = g
                .get(v)
                .unwrap_or_else(|| panic!("{case}: no gradient {role}"));
            assert!(
                got.all_close(&want, rtol, atol),
                "{case} ({}): {role} {:?} vs PyTorch {:?} (input {:?})",
                T::NAME,
                got,
                want,
                x.value()
            );
        }
    }
}

#[test]
fn special_points_of_backward_rules_match_pytorch_f64() {
    check_all::<f64>();
}

#[test]
fn special_points_of_backward_rules_match_pytorch_f32() {
    check_all::<f32>();
}
