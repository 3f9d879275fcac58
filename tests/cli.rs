//! The `fathom` binary end to end on small synthetic data: synth → train (quick) → eval → predict,
//! and the one-line errors a user meets.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn fathom(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fathom"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("run fathom")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn workdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fathom-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn synth_train_eval_predict() {
    let dir = workdir("e2e");
    let o = fathom(
        &[
            "synth",
            "--kind",
            "underwater",
            "--count",
            "6",
            "--val",
            "2",
            "--out",
            "flsea",
            "--height",
            "32",
            "--width",
            "48",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(dir
        .join("flsea/synthetic/seabed/imgs/dataset_with_matched_features.csv")
        .is_file());

    let o = fathom(
        &[
            "train",
            "--quick",
            "--quiet",
            "--set",
            "name=\"t\"",
            "--set",
            "train.seed=1",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", text(&o));
    let out = text(&o);
    assert!(
        out.contains("constant depth") && out.contains("rmse"),
        "{out}"
    );
    let run = dir.join("runs/t-quick");
    for f in [
        "config.toml",
        "metrics.csv",
        "plot.png",
        "panel_best.png",
        "summary.json",
        "checkpoints/best.safetensors",
    ] {
        assert!(run.join(f).is_file(), "{f} missing:\n{out}");
    }

    let o = fathom(&["eval", "--run", "runs/t-quick", "--json"], &dir);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("eval --json prints JSON");
    assert!(v["metrics"]["rmse"].as_f64().unwrap() > 0.0);

    // Tensor in, tensor out; then score that prediction against itself.
    let rgb: Vec<f32> = (0..3 * 64 * 64).map(|i| (i % 97) as f32 / 97.0).collect();
    let bytes: Vec<u8> = rgb.iter().flat_map(|v| v.to_le_bytes()).collect();
    let view =
        safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![1, 3, 64, 64], &bytes)
            .unwrap();
    std::fs::write(
        dir.join("x.safetensors"),
        safetensors::serialize([("rgb", view)], None).unwrap(),
    )
    .unwrap();
    let o = fathom(
        &[
            "predict",
            "--model",
            "fastdepth",
            "--weights",
            "runs/t-quick/checkpoints/best.safetensors",
            "--input",
            "x.safetensors",
            "--output",
            "y.safetensors",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", text(&o));
    let o = fathom(
        &[
            "eval",
            "--pred",
            "y.safetensors",
            "--gt",
            "y.safetensors",
            "--protocol",
            "nyu",
            "--json",
        ],
        &dir,
    );
    let v: serde_json::Value =
        serde_json::from_slice(&o.stdout).unwrap_or_else(|_| panic!("{}", text(&o)));
    // Predictions made elsewhere get the protocol's benchmark crop unless told otherwise.
    assert_eq!(v["crop"], "eigen", "{v}");
    // UwDepth's reporting: depth ranges and medians beside the whole range and the means.
    let o = fathom(
        &[
            "eval",
            "--pred",
            "y.safetensors",
            "--gt",
            "y.safetensors",
            "--protocol",
            "flsea",
            "--ranges",
            "5,1",
            "--median",
            "--json",
        ],
        &dir,
    );
    let r: serde_json::Value =
        serde_json::from_slice(&o.stdout).unwrap_or_else(|_| panic!("{}", text(&o)));
    assert_eq!(r["crop"], "none", "{r}");
    let ranges = r["ranges"].as_array().expect("ranges");
    assert_eq!(ranges.len(), 2, "{r}");
    assert_eq!(
        (ranges[0]["below"].as_f64(), ranges[1]["below"].as_f64()),
        (Some(5.0), Some(1.0))
    );
    assert!(
        r["median"].is_object() && ranges[0]["median"].is_object(),
        "{r}"
    );
    // A perfect prediction, unless every predicted pixel is outside the protocol's range.
    if v["images"].as_u64() == Some(1) {
        assert!(v["metrics"]["rmse"].as_f64().unwrap() < 1e-6);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn user_errors_are_one_clear_line() {
    let dir = workdir("errors");
    let cases: &[(&[&str], &str)] = &[
        (
            &["train", "--set", "model.name=\"resnet9000\""],
            "unknown model \"resnet9000\"",
        ),
        (
            &["train", "--set", "train.epochz=3"],
            "unknown field `epochz`",
        ),
        (
            &[
                "train",
                "--set",
                "data.dataset=\"kitti\"",
                "--set",
                "data.root=\"/nonexistent/kitti\"",
            ],
            "/nonexistent/kitti",
        ),
        (
            &[
                "train",
                "--set",
                "data.height=100",
                "--set",
                "data.width=100",
                "--set",
                "data.train_samples=4",
            ],
            "multiples of 32",
        ),
        (&["eval", "--run", "no-such-run"], "not a run folder"),
        (
            &[
                "predict",
                "--model",
                "fastdepth",
                "--weights",
                "missing.safetensors",
                "--input",
                "x.png",
                "--output",
                "y.png",
            ],
            "x.png",
        ),
        (
            &["synth", "--kind", "lunar", "--out", "o"],
            "unknown --kind \"lunar\"",
        ),
    ];
    for (args, want) in cases {
        let o = fathom(args, &dir);
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: expected {want:?} in {err}");
        assert!(
            !err.contains("panicked") && !err.contains("RUST_BACKTRACE"),
            "{args:?}: {err}"
        );
        assert!(
            err.trim().lines().last().unwrap().starts_with("error: "),
            "{args:?}: {err}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn info_lists_models_and_counts_parameters_and_flops() {
    let dir = workdir("info");
    let o = fathom(&["info"], &dir);
    assert!(
        o.status.success() && text(&o).contains("kd-student"),
        "{}",
        text(&o)
    );
    let o = fathom(
        &["info", "fastdepth", "--height", "64", "--width", "64"],
        &dir,
    );
    let out = text(&o);
    assert!(o.status.success(), "{out}");
    assert!(out.contains("total parameters: 3960930"), "{out}");
    // The op table: the first conv halves 64×64 to 32×32 with 32 channels; the last output is
    // the depth map.
    assert!(
        out.contains("conv2d") && out.contains("[1, 32, 32, 32]"),
        "{out}"
    );
    assert!(out.contains("output: [1, 1, 64, 64]"), "{out}");
    // Convolution FLOPs of FastDepth scale with the pixel count: 64² is 1/12.25 of 224², whose
    // count (conv weights 3,933,088 at their resolutions) is about 1.5 GFLOP.
    let gflop: f64 = out
        .lines()
        .find_map(|l| l.strip_prefix("forward: "))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no forward FLOP line in {out}"));
    assert!(gflop > 0.08 && gflop < 0.2, "{gflop} GFLOP at 64×64");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn lr_find_writes_its_plot_and_a_suggestion() {
    let dir = workdir("lrfind");
    let o = fathom(
        &[
            "lr-find",
            "--steps",
            "12",
            "--set",
            "data.height=64",
            "--set",
            "data.width=64",
            "--set",
            "data.train_samples=32",
            "--set",
            "data.val_samples=8",
        ],
        &dir,
    );
    let out = text(&o);
    assert!(o.status.success(), "{out}");
    assert!(out.contains("suggested learning rates: valley"), "{out}");
    assert!(dir.join("lr_find.png").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}
