//! `fathom fill`: a depth map's holes filled guided by its RGB image — the NYU toolbox's
//! colorization fill (`fathom::data::fill`, docs/fill.md).

use std::path::{Path, PathBuf};
use std::time::Instant;

use fathom::data::fill::{fill_depth_colorization, FillOptions};
use fathom::data::io::{read_depth_png, read_depth_tiff, read_rgb, write_depth_png, write_rgb_png};
use fathom::data::viz::{colorize_depth, ColorMap};
use fathom::tensor::{Error, Result, Tensor};

use super::tensors::{write_tensors, TensorFile};

/// Arguments of `fathom fill`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The RGB image (.png, .jpg, .tif).
    #[arg(long)]
    rgb: PathBuf,
    /// The depth map with holes (0 = missing): a 16-bit PNG (see --png-scale), a float TIFF in
    /// metres, or safetensors with tensor `depth`.
    #[arg(long)]
    depth: PathBuf,
    /// Output: a 16-bit PNG (a `_color.png` beside it) or `.safetensors` (tensor `depth`, metres).
    #[arg(long)]
    output: PathBuf,
    /// Metres per unit of 16-bit PNGs, read and written (1/1000: millimetres; KITTI uses 1/256).
    #[arg(long, default_value_t = 1e-3)]
    png_scale: f32,
    /// Weight of a measured pixel's pull towards its measurement (the toolbox's alpha).
    #[arg(long, default_value_t = 1.0)]
    alpha: f64,
    /// As the NYU toolbox: also treat exactly 10 m (the Kinect's saturated reading) as missing.
    #[arg(long)]
    nyu: bool,
    /// Keep the measured values instead of the solution's smoothed ones (the Python port).
    #[arg(long)]
    keep_measured: bool,
    /// Print one JSON object (the file written, the fill's time, hole counts).
    #[arg(long)]
    json: bool,
}

/// Reads a depth map in metres by its extension.
fn read_depth(path: &Path, scale: f32) -> Result<Tensor<f32>> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "png" => Ok(read_depth_png(path, scale)?.0),
        "tif" | "tiff" => Ok(read_depth_tiff(path)?.0),
        "safetensors" => TensorFile::open(path)?.get("depth"),
        _ => Err(Error::invalid(
            "fill",
            format!(
                "{}: unknown depth extension (expected .png, .tif, .tiff or .safetensors)",
                path.display()
            ),
        )),
    }
}

/// Runs `fathom fill`.
pub fn run(a: Args) -> Result<()> {
    let rgb = read_rgb(&a.rgb)?;
    let depth = read_depth(&a.depth, a.png_scale)?;
    let depth = match depth.shape() {
        [1, 1, h, w] => depth.reshape(&[1, *h, *w])?,
        _ => depth,
    };
    let opts = FillOptions {
        alpha: a.alpha,
        missing: a.nyu.then_some(10.0),
        keep_measured: a.keep_measured,
    };
    let holes = depth
        .data()
        .iter()
        .filter(|&&v| !v.is_finite() || v <= 0.0 || Some(v) == opts.missing)
        .count();
    let what = a.depth.display().to_string();
    let t = Instant::now();
    let filled = fill_depth_colorization(&rgb, &depth, &opts, &what)?;
    let seconds = t.elapsed().as_secs_f64();
    let is_tensor = a.output.extension().is_some_and(|e| e == "safetensors");
    let mut files = vec![a.output.display().to_string()];
    if is_tensor {
        let (h, w) = (filled.shape()[1], filled.shape()[2]);
        write_tensors(&a.output, &[("depth", &filled.reshape(&[1, 1, h, w])?)])?;
    } else {
        write_depth_png(&a.output, &filled, a.png_scale)?;
        let stem = a
            .output
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let color = a.output.with_file_name(format!("{stem}_color.png"));
        write_rgb_png(
            &color,
            &colorize_depth(&filled, None, None, ColorMap::Turbo)?,
        )?;
        files.push(color.display().to_string());
    }
    let (h, w) = (filled.shape()[1], filled.shape()[2]);
    if a.json {
        let v = serde_json::json!({
            "files": files,
            "height": h,
            "width": w,
            "holes": holes,
            "seconds": seconds,
        });
        println!("{v}");
    } else {
        println!(
            "filled {holes} of {} pixels ({h}×{w}) in {seconds:.2} s; wrote {}",
            h * w,
            files.join(" and ")
        );
    }
    Ok(())
}
