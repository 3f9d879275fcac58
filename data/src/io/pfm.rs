//! PFM (portable float map): `Pf` grayscale and `PF` colour float32 images (AirSim depth).
//!
//! The header is `PF`/`Pf`, then width and height, then a scale whose sign gives the byte order
//! (negative = little-endian), each followed by whitespace (one byte after the scale). Rows are
//! stored bottom-to-top; readers and writers here use top-to-bottom tensors.

use std::io::Write;
use std::path::Path;

use fathom_tensor::{Result, Tensor};

use super::{file_err, read_all, write_atomic};

/// Byte order of a PFM's samples (the sign of its header scale).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Endian {
    /// Little-endian, header scale `-1`.
    Little,
    /// Big-endian, header scale `1`.
    Big,
}

/// Splits off one whitespace-delimited header token starting at `*pos`, skipping leading whitespace.
fn token<'a>(bytes: &'a [u8], pos: &mut usize) -> Option<&'a str> {
    while *pos < bytes.len() && bytes[*pos].is_ascii_whitespace() {
        *pos += 1;
    }
    let start = *pos;
    while *pos < bytes.len() && !bytes[*pos].is_ascii_whitespace() {
        *pos += 1;
    }
    if start == *pos || *pos - start > 32 {
        return None;
    }
    std::str::from_utf8(&bytes[start..*pos]).ok()
}

/// Reads a PFM as a top-to-bottom tensor: `1×H×W` for `Pf`, `3×H×W` (planar) for `PF`.
/// Samples are returned bit-exact, NaN and infinities included. Returns the byte order found too.
pub fn read_pfm(path: impl AsRef<Path>) -> Result<(Tensor<f32>, Endian)> {
    const OP: &str = "read_pfm";
    let path = path.as_ref();
    let bytes = read_all(OP, path)?;
    let bad = |what: &str| file_err(OP, path, format_args!("unreadable PFM header: {what}"));
    let mut pos = 0;
    let channels = match token(&bytes, &mut pos) {
        Some("Pf") => 1,
        Some("PF") => 3,
        _ => return Err(bad("magic is not `Pf` or `PF`")),
    };
    let mut dim = |name: &str| -> Result<usize> {
        token(&bytes, &mut pos)
            .and_then(|t| t.parse::<usize>().ok())
            .filter(|&v| v > 0)
            .ok_or_else(|| bad(&format!("missing or invalid {name}")))
    };
    let w = dim("width")?;
    let h = dim("height")?;
    let scale: f64 = token(&bytes, &mut pos)
        .and_then(|t| t.parse().ok())
        .filter(|s: &f64| s.is_finite() && *s != 0.0)
        .ok_or_else(|| bad("missing, zero or invalid scale"))?;
    if pos >= bytes.len() || !bytes[pos].is_ascii_whitespace() {
        return Err(bad("no whitespace after the scale"));
    }
    pos += 1;
    let endian = if scale < 0.0 {
        Endian::Little
    } else {
        Endian::Big
    };
    let n = w
        .checked_mul(h)
        .and_then(|n| n.checked_mul(channels))
        .filter(|&n| n <= (1 << 32))
        .ok_or_else(|| bad(&format!("image {h}×{w} too large")))?;
    let body = &bytes[pos..];
    if body.len() < 4 * n {
        return Err(file_err(
            OP,
            path,
            format_args!(
                "truncated PFM data: {} bytes, expected {} for {h}×{w}×{channels}",
                body.len(),
                4 * n
            ),
        ));
    }
    let plane = h * w;
    let mut out = vec![0.0f32; n];
    for (k, b) in body[..4 * n].chunks_exact(4).enumerate() {
        let b = [b[0], b[1], b[2], b[3]];
        let v = match endian {
            Endian::Little => f32::from_le_bytes(b),
            Endian::Big => f32::from_be_bytes(b),
        };
        let (pix, c) = (k / channels, k % channels);
        let (file_row, col) = (pix / w, pix % w);
        out[c * plane + (h - 1 - file_row) * w + col] = v;
    }
    Ok((Tensor::from_vec(out, &[channels, h, w])?, endian))
}

/// Writes a `1×H×W` (or `H×W`) tensor as `Pf` or a `3×H×W` tensor as `PF`, in the given byte order,
/// bit-exact, rows bottom-to-top as the format requires. Atomic.
pub fn write_pfm(path: impl AsRef<Path>, image: &Tensor<f32>, endian: Endian) -> Result<()> {
    const OP: &str = "write_pfm";
    let path = path.as_ref();
    let (c, h, w) = match *image.shape() {
        [c @ (1 | 3), h, w] if h > 0 && w > 0 => (c, h, w),
        [h, w] if h > 0 && w > 0 => (1, h, w),
        ref s => {
            return Err(file_err(
                OP,
                path,
                format_args!(
                    "cannot write a tensor of shape {s:?}: expected [1|3, H, W] with H, W > 0"
                ),
            ))
        }
    };
    let d = image.data();
    let plane = h * w;
    let mut bytes = Vec::with_capacity(4 * c * plane + 32);
    let magic = if c == 1 { "Pf" } else { "PF" };
    let scale = if endian == Endian::Little {
        "-1.0"
    } else {
        "1.0"
    };
    bytes.extend_from_slice(format!("{magic}\n{w} {h}\n{scale}\n").as_bytes());
    for row in (0..h).rev() {
        for col in 0..w {
            for ch in 0..c {
                let v = d[ch * plane + row * w + col];
                bytes.extend_from_slice(&match endian {
                    Endian::Little => v.to_le_bytes(),
                    Endian::Big => v.to_be_bytes(),
                });
            }
        }
    }
    write_atomic(OP, path, |out| {
        out.write_all(&bytes)
            .map_err(|e| file_err(OP, path, format_args!("cannot write: {e}")))
    })
}
