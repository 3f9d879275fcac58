//! The ray–box slab test (Kay and Kajiya 1986) with a box's three axes side by side in SSE2
//! lanes: the same operations per axis as the one-axis-at-a-time [`oriented_box`], so the same
//! bits (tested against it).

#[cfg(any(test, not(target_arch = "x86_64")))]
use super::geometry::oriented_box;
use super::geometry::{Hit, Ray, Vec3};

/// The first hit of `ray` on the box of centre `c`, orthonormal `axes` and half extents `half`
/// with `t > T_MIN`, as [`oriented_box`] finds it.
#[inline]
pub(crate) fn oriented_box_lanes(ray: &Ray, c: Vec3, axes: &[Vec3; 3], half: Vec3) -> Option<Hit> {
    #[cfg(target_arch = "x86_64")]
    {
        sse2::oriented_box(ray, c, axes, half)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        oriented_box(ray, c, axes, half)
    }
}

#[cfg(target_arch = "x86_64")]
#[allow(unused_unsafe)] // the SSE2 intrinsics are safe to call in newer Rust, unsafe in 1.85
mod sse2 {
    use std::arch::x86_64::*;

    use crate::synth::geometry::{Hit, Ray, Vec3, T_MIN};

    /// Lane `k` (of 0..3) holds axis `k`'s slab; lane 3 is an unbounded slab.
    #[inline]
    pub(super) fn oriented_box(ray: &Ray, c: Vec3, axes: &[Vec3; 3], half: Vec3) -> Option<Hit> {
        // SAFETY: SSE2 is part of the x86-64 baseline; the only memory accesses are stores into
        // local arrays.
        unsafe {
            let [a, b, e] = axes;
            let (ax, ay, az) = (
                _mm_setr_ps(a.x, b.x, e.x, 0.0),
                _mm_setr_ps(a.y, b.y, e.y, 0.0),
                _mm_setr_ps(a.z, b.z, e.z, 0.0),
            );
            let dot = |p: Vec3| {
                let x = _mm_mul_ps(_mm_set1_ps(p.x), ax);
                let y = _mm_mul_ps(_mm_set1_ps(p.y), ay);
                let z = _mm_mul_ps(_mm_set1_ps(p.z), az);
                _mm_add_ps(_mm_add_ps(x, y), z)
            };
            let o = dot(ray.o - c);
            let d = dot(ray.d);
            let h = _mm_setr_ps(half.x, half.y, half.z, f32::INFINITY);
            let abs = |x: __m128| _mm_andnot_ps(_mm_set1_ps(-0.0), x);
            // Axes the ray runs parallel to: outside their slab it misses, inside they do not
            // bound it.
            let parallel = _mm_cmplt_ps(abs(d), _mm_set1_ps(1e-12));
            let outside = _mm_and_ps(parallel, _mm_cmpgt_ps(abs(o), h));
            if _mm_movemask_ps(outside) & 0b111 != 0 {
                return None;
            }
            let inv = _mm_div_ps(_mm_set1_ps(1.0), d);
            let t0 = _mm_mul_ps(_mm_sub_ps(_mm_xor_ps(h, _mm_set1_ps(-0.0)), o), inv);
            let t1 = _mm_mul_ps(_mm_sub_ps(h, o), inv);
            // Entered first is the face facing the ray: −axis unless the slab is reversed.
            let swapped = _mm_cmpgt_ps(t0, t1);
            let select = |m: __m128, yes: __m128, no: __m128| {
                _mm_or_ps(_mm_and_ps(m, yes), _mm_andnot_ps(m, no))
            };
            let lo = select(parallel, _mm_set1_ps(f32::NEG_INFINITY), _mm_min_ps(t0, t1));
            let hi = select(parallel, _mm_set1_ps(f32::INFINITY), _mm_max_ps(t0, t1));
            // Lane 3 never bounds the box.
            let lo = select(
                _mm_castsi128_ps(_mm_setr_epi32(0, 0, 0, -1)),
                _mm_set1_ps(f32::NEG_INFINITY),
                lo,
            );
            let hi = select(
                _mm_castsi128_ps(_mm_setr_epi32(0, 0, 0, -1)),
                _mm_set1_ps(f32::INFINITY),
                hi,
            );
            let (mut los, mut his) = ([0.0f32; 4], [0.0f32; 4]);
            _mm_storeu_ps(los.as_mut_ptr(), lo);
            _mm_storeu_ps(his.as_mut_ptr(), hi);
            // Reversed slabs; a parallel axis is never reversed (the one-axis version's default
            // sign, seen only when every axis is parallel).
            let swap = _mm_movemask_ps(_mm_andnot_ps(parallel, swapped));
            // The one-axis version keeps the first axis reaching the extreme (strict compares).
            let (mut near, mut far) = (0usize, 0usize);
            for k in 1..3 {
                if los[k] > los[near] {
                    near = k;
                }
                if his[k] < his[far] {
                    far = k;
                }
            }
            let (t_near, t_far) = (los[near], his[far]);
            if t_near > t_far {
                return None;
            }
            let sign = |k: usize, entering: bool| {
                let reversed = swap >> k & 1 == 1;
                let parallel = _mm_movemask_ps(parallel) >> k & 1 == 1;
                if parallel || reversed == entering {
                    1.0
                } else {
                    -1.0
                }
            };
            let axis = |k: usize| [*a, *b, *e][k];
            if t_near > T_MIN {
                Some(Hit {
                    t: t_near,
                    n: axis(near) * sign(near, true),
                })
            } else if t_far > T_MIN {
                Some(Hit {
                    t: t_far,
                    n: axis(far) * sign(far, false),
                })
            } else {
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::geometry::v3;
    use proptest::prelude::*;

    fn bits(h: Option<Hit>) -> Option<[u32; 4]> {
        h.map(|h| [h.t, h.n.x, h.n.y, h.n.z].map(f32::to_bits))
    }

    proptest! {
        /// The three-lane slab test gives the one-axis-at-a-time hits bit for bit: for boxes of
        /// every orientation and size, rays from inside, outside and behind them, and rays
        /// running parallel to an axis (inside and outside its slab).
        #[test]
        fn lanes_give_the_one_axis_hits(
            c in prop::array::uniform3(-5.0f32..5.0),
            half in prop::array::uniform3(0.05f32..4.0),
            yaw in 0.0f32..6.3, tilt in prop_oneof![Just(0.0f32), 0.0f32..1.6],
            o in prop::array::uniform3(-10.0f32..10.0),
            d in prop::array::uniform3(-1.0f32..1.0),
            zero in prop::array::uniform3(prop::bool::weighted(0.2)),
        ) {
            let (sy, cy) = yaw.sin_cos();
            let (st, ct) = tilt.sin_cos();
            let (ex, ey, ez) = (v3(cy, 0.0, -sy), v3(0.0, 1.0, 0.0), v3(sy, 0.0, cy));
            let axes = [ex * ct + ey * st, ey * ct - ex * st, ez];
            let d = v3(
                if zero[0] { 0.0 } else { d[0] },
                if zero[1] { 0.0 } else { d[1] },
                if zero[2] { 0.0 } else { d[2] + 0.01 },
            );
            let ray = Ray { o: v3(o[0], o[1], o[2]), d };
            let (c, half) = (v3(c[0], c[1], c[2]), v3(half[0], half[1], half[2]));
            prop_assert_eq!(
                bits(oriented_box_lanes(&ray, c, &axes, half)),
                bits(oriented_box(&ray, c, &axes, half))
            );
        }
    }
}
