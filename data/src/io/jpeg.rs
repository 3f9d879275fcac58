//! JPEG: 8-bit RGB or grayscale images (DenseDepth's NYU training images are JPEG).

use std::path::Path;

use fathom_tensor::{Result, Tensor};
use jpeg_decoder::{Decoder, PixelFormat};

use super::{file_err, interleaved_to_rgb, read_all};

/// Reads a baseline or progressive JPEG as a `3×H×W` RGB tensor in `[0, 1]` (gray is replicated
/// to three channels). CMYK and 16-bit JPEGs are errors naming the file.
pub fn read_rgb_jpeg(path: impl AsRef<Path>) -> Result<Tensor<f32>> {
    const OP: &str = "read_rgb_jpeg";
    let path = path.as_ref();
    let bytes = read_all(OP, path)?;
    let mut dec = Decoder::new(bytes.as_slice());
    let pixels = dec
        .decode()
        .map_err(|e| file_err(OP, path, format_args!("not a readable JPEG: {e}")))?;
    let info = dec
        .info()
        .ok_or_else(|| file_err(OP, path, "JPEG has no frame header"))?;
    let channels = match info.pixel_format {
        PixelFormat::RGB24 => 3,
        PixelFormat::L8 => 1,
        other => {
            return Err(file_err(
                OP,
                path,
                format_args!("unsupported JPEG pixel format {other:?} (expected RGB or gray)"),
            ))
        }
    };
    let (h, w) = (info.height as usize, info.width as usize);
    if pixels.len() < h * w * channels {
        return Err(file_err(OP, path, "truncated JPEG data"));
    }
    interleaved_to_rgb(&pixels, channels, h, w)
}
