//! TIFF: 8-bit RGB images and float32 depth maps (FLSea `imgs/*.tiff` and
//! `depth/*_SeaErra_abs_depth.tif`, the latter LZW-compressed with 0 meaning "no depth").

use std::fs::File;
use std::io::BufReader;
use std::path::Path;

use fathom_tensor::{Result, Tensor};
use tiff::decoder::{Decoder, DecodingResult};
use tiff::encoder::{colortype, Compression, TiffEncoder};
use tiff::ColorType;

use super::{
    depth_and_mask, dims_u32, file_err, image_hw, interleaved_to_rgb, rgb_to_interleaved,
    write_atomic,
};

/// Opens a TIFF, returning the decoder, its `(width, height)` and colour type.
fn open(
    op: &'static str,
    path: &Path,
) -> Result<(Decoder<BufReader<File>>, usize, usize, ColorType)> {
    let file =
        File::open(path).map_err(|e| file_err(op, path, format_args!("cannot open file: {e}")))?;
    let bad = |e: tiff::TiffError| file_err(op, path, format_args!("not a readable TIFF: {e}"));
    let mut dec = Decoder::new(BufReader::new(file)).map_err(bad)?;
    let (w, h) = dec.dimensions().map_err(bad)?;
    let color = dec.colortype().map_err(bad)?;
    Ok((dec, w as usize, h as usize, color))
}

/// Decodes the first image's samples, naming the file on failure.
fn decode(
    op: &'static str,
    path: &Path,
    dec: &mut Decoder<BufReader<File>>,
) -> Result<DecodingResult> {
    dec.read_image().map_err(|e| {
        file_err(
            op,
            path,
            format_args!("corrupt or truncated TIFF data: {e}"),
        )
    })
}

/// Checks that `n` decoded samples fill an `h×w` image of `c` channels.
fn check_len(op: &'static str, path: &Path, n: usize, h: usize, w: usize, c: usize) -> Result<()> {
    if n == h * w * c {
        Ok(())
    } else {
        Err(file_err(
            op,
            path,
            format_args!("decoded {n} samples, expected {h}×{w}×{c} (planar or truncated data?)"),
        ))
    }
}

/// Reads an 8-bit RGB (or RGBA, alpha dropped) TIFF as a `3×H×W` tensor in `[0, 1]` (`v / 255`).
/// Any other colour type or bit depth is an error.
pub fn read_rgb_tiff(path: impl AsRef<Path>) -> Result<Tensor<f32>> {
    const OP: &str = "read_rgb_tiff";
    let path = path.as_ref();
    let (mut dec, w, h, color) = open(OP, path)?;
    let channels = match color {
        ColorType::RGB(8) => 3,
        ColorType::RGBA(8) => 4,
        other => {
            return Err(file_err(
                OP,
                path,
                format_args!("expected an 8-bit RGB TIFF, found {other:?}"),
            ));
        }
    };
    match decode(OP, path, &mut dec)? {
        DecodingResult::U8(bytes) => {
            check_len(OP, path, bytes.len(), h, w, channels)?;
            interleaved_to_rgb(&bytes, channels, h, w)
        }
        _ => Err(file_err(OP, path, "expected unsigned 8-bit samples")),
    }
}

/// Writes a `3×H×W` tensor in `[0, 1]` as an LZW-compressed 8-bit RGB TIFF (`round(v·255)`
/// clamped, NaN → 0). Atomic.
pub fn write_rgb_tiff(path: impl AsRef<Path>, image: &Tensor<f32>) -> Result<()> {
    const OP: &str = "write_rgb_tiff";
    let path = path.as_ref();
    let (h, w) = image_hw(OP, path, image, 3)?;
    let (w32, h32) = dims_u32(OP, path, h, w)?;
    let bytes = rgb_to_interleaved(image, h, w);
    write_atomic(OP, path, |out| {
        let enc_err =
            |e: tiff::TiffError| file_err(OP, path, format_args!("TIFF encoding failed: {e}"));
        let mut enc = TiffEncoder::new(out)
            .map_err(enc_err)?
            .with_compression(Compression::Lzw);
        enc.write_image::<colortype::RGB8>(w32, h32, &bytes)
            .map_err(enc_err)
    })
}

/// Reads a float32 grayscale depth TIFF: returns `(depth, mask)`, both `1×H×W`. A pixel is valid
/// (mask 1, depth kept bit-exact) iff finite and `> 0`; otherwise mask 0 and depth 0.
/// Integer or multi-channel TIFFs are an error.
pub fn read_depth_tiff(path: impl AsRef<Path>) -> Result<(Tensor<f32>, Tensor<f32>)> {
    const OP: &str = "read_depth_tiff";
    let path = path.as_ref();
    let (mut dec, w, h, color) = open(OP, path)?;
    if color != ColorType::Gray(32) {
        return Err(file_err(
            OP,
            path,
            format_args!("expected a float32 grayscale depth TIFF, found {color:?}"),
        ));
    }
    match decode(OP, path, &mut dec)? {
        DecodingResult::F32(values) => {
            check_len(OP, path, values.len(), h, w, 1)?;
            depth_and_mask(values, h, w)
        }
        _ => Err(file_err(
            OP,
            path,
            "expected float32 samples, found integers",
        )),
    }
}

/// Writes a `1×H×W` (or `H×W`) depth map as an LZW-compressed float32 grayscale TIFF. Valid depths
/// (finite, `> 0`) are stored bit-exact; invalid ones (`≤ 0`, NaN, infinite) are stored as 0, FLSea's
/// "no depth". Atomic.
pub fn write_depth_tiff(path: impl AsRef<Path>, depth: &Tensor<f32>) -> Result<()> {
    const OP: &str = "write_depth_tiff";
    let path = path.as_ref();
    let (h, w) = image_hw(OP, path, depth, 1)?;
    let (w32, h32) = dims_u32(OP, path, h, w)?;
    let values: Vec<f32> = depth
        .data()
        .iter()
        .map(|&d| if d.is_finite() && d > 0.0 { d } else { 0.0 })
        .collect();
    write_atomic(OP, path, |out| {
        let enc_err =
            |e: tiff::TiffError| file_err(OP, path, format_args!("TIFF encoding failed: {e}"));
        let mut enc = TiffEncoder::new(out)
            .map_err(enc_err)?
            .with_compression(Compression::Lzw);
        enc.write_image::<colortype::Gray32Float>(w32, h32, &values)
            .map_err(enc_err)
    })
}
