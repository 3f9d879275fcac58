//! Sparse depth points as CSV (UwDepth's per-image feature files, header `row,column,depth`):
//! pixel coordinates (float) and depth in metres, one point a line.

use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;

use fathom_tensor::Result;

use super::{file_err, read_all, write_atomic};

/// One sparse depth point: pixel coordinates (may be fractional) and depth in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SparsePoint {
    /// Row (y) in pixels.
    pub row: f32,
    /// Column (x) in pixels.
    pub col: f32,
    /// Depth in metres (`≤ 0` means no depth; the file is returned as is, not filtered).
    pub depth: f32,
}

/// Reads a `row,column,depth` CSV. The header line is optional; when present, the columns are
/// found by name (so an extra index column is fine), otherwise each line must have exactly three
/// numbers. Blank lines are skipped. A bad line is an error naming the file and the 1-based line.
pub fn read_points_csv(path: impl AsRef<Path>) -> Result<Vec<SparsePoint>> {
    const OP: &str = "read_points_csv";
    let path = path.as_ref();
    let bytes = read_all(OP, path)?;
    let text = std::str::from_utf8(&bytes)
        .map_err(|e| file_err(OP, path, format_args!("not UTF-8 text: {e}")))?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    // Column indices of row, column, depth, and the number of fields a line must have.
    let mut layout: Option<([usize; 3], usize)> = None;
    let mut points = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let lineno = i + 1;
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if layout.is_none() && points.is_empty() && fields.iter().any(|f| f.parse::<f32>().is_err())
        {
            let find = |names: &[&str]| {
                fields
                    .iter()
                    .position(|f| names.iter().any(|n| f.eq_ignore_ascii_case(n)))
            };
            match (
                find(&["row", "y"]),
                find(&["column", "col", "x"]),
                find(&["depth"]),
            ) {
                (Some(r), Some(c), Some(d)) => {
                    layout = Some(([r, c, d], fields.len()));
                    continue;
                }
                _ => {
                    return Err(file_err(
                        OP,
                        path,
                        format_args!(
                            "line {lineno}: header `{line}` lacks row, column and depth columns"
                        ),
                    ))
                }
            }
        }
        let ([r, c, d], nfields) = *layout.get_or_insert(([0, 1, 2], 3));
        if fields.len() != nfields {
            return Err(file_err(
                OP,
                path,
                format_args!(
                    "line {lineno}: expected {nfields} fields, found {} in `{line}`",
                    fields.len()
                ),
            ));
        }
        let num = |k: usize, name: &str| -> Result<f32> {
            fields[k].parse::<f32>().map_err(|_| {
                file_err(
                    OP,
                    path,
                    format_args!("line {lineno}: {name} `{}` is not a number", fields[k]),
                )
            })
        };
        points.push(SparsePoint {
            row: num(r, "row")?,
            col: num(c, "column")?,
            depth: num(d, "depth")?,
        });
    }
    Ok(points)
}

/// Writes points as a CSV with the header `row,column,depth`, values in Rust's shortest
/// round-trip form (so reading gives back the same `f32`s). Atomic.
pub fn write_points_csv(path: impl AsRef<Path>, points: &[SparsePoint]) -> Result<()> {
    const OP: &str = "write_points_csv";
    let path = path.as_ref();
    let mut text = String::from("row,column,depth\n");
    for p in points {
        let _ = writeln!(text, "{},{},{}", p.row, p.col, p.depth);
    }
    write_atomic(OP, path, |out| {
        out.write_all(text.as_bytes())
            .map_err(|e| file_err(OP, path, format_args!("cannot write: {e}")))
    })
}
