//! PNG: 8-bit RGB images and 16-bit grayscale depth maps (KITTI, NYU, TransCG).
//!
//! A depth PNG stores `round(d / scale)` in each 16-bit sample, `0` meaning "no depth". KITTI uses
//! `scale = 1/256`; TransCG uses `1/1000` (D435) and `1/4000` (L515).

use std::fs::File;
use std::io::BufReader;
use std::path::Path;

use fathom_tensor::{Result, Tensor};
use png::{BitDepth, ColorType, Decoder, Encoder, Transformations};

use super::{
    depth_and_mask, dims_u32, file_err, image_hw, interleaved_to_rgb, rgb_to_interleaved,
    write_atomic,
};

/// Opens a PNG and reads its header, with `transform` applied to the decoded samples.
fn open(
    op: &'static str,
    path: &Path,
    transform: Transformations,
) -> Result<png::Reader<BufReader<File>>> {
    let file =
        File::open(path).map_err(|e| file_err(op, path, format_args!("cannot open file: {e}")))?;
    let mut dec = Decoder::new(BufReader::new(file));
    dec.set_transformations(transform);
    dec.read_info()
        .map_err(|e| file_err(op, path, format_args!("not a readable PNG: {e}")))
}

/// Decodes the first frame into rows of `row_bytes` bytes each, dropping any row padding.
fn decode(
    op: &'static str,
    path: &Path,
    reader: &mut png::Reader<BufReader<File>>,
    row_bytes: usize,
) -> Result<Vec<u8>> {
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| file_err(op, path, "image too large for memory"))?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| file_err(op, path, format_args!("corrupt or truncated PNG data: {e}")))?;
    let h = info.height as usize;
    if info.line_size == row_bytes {
        buf.truncate(row_bytes * h);
        return Ok(buf);
    }
    let mut out = Vec::with_capacity(row_bytes * h);
    for row in buf.chunks(info.line_size).take(h) {
        out.extend_from_slice(&row[..row_bytes]);
    }
    Ok(out)
}

/// Reads a PNG as a `3×H×W` RGB tensor in `[0, 1]`.
///
/// 8-bit RGB is read exactly (`v / 255`). Other colour types are converted: gray is replicated to
/// three channels, palette is expanded, alpha is dropped (not composited) and 16-bit samples are
/// reduced to their high byte.
pub fn read_rgb_png(path: impl AsRef<Path>) -> Result<Tensor<f32>> {
    const OP: &str = "read_rgb_png";
    let path = path.as_ref();
    let mut reader = open(
        OP,
        path,
        Transformations::EXPAND | Transformations::STRIP_16,
    )?;
    let (color, depth) = reader.output_color_type();
    if depth != BitDepth::Eight {
        return Err(file_err(
            OP,
            path,
            format_args!("unsupported bit depth {depth:?} after expansion"),
        ));
    }
    let channels = color.samples();
    let (w, h) = (reader.info().width as usize, reader.info().height as usize);
    let bytes = decode(OP, path, &mut reader, w * channels)?;
    interleaved_to_rgb(&bytes, channels, h, w)
}

/// Writes a `3×H×W` tensor in `[0, 1]` as an 8-bit RGB PNG: each sample becomes `round(v·255)`
/// clamped to `[0, 255]` (NaN → 0). Atomic.
pub fn write_rgb_png(path: impl AsRef<Path>, image: &Tensor<f32>) -> Result<()> {
    const OP: &str = "write_rgb_png";
    let path = path.as_ref();
    let (h, w) = image_hw(OP, path, image, 3)?;
    let (w32, h32) = dims_u32(OP, path, h, w)?;
    let bytes = rgb_to_interleaved(image, h, w);
    encode(
        OP,
        path,
        (w32, h32),
        ColorType::Rgb,
        BitDepth::Eight,
        &bytes,
    )
}

/// Encodes `bytes` (rows of `color` samples at `depth` bits, big-endian for 16-bit) as a PNG at
/// `path`, atomically.
fn encode(
    op: &'static str,
    path: &Path,
    (w, h): (u32, u32),
    color: ColorType,
    depth: BitDepth,
    bytes: &[u8],
) -> Result<()> {
    write_atomic(op, path, |out| {
        let mut enc = Encoder::new(out, w, h);
        enc.set_color(color);
        enc.set_depth(depth);
        let png_err =
            |e: png::EncodingError| file_err(op, path, format_args!("PNG encoding failed: {e}"));
        let mut writer = enc.write_header().map_err(png_err)?;
        writer.write_image_data(bytes).map_err(png_err)?;
        writer.finish().map_err(png_err)
    })
}

/// Checks that a depth scale is finite and positive.
fn check_scale(op: &'static str, path: &Path, scale: f32) -> Result<()> {
    if scale.is_finite() && scale > 0.0 {
        Ok(())
    } else {
        Err(file_err(
            op,
            path,
            format_args!("depth scale must be finite and > 0, got {scale}"),
        ))
    }
}

