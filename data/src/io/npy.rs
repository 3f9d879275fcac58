//! Minimal `.npy` reader for small float arrays such as TransCG's camera intrinsics
//! (`camIntrinsics-D435.npy`, a 3×3 K). Little-endian `float32`/`float64`, C order, format
//! versions 1–3; anything else is a clear error.

use std::path::Path;

use fathom_tensor::{Result, Tensor};

use super::{file_err, read_all};

/// Extracts the value text of `'key':` from a `.npy` header dict, up to the next top-level comma.
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let start = header
        .find(&format!("'{key}'"))
        .or_else(|| header.find(&format!("\"{key}\"")))?
        + key.len()
        + 2;
    let rest = header[start..].trim_start().strip_prefix(':')?.trim_start();
    let end = if rest.starts_with('(') {
        rest.find(')')? + 1
    } else {
        rest.find([',', '}']).unwrap_or(rest.len())
    };
    Some(rest[..end].trim())
}

/// Reads a little-endian `float32` or `float64`, C-order `.npy` array as a `Tensor<f64>` of its shape.
/// A scalar (shape `()`) becomes shape `[1]`.
pub fn read_npy(path: impl AsRef<Path>) -> Result<Tensor<f64>> {
    const OP: &str = "read_npy";
    let path = path.as_ref();
    let bytes = read_all(OP, path)?;
    let bad = |what: String| file_err(OP, path, format_args!("unreadable .npy header: {what}"));
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(bad("missing the \\x93NUMPY magic".into()));
    }
    let (hlen, hstart): (usize, usize) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(bad(format!("unsupported format version {v}"))),
    };
    let header = bytes
        .get(hstart..hstart.saturating_add(hlen))
        .ok_or_else(|| bad(format!("header of {hlen} bytes is truncated")))?;
    let header = std::str::from_utf8(header).map_err(|_| bad("header is not text".into()))?;
    let descr =
        dict_value(header, "descr").ok_or_else(|| bad(format!("no 'descr' in {header:?}")))?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"');
    let width = match descr {
        "<f8" => 8,
        "<f4" => 4,
        other => {
            return Err(file_err(
                OP,
                path,
                format_args!("unsupported dtype {other:?}: only little-endian float32 ('<f4') and float64 ('<f8')"),
            ))
        }
    };
    match dict_value(header, "fortran_order") {
        Some("False") => {}
        Some("True") => return Err(file_err(OP, path, "Fortran-order arrays are not supported")),
        _ => return Err(bad(format!("no valid 'fortran_order' in {header:?}"))),
    }
    let shape_text =
        dict_value(header, "shape").ok_or_else(|| bad(format!("no 'shape' in {header:?}")))?;
    let inner = shape_text
        .strip_prefix('(')
        .and_then(|s| s.strip_suffix(')'))
        .ok_or_else(|| bad(format!("shape {shape_text:?} is not a tuple")))?;
    let mut shape = Vec::new();
    for part in inner.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        shape.push(
            part.parse::<usize>()
                .map_err(|_| bad(format!("shape {shape_text:?} has a non-integer dimension")))?,
        );
    }
    if shape.is_empty() {
        shape.push(1);
    }
    let n = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .filter(|&n| n <= (1 << 32))
        .ok_or_else(|| bad(format!("shape {shape:?} is too large")))?;
    let data = &bytes[hstart + hlen..];
    if data.len() != n * width {
        return Err(file_err(
            OP,
            path,
            format_args!(
                "data is {} bytes, expected {} for shape {shape:?} of {descr} (truncated or wrong header)",
                data.len(),
                n * width
            ),
        ));
    }
    let values: Vec<f64> = if width == 8 {
        data.chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().expect("chunk of 8")))
            .collect()
    } else {
        data.chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().expect("chunk of 4")) as f64)
            .collect()
    };
    Tensor::from_vec(values, &shape)
}

/// Reads a 3×3 camera matrix K (`fx = K[0][0]`, `fy = K[1][1]`, `cx = K[0][2]`, `cy = K[1][2]`)
/// from a `.npy` file; any other shape is an error naming the file and the shape found.
pub fn read_intrinsics_npy(path: impl AsRef<Path>) -> Result<[[f64; 3]; 3]> {
    let path = path.as_ref();
    let t = read_npy(path)?;
    if t.shape() != [3, 3] {
        return Err(file_err(
            "read_intrinsics_npy",
            path,
            format_args!(
                "expected a 3×3 intrinsics matrix, found shape {:?}",
                t.shape()
            ),
        ));
    }
    let d = t.data();
    Ok([[d[0], d[1], d[2]], [d[3], d[4], d[5]], [d[6], d[7], d[8]]])
}

/// Writes a C-order little-endian `float64` `.npy` (format 1.0) of `shape`. Atomic.
pub fn write_npy_f64(path: impl AsRef<Path>, data: &[f64], shape: &[usize]) -> Result<()> {
    const OP: &str = "write_npy_f64";
    let path = path.as_ref();
    if data.len() != shape.iter().product::<usize>() {
        return Err(file_err(
            OP,
            path,
            format_args!("{} values do not fill shape {shape:?}", data.len()),
        ));
    }
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_text = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let mut header = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': {shape_text}, }}");
    // Magic (6) + version (2) + length (2) + header + '\n' must be a multiple of 64.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    super::write_atomic(OP, path, |out| {
        use std::io::Write;
        let io = |e: std::io::Error| file_err(OP, path, format_args!("cannot write: {e}"));
        out.write_all(b"\x93NUMPY\x01\x00").map_err(io)?;
        out.write_all(&(header.len() as u16).to_le_bytes())
            .map_err(io)?;
        out.write_all(header.as_bytes()).map_err(io)?;
        for v in data {
            out.write_all(&v.to_le_bytes()).map_err(io)?;
        }
        Ok(())
    })
}
