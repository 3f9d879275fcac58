//! File formats of the depth datasets, each read into and written from [`Tensor<f32>`] images.
//!
//! Conventions shared by every module:
//! - Images are channel-first: RGB is `3×H×W` in `[0, 1]`, depth is `1×H×W` in metres.
//! - A depth reader also returns a validity mask of the same shape: `1.0` where the pixel holds a
//!   depth (finite and `> 0`), `0.0` where it does not. Invalid pixels hold depth `0.0`.
//! - Every failure — missing or corrupt file, bad header, wrong bit depth or channel count, truncated
//!   data — is an [`Error`] whose message names the file and the problem; no reader panics.
//! - Writers are atomic: they write a temporary file in the target's folder, then rename it.
//!
//! [`Tensor<f32>`]: fathom_tensor::Tensor
//! [`Error`]: fathom_tensor::Error

pub mod csv_points;
pub mod jpeg;
pub mod npy;
pub mod pfm;
pub mod png;
pub mod tiff;

pub use self::csv_points::{read_points_csv, write_points_csv, SparsePoint};
pub use self::jpeg::read_rgb_jpeg;
pub use self::npy::{read_intrinsics_npy, read_npy, write_npy_f64};
pub use self::pfm::{read_pfm, write_pfm, Endian};
pub use self::png::{
    read_depth_png, read_gray_png, read_mask_png, read_rgb_png, write_depth_png, write_gray8_png,
    write_rgb_png,
};
pub use self::tiff::{read_depth_tiff, read_rgb_tiff, write_depth_tiff, write_rgb_tiff};

use std::path::Path;

use fathom_tensor::{Error, Result, Tensor};

/// Reads an RGB image by its extension: `.png`, `.jpg`/`.jpeg`, `.tif`/`.tiff`. Any other
/// extension is an error naming the file.
pub fn read_rgb(path: impl AsRef<Path>) -> Result<Tensor<f32>> {
    let path = path.as_ref();
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "png" => read_rgb_png(path),
        "jpg" | "jpeg" => read_rgb_jpeg(path),
        "tif" | "tiff" => read_rgb_tiff(path),
        _ => Err(file_err(
            "read_rgb",
            path,
            "unknown image extension (expected .png, .jpg, .jpeg, .tif or .tiff)",
        )),
    }
}

/// An [`Error`] for `op` whose message starts with the file's path.
pub(crate) fn file_err(op: &'static str, path: &Path, msg: impl std::fmt::Display) -> Error {
    Error::invalid(op, format!("{}: {msg}", path.display()))
}

/// Reads the whole file, naming the path in the error.
pub(crate) fn read_all(op: &'static str, path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| file_err(op, path, format_args!("cannot read file: {e}")))
}

/// Writes `path` atomically (the workspace's one helper, [`fathom_tensor::fs::write_atomic`]).
pub(crate) use fathom_tensor::fs::write_atomic;

/// Height and width of an image tensor of shape `[c, H, W]` (or `[H, W]` when `c == 1`).
pub(crate) fn image_hw(
    op: &'static str,
    path: &Path,
    t: &Tensor<f32>,
    c: usize,
) -> Result<(usize, usize)> {
    match *t.shape() {
        [cc, h, w] if cc == c && h > 0 && w > 0 => Ok((h, w)),
        [h, w] if c == 1 && h > 0 && w > 0 => Ok((h, w)),
        ref s => Err(file_err(
            op,
            path,
            format_args!(
                "cannot write a tensor of shape {s:?}: expected [{c}, H, W] with H, W > 0"
            ),
        )),
    }
}

/// Checks that `w × h` is a non-empty image that fits in `u32` dimensions.
pub(crate) fn dims_u32(op: &'static str, path: &Path, h: usize, w: usize) -> Result<(u32, u32)> {
    match (u32::try_from(w), u32::try_from(h)) {
        (Ok(w), Ok(h)) => Ok((w, h)),
        _ => Err(file_err(
            op,
            path,
            format_args!("image {h}×{w} is too large"),
        )),
    }
}

/// Depth and mask tensors (`1×H×W`) from raw values: valid iff finite and `> 0`; invalid pixels
/// get depth 0.
pub(crate) fn depth_and_mask(
    values: Vec<f32>,
    h: usize,
    w: usize,
) -> Result<(Tensor<f32>, Tensor<f32>)> {
    let mut mask = Vec::with_capacity(values.len());
    let mut depth = values;
    for d in depth.iter_mut() {
        if d.is_finite() && *d > 0.0 {
            mask.push(1.0);
        } else {
            *d = 0.0;
            mask.push(0.0);
        }
    }
    Ok((
        Tensor::from_vec(depth, &[1, h, w])?,
        Tensor::from_vec(mask, &[1, h, w])?,
    ))
}

/// Interleaved 8-bit samples (`channels` per pixel, first three used as RGB, one used as gray)
/// to a planar `3×H×W` tensor in `[0, 1]`.
pub(crate) fn interleaved_to_rgb(
    bytes: &[u8],
    channels: usize,
    h: usize,
    w: usize,
) -> Result<Tensor<f32>> {
    let n = h * w;
    let mut out = vec![0.0f32; 3 * n];
    for (i, px) in bytes.chunks_exact(channels).take(n).enumerate() {
        let (r, g, b) = if channels >= 3 {
            (px[0], px[1], px[2])
        } else {
            (px[0], px[0], px[0])
        };
        out[i] = r as f32 / 255.0;
        out[n + i] = g as f32 / 255.0;
        out[2 * n + i] = b as f32 / 255.0;
    }
    Tensor::from_vec(out, &[3, h, w])
}

/// A planar `3×H×W` tensor to interleaved 8-bit RGB: `round(v·255)` clamped to `[0, 255]`, NaN → 0.
pub(crate) fn rgb_to_interleaved(t: &Tensor<f32>, h: usize, w: usize) -> Vec<u8> {
    let n = h * w;
    let d = t.data();
    let q = |v: f32| -> u8 {
        if v.is_nan() {
            0
        } else {
            (v * 255.0).round().clamp(0.0, 255.0) as u8
        }
    };
    let mut out = Vec::with_capacity(3 * n);
    for i in 0..n {
        out.push(q(d[i]));
        out.push(q(d[n + i]));
        out.push(q(d[2 * n + i]));
    }
    out
}
