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

/// Writes `rgb` (a 1×3×64×64 image, row-major) as tensor `rgb` of a safetensors file.
fn write_rgb_tensor(path: &Path, rgb: &[f32]) {
    let bytes: Vec<u8> = rgb.iter().flat_map(|v| v.to_le_bytes()).collect();
    let view =
        safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![1, 3, 64, 64], &bytes)
            .unwrap();
    std::fs::write(path, safetensors::serialize([("rgb", view)], None).unwrap()).unwrap();
}

fn workdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fathom-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// On one thread the main thread must not become the pool's only worker: the data loader's
/// thread hands its sample reading to the pool while the main thread waits for the batch, and
/// would wait for ever (`fathom::tensor::threads::init`). A hang fails after two minutes.
#[test]
fn trains_on_one_thread() {
    let dir = workdir("one-thread");
    let mut child = Command::new(env!("CARGO_BIN_EXE_fathom"))
        .args(["train", "--quick", "--quiet", "--set", "name=\"one\""])
        .env("RAYON_NUM_THREADS", "1")
        .current_dir(&dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("run fathom");
    let start = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > std::time::Duration::from_secs(120) {
            let _ = child.kill();
            panic!("fathom train on one thread did not finish in 120 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    };
    assert!(
        status.success(),
        "fathom train on one thread failed: {status}"
    );
    assert!(dir.join("runs/one-quick/summary.json").is_file());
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
    // Progress is drawn only on a terminal: a log of stderr holds no carriage returns.
    assert!(!o.stderr.contains(&b'\r'), "{}", text(&o));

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
    // metrics.csv is tidy: the header and six fields in every row, as any CSV reader expects.
    let mut csv = csv::Reader::from_path(run.join("metrics.csv")).unwrap();
    assert_eq!(
        csv.headers().unwrap(),
        vec!["kind", "epoch", "step", "lr", "name", "value"].as_slice()
    );
    let recs: Vec<csv::StringRecord> = csv.records().map(|r| r.unwrap()).collect();
    assert!(
        recs.iter().any(|r| &r[0] == "val" && &r[4] == "rmse"),
        "{recs:?}"
    );
    assert!(recs
        .iter()
        .all(|r| r.len() == 6 && r[5].parse::<f64>().is_ok()));

    let o = fathom(&["eval", "--run", "runs/t-quick", "--json"], &dir);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("eval --json prints JSON");
    assert!(v["metrics"]["rmse"].as_f64().unwrap() > 0.0);

    // Tensor in, tensor out; then score that prediction against itself.
    let rgb: Vec<f32> = (0..3 * 64 * 64).map(|i| (i % 97) as f32 / 97.0).collect();
    write_rgb_tensor(&dir.join("x.safetensors"), &rgb);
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
            "--json",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", text(&o));
    let p: serde_json::Value =
        serde_json::from_slice(&o.stdout).unwrap_or_else(|_| panic!("{}", text(&o)));
    assert_eq!(p["shape"], serde_json::json!([1, 1, 64, 64]), "{p}");
    assert_eq!(p["files"][0], "y.safetensors", "{p}");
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
fn bad_choices_and_conflicting_flags_exit_2_with_the_choices() {
    let dir = workdir("choices");
    let cases: &[(&[&str], &[&str])] = &[
        (
            &["synth", "--kind", "lunar", "--out", "o"],
            &[
                "lunar",
                "indoor",
                "driving",
                "aerial",
                "underwater",
                "transparent",
            ],
        ),
        (
            &[
                "eval",
                "--pred",
                "p.png",
                "--gt",
                "g.png",
                "--protocol",
                "mars",
            ],
            &["mars", "nyu", "kitti", "flsea", "transcg", "uav"],
        ),
        (
            &["eval", "--run", "r", "--split", "training"],
            &["training", "val", "test"],
        ),
        (
            &["eval", "--run", "r", "--crop", "tight"],
            &["tight", "garg", "eigen", "guidedepth", "none"],
        ),
        (
            &[
                "predict",
                "--model",
                "resnet9000",
                "--weights",
                "w",
                "--input",
                "x",
                "--output",
                "y",
            ],
            &["resnet9000", "fastdepth", "uwdepth", "guidedepth-s"],
        ),
        (&["info", "resnet9000"], &["fastdepth", "kd-student"]),
        (&["bench", "resnet9000"], &["fastdepth", "kd-student"]),
        (&["train", "--quiet", "--json"], &["--quiet", "--json"]),
        (
            &[
                "eval",
                "--run",
                "r",
                "--weights",
                "w.safetensors",
                "--config",
                "c.toml",
            ],
            &["--run", "--weights"],
        ),
    ];
    for (args, want) in cases {
        let o = fathom(args, &dir);
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        for w in *want {
            assert!(err.contains(w), "{args:?}: expected {w:?} in {err}");
        }
    }
    // `--help` lists the choices too.
    let o = fathom(&["synth", "--help"], &dir);
    let help = text(&o);
    assert!(
        help.contains("possible values") && help.contains("underwater"),
        "{help}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `train --json` prints JSON lines only, ending with the summary; a SIGINT saves the checkpoint
/// and exits 130, and the run resumes from it.
#[test]
#[cfg(unix)]
fn train_json_is_json_lines_and_sigint_exits_130_after_saving() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    let dir = workdir("sigint");
    let mut child = Command::new(env!("CARGO_BIN_EXE_fathom"))
        .args([
            "train",
            "--json",
            "--set",
            "name=\"s\"",
            "--set",
            "train.epochs=1000",
            "--set",
            "data.train_samples=48",
            "--set",
            "data.val_samples=8",
            "--set",
            "data.height=64",
            "--set",
            "data.width=64",
            "--set",
            "train.batch_size=8",
        ])
        .current_dir(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run fathom");
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let mut events = vec![];
    // Interrupt once the second batch is reported (training is under way).
    for line in lines.by_ref() {
        let line = line.unwrap();
        let v: serde_json::Value =
            serde_json::from_str(&line).unwrap_or_else(|e| panic!("not JSON ({e}): {line}"));
        let batches = events
            .iter()
            .filter(|e: &&serde_json::Value| e["event"] == "batch")
            .count();
        events.push(v);
        if batches >= 1 && events.last().unwrap()["event"] == "batch" {
            break;
        }
    }
    let pid = child.id().to_string();
    let kill = Command::new("kill").args(["-INT", &pid]).status().unwrap();
    assert!(kill.success());
    for line in lines {
        let line = line.unwrap();
        let v: serde_json::Value =
            serde_json::from_str(&line).unwrap_or_else(|e| panic!("not JSON ({e}): {line}"));
        events.push(v);
    }
    let status = child.wait().unwrap();
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    assert_eq!(status.code(), Some(130), "{stderr}");
    let last = events.last().unwrap();
    assert_eq!(last["event"], "summary", "{last}");
    assert_eq!(last["status"], "Interrupted", "{last}");
    let run = dir.join("runs/s");
    assert!(run.join("checkpoints/last.safetensors").is_file());
    let steps = last["steps"].as_u64().unwrap();
    assert!(steps >= 2, "{last}");
    // The interrupted run goes on from its checkpoint.
    let o = fathom(
        &[
            "train",
            "--resume",
            "runs/s",
            "--json",
            "--set",
            "train.epochs=1",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let resumed: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}")))
        .collect();
    let end = resumed.last().unwrap();
    assert_eq!(end["event"], "summary", "{end}");
    assert!(end["steps"].as_u64().unwrap() > steps, "{end}");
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
    let o = fathom(
        &[
            "info",
            "fastdepth",
            "--height",
            "64",
            "--width",
            "64",
            "--json",
        ],
        &dir,
    );
    let v: serde_json::Value =
        serde_json::from_slice(&o.stdout).unwrap_or_else(|_| panic!("{}", text(&o)));
    assert_eq!(v["parameters"], 3960930, "{v}");
    assert_eq!(v["output"], serde_json::json!([1, 1, 64, 64]), "{v}");
    let json_gflop = v["flops"].as_f64().unwrap() / 1e9;
    assert!(
        (json_gflop - gflop).abs() <= 6e-4,
        "{json_gflop} vs {gflop}"
    );
    assert!(v["ops"].as_array().unwrap().len() > 10, "{v}");
    let o = fathom(&["info", "--json"], &dir);
    let v: serde_json::Value =
        serde_json::from_slice(&o.stdout).unwrap_or_else(|_| panic!("{}", text(&o)));
    assert!(
        v["models"]
            .as_array()
            .unwrap()
            .iter()
            .any(|m| m["name"] == "uwdepth"),
        "{v}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bench_convs_times_each_distinct_conv_on_every_kernel() {
    let dir = workdir("bench-convs");
    let args = [
        "bench",
        "guidedepth",
        "--height",
        "64",
        "--width",
        "64",
        "--batch",
        "2",
        "--runs",
        "1",
        "--convs",
    ];
    let o = fathom(&[&args[..], &["--json"]].concat(), &dir);
    let v: serde_json::Value =
        serde_json::from_slice(&o.stdout).unwrap_or_else(|_| panic!("{}", text(&o)));
    let rows = v.as_array().unwrap_or_else(|| panic!("{v}"));
    for phase in ["inference", "train forward"] {
        assert!(
            rows.iter().any(|r| r["phase"] == phase),
            "no {phase} row: {v}"
        );
    }
    for r in rows {
        assert!(
            r["count"].as_u64().unwrap() >= 1 && r["im2col_ms"].as_f64().unwrap() > 0.0,
            "{r}"
        );
        assert!(r["gflop"].as_f64().unwrap() > 0.0, "{r}");
        // The automatic pick is a Winograd kernel only where that kernel runs at all.
        if r["auto"] == "winograd" {
            assert!(r["winograd_ms"].as_f64().unwrap() > 0.0, "{r}");
        }
        if r["auto"] == "winograd4" {
            assert!(r["winograd4_ms"].as_f64().unwrap() > 0.0, "{r}");
        }
    }
    // GuideDepth's 16→16 decoder convs at 64×64 (1024 2×2 tiles, 256 4×4 tiles) take
    // F(4×4, 3×3); its 3×3 convs at 8×8 and below (16 2×2 tiles or fewer at batch 1) could but
    // do not.
    assert!(rows.iter().any(|r| r["auto"] == "winograd4"), "{v}");
    assert!(
        rows.iter()
            .any(|r| r["auto"] == "im2col" && r["winograd_ms"].is_f64()),
        "{v}"
    );
    let o = fathom(&args, &dir);
    assert!(
        o.status.success() && text(&o).contains("on the automatic choice"),
        "{}",
        text(&o)
    );
    let o = fathom(&[&args[..], &["--profile"]].concat(), &dir);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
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
    let o = fathom(
        &[
            "lr-find",
            "--steps",
            "12",
            "--json",
            "--plot",
            "lr2.png",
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
    let v: serde_json::Value =
        serde_json::from_slice(&o.stdout).unwrap_or_else(|_| panic!("{}", text(&o)));
    let valley = v["valley"].as_f64().unwrap();
    assert!(valley > 1e-7 && valley < 10.0, "{v}");
    assert_eq!(
        v["lrs"].as_array().unwrap().len(),
        v["losses"].as_array().unwrap().len()
    );
    assert!(dir.join("lr2.png").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Seed 002's networks predict through `fathom predict` with their variant: metres in `depth`,
/// the paper's 8-bit units in `depth_8bit` (tensor input) and an `_8bit.png` beside the depth
/// PNG (image input); the metres match the task's own prediction.
#[test]
fn predict_gives_seed_002_depth_in_metres_and_8_bit_units() {
    use fathom::experiment::multiscale_task::MultiScaleTask;
    use fathom::experiment::uav_eval::prediction_to_8bit;
    use fathom::train::Task;
    let dir = workdir("predict-seed002");
    let info = crate::trainer::gan_info();
    let task = MultiScaleTask::new(
        (64, 64),
        "coarse-difference",
        20.0,
        &mut fathom::tensor::Rng::seed(2),
        &info,
    )
    .unwrap();
    let weights = dir.join("w.safetensors");
    fathom::nn::checkpoint::save(
        task.module(),
        &weights,
        fathom::nn::checkpoint::DiskDtype::F32,
    )
    .unwrap();
    let rgb: Vec<f32> = (0..3 * 64 * 64).map(|i| (i % 89) as f32 / 89.0).collect();
    let x = fathom::tensor::Tensor::from_vec(rgb.clone(), &[1, 3, 64, 64]).unwrap();
    write_rgb_tensor(&dir.join("x.safetensors"), &rgb);
    let args = |input: &str, output: &str| {
        let mut v = vec![
            "predict",
            "--model",
            "multiscale",
            "--variant",
            "coarse-difference",
        ];
        v.extend([
            "--max-depth",
            "20",
            "--weights",
            "w.safetensors",
            "--input",
            input,
        ]);
        v.extend(["--output", output]);
        v.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let run = |a: Vec<String>| {
        let a: Vec<&str> = a.iter().map(|s| s.as_str()).collect();
        let o = fathom(&a, &dir);
        assert!(o.status.success(), "{}", text(&o));
    };
    run(args("x.safetensors", "y.safetensors"));
    let y = std::fs::read(dir.join("y.safetensors")).unwrap();
    let y = safetensors::SafeTensors::deserialize(&y).unwrap();
    let floats = |name: &str| -> Vec<f32> {
        let t = y.tensor(name).unwrap_or_else(|_| panic!("{name} written"));
        assert_eq!(t.shape(), &[1, 1, 64, 64], "{name}");
        t.data()
            .chunks(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect()
    };
    let (depth, d8) = (floats("depth"), floats("depth_8bit"));
    task.module().set_training(false);
    let map = fathom::tensor::Tensor::zeros(&[1, 1, 64, 64]);
    let batch = fathom::data::Batch::from_maps(x.clone(), map.clone(), map).unwrap();
    let want = fathom::autograd::no_grad(|| task.predict(&batch)).unwrap();
    for (i, (a, b)) in depth.iter().zip(want.data()).enumerate() {
        assert!(
            (a - b).abs() <= 1e-5 * b.abs().max(1.0),
            "depth {i}: {a} vs {b}"
        );
    }
    for (i, (&z, &v)) in depth.iter().zip(&d8).enumerate() {
        assert_eq!(
            v,
            prediction_to_8bit(z, 20.0) as f32,
            "depth_8bit {i} of {z} m"
        );
    }

    let png = x.reshape(&[3, 64, 64]).unwrap();
    fathom::data::io::write_rgb_png(dir.join("x.png"), &png).unwrap();
    run(args("x.png", "y.png"));
    for f in ["y.png", "y_color.png", "y_8bit.png"] {
        assert!(dir.join(f).is_file(), "{f} written");
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// A relative model (MiDaS) predicts relative inverse depth (`disparity`), and `fathom eval
/// --align` scores such a prediction after the per-image scale-and-shift alignment: a ground
/// truth whose disparity is affine in the prediction scores perfectly, the unaligned reading
/// does not.
#[test]
fn midas_predicts_disparity_and_eval_aligns_it() {
    let dir = workdir("predict-midas");
    let model = fathom::experiment::ModelConfig {
        name: "midas-small".into(),
        ..Default::default()
    };
    let task = fathom::experiment::task_for_model(&model, 64, 64).unwrap();
    let weights = dir.join("w.safetensors");
    fathom::nn::checkpoint::save(
        task.module(),
        &weights,
        fathom::nn::checkpoint::DiskDtype::F32,
    )
    .unwrap();
    let rgb: Vec<f32> = (0..3 * 64 * 64).map(|i| (i % 97) as f32 / 97.0).collect();
    write_rgb_tensor(&dir.join("x.safetensors"), &rgb);
    let o = fathom(
        &[
            "predict",
            "--model",
            "midas-small",
            "--weights",
            "w.safetensors",
            "--input",
            "x.safetensors",
            "--output",
            "y.safetensors",
            "--json",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("\"relative\":true"), "{}", text(&o));
    let y = std::fs::read(dir.join("y.safetensors")).unwrap();
    let y = safetensors::SafeTensors::deserialize(&y).unwrap();
    let t = y.tensor("disparity").expect("disparity written");
    assert_eq!(t.shape(), &[1, 1, 64, 64]);
    let disp: Vec<f32> = t
        .data()
        .chunks(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    // Ground truth with 1/d = 3·disparity + 0.1 (so d ≤ 10 m), in a tensor file.
    let gt: Vec<f32> = disp.iter().map(|v| 1.0 / (3.0 * v + 0.1)).collect();
    let bytes: Vec<u8> = gt.iter().flat_map(|v| v.to_le_bytes()).collect();
    let view =
        safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![1, 1, 64, 64], &bytes)
            .unwrap();
    std::fs::write(
        dir.join("g.safetensors"),
        safetensors::serialize([("depth", view)], None).unwrap(),
    )
    .unwrap();
    let score = |extra: &[&str]| -> serde_json::Value {
        let mut a = vec![
            "eval",
            "--pred",
            "y.safetensors",
            "--gt",
            "g.safetensors",
            "--protocol",
            "kitti",
            "--crop",
            "none",
            "--json",
        ];
        a.extend(extra);
        let o = fathom(&a, &dir);
        assert!(o.status.success(), "{}", text(&o));
        serde_json::from_str(String::from_utf8_lossy(&o.stdout).trim()).unwrap()
    };
    let aligned = score(&["--align"]);
    let abs_rel = aligned["metrics"]["abs_rel"].as_f64().unwrap();
    assert!(abs_rel < 1e-4, "aligned abs_rel {abs_rel}");
    assert_eq!(aligned["metrics"]["delta1"].as_f64().unwrap(), 1.0);
    // A cap at half the nearest ground truth binds everywhere: abs rel = mean(1 − cap/g) ≥ 0.5.
    let nearest = gt.iter().fold(f32::INFINITY, |m, &v| m.min(v));
    let cap = format!("{}", nearest / 2.0);
    let capped = score(&["--align", "--depth-cap", &cap]);
    assert!(capped["metrics"]["abs_rel"].as_f64().unwrap() >= 0.5);
    let o = fathom(
        &[
            "eval",
            "--pred",
            "y.safetensors",
            "--gt",
            "g.safetensors",
            "--depth-cap",
            "5",
        ],
        &dir,
    );
    assert_eq!(
        o.status.code(),
        Some(2),
        "--depth-cap without --align: {}",
        text(&o)
    );
    // An image in: MiDaS's 16-bit PNG of the stretched disparity (0 at its minimum, 65535 at its
    // maximum) and the colourised view.
    let img = fathom::tensor::Tensor::from_vec(rgb, &[3, 64, 64]).unwrap();
    fathom::data::io::write_rgb_png(dir.join("x.png"), &img).unwrap();
    let o = fathom(
        &[
            "predict",
            "--model",
            "midas-small",
            "--weights",
            "w.safetensors",
            "--input",
            "x.png",
            "--output",
            "y.png",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(dir.join("y_color.png").is_file());
    let (raw, _) = fathom::data::io::read_gray_png(dir.join("y.png")).unwrap();
    let (lo, hi) = raw
        .data()
        .iter()
        .fold((f32::MAX, f32::MIN), |(l, h), &v| (l.min(v), h.max(v)));
    assert_eq!((lo, hi), (0.0, 65535.0), "stretched over the 16-bit range");
    let _ = std::fs::remove_dir_all(dir);
}

/// `fathom fill` reads an RGB image and a 16-bit depth PNG with holes, writes the filled PNG and
/// its colourised view, and names the file when the sizes differ.
#[test]
fn fill_fills_the_holes_of_a_depth_png() {
    let dir = workdir("fill");
    let (h, w) = (12, 20);
    let rgb = fathom::tensor::Tensor::<f32>::full(&[3, h, w], 0.4);
    fathom::data::io::write_rgb_png(dir.join("rgb.png"), &rgb).unwrap();
    // 3 m measured on every other column: the holes fill with 3 m.
    let depth: Vec<f32> = (0..h * w)
        .map(|i| if i % 2 == 0 { 3.0 } else { 0.0 })
        .collect();
    let depth = fathom::tensor::Tensor::from_vec(depth, &[1, h, w]).unwrap();
    fathom::data::io::write_depth_png(dir.join("d.png"), &depth, 1e-3).unwrap();
    let o = fathom(
        &[
            "fill", "--rgb", "rgb.png", "--depth", "d.png", "--output", "f.png", "--json",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&o.stdout).trim()).unwrap();
    assert_eq!(v["holes"].as_u64(), Some((h * w / 2) as u64));
    assert!(dir.join("f_color.png").is_file());
    let (filled, valid) = fathom::data::io::read_depth_png(dir.join("f.png"), 1e-3).unwrap();
    assert!(valid.data().iter().all(|&m| m == 1.0), "every pixel filled");
    assert!(
        filled.data().iter().all(|&d| (d - 3.0).abs() < 2e-3),
        "{:?}",
        &filled.data()[..4]
    );
    fathom::data::io::write_depth_png(dir.join("small.png"), &depth.narrow(1, 0, 6).unwrap(), 1e-3)
        .unwrap();
    let o = fathom(
        &[
            "fill",
            "--rgb",
            "rgb.png",
            "--depth",
            "small.png",
            "--output",
            "g.png",
        ],
        &dir,
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o).contains("small.png") && text(&o).contains("differ in size"),
        "{}",
        text(&o)
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// Writes f32 tensors `(name, shape, data)` into one safetensors file.
fn write_f32_tensors(path: &Path, tensors: &[(&str, Vec<usize>, &[f32])]) {
    let bytes: Vec<Vec<u8>> = tensors
        .iter()
        .map(|(_, _, d)| d.iter().flat_map(|v| v.to_le_bytes()).collect())
        .collect();
    let views: Vec<(&str, safetensors::tensor::TensorView)> = tensors
        .iter()
        .zip(&bytes)
        .map(|((n, s, _), b)| {
            let v = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b);
            (*n, v.unwrap())
        })
        .collect();
    std::fs::write(path, safetensors::serialize(views, None).unwrap()).unwrap();
}

#[test]
fn completion_models_predict_from_rgb_raw_depth_and_intrinsics() {
    use fathom::experiment::{task_for_model, ModelConfig};
    let dir = workdir("predict-completion");
    let b = crate::dfnet_task::transparent_batch(1, 64, 64, 9);
    let k = b.intrinsics[0].unwrap();
    let kv = [k.fx as f32, k.fy as f32, k.cx as f32, k.cy as f32];
    let raw = b.raw_depth.clone().unwrap();
    write_f32_tensors(
        &dir.join("x.safetensors"),
        &[
            ("rgb", vec![1, 3, 64, 64], b.rgb.data()),
            ("depth", vec![1, 1, 64, 64], raw.data()),
            ("intrinsics", vec![1, 4], &kv),
        ],
    );
    let far = vec![5.0f32; 64 * 64];
    write_f32_tensors(
        &dir.join("empty.safetensors"),
        &[
            ("rgb", vec![1, 3, 64, 64], b.rgb.data()),
            ("depth", vec![1, 1, 64, 64], &far),
            ("intrinsics", vec![1, 4], &kv),
        ],
    );
    write_f32_tensors(
        &dir.join("rgb_only.safetensors"),
        &[("rgb", vec![1, 3, 64, 64], b.rgb.data())],
    );
    for name in ["dfnet", "srnet-trans"] {
        let model = ModelConfig {
            name: name.into(),
            ..ModelConfig::default()
        };
        let task = task_for_model(&model, 64, 64).unwrap();
        // One training-mode forward first, as any trained checkpoint has had: spectral norm's
        // u and v start random (PyTorch's `spectral_norm`), and an evaluation forward with them
        // unrefined divides SRNet-Trans's weights by a σ near zero.
        fathom::autograd::no_grad(|| task.predict(&b)).unwrap();
        let weights = dir.join(format!("{name}.safetensors"));
        fathom::nn::checkpoint::save(
            task.module(),
            &weights,
            fathom::nn::checkpoint::DiskDtype::F32,
        )
        .unwrap();
        task.module().set_training(false);
        let mut input =
            fathom::data::Batch::from_maps(b.rgb.clone(), b.depth.clone(), b.mask.clone()).unwrap();
        input.raw_depth = b.raw_depth.clone();
        input.intrinsics = b.intrinsics.clone();
        let want = fathom::autograd::no_grad(|| task.predict(&input)).unwrap();
        let w = weights.to_string_lossy().into_owned();
        let predict = |input: &str, output: &str, extra: &[&str]| {
            let mut args = vec![
                "predict",
                "--model",
                name,
                "--weights",
                &w,
                "--input",
                input,
                "--output",
                output,
            ];
            args.extend(extra);
            fathom(&args, &dir)
        };
        let read_depth = |file: &str| -> Vec<f32> {
            let y = std::fs::read(dir.join(file)).unwrap();
            let y = safetensors::SafeTensors::deserialize(&y).unwrap();
            let t = y.tensor("depth").unwrap();
            t.data()
                .chunks(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect()
        };
        let o = predict("x.safetensors", "y.safetensors", &[]);
        assert!(o.status.success(), "{name}: {}", text(&o));
        let got = read_depth("y.safetensors");
        assert_eq!(got.len(), want.data().len());
        for (g, w) in got.iter().zip(want.data()) {
            assert!(
                (g - w).abs() <= 1e-5 * w.abs().max(1e-3),
                "{name}: {g} vs {w}"
            );
        }
        // --refine: the same prediction through the refinement.
        let o = predict("x.safetensors", "r.safetensors", &["--refine"]);
        assert!(o.status.success(), "{name} --refine: {}", text(&o));
        let refined = fathom::experiment::refined::refine_batch(
            &input,
            &want,
            &Default::default(),
            &Default::default(),
        )
        .unwrap();
        for (g, r) in read_depth("r.safetensors").iter().zip(refined.data()) {
            assert!(
                (g - r).abs() <= 1e-4 * r.abs().max(1e-3),
                "{name} --refine: {g} vs {r}"
            );
        }
        // Without the raw depth: one clear line naming what is missing.
        let o = predict("rgb_only.safetensors", "z.safetensors", &[]);
        assert!(
            !o.status.success() && text(&o).contains("`depth`"),
            "{name}: {}",
            text(&o)
        );
        // A raw depth with nothing in TransCG's range: a clear error naming the image.
        let o = predict("empty.safetensors", "z.safetensors", &[]);
        assert!(
            !o.status.success() && text(&o).contains("image 0 of `depth` has no pixel"),
            "{name}: {}",
            text(&o)
        );
    }
}
