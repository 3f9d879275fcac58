//! `fathom predict`: depth from tensors (`rgb` in, `depth` out, safetensors) or from image files
//! (16-bit depth PNG in the dataset's scale plus a colourised PNG). Seed 002's networks also give
//! their depth in the paper's 8-bit units (`depth_8bit`, `_8bit.png`).

use std::path::{Path, PathBuf};

use fathom::autograd::no_grad;
use fathom::data::io::{read_rgb, write_depth_png, write_rgb_png};
use fathom::data::viz::{colorize_depth, ColorMap};
use fathom::tensor::ops::nn::{InterpMode, InterpTarget};
use fathom::tensor::{Error, Result};

use fathom::data::Intrinsics;
use fathom::experiment::config::ModelConfig;
use fathom::experiment::uav_eval::prediction_image_8bit;
use fathom::experiment::zoo::{task_for_model, transcg_prep, COMPLETION_MODELS};
use fathom::tensor::Tensor;

use super::common::{model_names, rgb_batch};
use super::tensors::{write_tensors, TensorFile};

/// Arguments of `fathom predict`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Model name (`fathom info` describes them).
    #[arg(long, value_parser = model_names())]
    model: String,
    /// Weights (safetensors with the model's PyTorch names).
    #[arg(long)]
    weights: PathBuf,
    /// Input: a safetensors file with `rgb` (N×3×H×W in [0,1]; UwDepth also `prior`; DFNet and
    /// SRNet-Trans also `depth`, the raw sensor depth with holes as 0, N×1×H×W metres, and
    /// SRNet-Trans `intrinsics`, N×4 `fx, fy, cx, cy` in pixels of this size), or an image
    /// (.png, .jpg, .tif).
    #[arg(long)]
    input: PathBuf,
    /// Output: `.safetensors` (tensor `depth`, metres) for tensor input; for an image, the 16-bit
    /// depth PNG (a `_color.png` beside it is written too). A relative model (`midas-small`)
    /// writes its relative inverse depth instead: tensor `disparity`, or a 16-bit PNG of it
    /// stretched over 0–65535 per image, as MiDaS writes its output.
    #[arg(long)]
    output: PathBuf,
    /// Metres per unit of the 16-bit PNG (default 1/1000: millimetres; KITTI uses 1/256).
    #[arg(long, default_value_t = 1e-3)]
    png_scale: f32,
    /// Model variant (`model.variant`), as the weights were trained: e.g. `fine-difference` for
    /// the multi-scale network trained with the difference loss.
    #[arg(long, default_value = "")]
    variant: String,
    /// GuideDepth / GuideDepth-S: the depth scale D of their inverse-depth output, metres
    /// (`clamp(D/out, D/100, D)`): 10 for NYU weights, 80 for KITTI weights. The U-Nets: the
    /// top of their `y_range` (0, D), as the weights were trained with. Seed 002's networks:
    /// the full scale of their depth images. Default: 200 for seed 002's networks (the AirSim
    /// protocol's range, what `fathom train` on aerial scenes uses), 10 for the others.
    #[arg(long)]
    max_depth: Option<f64>,
    /// DFNet and SRNet-Trans: refine the completed depth with the raw depth by the global
    /// system of `fathom_data::refine` (`model.refine`, SRNet-Trans's "Re").
    #[arg(long)]
    refine: bool,
    /// Print one JSON object (the files written, the depth's shape and range) instead of text.
    #[arg(long)]
    json: bool,
}

/// Each image of a completion model's raw depth (`N×1×H×W`) must keep a pixel inside TransCG's
/// range `[model.depth_min, model.depth_max]` (the default ones, which `predict` uses): with
/// none there is nothing to complete from (TransCG's code would answer about 0 m).
fn check_completable(raw: &Tensor<f32>, file: &Path) -> Result<()> {
    let prep = transcg_prep(&ModelConfig::default());
    let (lo, hi) = (prep.depth_min, prep.depth_max);
    let plane = raw.shape()[1..].iter().product::<usize>().max(1);
    for (i, image) in raw.data().chunks(plane).enumerate() {
        if !image.iter().any(|&d| prep.in_range(d)) {
            return Err(Error::invalid(
                "predict",
                format!(
                    "{}: image {i} of `depth` has no pixel in [{lo}, {hi}] m; there is nothing to complete from",
                    file.display()
                ),
            ));
        }
    }
    Ok(())
}