/// Reads a 16-bit grayscale depth PNG: returns `(depth, mask)`, both `1×H×W`, with
/// `depth = value · scale` metres where `value > 0` (mask 1) and depth 0, mask 0 where `value == 0`.
///
/// Any other colour type or bit depth is an error (depth must not be guessed from an 8-bit image).
pub fn read_depth_png(path: impl AsRef<Path>, scale: f32) -> Result<(Tensor<f32>, Tensor<f32>)> {
    const OP: &str = "read_depth_png";
    let path = path.as_ref();
    check_scale(OP, path, scale)?;
    let mut reader = open(OP, path, Transformations::IDENTITY)?;
    let info = reader.info();
    if info.color_type != ColorType::Grayscale || info.bit_depth != BitDepth::Sixteen {
        return Err(file_err(
            OP,
            path,
            format_args!(
                "expected a 16-bit grayscale depth PNG, found {:?} at {} bits",
                info.color_type, info.bit_depth as u8
            ),
        ));
    }
    let (w, h) = (info.width as usize, info.height as usize);
    let bytes = decode(OP, path, &mut reader, w * 2)?;
    let scale = scale as f64;
    let values = bytes
        .chunks_exact(2)
        .map(|b| (u16::from_be_bytes([b[0], b[1]]) as f64 * scale) as f32)
        .collect();
    depth_and_mask(values, h, w)
}

/// Writes a `1×H×W` (or `H×W`) depth map in metres as a 16-bit grayscale PNG with KITTI's rule:
/// a valid depth (finite, `> 0`) becomes `max(round(d / scale), 1)` clamped to 65535; an invalid
/// one (`≤ 0` or NaN, or infinite) becomes 0. Atomic.
pub fn write_depth_png(path: impl AsRef<Path>, depth: &Tensor<f32>, scale: f32) -> Result<()> {
    const OP: &str = "write_depth_png";
    let path = path.as_ref();
    check_scale(OP, path, scale)?;
    let (h, w) = image_hw(OP, path, depth, 1)?;
    let (w32, h32) = dims_u32(OP, path, h, w)?;
    let scale = scale as f64;
    let mut bytes = Vec::with_capacity(2 * h * w);
    for &d in depth.data() {
        let v: u16 = if d.is_finite() && d > 0.0 {
            (d as f64 / scale).round().clamp(1.0, 65535.0) as u16
        } else {
            0
        };
        bytes.extend_from_slice(&v.to_be_bytes());
    }
    encode(
        OP,
        path,
        (w32, h32),
        ColorType::Grayscale,
        BitDepth::Sixteen,
        &bytes,
    )
}

/// Reads an 8- or 16-bit grayscale PNG as its raw sample values (`1×H×W`, unscaled) and the bit
/// depth (8 or 16). Used where a dataset's unit depends on the file (DenseDepth's 8-bit training
/// depth against its 16-bit test depth) and for masks.
pub fn read_gray_png(path: impl AsRef<Path>) -> Result<(Tensor<f32>, u8)> {
    const OP: &str = "read_gray_png";
    let path = path.as_ref();
    let mut reader = open(OP, path, Transformations::IDENTITY)?;
    let info = reader.info();
    let bits = match (info.color_type, info.bit_depth) {
        (ColorType::Grayscale, BitDepth::Eight) => 8u8,
        (ColorType::Grayscale, BitDepth::Sixteen) => 16u8,
        (c, b) => {
            return Err(file_err(
                OP,
                path,
                format_args!(
                    "expected an 8- or 16-bit grayscale PNG, found {c:?} at {} bits",
                    b as u8
                ),
            ))
        }
    };
    let (w, h) = (info.width as usize, info.height as usize);
    let bytes = decode(OP, path, &mut reader, w * bits as usize / 8)?;
    let values: Vec<f32> = if bits == 8 {
        bytes.iter().map(|&b| b as f32).collect()
    } else {
        bytes
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]) as f32)
            .collect()
    };
    Ok((Tensor::from_vec(values, &[1, h, w])?, bits))
}

/// Reads a grayscale mask PNG (8- or 16-bit) as a `1×H×W` tensor: `1.0` where the sample is
/// non-zero, `0.0` where it is zero.
pub fn read_mask_png(path: impl AsRef<Path>) -> Result<Tensor<f32>> {
    let (raw, _) = read_gray_png(path)?;
    Ok(raw.map(|v| if v != 0.0 { 1.0 } else { 0.0 }))
}

/// Writes a `1×H×W` (or `H×W`) tensor as an 8-bit grayscale PNG: each value becomes
/// `round(v)` clamped to `[0, 255]` (NaN → 0). Atomic. Masks are written as 0/255 by passing
/// `mask · 255`.
pub fn write_gray8_png(path: impl AsRef<Path>, image: &Tensor<f32>) -> Result<()> {
    const OP: &str = "write_gray8_png";
    let path = path.as_ref();
    let (h, w) = image_hw(OP, path, image, 1)?;
    let (w32, h32) = dims_u32(OP, path, h, w)?;
    let bytes: Vec<u8> = image
        .data()
        .iter()
        .map(|&v| {
            if v.is_nan() {
                0
            } else {
                v.round().clamp(0.0, 255.0) as u8
            }
        })
        .collect();
    encode(
        OP,
        path,
        (w32, h32),
        ColorType::Grayscale,
        BitDepth::Eight,
        &bytes,
    )
}
