//! The kernels against PyTorch: forward outputs and the backward kernels' gradients of
//! L = Σ y·gy, for every case of the committed fixtures, in f64 (1e-10 relative) and in f32 (1e-5).

use fathom_tensor::kernels::pixel_shuffle::PixelShuffleGeometry;
use fathom_tensor::kernels::pool::AdaptivePool2dGeometry;
use fathom_tensor::kernels::{batch_norm, conv, interp, pixel_shuffle, pool};
use fathom_tensor::ops::nn::{ConvTranspose2dOptions, InterpMode, InterpTarget, Pool2dOptions};
use fathom_tensor::{Float, Tensor};
use fathom_testkit::assert_close;
use fathom_testkit::fixtures::{conv2d_options, pair, tol, Fixture};

fn close<T: Float>(got: &Tensor<T>, want: &Tensor<T>, what: &str) {
    assert_eq!(got.shape(), want.shape(), "{what}: shape");
    let (r, a) = tol::<T>();
    assert_close(got.data(), want.data(), r, a, what);
}

fn conv2d_cases<T: Float>() {
    let fx = Fixture::load("conv2d");
    for (case, p) in &fx.cases {
        let (x, w, gy) = (
            fx.get::<T>(case, "x"),
            fx.get::<T>(case, "w"),
            fx.get::<T>(case, "gy"),
        );
        let b = p["bias"].as_bool().unwrap().then(|| fx.get::<T>(case, "b"));
        let o = conv2d_options(p);
        let y = x.conv2d(&w, b.as_ref(), &o).unwrap();
        let what = format!("conv2d/{case} ({})", T::NAME);
        close(&y, &fx.want(case, "y"), &format!("{what} y"));
        let g = x.conv2d_geometry(&w, &o).unwrap();
        let gx = Tensor::from_vec(
            conv::conv2d_backward_input(&g, gy.data(), w.data()).unwrap(),
            x.shape(),
        )
        .unwrap();
        close(&gx, &fx.want(case, "gx"), &format!("{what} gx"));
        let gw = Tensor::from_vec(
            conv::conv2d_backward_weight(&g, x.data(), gy.data()).unwrap(),
            w.shape(),
        )
        .unwrap();
        close(&gw, &fx.want(case, "gw"), &format!("{what} gw"));
        if b.is_some() {
            let gb =
                Tensor::from_vec(conv::conv2d_backward_bias(&g, gy.data()), &[g.c_out]).unwrap();
            close(&gb, &fx.want(case, "gb"), &format!("{what} gb"));
        }
    }
}

fn conv_transpose2d_cases<T: Float>() {
    let fx = Fixture::load("conv_transpose2d");
    for (case, p) in &fx.cases {
        let (x, w, gy) = (
            fx.get::<T>(case, "x"),
            fx.get::<T>(case, "w"),
            fx.get::<T>(case, "gy"),
        );
        let b = p["bias"].as_bool().unwrap().then(|| fx.get::<T>(case, "b"));
        let o = ConvTranspose2dOptions {
            stride: pair(p, "stride"),
            padding: fathom_testkit::fixtures::padding(p, "padding"),
            output_padding: pair(p, "output_padding"),
            dilation: pair(p, "dilation"),
            groups: p["groups"].as_u64().unwrap() as usize,
        };
        let what = format!("conv_transpose2d/{case} ({})", T::NAME);
        let y = x.conv_transpose2d(&w, b.as_ref(), &o).unwrap();
        close(&y, &fx.want(case, "y"), &format!("{what} y"));
        let g = x.conv_transpose2d_geometry(&w, &o).unwrap();
        let gx = Tensor::from_vec(
            conv::conv_transpose2d_backward_input(&g, gy.data(), w.data()).unwrap(),
            x.shape(),
        )
        .unwrap();
        close(&gx, &fx.want(case, "gx"), &format!("{what} gx"));
        let gw = Tensor::from_vec(
            conv::conv_transpose2d_backward_weight(&g, x.data(), gy.data()).unwrap(),
            w.shape(),
        )
        .unwrap();
        close(&gw, &fx.want(case, "gw"), &format!("{what} gw"));
        if b.is_some() {
            let gb = Tensor::from_vec(
                conv::conv_transpose2d_backward_bias(&g, gy.data()),
                &[g.c_out],
            )
            .unwrap();
            close(&gb, &fx.want(case, "gb"), &format!("{what} gb"));
        }
    }
}

fn pool_opts(p: &serde_json::Value) -> Pool2dOptions {
    Pool2dOptions {
        kernel: pair(p, "kernel"),
        stride: Some(pair(p, "stride")),
        padding: fathom_testkit::fixtures::padding(p, "padding"),
        dilation: if p.get("dilation").is_some() {
            pair(p, "dilation")
        } else {
            (1, 1)
        },
        ceil_mode: p["ceil_mode"].as_bool().unwrap(),
    }
}