/// Seed 002's networks, whose depth is also written in the paper's 8-bit units.
const SEED_002: [&str; 4] = ["pix2pix", "cyclegan", "multiscale", "style-transfer"];

/// The smallest and largest value of `t`.
fn range(t: &Tensor<f32>) -> (f32, f32) {
    t.data()
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        })
}

/// What `fathom predict` reports for a relative model (MiDaS): the files and the relative
/// inverse depth's shape and range.
fn report_relative(json_out: bool, files: &[&Path], disparity: &Tensor<f32>) {
    let (lo, hi) = range(disparity);
    let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
    if json_out {
        let v = serde_json::json!({
            "files": names,
            "shape": disparity.shape(),
            "relative": true,
            "min_disparity": lo,
            "max_disparity": hi,
        });
        println!("{v}");
    } else {
        println!(
            "wrote {} (relative inverse depth {:?}, {lo:.4}–{hi:.4}; scale and shift unknown: `fathom eval` aligns it to ground truth)",
            names.join(" and "),
            disparity.shape()
        );
    }
}

/// What `fathom predict` reports: the files written and the predicted depth's shape and range.
fn report(json_out: bool, files: &[&Path], depth: &fathom::tensor::Tensor<f32>) {
    let (lo, hi) = range(depth);
    if json_out {
        let v = serde_json::json!({
            "files": files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>(),
            "shape": depth.shape(),
            "min_depth": lo,
            "max_depth": hi,
        });
        println!("{v}");
    } else {
        let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
        println!(
            "wrote {} (depth {:?}, {lo:.3}–{hi:.3} m)",
            names.join(" and "),
            depth.shape()
        );
    }
}

