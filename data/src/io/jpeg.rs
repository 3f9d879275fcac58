//! JPEG: 8-bit RGB or grayscale images (DenseDepth's NYU training images are JPEG), decoded by
//! `zune-jpeg` (baseline and progressive, any chroma subsampling; CMYK and YCCK are converted).

use std::path::Path;

use fathom_tensor::{Result, Tensor};
use zune_core::bytestream::ZCursor;
use zune_core::colorspace::ColorSpace;
use zune_core::options::DecoderOptions;
use zune_jpeg::JpegDecoder;

use super::{file_err, interleaved_to_rgb, read_all};

/// Largest width or height accepted: a corrupt header cannot make the decoder allocate more
/// than a 16384 × 16384 image.
const MAX_SIDE: usize = 16384;

/// Reads a baseline or progressive JPEG as a `3×H×W` RGB tensor in `[0, 1]` (gray is replicated
/// to three channels). Corrupt or truncated files are errors naming the file.
pub fn read_rgb_jpeg(path: impl AsRef<Path>) -> Result<Tensor<f32>> {
    const OP: &str = "read_rgb_jpeg";
    let path = path.as_ref();
    let bytes = read_all(OP, path)?;
    let options = DecoderOptions::default()
        .jpeg_set_out_colorspace(ColorSpace::RGB)
        .set_max_width(MAX_SIDE)
        .set_max_height(MAX_SIDE)
        .set_strict_mode(true);
    let mut dec = JpegDecoder::new_with_options(ZCursor::new(bytes.as_slice()), options);
    let pixels = dec
        .decode()
        .map_err(|e| file_err(OP, path, format_args!("not a readable JPEG: {e:?}")))?;
    let info = dec
        .info()
        .ok_or_else(|| file_err(OP, path, "JPEG has no frame header"))?;
    let channels = dec
        .output_colorspace()
        .map(|c| c.num_components())
        .unwrap_or(0);
    if channels != 3 {
        return Err(file_err(
            OP,
            path,
            format_args!("decoded to {channels} channels, expected RGB"),
        ));
    }
    let (h, w) = (info.height as usize, info.width as usize);
    if pixels.len() < h * w * channels {
        return Err(file_err(OP, path, "truncated JPEG data"));
    }
    interleaved_to_rgb(&pixels, channels, h, w)
}
