//! UwDepth's sparse-prior parametrisation (docs/models/uwdepth.md; uw_depth `utils/depth_prior.py`,
//! `utils/data.py`): from sparse depth probes, a 2×h×w map of
//! channel 0 = the depth of the Euclidean-nearest probe (a nearest-neighbour mosaic) and
//! channel 1 = `exp(−δ²/200)`, δ the pixel distance to that probe (a Gaussian of σ = 10 px
//! scaled to 1 at the probes). No probes give the all-zero "null prior".

use fathom_tensor::{Error, Result, Rng, Tensor};

/// UwDepth keeps at most this many probes per image.
pub const MAX_PRIOR_POINTS: usize = 200;

/// The σ (pixels) of the signal-strength channel.
pub const PRIOR_SIGMA: f64 = 10.0;

/// One sparse depth probe: pixel row and column (of the prior grid, 240×320 in UwDepth) and
/// depth in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PriorPoint {
    /// Row (may be fractional; rounded half-to-even as `torch.round` does).
    pub row: f32,
    /// Column.
    pub col: f32,
    /// Depth (m); probes with depth ≤ 0 (or non-finite) are dropped.
    pub depth: f32,
}

/// UwDepth's loading step: drops probes with depth ≤ 0, then keeps a random subset of at most
/// `max_points` (in list order when there are no more than `max_points`).
pub fn select_prior_points(
    points: &[PriorPoint],
    max_points: usize,
    rng: &mut Rng,
) -> Vec<PriorPoint> {
    let mut valid: Vec<PriorPoint> = points
        .iter()
        .copied()
        .filter(|p| p.depth.is_finite() && p.depth > 0.0)
        .collect();
    if valid.len() > max_points {
        // Partial Fisher–Yates: a uniform random subset.
        for i in 0..max_points {
            let j = i + (rng.next_u64() % (valid.len() - i) as u64) as usize;
            valid.swap(i, j);
        }
        valid.truncate(max_points);
    }
    valid
}

/// The 2×h×w prior parametrisation from probes in the h×w grid (coordinates rounded; depth ≤ 0
/// dropped; ties go to the first probe in list order, as `torch.min`).
pub fn prior_from_points(points: &[PriorPoint], h: usize, w: usize) -> Result<Tensor<f32>> {
    if h == 0 || w == 0 {
        return Err(Error::invalid("prior_from_points", "empty target size"));
    }
    let pts: Vec<(f64, f64, f32)> = points
        .iter()
        .filter(|p| p.depth.is_finite() && p.depth > 0.0 && p.row.is_finite() && p.col.is_finite())
        .map(|p| {
            (
                (p.row as f64).round_ties_even(),
                (p.col as f64).round_ties_even(),
                p.depth,
            )
        })
        .collect();
    let mut out = vec![0f32; 2 * h * w];
    if pts.is_empty() {
        return Tensor::from_vec(out, &[2, h, w]);
    }
    let two_sigma2 = 2.0 * PRIOR_SIGMA * PRIOR_SIGMA;
    for i in 0..h {
        for j in 0..w {
            let (mut best, mut depth) = (f64::INFINITY, 0f32);
            for &(r, c, d) in &pts {
                let d2 = (i as f64 - r).powi(2) + (j as f64 - c).powi(2);
                if d2 < best {
                    best = d2;
                    depth = d;
                }
            }
            out[i * w + j] = depth;
            out[h * w + i * w + j] = (-best / two_sigma2).exp() as f32;
        }
    }
    Tensor::from_vec(out, &[2, h, w])
}

/// The prior from a sparse depth map (1×H×W or H×W; zeros are "no probe"), resampled to the
/// h×w grid: a probe at (r, c) lands at (r·h/H, c·w/W), rounded. Uses every non-zero pixel;
/// apply [`select_prior_points`] first to keep UwDepth's 200.
pub fn prior_from_sparse_map(map: &Tensor<f32>, h: usize, w: usize) -> Result<Tensor<f32>> {
    let s = map.shape();
    let (sh, sw) = match s {
        [1, a, b] | [a, b] => (*a, *b),
        _ => {
            return Err(Error::invalid(
                "prior_from_sparse_map",
                format!("expected a 1×H×W or H×W map, got {s:?}"),
            ))
        }
    };
    let points = sparse_map_points(map.data(), sh, sw, h, w);
    prior_from_points(&points, h, w)
}

/// The probes of an sh×sw sparse map in h×w coordinates.
fn sparse_map_points(data: &[f32], sh: usize, sw: usize, h: usize, w: usize) -> Vec<PriorPoint> {
    let (fy, fx) = (h as f32 / sh as f32, w as f32 / sw as f32);
    let mut pts = vec![];
    for r in 0..sh {
        for c in 0..sw {
            let d = data[r * sw + c];
            if d > 0.0 && d.is_finite() {
                pts.push(PriorPoint {
                    row: r as f32 * fy,
                    col: c as f32 * fx,
                    depth: d,
                });
            }
        }
    }
    pts
}

/// Parses UwDepth's per-image feature CSV (header `row,column,depth`) into probes.
pub fn parse_prior_csv(text: &str) -> Result<Vec<PriorPoint>> {
    let mut out = vec![];
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || (n == 0 && line.starts_with("row")) {
            continue;
        }
        let v: Vec<&str> = line.split(',').map(str::trim).collect();
        let parse = |s: &str| {
            s.parse::<f32>().map_err(|_| {
                Error::invalid(
                    "parse_prior_csv",
                    format!("line {}: bad number {s:?}", n + 1),
                )
            })
        };
        if v.len() != 3 {
            return Err(Error::invalid(
                "parse_prior_csv",
                format!("line {}: expected row,column,depth", n + 1),
            ));
        }
        out.push(PriorPoint {
            row: parse(v[0])?,
            col: parse(v[1])?,
            depth: parse(v[2])?,
        });
    }
    Ok(out)
}