/// Runs `fathom predict`.
pub fn run(a: Args) -> Result<()> {
    let weights = a.weights.to_string_lossy().into_owned();
    let seed_002 = SEED_002.contains(&a.model.as_str());
    let max_depth = a.max_depth.unwrap_or(if seed_002 { 200.0 } else { 10.0 });
    let task_for = |h: usize, w: usize| {
        let model = ModelConfig {
            name: a.model.clone(),
            weights: weights.clone(),
            variant: a.variant.clone(),
            max_depth,
            refine: a.refine,
            ..ModelConfig::default()
        };
        task_for_model(&model, h, w)
    };
    let is_tensor = a.input.extension().is_some_and(|e| e == "safetensors");
    if is_tensor {
        let input = TensorFile::open(&a.input)?;
        let rgb = input.get("rgb")?;
        if rgb.shape().len() != 4 || rgb.shape()[1] != 3 {
            return Err(Error::invalid(
                "predict",
                format!(
                    "{}: `rgb` must be N×3×H×W, got {:?}",
                    a.input.display(),
                    rgb.shape()
                ),
            ));
        }
        let (h, w) = (rgb.shape()[2], rgb.shape()[3]);
        let task = task_for(h, w)?;
        let prior = if input.has("prior") {
            Some(input.get("prior")?)
        } else {
            None
        };
        task.module().set_training(false);
        let mut batch = rgb_batch(rgb, prior)?;
        if input.has("depth") {
            let raw = input.get("depth")?;
            if raw.shape() != batch.depth.shape() {
                return Err(Error::invalid(
                    "predict",
                    format!(
                        "{}: `depth` (the raw depth) must be {:?} to match `rgb`, got {:?}",
                        a.input.display(),
                        batch.depth.shape(),
                        raw.shape()
                    ),
                ));
            }
            if COMPLETION_MODELS.contains(&a.model.as_str()) {
                check_completable(&raw, &a.input)?;
            }
            batch.raw_depth = Some(raw);
        } else if COMPLETION_MODELS.contains(&a.model.as_str()) {
            return Err(Error::invalid(
                "predict",
                format!(
                    "{}: {} completes a raw depth map: the file needs `depth` (N×1×H×W metres, holes 0) beside `rgb`",
                    a.input.display(),
                    a.model
                ),
            ));
        }
        if input.has("intrinsics") {
            batch.intrinsics = read_intrinsics(&input.get("intrinsics")?, batch.len(), &a.input)?;
        }
        if let Some(disparity) = no_grad(|| task.relative_prediction(&batch)) {
            let disparity = disparity?;
            write_tensors(&a.output, &[("disparity", &disparity)])?;
            report_relative(a.json, &[&a.output], &disparity);
            return Ok(());
        }
        let depth = no_grad(|| task.predict(&batch))?;
        if seed_002 {
            let d8 = prediction_image_8bit(&depth, max_depth)?;
            write_tensors(&a.output, &[("depth", &depth), ("depth_8bit", &d8)])?;
        } else {
            write_tensors(&a.output, &[("depth", &depth)])?;
        }
        report(a.json, &[&a.output], &depth);
        return Ok(());
    }
    if COMPLETION_MODELS.contains(&a.model.as_str()) {
        return Err(Error::invalid(
            "predict",
            format!(
                "{}: {} completes a raw depth map, which an image does not carry: give a .safetensors file with `rgb` and `depth`",
                a.input.display(),
                a.model
            ),
        ));
    }
    let img = read_rgb(&a.input)?;
    let (h, w) = (img.shape()[1], img.shape()[2]);
    // Networks take multiples of 32: resize to the nearest such size, and back afterwards.
    let round = |v: usize| ((v as f64 / 32.0).round() as usize).max(1) * 32;
    let (mh, mw) = (round(h), round(w));
    let task = task_for(mh, mw)?;
    let x = img.reshape(&[1, 3, h, w])?;
    let x = if (mh, mw) != (h, w) {
        x.interpolate(
            InterpTarget::Size(mh, mw),
            InterpMode::Bilinear {
                align_corners: false,
            },
        )?
    } else {
        x
    };
    task.module().set_training(false);
    let batch = rgb_batch(x, None)?;
    let relative = no_grad(|| task.relative_prediction(&batch)).transpose()?;
    let depth = match &relative {
        Some(disparity) => disparity.clone(),
        None => no_grad(|| task.predict(&batch))?,
    };
    let depth = if (mh, mw) != (h, w) {
        depth.interpolate(
            InterpTarget::Size(h, w),
            InterpMode::Bilinear {
                align_corners: false,
            },
        )?
    } else {
        depth
    };
    let depth = depth.reshape(&[1, h, w])?;
    if relative.is_some() {
        // MiDaS's own output image: the relative inverse depth stretched over 0–65535.
        let (lo, hi) = range(&depth);
        let span = if hi > lo { hi - lo } else { 1.0 };
        let stretched = depth.map(|v| (v - lo) / span * 65535.0);
        write_depth_png(&a.output, &stretched, 1.0)?;
        let color_path = color_path(&a.output);
        write_rgb_png(
            &color_path,
            &colorize_depth(&depth, None, None, ColorMap::Turbo)?,
        )?;
        report_relative(a.json, &[&a.output, &color_path], &depth);
        return Ok(());
    }
    write_depth_png(&a.output, &depth, a.png_scale)?;
    let color_path = color_path(&a.output);
    write_rgb_png(
        &color_path,
        &colorize_depth(&depth, None, None, ColorMap::Turbo)?,
    )?;
    if seed_002 {
        // The paper's grayscale depth image, duplicated into RGB as the paper converts it.
        let path = suffixed(&a.output, "_8bit");
        let d8 = prediction_image_8bit(&depth, max_depth)?.mul_scalar(1.0 / 255.0);
        write_rgb_png(&path, &Tensor::concat(&[&d8, &d8, &d8], 0)?)?;
        report(a.json, &[&a.output, &color_path, &path], &depth);
    } else {
        report(a.json, &[&a.output, &color_path], &depth);
    }
    Ok(())
}

/// Per-image intrinsics from an `N×4` tensor of `fx, fy, cx, cy`; the error names the file.
fn read_intrinsics(
    t: &fathom::tensor::Tensor<f32>,
    n: usize,
    file: &Path,
) -> Result<Vec<Option<Intrinsics>>> {
    if t.shape() != [n, 4] {
        return Err(Error::invalid(
            "predict",
            format!(
                "{}: `intrinsics` must be {n}×4 (fx, fy, cx, cy per image), got {:?}",
                file.display(),
                t.shape()
            ),
        ));
    }
    Ok(t.data()
        .chunks(4)
        .map(|k| {
            Some(Intrinsics {
                fx: k[0] as f64,
                fy: k[1] as f64,
                cx: k[2] as f64,
                cy: k[3] as f64,
            })
        })
        .collect())
}

fn color_path(p: &Path) -> PathBuf {
    suffixed(p, "_color")
}

/// `p` with `suffix` after its stem, as a PNG.
fn suffixed(p: &Path, suffix: &str) -> PathBuf {
    let stem = p
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    p.with_file_name(format!("{stem}{suffix}.png"))
}
