//! A bilinear height field on a square grid, and its exact ray cast.
//!
//! Between the grid points the surface is the bilinear interpolation of the four corners of a
//! cell, so along a ray it is a quadratic in the ray parameter. [`HeightField::cast`] walks the
//! cells the ray crosses (a 2-D DDA, Amanatides and Woo 1987), skips every cell whose highest
//! corner lies below the ray, and solves the quadratic in the rest: the first crossing, without
//! sampling.

use super::geometry::{cell_index, Ray, T_MIN};

/// Heights sampled on an `n × n` grid of square cells.
#[derive(Clone, Debug)]
pub struct HeightField {
    x0: f32,
    z0: f32,
    inv_cell: f32,
    n: usize,
    /// `n − 1` as `f32` (the bound of the cell coordinates; `usize → f32` is not free).
    last: f32,
    /// Heights, row-major over `z` then `x`.
    h: Vec<f32>,
    /// Highest corner of every cell, row-major `(n − 1) × (n − 1)`.
    cell_max: Vec<f32>,
    /// Lowest and highest grid height.
    lo: f32,
    hi: f32,
}

/// What [`HeightField::cast`] found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Cast {
    /// The first crossing, at this ray parameter.
    Hit(f32),
    /// No crossing before the limit (or the ray starts below the surface).
    Miss,
    /// Part of the ray's path through the height slab leaves the grid: the grid cannot answer.
    OffGrid,
}

impl HeightField {
    /// The grid of `n × n` heights `h` (row-major over `z`, then `x`) whose first point
    /// is `(x0, z0)`, spaced `cell` metres apart. Panics unless `2 ≤ n ≤ 2048` (cell indices
    /// then fit the renderer's truncating conversion), `h` has `n²` heights and `cell > 0`.
    pub fn new(x0: f32, z0: f32, cell: f32, n: usize, h: Vec<f32>) -> HeightField {
        assert!(
            (2..=2048).contains(&n) && h.len() == n * n && cell > 0.0,
            "a height field needs 2 ≤ n ≤ 2048, n² heights and a positive cell size"
        );
        let m = n - 1;
        let mut cell_max = Vec::with_capacity(m * m);
        for j in 0..m {
            for i in 0..m {
                let k = j * n + i;
                cell_max.push(h[k].max(h[k + 1]).max(h[k + n]).max(h[k + n + 1]));
            }
        }
        let lo = h.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = h.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        HeightField {
            x0,
            z0,
            inv_cell: 1.0 / cell,
            n,
            last: m as f32,
            h,
            cell_max,
            lo,
            hi,
        }
    }

    /// Lowest and highest height of the grid (the bilinear surface stays between them).
    pub fn range(&self) -> (f32, f32) {
        (self.lo, self.hi)
    }

    /// True when ground point `(x, z)` lies on the grid.
    pub fn contains(&self, x: f32, z: f32) -> bool {
        self.locate(x, z).is_some()
    }

    /// The interpolated height at `(x, z)`, `None` off the grid.
    #[inline(always)]
    pub fn height(&self, x: f32, z: f32) -> Option<f32> {
        let (k, fu, fv) = self.locate(x, z)?;
        let (h00, h10, h01, h11) = (
            self.h[k],
            self.h[k + 1],
            self.h[k + self.n],
            self.h[k + self.n + 1],
        );
        let a = h00 + (h10 - h00) * fu;
        let b = h01 + (h11 - h01) * fu;
        Some(a + (b - a) * fv)
    }

    /// The cell containing ground point `(x, z)`: index of its lower corner in `h` and the
    /// position inside it, `None` off the grid.
    #[inline(always)]
    fn locate(&self, x: f32, z: f32) -> Option<(usize, f32, f32)> {
        let u = (x - self.x0) * self.inv_cell;
        let v = (z - self.z0) * self.inv_cell;
        if u >= 0.0 && v >= 0.0 && u < self.last && v < self.last {
            let (i, j) = (cell_index(u), cell_index(v));
            Some((j as usize * self.n + i as usize, u - i as f32, v - j as f32))
        } else {
            None
        }
    }

