//! Vectors, rays, the primitive shapes of the synthetic scenes and their ray intersections.
//!
//! Ray directions need not be unit length: the renderer uses camera rays whose camera-frame `z`
//! component is 1, so the ray parameter `t` of a hit is directly its depth along the optical axis.

use std::ops::{Add, Mul, Neg, Sub};

/// A 3-vector of `f32` (points, directions, colours).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Vec3 {
    /// x component (world: right / east).
    pub x: f32,
    /// y component (world: up).
    pub y: f32,
    /// z component (world: forward / north).
    pub z: f32,
}

/// Shorthand constructor for [`Vec3`].
pub const fn v3(x: f32, y: f32, z: f32) -> Vec3 {
    Vec3 { x, y, z }
}

impl Vec3 {
    /// Dot product.
    pub fn dot(self, o: Vec3) -> f32 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    /// Cross product.
    pub fn cross(self, o: Vec3) -> Vec3 {
        v3(
            self.y * o.z - self.z * o.y,
            self.z * o.x - self.x * o.z,
            self.x * o.y - self.y * o.x,
        )
    }
    /// Euclidean length.
    pub fn length(self) -> f32 {
        self.dot(self).sqrt()
    }
    /// The unit vector along `self` (zero stays zero).
    pub fn normalize(self) -> Vec3 {
        let l = self.length();
        if l > 0.0 {
            self * (1.0 / l)
        } else {
            self
        }
    }
    /// Component-wise product.
    pub fn hadamard(self, o: Vec3) -> Vec3 {
        v3(self.x * o.x, self.y * o.y, self.z * o.z)
    }
    /// Linear interpolation `self + (o - self)·t`.
    pub fn lerp(self, o: Vec3, t: f32) -> Vec3 {
        self + (o - self) * t
    }
}