fn max_pool_cases<T: Float>() {
    let fx = Fixture::load("max_pool2d");
    for (case, p) in &fx.cases {
        let (x, gy) = (fx.get::<T>(case, "x"), fx.get::<T>(case, "gy"));
        let o = pool_opts(p);
        let what = format!("max_pool2d/{case} ({})", T::NAME);
        let (y, idx) = x.max_pool2d(&o).unwrap();
        close(&y, &fx.want(case, "y"), &format!("{what} y"));
        let want_idx: Vec<u32> = fx
            .want::<f64>(case, "indices")
            .data()
            .iter()
            .map(|&v| v as u32)
            .collect();
        let want_idx = if T::NAME == "f64" {
            want_idx
        } else {
            fx.get::<f64>(case, "indices_f32")
                .data()
                .iter()
                .map(|&v| v as u32)
                .collect()
        };
        assert_eq!(idx, want_idx, "{what} indices");
        let g = x.pool2d_geometry("max_pool2d", &o).unwrap();
        let gx = Tensor::from_vec(
            pool::max_pool2d_backward(&g, gy.data(), &idx).unwrap(),
            x.shape(),
        )
        .unwrap();
        close(&gx, &fx.want(case, "gx"), &format!("{what} gx"));
    }
}

fn avg_pool_cases<T: Float>() {
    let fx = Fixture::load("avg_pool2d");
    for (case, p) in &fx.cases {
        let (x, gy) = (fx.get::<T>(case, "x"), fx.get::<T>(case, "gy"));
        let o = pool_opts(p);
        let cip = p["count_include_pad"].as_bool().unwrap();
        let what = format!("avg_pool2d/{case} ({})", T::NAME);
        close(
            &x.avg_pool2d(&o, cip).unwrap(),
            &fx.want(case, "y"),
            &format!("{what} y"),
        );
        let g = x.pool2d_geometry("avg_pool2d", &o).unwrap();
        let gx = Tensor::from_vec(
            pool::avg_pool2d_backward(&g, gy.data(), cip).unwrap(),
            x.shape(),
        )
        .unwrap();
        close(&gx, &fx.want(case, "gx"), &format!("{what} gx"));
    }
}

fn adaptive_cases<T: Float>() {
    let fx = Fixture::load("adaptive_avg_pool2d");
    for (case, p) in &fx.cases {
        let (x, gy) = (fx.get::<T>(case, "x"), fx.get::<T>(case, "gy"));
        let (oh, ow) = pair(p, "output_size");
        let what = format!("adaptive_avg_pool2d/{case} ({})", T::NAME);
        close(
            &x.adaptive_avg_pool2d(oh, ow).unwrap(),
            &fx.want(case, "y"),
            &format!("{what} y"),
        );
        let s = x.shape();
        let gx = Tensor::from_vec(
            pool::adaptive_avg_pool2d_backward(
                &AdaptivePool2dGeometry::new(s[0], s[1], s[2], s[3], oh, ow),
                gy.data(),
            )
            .unwrap(),
            s,
        )
        .unwrap();
        close(&gx, &fx.want(case, "gx"), &format!("{what} gx"));
    }
}

fn interp_cases<T: Float>() {
    let fx = Fixture::load("interpolate");
    for (case, p) in &fx.cases {
        let (x, gy) = (fx.get::<T>(case, "x"), fx.get::<T>(case, "gy"));
        let target = if p["size"].is_null() {
            let s = p["scale_factor"].as_array().unwrap();
            InterpTarget::Scale(s[0].as_f64().unwrap(), s[1].as_f64().unwrap())
        } else {
            let (h, w) = pair(p, "size");
            InterpTarget::Size(h, w)
        };
        let mode = match p["mode"].as_str().unwrap() {
            "nearest" => InterpMode::Nearest,
            _ => InterpMode::Bilinear {
                align_corners: p["align_corners"].as_bool().unwrap(),
            },
        };
        let what = format!("interpolate/{case} ({})", T::NAME);
        close(
            &x.interpolate(target, mode).unwrap(),
            &fx.want(case, "y"),
            &format!("{what} y"),
        );
        let g = x.interp_geometry(target).unwrap();
        let gx = match mode {
            InterpMode::Nearest => interp::upsample_nearest2d_backward(&g, gy.data()).unwrap(),
            InterpMode::Bilinear { align_corners } => {
                interp::upsample_bilinear2d_backward(&g, gy.data(), align_corners).unwrap()
            }
        };
        close(
            &Tensor::from_vec(gx, x.shape()).unwrap(),
            &fx.want(case, "gx"),
            &format!("{what} gx"),
        );
    }
}