    /// The first crossing of `ray` with the surface at a parameter in `[T_MIN, t_max]`.
    ///
    /// `slab` bounds the surface's height wherever the ray may leave the grid (the caller's
    /// analytic bound); when the ray's path through that slab (widened to the grid's own range)
    /// stays on the grid, the answer is exact, else [`Cast::OffGrid`] and the caller must find
    /// the hit another way. A ray that starts below the surface misses.
    pub fn cast(&self, ray: &Ray, t_max: f32, slab: (f32, f32)) -> Cast {
        let (o, d) = (ray.o, ray.d);
        let inv_dy = 1.0 / d.y;
        // The ground track in grid units: u(t) = uo + du·t, v(t) = vo + dv·t.
        let (uo, vo) = (
            (o.x - self.x0) * self.inv_cell,
            (o.z - self.z0) * self.inv_cell,
        );
        let (du, dv) = (d.x * self.inv_cell, d.z * self.inv_cell);
        let on_grid = |t: f32| {
            let (u, v) = (uo + du * t, vo + dv * t);
            u >= 0.0 && v >= 0.0 && u < self.last && v < self.last
        };
        // On the grid the surface lies within [lo, hi]. The span walked reaches a little below
        // `lo` (by more than the rounding of the ray's height), so that a ray rounded to just
        // above a flat field's plane at the slab's top still crosses it inside the span.
        let floor = self.lo - 1e-6 * (self.lo.abs() + o.y.abs() + 1.0);
        // The path through the caller's slab (and the grid's) must stay on the grid (a segment
        // lies in the square when both ends do).
        let outer = (min(slab.0, floor), max(slab.1, self.hi));
        let Some((t0, t1)) = slab_span(o.y, d.y, inv_dy, outer, t_max) else {
            return Cast::Miss;
        };
        if !on_grid(t0) || !on_grid(t1) {
            return Cast::OffGrid;
        }
        if o.y < self.lo {
            return Cast::Miss; // starts below every point of the surface
        }
        let Some((t0, t1)) = slab_span(o.y, d.y, inv_dy, (floor, self.hi), t_max) else {
            return Cast::Miss;
        };
        if t0 <= T_MIN {
            // Inside the slab from the start: below the surface there, it misses.
            let p = ray.at(t0);
            if self.height(p.x, p.z).is_some_and(|h| p.y < h) {
                return Cast::Miss;
            }
        }
        // The track is walked cell by cell (a 2-D DDA, Amanatides and Woo 1987).
        let last_cell = self.n as i32 - 2;
        let start = |c: f32| (c.clamp(0.0, self.last) as i32).min(last_cell);
        let (mut i, mut j) = (start(uo + du * t0), start(vo + dv * t0));
        let row = self.n as isize - 1;
        let mut cell = j as isize * row + i as isize;
        // Per axis: the index step, the next cell boundary (an integer, exact in f32) and the
        // parameter per grid unit.
        let axis = |dc: f32, c: i32| match dc {
            dc if dc > 0.0 => (1, c as f32 + 1.0, 1.0 / dc),
            dc if dc < 0.0 => (-1, c as f32, 1.0 / dc),
            _ => (0, 0.0, 0.0),
        };
        let ((si, mut bu, per_u), (sj, mut bv, per_v)) = (axis(du, i), axis(dv, j));
        let boundary = |step: i32, b: f32, co: f32, per: f32| {
            if step == 0 {
                f32::INFINITY
            } else {
                (b - co) * per
            }
        };
        let (mut tu, mut tv) = (boundary(si, bu, uo, per_u), boundary(sj, bv, vo, per_v));
        let (mut ta, mut ya) = (t0, o.y + d.y * t0);
        loop {
            let tb = min(min(tu, tv), t1);
            let yb = o.y + d.y * tb;
            // Cells whose highest corner the ray stays above are skipped; the rest are solved.
            // Entering through the top, the ray can be below the surface at `t0` only by
            // rounding: the first cell then reports a hit at `t0`.
            if min(ya, yb) <= self.cell_max[cell as usize] {
                let k = j as usize * self.n + i as usize;
                let corners = [
                    self.h[k],
                    self.h[k + 1],
                    self.h[k + self.n],
                    self.h[k + self.n + 1],
                ];
                let (fu, fv) = (uo + du * ta - i as f32, vo + dv * ta - j as f32);
                let g0 = ya - bilinear(corners, fu, fv);
                if let Some(s) = patch_crossing(corners, (fu, fv), (du, dv, d.y), g0, tb - ta) {
                    return Cast::Hit(ta + s);
                }
            }
            if tb >= t1 {
                return Cast::Miss;
            }
            (ta, ya) = (tb, yb);
            if tu <= tv {
                i += si;
                cell += si as isize;
                bu += si as f32;
                tu = boundary(si, bu, uo, per_u);
            } else {
                j += sj;
                cell += sj as isize * row;
                bv += sj as f32;
                tv = boundary(sj, bv, vo, per_v);
            }
            if i < 0 || j < 0 || i > last_cell || j > last_cell {
                return Cast::Miss; // rounding at the grid's edge: the path was checked to be on it
            }
        }
    }
}