impl Add for Vec3 {
    type Output = Vec3;
    fn add(self, o: Vec3) -> Vec3 {
        v3(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}
impl Sub for Vec3 {
    type Output = Vec3;
    fn sub(self, o: Vec3) -> Vec3 {
        v3(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}
impl Mul<f32> for Vec3 {
    type Output = Vec3;
    fn mul(self, s: f32) -> Vec3 {
        v3(self.x * s, self.y * s, self.z * s)
    }
}
impl Neg for Vec3 {
    type Output = Vec3;
    fn neg(self) -> Vec3 {
        v3(-self.x, -self.y, -self.z)
    }
}

/// `sin(x)` by range reduction and a degree-9 odd polynomial (abs. error < 4e-6): cheaper than
/// `f32::sin` and identical on every platform.
pub fn fast_sin(x: f32) -> f32 {
    use std::f32::consts::{FRAC_PI_2, PI, TAU};
    let q = x * (1.0 / TAU);
    let k = (q + if q >= 0.0 { 0.5 } else { -0.5 }) as i32 as f32;
    let y = x - k * TAU;
    let y = if y > FRAC_PI_2 {
        PI - y
    } else if y < -FRAC_PI_2 {
        -PI - y
    } else {
        y
    };
    let y2 = y * y;
    y * (1.0
        + y2 * (-1.0 / 6.0 + y2 * (1.0 / 120.0 + y2 * (-1.0 / 5040.0 + y2 * (1.0 / 362_880.0)))))
}

/// `floor(x)` as an integer (for |x| < 2³¹), without a libm call.
pub fn floor_i32(x: f32) -> i32 {
    let i = x as i32;
    if (i as f32) > x {
        i - 1
    } else {
        i
    }
}

/// `x.floor()`, bit for bit, without the libm call the baseline x86-64 target makes for it
/// (`roundss` needs SSE4.1).
pub fn floor_f32(x: f32) -> f32 {
    if x.is_nan() || x.abs() >= 8_388_608.0 {
        return x; // already an integer (|x| ≥ 2²³), ±∞ or NaN
    }
    let t = x as i32 as f32;
    if t > x {
        t - 1.0
    } else if t == x {
        x // keeps the sign of −0.0
    } else {
        t
    }
}

/// `x.rem_euclid(m)` for `m > 0`, without libm's bit-by-bit `fmodf`: `x − ⌊x/m⌋·m` formed in
/// `f64` (the product is exact) and moved into `[0, m)`. The same `f32` as `rem_euclid` except
/// that an exact multiple gives `+0.0` for `−0.0`, and (in principle) where rounding the `f64`
/// remainder of a negative `x` to `f32` meets a tie.
pub fn rem_euclid_f32(x: f32, m: f32) -> f32 {
    let q = floor_f32(x / m);
    if q.is_nan() || q.abs() >= 16_777_216.0 {
        return x.rem_euclid(m); // quotient too large for the exact product
    }
    let (x, m) = (x as f64, m as f64);
    let mut r = x - q as f64 * m;
    if r < 0.0 {
        r += m;
    } else if r >= m {
        r -= m;
    }
    r as f32
}

/// `⌊c⌋` of a cell coordinate already checked to lie in `[0, 2048)`, as one truncating
/// instruction (a saturating `c as usize` costs a branchy sequence on x86-64, ~25 instructions,
/// in the renderer's hottest loop).
#[inline(always)]
pub(crate) fn cell_index(c: f32) -> i32 {
    debug_assert!((0.0..2048.0).contains(&c));
    // SAFETY: `c` is finite, non-negative and below 2048 (checked by every caller), so it is
    // representable in `i32` after truncation.
    unsafe { c.to_int_unchecked::<i32>() }
}

/// `cos(x)` via [`fast_sin`].
pub fn fast_cos(x: f32) -> f32 {
    fast_sin(x + std::f32::consts::FRAC_PI_2)
}

/// A ray `o + t·d`, `t > 0`. `d` need not be unit length.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    /// Origin.
    pub o: Vec3,
    /// Direction.
    pub d: Vec3,
}

impl Ray {
    /// The point at parameter `t`.
    pub fn at(&self, t: f32) -> Vec3 {
        self.o + self.d * t
    }
}

/// Smallest accepted ray parameter, so that secondary rays do not hit their own surface.
pub const T_MIN: f32 = 1e-3;

const UNIT_AXES: [Vec3; 3] = [v3(1.0, 0.0, 0.0), v3(0.0, 1.0, 0.0), v3(0.0, 0.0, 1.0)];

/// A primitive surface.
#[derive(Clone, Copy, Debug)]
pub enum Shape {
    /// The plane `n·p = dist` (`n` unit length), seen from both sides.
    Plane {
        /// Unit normal.
        n: Vec3,
        /// Signed distance of the plane from the origin along `n`.
        dist: f32,
    },
    /// An oriented box: centre, three orthonormal axes and half extents along them.
    Box {
        /// Centre.
        c: Vec3,
        /// Orthonormal local axes.
        axes: [Vec3; 3],
        /// Half extents along `axes`.
        half: Vec3,
    },
    /// A sphere.
    Sphere {
        /// Centre.
        c: Vec3,
        /// Radius.
        r: f32,
    },
    /// An axis-aligned ellipsoid with semi-axes `r`.
    Ellipsoid {
        /// Centre.
        c: Vec3,
        /// Semi-axes along x, y, z.
        r: Vec3,
    },
    /// A vertical (y-axis) capped cylinder standing on `base`.
    Cylinder {
        /// Centre of the bottom cap.
        base: Vec3,
        /// Radius.
        r: f32,
        /// Height.
        h: f32,
    },
}

/// A ray hit: parameter and unit surface normal facing the ray.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Ray parameter of the hit.
    pub t: f32,
    /// Unit normal, oriented against the ray direction.
    pub n: Vec3,
}

/// An axis-aligned box from `lo` to `hi` with the identity axes.
pub fn aabox(lo: Vec3, hi: Vec3) -> Shape {
    Shape::Box {
        c: (lo + hi) * 0.5,
        axes: [v3(1.0, 0.0, 0.0), v3(0.0, 1.0, 0.0), v3(0.0, 0.0, 1.0)],
        half: (hi - lo) * 0.5,
    }
}

/// A box standing on the point `foot` (centre of its bottom face), rotated by `yaw` radians about
/// the vertical, with full size `size` (x, y, z before rotation).
pub fn yaw_box(foot: Vec3, size: Vec3, yaw: f32) -> Shape {
    let (s, c) = yaw.sin_cos();
    Shape::Box {
        c: foot + v3(0.0, size.y * 0.5, 0.0),
        axes: [v3(c, 0.0, -s), v3(0.0, 1.0, 0.0), v3(s, 0.0, c)],
        half: size * 0.5,
    }
}

impl Shape {
    /// Bounding sphere (centre, radius); `None` for unbounded planes.
    pub fn bound(&self) -> Option<(Vec3, f32)> {
        match *self {
            Shape::Plane { .. } => None,
            Shape::Box { c, half, .. } => Some((c, half.length())),
            Shape::Sphere { c, r } => Some((c, r)),
            Shape::Ellipsoid { c, r } => Some((c, r.x.max(r.y).max(r.z))),
            Shape::Cylinder { base, r, h } => {
                Some((base + v3(0.0, h * 0.5, 0.0), (r * r + h * h * 0.25).sqrt()))
            }
        }
    }

    /// The eight corners of a box enclosing the shape (tighter than the bounding sphere);
    /// `None` for planes.
    pub fn corners(&self) -> Option<[Vec3; 8]> {
        let (c, axes, half) = match *self {
            Shape::Plane { .. } => return None,
            Shape::Box { c, axes, half } => (c, axes, half),
            Shape::Sphere { c, r } => (c, UNIT_AXES, v3(r, r, r)),
            Shape::Ellipsoid { c, r } => (c, UNIT_AXES, r),
            Shape::Cylinder { base, r, h } => {
                (base + v3(0.0, h * 0.5, 0.0), UNIT_AXES, v3(r, h * 0.5, r))
            }
        };
        let mut out = [c; 8];
        for (k, o) in out.iter_mut().enumerate() {
            let sx = if k & 1 == 0 { -half.x } else { half.x };
            let sy = if k & 2 == 0 { -half.y } else { half.y };
            let sz = if k & 4 == 0 { -half.z } else { half.z };
            *o = c + axes[0] * sx + axes[1] * sy + axes[2] * sz;
        }
        Some(out)
    }

    /// The nearest hit with `T_MIN < t < t_max`, if any.
    pub fn intersect(&self, ray: &Ray, t_max: f32) -> Option<Hit> {
        let hit = match *self {
            Shape::Plane { n, dist } => plane(ray, n, dist),
            Shape::Box { c, axes, half } => oriented_box(ray, c, &axes, half),
            Shape::Sphere { c, r } => ellipsoid(ray, c, v3(r, r, r)),
            Shape::Ellipsoid { c, r } => ellipsoid(ray, c, r),
            Shape::Cylinder { base, r, h } => cylinder(ray, base, r, h),
        }?;
        if hit.t < t_max {
            let n = if hit.n.dot(ray.d) > 0.0 {
                -hit.n
            } else {
                hit.n
            };
            Some(Hit { t: hit.t, n })
        } else {
            None
        }
    }
}

fn plane(ray: &Ray, n: Vec3, dist: f32) -> Option<Hit> {
    let den = n.dot(ray.d);
    if den.abs() < 1e-12 {
        return None;
    }
    let t = (dist - n.dot(ray.o)) / den;
    (t > T_MIN).then_some(Hit { t, n })
}

/// The first hit of `ray` on the box of centre `c`, orthonormal `axes` and half extents `half`
/// with `t > T_MIN`: the slab test (Kay and Kajiya 1986) one axis at a time.
pub(crate) fn oriented_box(ray: &Ray, c: Vec3, axes: &[Vec3; 3], half: Vec3) -> Option<Hit> {
    let rel = ray.o - c;
    let h = [half.x, half.y, half.z];
    let mut t_near = f32::NEG_INFINITY;
    let mut t_far = f32::INFINITY;
    let mut near_axis = 0;
    let mut near_sign = 1.0f32;
    let mut far_axis = 0;
    let mut far_sign = 1.0f32;
    for k in 0..3 {
        let o = rel.dot(axes[k]);
        let d = ray.d.dot(axes[k]);
        if d.abs() < 1e-12 {
            if o.abs() > h[k] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d;
        let mut t0 = (-h[k] - o) * inv;
        let mut t1 = (h[k] - o) * inv;
        // The face entered first is the one facing the ray: -axis if d > 0.
        let mut s0 = -1.0;
        if t0 > t1 {
            std::mem::swap(&mut t0, &mut t1);
            s0 = 1.0;
        }
        if t0 > t_near {
            t_near = t0;
            near_axis = k;
            near_sign = s0;
        }
        if t1 < t_far {
            t_far = t1;
            far_axis = k;
            far_sign = -s0;
        }
        if t_near > t_far {
            return None;
        }
    }
    if t_near > T_MIN {
        Some(Hit {
            t: t_near,
            n: axes[near_axis] * near_sign,
        })
    } else if t_far > T_MIN {
        Some(Hit {
            t: t_far,
            n: axes[far_axis] * far_sign,
        })
    } else {
        None
    }
}

fn ellipsoid(ray: &Ray, c: Vec3, r: Vec3) -> Option<Hit> {
    let inv = v3(1.0 / r.x, 1.0 / r.y, 1.0 / r.z);
    let o = (ray.o - c).hadamard(inv);
    let d = ray.d.hadamard(inv);
    let a = d.dot(d);
    let b = o.dot(d);
    let cc = o.dot(o) - 1.0;
    let disc = b * b - a * cc;
    if disc < 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    let mut t = (-b - sq) / a;
    if t <= T_MIN {
        t = (-b + sq) / a;
        if t <= T_MIN {
            return None;
        }
    }
    let p = o + d * t;
    let n = p.hadamard(inv).normalize();
    Some(Hit { t, n })
}

fn cylinder(ray: &Ray, base: Vec3, r: f32, h: f32) -> Option<Hit> {
    let o = ray.o - base;
    let d = ray.d;
    let mut best: Option<Hit> = None;
    let mut take = |t: f32, n: Vec3| {
        if t > T_MIN && best.is_none_or(|b| t < b.t) {
            best = Some(Hit { t, n });
        }
    };
    // Side: (ox + t dx)^2 + (oz + t dz)^2 = r^2.
    let a = d.x * d.x + d.z * d.z;
    if a > 1e-12 {
        let b = o.x * d.x + o.z * d.z;
        let c = o.x * o.x + o.z * o.z - r * r;
        let disc = b * b - a * c;
        if disc >= 0.0 {
            let sq = disc.sqrt();
            for t in [(-b - sq) / a, (-b + sq) / a] {
                let y = o.y + t * d.y;
                if (0.0..=h).contains(&y) {
                    let p = o + d * t;
                    take(t, v3(p.x, 0.0, p.z) * (1.0 / r));
                }
            }
        }
    }
    // Caps.
    if d.y.abs() > 1e-12 {
        for (y, ny) in [(0.0, -1.0), (h, 1.0)] {
            let t = (y - o.y) / d.y;
            let p = o + d * t;
            if p.x * p.x + p.z * p.z <= r * r {
                take(t, v3(0.0, ny, 0.0));
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Values around integers, tiny, huge and special, where floor implementations go wrong.
    fn awkward() -> impl Strategy<Value = f32> {
        prop_oneof![
            -1.0e4f32..1.0e4,
            (-100i32..100).prop_map(|i| i as f32),
            (-100i32..100, -3i32..4)
                .prop_map(|(i, k)| f32::from_bits((i as f32).to_bits().wrapping_add(k as u32))),
            -1.0e-6f32..1.0e-6,
            prop_oneof![-1.0e9f32..-8.0e6, 8.0e6f32..1.0e9],
            Just(-0.0f32),
            Just(f32::INFINITY),
            Just(f32::NEG_INFINITY),
            Just(f32::NAN),
        ]
    }

    proptest! {
        /// `floor_f32` is `f32::floor` bit for bit, signed zeros and NaN included.
        #[test]
        fn floor_f32_is_floor(x in awkward()) {
            let (a, b) = (floor_f32(x), x.floor());
            prop_assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "{x}: {a} vs {b}");
        }

        /// `rem_euclid_f32` is `rem_euclid` (`+0.0` standing in for `−0.0`).
        #[test]
        fn rem_euclid_f32_is_rem_euclid(x in awkward().prop_filter("finite", |x| x.is_finite()), m in 0.05f32..500.0) {
            let (a, b) = (rem_euclid_f32(x, m), x.rem_euclid(m));
            prop_assert!(a == b, "{x} mod {m}: {a} vs {b}");
        }
    }
}
