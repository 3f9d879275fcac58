//! Nearest-pixel hole filling and the cross erosion against brute-force definitions, over random
//! masks and sizes.

use fathom_data::inpaint::{erode_cross, nearest_fill, nearest_valid_index};
use proptest::prelude::*;

fn dist2(a: usize, b: usize, w: usize) -> usize {
    let (ay, ax) = ((a / w) as isize, (a % w) as isize);
    let (by, bx) = ((b / w) as isize, (b % w) as isize);
    ((ay - by) * (ay - by) + (ax - bx) * (ax - bx)) as usize
}

/// A random `h × w` mask with about `density` valid pixels, at least one valid.
fn mask_strategy() -> impl Strategy<Value = (usize, usize, Vec<bool>)> {
    (1usize..14, 1usize..14, 0.02f64..0.9).prop_flat_map(|(h, w, density)| {
        proptest::collection::vec(proptest::bool::weighted(density), h * w).prop_map(
            move |mut m| {
                if !m.iter().any(|&v| v) {
                    m[(h * w) / 2] = true;
                }
                (h, w, m)
            },
        )
    })
}

proptest! {
    #[test]
    fn nearest_index_is_at_the_brute_force_distance((h, w, valid) in mask_strategy()) {
        let source = nearest_valid_index(&valid, h, w);
        for i in 0..h * w {
            prop_assert!(valid[source[i]], "pixel {i} took invalid pixel {}", source[i]);
            let best = (0..h * w).filter(|&j| valid[j]).map(|j| dist2(i, j, w)).min().unwrap();
            prop_assert_eq!(dist2(i, source[i], w), best, "pixel {} of {}×{}", i, h, w);
        }
    }

    #[test]
    fn fill_keeps_valid_pixels_and_copies_a_nearest_value((h, w, valid) in mask_strategy()) {
        let original: Vec<f32> = (0..h * w).map(|i| if valid[i] { 1.0 + i as f32 } else { 0.0 }).collect();
        let mut filled = original.clone();
        nearest_fill(&mut filled, &valid, h, w);
        for i in 0..h * w {
            if valid[i] {
                prop_assert_eq!(filled[i], original[i]);
            } else {
                // The value names its source pixel (1 + index); it must be a nearest valid one.
                let j = (filled[i] - 1.0) as usize;
                prop_assert!(valid[j]);
                let best = (0..h * w).filter(|&k| valid[k]).map(|k| dist2(i, k, w)).min().unwrap();
                prop_assert_eq!(dist2(i, j, w), best);
            }
        }
    }

    #[test]
    fn erosion_matches_its_definition((h, w, mask) in mask_strategy()) {
        let out = erode_cross(&mask, h, w);
        for y in 0..h {
            for x in 0..w {
                let at = |yy: isize, xx: isize| {
                    yy < 0 || xx < 0 || yy >= h as isize || xx >= w as isize
                        || mask[yy as usize * w + xx as usize]
                };
                let (yi, xi) = (y as isize, x as isize);
                let expect = at(yi, xi) && at(yi - 1, xi) && at(yi + 1, xi) && at(yi, xi - 1) && at(yi, xi + 1);
                prop_assert_eq!(out[y * w + x], expect);
            }
        }
    }
}

#[test]
fn a_plane_without_valid_pixels_is_left_alone() {
    let mut v = vec![0.5f32; 6];
    nearest_fill(&mut v, &[false; 6], 2, 3);
    assert_eq!(v, vec![0.5; 6]);
}

#[test]
fn holes_take_the_nearest_value_not_the_first_in_scan_order() {
    // 1×7: valid at 0 (value 1) and 6 (value 7); pixel 4 is nearer to 6.
    let mut v = vec![1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 7.0];
    let valid = [true, false, false, false, false, false, true];
    nearest_fill(&mut v, &valid, 1, 7);
    assert_eq!(&v[..3], &[1.0, 1.0, 1.0]);
    assert_eq!(&v[4..], &[7.0, 7.0, 7.0]);
    // 5×5 with one valid pixel at a corner and one in the centre: (0, 4) is nearer the centre
    // (distance² 8) than the corner (0, 0) (distance² 16).
    let mut m = vec![false; 25];
    m[0] = true;
    m[12] = true;
    let src = nearest_valid_index(&m, 5, 5);
    assert_eq!(src[4], 12);
    assert_eq!(src[1], 0);
}