/// The smaller of `a` and `b` (one `minss`; `f32::min`'s NaN handling costs five more).
#[inline(always)]
fn min(a: f32, b: f32) -> f32 {
    if a < b {
        a
    } else {
        b
    }
}

/// The larger of `a` and `b` (one `maxss`).
#[inline(always)]
fn max(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}

/// Parameter range `[t0, t1]` (within `[T_MIN, t_max]`) over which a ray at height `oy` with
/// vertical direction `dy` (`inv_dy = 1 / dy`) lies between the heights `lo` and `hi`; `None`
/// if empty.
#[inline(always)]
fn slab_span(
    oy: f32,
    dy: f32,
    inv_dy: f32,
    (lo, hi): (f32, f32),
    t_max: f32,
) -> Option<(f32, f32)> {
    let (t0, t1) = if dy.abs() < 1e-9 {
        if oy < lo || oy > hi {
            return None;
        }
        (T_MIN, t_max)
    } else {
        let ta = (hi - oy) * inv_dy;
        let tb = (lo - oy) * inv_dy;
        let (near, far) = if ta < tb { (ta, tb) } else { (tb, ta) };
        (max(near, T_MIN), min(far, t_max))
    };
    (t0 <= t1).then_some((t0, t1)) // a flat field's slab is one plane
}

/// The bilinear interpolation of cell corners `[h00, h10, h01, h11]` at `(fu, fv)`.
#[inline(always)]
fn bilinear([h00, h10, h01, h11]: [f32; 4], fu: f32, fv: f32) -> f32 {
    let a = h00 + (h10 - h00) * fu;
    let b = h01 + (h11 - h01) * fu;
    a + (b - a) * fv
}

