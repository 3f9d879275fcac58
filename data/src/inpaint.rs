//! Plain per-plane map operations of depth-completion pipelines: filling holes with the nearest
//! measured pixel, and shrinking a validity mask by the 3×3 cross.
//!
//! [`nearest_fill`] is what TransCG's `depth_inpainting` computes with SciPy's
//! `NearestNDInterpolator` (every pixel takes the value of the valid pixel at the smallest
//! Euclidean distance), done exactly in `O(H·W)` with the distance transform of Felzenszwalb and
//! Huttenlocher ("Distance Transforms of Sampled Functions", 2012) carrying the source index: a
//! nearest valid pixel per column, then the lower envelope of parabolas along each row. Where
//! two valid pixels are equally near, which one gives the value is not specified (SciPy's k-d tree
//! does not specify it either).

/// Fills every pixel of the `h × w` plane `values` where `valid` is false with the value of the
/// nearest valid pixel (Euclidean distance between pixel indices). A plane without a valid
/// pixel is left as it is. Panics if the slices are not `h·w` long.
pub fn nearest_fill(values: &mut [f32], valid: &[bool], h: usize, w: usize) {
    assert_eq!(values.len(), h * w, "nearest_fill: values are not h·w");
    assert_eq!(valid.len(), h * w, "nearest_fill: mask is not h·w");
    if valid.iter().all(|&v| v) || !valid.iter().any(|&v| v) {
        return;
    }
    let source = nearest_valid_index(valid, h, w);
    let original = values.to_vec();
    for (i, v) in values.iter_mut().enumerate() {
        if !valid[i] {
            *v = original[source[i]];
        }
    }
}

/// For every pixel of an `h × w` mask with at least one valid pixel, the flat index of a valid
/// pixel at the smallest Euclidean distance (a valid pixel is its own).
/// Panics when no pixel is valid (callers check first, as [`nearest_fill`] does).
pub fn nearest_valid_index(valid: &[bool], h: usize, w: usize) -> Vec<usize> {
    assert!(
        valid.contains(&true),
        "nearest_valid_index: the mask has no valid pixel"
    );
    // Pass 1, per column: the row of the nearest valid pixel in the same column (None if the
    // column has none).
    let mut col_row: Vec<Option<usize>> = vec![None; h * w];
    for x in 0..w {
        let mut last: Option<usize> = None;
        for y in 0..h {
            if valid[y * w + x] {
                last = Some(y);
            }
            col_row[y * w + x] = last;
        }
        let mut next: Option<usize> = None;
        for y in (0..h).rev() {
            if valid[y * w + x] {
                next = Some(y);
            }
            let i = y * w + x;
            col_row[i] = match (col_row[i], next) {
                (Some(a), Some(b)) => Some(if y - a <= b - y { a } else { b }),
                (a, b) => a.or(b),
            };
        }
    }
    // Pass 2, per row: minimise (x − x')² + g(x')² over the columns x' that have a valid pixel,
    // g(x') the vertical distance from pass 1, by the lower envelope of the parabolas.
    let mut source = vec![0usize; h * w];
    let mut sites: Vec<usize> = Vec::with_capacity(w);
    let mut bounds: Vec<f64> = Vec::with_capacity(w + 1);
    for y in 0..h {
        let g = |x: usize| -> Option<f64> {
            col_row[y * w + x].map(|r| {
                let d = r as f64 - y as f64;
                d * d
            })
        };
        sites.clear();
        bounds.clear();
        for x in 0..w {
            let Some(gx) = g(x) else { continue };
            // Where the parabola of x overtakes the envelope's last one.
            loop {
                let Some(&last) = sites.last() else {
                    sites.push(x);
                    bounds.push(f64::NEG_INFINITY);
                    break;
                };
                let gl = g(last).expect("a site has a valid column");
                let (xf, lf) = (x as f64, last as f64);
                let s = ((gx + xf * xf) - (gl + lf * lf)) / (2.0 * (xf - lf));
                if s <= *bounds.last().expect("one bound per site") {
                    sites.pop();
                    bounds.pop();
                } else {
                    sites.push(x);
                    bounds.push(s);
                    break;
                }
            }
        }
        let mut k = 0;
        for x in 0..w {
            while k + 1 < sites.len() && bounds[k + 1] < x as f64 {
                k += 1;
            }
            let sx = sites[k];
            let row = col_row[y * w + sx].expect("a site has a valid column");
            source[y * w + x] = row * w + sx;
        }
    }
    source
}

/// `mask` shrunk by the 3×3 cross: a pixel stays valid only if it and its four neighbours inside
/// the image are valid (neighbours outside the image do not count). This is TransCG's
/// `zero_mask_dilated`: the complement of the invalid region dilated by `cv2.dilate` with the
/// cross kernel, whose border adds nothing.
pub fn erode_cross(mask: &[bool], h: usize, w: usize) -> Vec<bool> {
    assert_eq!(mask.len(), h * w, "erode_cross: mask is not h·w");
    let mut out = vec![false; h * w];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            out[i] = mask[i]
                && (y == 0 || mask[i - w])
                && (y + 1 == h || mask[i + w])
                && (x == 0 || mask[i - 1])
                && (x + 1 == w || mask[i + 1]);
        }
    }
    out
}