fn pixel_shuffle_cases<T: Float>() {
    let fx = Fixture::load("pixel_shuffle");
    for (case, p) in &fx.cases {
        let (x, gy) = (fx.get::<T>(case, "x"), fx.get::<T>(case, "gy"));
        let r = p["factor"].as_u64().unwrap() as usize;
        let s = x.shape().to_vec();
        let what = format!("pixel_shuffle/{case} ({})", T::NAME);
        let (y, gx) = if p["op"] == "shuffle" {
            (
                x.pixel_shuffle(r).unwrap(),
                pixel_shuffle::pixel_shuffle_backward(
                    &PixelShuffleGeometry::new(s[0], s[1], s[2], s[3], r),
                    gy.data(),
                )
                .unwrap(),
            )
        } else {
            (
                x.pixel_unshuffle(r).unwrap(),
                pixel_shuffle::pixel_unshuffle_backward(
                    &PixelShuffleGeometry::new(s[0], s[1], s[2], s[3], r),
                    gy.data(),
                )
                .unwrap(),
            )
        };
        close(&y, &fx.want(case, "y"), &format!("{what} y"));
        close(
            &Tensor::from_vec(gx, &s).unwrap(),
            &fx.want(case, "gx"),
            &format!("{what} gx"),
        );
    }
}

fn batch_norm_cases<T: Float>() {
    let fx = Fixture::load("batch_norm");
    for (case, p) in &fx.cases {
        let (x, gy) = (fx.get::<T>(case, "x"), fx.get::<T>(case, "gy"));
        let (gamma, beta) = (fx.get::<T>(case, "weight"), fx.get::<T>(case, "bias"));
        let eps = p["eps"].as_f64().unwrap();
        let what = format!("batch_norm/{case} ({})", T::NAME);
        let (y, mean, var) = x.batch_norm_train(Some(&gamma), Some(&beta), eps).unwrap();
        close(&y, &fx.want(case, "y"), &format!("{what} y"));
        let (n, c, hw) = x.batch_norm_dims().unwrap();
        let (gx, gg, gb) = batch_norm::batch_norm_backward_training(
            x.data(),
            gy.data(),
            n,
            c,
            hw,
            &mean,
            &var,
            Some(gamma.data()),
            eps,
        )
        .unwrap();
        close(
            &Tensor::from_vec(gx, x.shape()).unwrap(),
            &fx.want(case, "gx"),
            &format!("{what} gx"),
        );
        close(
            &Tensor::from_vec(gg, &[c]).unwrap(),
            &fx.want(case, "gweight"),
            &format!("{what} gweight"),
        );
        close(
            &Tensor::from_vec(gb, &[c]).unwrap(),
            &fx.want(case, "gbias"),
            &format!("{what} gbias"),
        );
        let mut rm = fx.get::<T>(case, "running_mean_in").to_vec();
        let mut rv = fx.get::<T>(case, "running_var_in").to_vec();
        batch_norm::update_running_stats(
            &mut rm,
            &mut rv,
            &mean,
            &var,
            n * hw,
            p["momentum"].as_f64().unwrap(),
        )
        .unwrap();
        close(
            &Tensor::from_vec(rm, &[c]).unwrap(),
            &fx.want(case, "running_mean_out"),
            &format!("{what} running_mean"),
        );
        close(
            &Tensor::from_vec(rv, &[c]).unwrap(),
            &fx.want(case, "running_var_out"),
            &format!("{what} running_var"),
        );
    }
}

macro_rules! both {
    ($($name:ident => $f:ident;)*) => {$(
        #[test]
        fn $name() {
            $f::<f64>();
            $f::<f32>();
        }
    )*};
}

both! {
    conv2d_matches_pytorch => conv2d_cases;
    conv_transpose2d_matches_pytorch => conv_transpose2d_cases;
    max_pool2d_matches_pytorch => max_pool_cases;
    avg_pool2d_matches_pytorch => avg_pool_cases;
    adaptive_avg_pool2d_matches_pytorch => adaptive_cases;
    interpolate_matches_pytorch => interp_cases;
    pixel_shuffle_matches_pytorch => pixel_shuffle_cases;
    batch_norm_matches_pytorch => batch_norm_cases;
}

#[test]
fn every_fixture_file_has_cases() {
    for f in [
        "conv2d",
        "conv_transpose2d",
        "max_pool2d",
        "avg_pool2d",
        "adaptive_avg_pool2d",
        "interpolate",
        "pixel_shuffle",
        "batch_norm",
    ] {
        assert!(Fixture::load(f).cases.len() >= 3, "{f} has too few cases");
    }
}