/// The first `s ∈ [0, len]` at which a ray segment crosses below one bilinear cell.
///
/// The segment starts at cell position `(fu, fv)`, moves `(du, dv)` cells and `dy` metres per
/// unit of `s`, and starts `g0 ≥ 0` metres above the surface. Its height above the surface is
/// the quadratic `g(s) = g0 + c1·s + c2·s²`; the smaller positive root comes from the form
/// that does not cancel (`2·g0 / (−c1 + √disc)` for a falling start).
#[inline(always)]
fn patch_crossing(
    [h00, h10, h01, h11]: [f32; 4],
    (fu, fv): (f32, f32),
    (du, dv, dy): (f32, f32, f32),
    g0: f32,
    len: f32,
) -> Option<f32> {
    if g0 <= 0.0 {
        return Some(0.0);
    }
    let (ex, ez, k) = (h10 - h00, h01 - h00, h00 - h10 - h01 + h11);
    let c1 = dy - (ex * du + ez * dv + k * (fu * dv + fv * du));
    let c2 = -k * du * dv;
    let g_end = g0 + (c1 + c2 * len) * len;
    let disc = c1 * c1 - 4.0 * c2 * g0;
    let root = if c1 < 0.0 && disc >= 0.0 {
        Some(2.0 * g0 / (disc.sqrt() - c1))
    } else if c1 >= 0.0 && c2 < 0.0 {
        Some((c1 + disc.max(0.0).sqrt()) / (-2.0 * c2))
    } else {
        None
    };
    match root {
        Some(s) if s <= len => Some(s.max(0.0)),
        // Rounding lost a crossing the end points show: interpolate between them.
        _ if g_end <= 0.0 => Some(len * g0 / (g0 - g_end)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::geometry::v3;
    use proptest::prelude::*;

    /// A rough random field: `n × n` heights in `[−amp, amp]` with cell size `cell`.
    fn field(seed: u64, n: usize, cell: f32, amp: f32) -> HeightField {
        let mut rng = fathom_tensor::Rng::seed(seed);
        let h = (0..n * n)
            .map(|_| rng.uniform(-amp as f64, amp as f64) as f32)
            .collect();
        HeightField::new(
            -(n as f32 - 1.0) * cell / 2.0,
            -(n as f32 - 1.0) * cell / 2.0,
            cell,
            n,
            h,
        )
    }

    /// The reference: the surface height under the ray sampled every `1e-4` of the span,
    /// the first sign change refined by 60 bisections; also the lowest local minimum of the
    /// ray's height above the surface before that crossing (or anywhere, for a miss), so rays
    /// that graze the surface can be told apart.
    fn reference(f: &HeightField, ray: &Ray, t_max: f32) -> (Option<f32>, f32) {
        let g = |t: f32| {
            let p = ray.at(t);
            p.y - f.height(p.x, p.z).expect("the test rays stay on the grid")
        };
        let Some((t0, t1)) = slab_span(ray.o.y, ray.d.y, 1.0 / ray.d.y, f.range(), t_max) else {
            return (None, f32::INFINITY);
        };
        let steps = 10_000;
        let mut closest = f32::INFINITY;
        let (mut a, mut ga) = (t0, g(t0));
        let mut falling = false;
        for s in 1..=steps {
            let b = t0 + (t1 - t0) * s as f32 / steps as f32;
            let gb = g(b);
            if gb <= 0.0 {
                let (mut l, mut r) = (a, b);
                for _ in 0..60 {
                    let m = 0.5 * (l + r);
                    if g(m) > 0.0 {
                        l = m;
                    } else {
                        r = m;
                    }
                }
                return (Some(0.5 * (l + r)), closest);
            }
            if gb > ga && falling {
                closest = closest.min(ga);
            }
            falling = gb < ga;
            (a, ga) = (b, gb);
        }
        (None, closest.min(if falling { ga } else { f32::INFINITY }))
    }

    proptest! {
        /// The DDA's crossing is the densely sampled first crossing (within 1 mm, or 1e-5 of the
        /// distance), over random rough fields and rays from inside and above the slab in every
        /// direction; rays that come within 2 mm of the surface without crossing (tangent, where
        /// sampling cannot decide) are left out.
        #[test]
        fn cast_finds_the_first_crossing(
            seed in 0u64..1000,
            n in 2usize..100,
            cell in 0.2f32..20.0,
            ox in -0.45f32..0.45, oz in -0.45f32..0.45, oh in 0.0f32..2.0,
            yaw in 0.0f32..6.3, pitch in -1.5f32..0.3,
        ) {
            let amp = 0.3 * cell;
            let f = field(seed, n, cell, amp);
            let half = (n as f32 - 1.0) * cell / 2.0;
            let (x, z) = (ox * half, oz * half);
            let o = v3(x, f.height(x, z).unwrap() + 0.01 + amp * oh, z);
            let d = v3(yaw.sin() * pitch.cos(), pitch.sin(), yaw.cos() * pitch.cos());
            // Stop the ray before it leaves the grid.
            let exit = |oc: f32, dc: f32| if dc.abs() < 1e-6 { f32::INFINITY } else { ((dc.signum() * half * 0.999) - oc) / dc };
            let t_max = exit(o.x, d.x).min(exit(o.z, d.z));
            let ray = Ray { o, d };
            let (want, closest) = reference(&f, &ray, t_max);
            prop_assume!(closest > 2e-3);
            let got = match f.cast(&ray, t_max, f.range()) {
                Cast::Hit(t) => Some(t),
                Cast::Miss => None,
                Cast::OffGrid => panic!("the ray stays on the grid"),
            };
            match (want, got) {
                (Some(w), Some(g)) => prop_assert!((w - g).abs() <= 1e-3_f32.max(1e-5 * w), "reference {w}, cast {g}"),
                (None, None) => {}
                _ => prop_assert!(false, "reference {want:?}, cast {got:?}"),
            }
            if let Some(t) = got {
                let p = ray.at(t);
                prop_assert!((p.y - f.height(p.x, p.z).unwrap()).abs() < 1e-3, "the hit lies off the surface");
            }
        }

        /// A flat field (a zero-thickness slab) is hit where its plane is, by every falling ray
        /// that reaches it on the grid, and missed by the rest.
        #[test]
        fn cast_hits_flat_fields(
            level in -50.0f32..50.0, n in 2usize..60, cell in 0.2f32..20.0,
            ox in -0.45f32..0.45, oz in -0.45f32..0.45, up in 0.01f32..20.0,
            yaw in 0.0f32..6.3, pitch in -1.5f32..-0.01,
        ) {
            let half = (n as f32 - 1.0) * cell / 2.0;
            let f = HeightField::new(-half, -half, cell, n, vec![level; n * n]);
            let o = v3(ox * half, level + up, oz * half);
            let d = v3(yaw.sin() * pitch.cos(), pitch.sin(), yaw.cos() * pitch.cos());
            let exit = |oc: f32, dc: f32| if dc.abs() < 1e-6 { f32::INFINITY } else { ((dc.signum() * half * 0.999) - oc) / dc };
            let t_max = exit(o.x, d.x).min(exit(o.z, d.z));
            let want = (level as f64 - o.y as f64) / d.y as f64;
            let got = f.cast(&Ray { o, d }, t_max, (level, level));
            if want < t_max as f64 * 0.999 {
                let Cast::Hit(t) = got else { panic!("missed a plane at t = {want}: {got:?}") };
                prop_assert!((t as f64 - want).abs() <= 1e-5 * want + 1e-5, "hit at {t}, plane at {want}");
            } else if want > t_max as f64 * 1.001 {
                prop_assert_eq!(got, Cast::Miss);
            }
        }

        /// With the caller's wider slab and rays running past the grid's edge (horizontal ones
        /// too): a path through the slab that leaves the grid is handed back (`OffGrid`), one
        /// that stays on it is answered as the dense reference answers, and a ray starting
        /// below the surface misses (or is handed back). Paths within 1e-3 cells of the edge
        /// are left out.
        #[test]
        fn cast_answers_on_the_grid_and_hands_back_the_rest(
            seed in 0u64..1000, n in 2usize..60, cell in 0.2f32..20.0,
            ox in -0.45f32..0.45, oz in -0.45f32..0.45, oh in -1.0f32..2.0,
            yaw in 0.0f32..6.3, pitch in prop_oneof![Just(0.0f32), -1.5f32..0.3],
            below in 0.0f32..2.0, above in 0.0f32..2.0, far in 0.2f32..3.0,
        ) {
            let amp = 0.3 * cell;
            let f = field(seed, n, cell, amp);
            let half = (n as f32 - 1.0) * cell / 2.0;
            let (x, z) = (ox * half, oz * half);
            let ground = f.height(x, z).unwrap();
            let o = v3(x, ground + amp * oh, z);
            let d = v3(yaw.sin() * pitch.cos(), pitch.sin(), yaw.cos() * pitch.cos());
            let ray = Ray { o, d };
            let (lo, hi) = f.range();
            let slab = (lo - below * amp, hi + above * amp);
            let t_max = far * 2.0 * half;
            let got = f.cast(&ray, t_max, slab);
            if o.y < ground {
                // Below the surface: a miss (or, if its path leaves the grid, the caller's).
                prop_assert!(got == Cast::Miss || got == Cast::OffGrid, "{got:?}");
                return Ok(());
            }
            prop_assume!(o.y > ground + 1e-2); // starting on the surface is ambiguous
            // The path through the slab, in f64.
            let (oy, dy) = (o.y as f64, d.y as f64);
            let (t0, t1) = if dy.abs() < 1e-9 {
                if oy < slab.0 as f64 || oy > slab.1 as f64 {
                    prop_assert_eq!(got, Cast::Miss); // level, outside the slab
                    return Ok(());
                }
                (1e-3, t_max as f64)
            } else {
                let (ta, tb) = ((slab.1 as f64 - oy) / dy, (slab.0 as f64 - oy) / dy);
                (ta.min(tb).max(1e-3), ta.max(tb).min(t_max as f64))
            };
            prop_assume!(t0 <= t1);
            let cells = |t: f64| [(o.x as f64 + d.x as f64 * t + half as f64) / cell as f64, (o.z as f64 + d.z as f64 * t + half as f64) / cell as f64];
            let last = n as f64 - 1.0;
            let coords = [cells(t0), cells(t1)].concat();
            let m = 1e-3;
            if coords.iter().any(|&c| c < -m || c > last + m) {
                prop_assert_eq!(got, Cast::OffGrid);
            } else {
                prop_assume!(coords.iter().all(|&c| c > m && c < last - m));
                let (want, closest) = reference(&f, &ray, t_max);
                prop_assume!(closest > 2e-3);
                match (want, got) {
                    (Some(w), Cast::Hit(g)) => prop_assert!((w - g).abs() <= 1e-3_f32.max(1e-5 * w), "reference {w}, cast {g}"),
                    (None, Cast::Miss) => {}
                    _ => prop_assert!(false, "reference {want:?}, cast {got:?}"),
                }
            }
        }
    }

    /// A ray whose path through the slab leaves the grid is handed back to the caller.
    #[test]
    fn a_path_off_the_grid_is_not_answered() {
        let f = field(1, 8, 1.0, 0.5);
        let ray = Ray {
            o: v3(0.0, 2.0, 0.0),
            d: v3(1.0, -0.05, 0.0),
        };
        assert_eq!(f.cast(&ray, 100.0, (-0.5, 0.5)), Cast::OffGrid);
        // A steep ray through the same slab stays on the grid and hits.
        let ray = Ray {
            o: v3(0.0, 2.0, 0.0),
            d: v3(0.1, -1.0, 0.0),
        };
        assert!(matches!(f.cast(&ray, 100.0, (-0.5, 0.5)), Cast::Hit(_)));
    }

    /// A ray starting under the surface misses; a flat field is hit where the plane is.
    #[test]
    fn below_the_surface_misses_and_a_plane_is_hit_exactly() {
        let flat = HeightField::new(-5.0, -5.0, 1.0, 11, vec![0.25; 121]);
        let down = Ray {
            o: v3(0.3, 2.25, -0.7),
            d: v3(0.6, -0.5, 0.2),
        };
        assert_eq!(flat.cast(&down, 50.0, (0.25, 0.25)), Cast::Hit(4.0));
        let under = Ray {
            o: v3(0.3, 0.1, -0.7),
            d: v3(0.6, 0.5, 0.2),
        };
        assert_eq!(flat.cast(&under, 50.0, (-1.0, 1.0)), Cast::Miss);
    }
}
