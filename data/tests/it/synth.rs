//! Tests of the synthetic scene generator: determinism, shapes and ranges, exact depth of
//! analytic scenes, the simulated LiDAR, the underwater colour model and TransCG raw depth.

use fathom_data::synth::camera::{Camera, KITTI, NYU};
use fathom_data::synth::geometry::{v3, Shape};
use fathom_data::synth::lighting::Light;
use fathom_data::synth::scene::{Material, Object, Scene};
use fathom_data::synth::texture::Texture;
use fathom_data::synth::underwater::Water;
use fathom_data::synth::{render, render_scene, SceneKind, SynthDataset};
use fathom_data::{Dataset, Intrinsics, Sample};

const H: usize = 48;
const W: usize = 64;

fn maps(s: &Sample) -> Vec<Option<&[f32]>> {
    vec![
        Some(s.rgb.data()),
        Some(s.depth.data()),
        Some(s.mask.data()),
        s.sparse.as_ref().map(|t| t.data()),
        s.raw_depth.as_ref().map(|t| t.data()),
        s.object_mask.as_ref().map(|t| t.data()),
    ]
}

fn bits(v: Option<&[f32]>) -> Option<Vec<u32>> {
    v.map(|d| d.iter().map(|x| x.to_bits()).collect())
}

#[test]
fn same_arguments_give_identical_bytes_and_indices_differ() {
    for kind in SceneKind::ALL {
        let a = render(kind, 11, 3, H, W);
        let b = render(kind, 11, 3, H, W);
        assert_eq!(a.name, format!("{}_000003", kind.name()));
        for (x, y) in maps(&a).into_iter().zip(maps(&b)) {
            assert_eq!(bits(x), bits(y), "{kind:?} not deterministic");
        }
        assert_eq!(a.intrinsics, b.intrinsics);
        let c = render(kind, 11, 4, H, W);
        assert_ne!(
            bits(Some(a.rgb.data())),
            bits(Some(c.rgb.data())),
            "{kind:?}"
        );
        assert_ne!(
            bits(Some(a.depth.data())),
            bits(Some(c.depth.data())),
            "{kind:?}"
        );
        let d = render(kind, 12, 3, H, W);
        assert_ne!(
            bits(Some(a.depth.data())),
            bits(Some(d.depth.data())),
            "{kind:?}"
        );
    }
}

#[test]
fn shapes_and_ranges_per_kind() {
    for kind in SceneKind::ALL {
        for index in 0..4 {
            let s = render(kind, 5, index, H, W);
            s.validate().unwrap();
            assert_eq!(s.hw(), (H, W));
            assert!(s.rgb.data().iter().all(|v| (0.0..=1.0).contains(v)));
            let (d, m) = (s.depth.data(), s.mask.data());
            let mut valid = 0;
            for i in 0..d.len() {
                if m[i] == 1.0 {
                    valid += 1;
                    assert!(
                        d[i] > 0.0 && d[i] <= kind.max_depth(),
                        "{kind:?} depth {}",
                        d[i]
                    );
                } else {
                    assert_eq!((m[i], d[i]), (0.0, 0.0), "{kind:?}");
                }
            }
            assert!(
                valid as f32 > 0.3 * d.len() as f32,
                "{kind:?}: {valid} valid"
            );
            let k = s.intrinsics.expect("intrinsics");
            assert!(k.fx > 10.0 && k.cx > 0.0 && k.cx < W as f64 && k.cy > 0.0 && k.cy < H as f64);
            match kind {
                SceneKind::Driving | SceneKind::Underwater => assert!(s.sparse.is_some()),
                SceneKind::Transparent => {
                    assert!(s.raw_depth.is_some() && s.object_mask.is_some())
                }
                _ => assert!(s.sparse.is_none() && s.raw_depth.is_none()),
            }
        }
    }
}

#[test]
fn typical_depth_ranges() {
    let median = |kind: SceneKind| {
        let mut v: Vec<f32> = (0..4)
            .flat_map(|i| {
                let s = render(kind, 9, i, H, W);
                s.depth
                    .data()
                    .iter()
                    .copied()
                    .filter(|d| *d > 0.0)
                    .collect::<Vec<_>>()
            })
            .collect();
        v.sort_by(f32::total_cmp);
        v[v.len() / 2]
    };
    let ranges = [
        (SceneKind::Indoor, 1.0, 6.0),
        (SceneKind::Driving, 5.0, 40.0),
        (SceneKind::Aerial, 15.0, 150.0),
        (SceneKind::Underwater, 0.8, 8.0),
        (SceneKind::Transparent, 0.3, 1.5),
    ];
    for (kind, lo, hi) in ranges {
        let m = median(kind);
        assert!(m > lo && m < hi, "{kind:?} median depth {m}");
    }
}

#[test]
fn intrinsics_are_scaled_from_the_sensor() {
    let k = NYU.scaled(240, 320);
    assert!((k.fx - 518.86 / 2.0).abs() < 1e-9 && (k.fy - 519.47 / 2.0).abs() < 1e-9);
    assert!((k.cx - ((325.58 + 0.5) / 2.0 - 0.5)).abs() < 1e-9);
    // KITTI at 4:3 keeps the full height and crops the width around the centre.
    let k = KITTI.scaled(375, 500);
    assert!((k.fx - 721.54).abs() < 1e-9);
    assert!((k.cx - (609.56 - 371.0)).abs() < 1e-9);
    assert!((k.cy - 172.85).abs() < 1e-9);
}

fn test_camera(pos: fathom_data::synth::geometry::Vec3, yaw: f32, pitch: f32) -> Camera {
    let k = Intrinsics {
        fx: 50.0,
        fy: 50.0,
        cx: 31.0,
        cy: 23.0,
    };
    Camera::from_ypr(&k, pos, yaw, pitch, 0.0)
}

fn analytic_scene(camera: Camera, objects: Vec<Shape>) -> Scene {
    Scene {
        camera,
        objects: objects
            .into_iter()
            .map(|shape| Object {
                shape,
                material: Material::opaque(Texture::Solid(v3(0.5, 0.5, 0.5))),
            })
            .collect(),
        terrain: None,
        light: Light::sun_at(1.0, 0.5, v3(1.0, 1.0, 1.0), v3(0.3, 0.3, 0.3), true),
        sky_horizon: v3(0.0, 0.0, 0.0),
        sky_zenith: v3(0.0, 0.0, 0.0),
        fog: None,
        max_depth: 100.0,
        far: 200.0,
    }
}

#[test]
fn fronto_parallel_plane_has_constant_depth() {
    let plane = Shape::Plane {
        n: v3(0.0, 0.0, 1.0),
        dist: 5.0,
    };
    let s = render_scene(
        "plane",
        &analytic_scene(test_camera(v3(0.0, 0.0, 0.0), 0.0, 0.0), vec![plane]),
        H,
        W,
    );
    for &d in s.depth.data() {
        assert!((d - 5.0).abs() < 1e-4, "depth {d}");
    }
    assert!(s.mask.data().iter().all(|m| *m == 1.0));
}

#[test]
fn ground_plane_depth_matches_the_pinhole_formula() {
    // Camera 1.5 m above the ground looking level: row r below the principal point sees the
    // ground at depth h · fy / (r − cy); rows above see nothing.
    let ground = Shape::Plane {
        n: v3(0.0, 1.0, 0.0),
        dist: 0.0,
    };
    let s = render_scene(
        "ground",
        &analytic_scene(test_camera(v3(0.0, 1.5, 0.0), 0.3, 0.0), vec![ground]),
        H,
        W,
    );
    let d = s.depth.data();
    for r in 0..H {
        for c in 0..W {
            let got = d[r * W + c];
            if r as f32 > 23.0 + 1.0 {
                let want = 1.5 * 50.0 / (r as f32 - 23.0);
                assert!((got - want).abs() < 1e-3 * want, "row {r}: {got} vs {want}");
            } else if (r as f32) <= 23.0 {
                assert_eq!(got, 0.0, "row {r} above the horizon");
            }
        }
    }
}

#[test]
fn sphere_depth_at_centre_and_off_centre() {
    let sphere = Shape::Sphere {
        c: v3(0.0, 0.0, 4.0),
        r: 1.0,
    };
    let s = render_scene(
        "sphere",
        &analytic_scene(test_camera(v3(0.0, 0.0, 0.0), 0.0, 0.0), vec![sphere]),
        H,
        W,
    );
    let d = s.depth.data();
    assert!(
        (d[23 * W + 31] - 3.0).abs() < 1e-4,
        "centre depth {}",
        d[23 * W + 31]
    );
    // Pixel 5 columns right of centre: ray (x, 0, 1) with x = 0.1 meets x² t² + (t − 4)² = 1.
    let x: f64 = 5.0 / 50.0;
    let (a, b, c) = (x * x + 1.0, -8.0, 15.0);
    let t = (-b - (b * b - 4.0 * a * c).sqrt()) / (2.0 * a);
    assert!(
        (d[23 * W + 36] as f64 - t).abs() < 1e-4,
        "{} vs {t}",
        d[23 * W + 36]
    );
    // Corners miss the sphere: invalid.
    assert_eq!(s.mask.data()[0], 0.0);
}

#[test]
fn box_and_cylinder_depths() {
    // Box face at z = 3, cylinder (vertical, r = 0.5) whose front is at z = 2.5 below the view.
    let bx = fathom_data::synth::geometry::aabox(v3(-0.2, -0.2, 3.0), v3(0.2, 0.2, 3.5));
    let s = render_scene(
        "box",
        &analytic_scene(test_camera(v3(0.0, 0.0, 0.0), 0.0, 0.0), vec![bx]),
        H,
        W,
    );
    assert!((s.depth.data()[23 * W + 31] - 3.0).abs() < 1e-4);
    let cyl = Shape::Cylinder {
        base: v3(0.0, -1.0, 3.0),
        r: 0.5,
        h: 2.0,
    };
    let s = render_scene(
        "cyl",
        &analytic_scene(test_camera(v3(0.0, 0.0, 0.0), 0.0, 0.0), vec![cyl]),
        H,
        W,
    );
    assert!((s.depth.data()[23 * W + 31] - 2.5).abs() < 1e-4);
}

#[test]
fn lidar_returns_are_scan_lines_in_the_lower_image() {
    let (h, w) = (96, 128);
    let mut total = 0usize;
    let mut lower = 0usize;
    let mut checked = 0usize;
    let mut agree = 0usize;
    for index in 0..3 {
        let s = render(SceneKind::Driving, 3, index, h, w);
        let sp = s.sparse.as_ref().unwrap().data();
        let d = s.depth.data();
        for (i, &v) in sp.iter().enumerate() {
            if v == 0.0 {
                continue;
            }
            let row = i / w;
            assert!(row >= h / 5, "LiDAR return in row {row}");
            assert!(v > 0.0 && v <= 80.0);
            total += 1;
            if row >= h / 2 {
                lower += 1;
            }
            if d[i] > 0.0 {
                checked += 1;
                if (v - d[i]).abs() <= 0.05 * d[i] {
                    agree += 1;
                }
            }
        }
    }
    let density = lower as f32 / (3 * (h / 2) * w) as f32;
    assert!(
        total > 0 && density > 0.02 && density < 0.6,
        "density {density}"
    );
    assert!(
        agree as f32 >= 0.9 * checked as f32,
        "{agree} of {checked} agree with dense depth"
    );
}

#[test]
fn underwater_red_attenuates_fastest() {
    let water = Water {
        beta_d: v3(0.45, 0.1, 0.07),
        beta_b: v3(0.4, 0.1, 0.08),
        veil: v3(0.05, 0.35, 0.45),
    };
    let j = v3(0.6, 0.6, 0.6);
    let mut last = f32::INFINITY;
    for r in [0.5f32, 1.0, 2.0, 4.0, 8.0] {
        let c = water.apply(j, r);
        let ratio = c.x / c.z;
        assert!(ratio < last, "red/blue ratio {ratio} at {r} m");
        last = ratio;
    }
    // On rendered samples, far pixels are less red relative to blue than near ones.
    let (mut near, mut far) = ((0.0f64, 0usize), (0.0f64, 0usize));
    for index in 0..4 {
        let s = render(SceneKind::Underwater, 8, index, H, W);
        let (rgb, d) = (s.rgb.data(), s.depth.data());
        let n = H * W;
        for i in 0..n {
            if d[i] <= 0.0 {
                continue;
            }
            let ratio = rgb[i] as f64 / (rgb[2 * n + i] as f64 + 1e-3);
            if d[i] < 1.5 {
                near = (near.0 + ratio, near.1 + 1);
            } else if d[i] > 4.0 {
                far = (far.0 + ratio, far.1 + 1);
            }
        }
    }
    assert!(near.1 > 0 && far.1 > 0);
    let (near, far) = (near.0 / near.1 as f64, far.0 / far.1 as f64);
    assert!(near > far * 1.2, "near red/blue {near}, far {far}");
}

#[test]
fn underwater_priors_are_a_few_hundred_noisy_points() {
    for index in 0..3 {
        let s = render(SceneKind::Underwater, 2, index, 96, 128);
        let sp = s.sparse.as_ref().unwrap().data();
        let d = s.depth.data();
        let pts: Vec<usize> = (0..sp.len()).filter(|&i| sp[i] > 0.0).collect();
        assert!(pts.len() >= 50 && pts.len() <= 400, "{} points", pts.len());
        for &i in &pts {
            assert!(d[i] > 0.0 && (sp[i] / d[i] - 1.0).abs() <= 0.1001);
        }
    }
}

#[test]
fn transparent_raw_depth_is_wrong_on_objects_only() {
    let (mut on, mut on_wrong, mut off, mut off_ok) = (0, 0, 0, 0);
    for index in 0..4 {
        let s = render(SceneKind::Transparent, 4, index, H, W);
        let raw = s.raw_depth.as_ref().unwrap().data();
        let obj = s.object_mask.as_ref().unwrap().data();
        let d = s.depth.data();
        for i in 0..d.len() {
            if d[i] == 0.0 {
                continue;
            }
            if obj[i] == 1.0 {
                on += 1;
                if (raw[i] - d[i]).abs() > 0.005 {
                    on_wrong += 1;
                }
            } else {
                off += 1;
                if raw[i] > 0.0 && (raw[i] - d[i]).abs() <= 0.02 * d[i] + 1e-3 {
                    off_ok += 1;
                }
            }
        }
    }
    assert!(on > 20, "only {on} transparent pixels");
    assert!(on_wrong as f32 >= 0.9 * on as f32, "{on_wrong} of {on}");
    assert!(off_ok as f32 >= 0.999 * off as f32, "{off_ok} of {off}");
}

#[test]
fn dataset_renders_on_get() {
    let ds = SynthDataset::new(SceneKind::Indoor, 1, 3, H, W);
    assert_eq!(ds.len(), 3);
    assert!(ds.get(3).is_err());
    let s = ds.get(2).unwrap();
    let r = render(SceneKind::Indoor, 1, 2, H, W);
    assert_eq!(bits(Some(s.depth.data())), bits(Some(r.depth.data())));
    assert_eq!(ds.describe(2), "synth:indoor_000002");
}

#[test]
fn kinds_parse_their_names() {
    for kind in SceneKind::ALL {
        assert_eq!(SceneKind::parse(kind.name()), Some(kind));
    }
    assert_eq!(SceneKind::parse("nyu"), None);
}

#[test]
fn tiny_and_odd_sizes_render() {
    for kind in SceneKind::ALL {
        for (h, w) in [(1, 1), (2, 3), (7, 50), (50, 7)] {
            let s = render(kind, 1, 0, h, w);
            s.validate().unwrap();
            assert_eq!(s.hw(), (h, w));
        }
    }
}

#[test]
fn small_driving_images_still_get_lidar_points() {
    for index in 0..3 {
        let s = render(SceneKind::Driving, 11, index, 24, 32);
        let n = s
            .sparse
            .unwrap()
            .data()
            .iter()
            .filter(|d| **d > 0.0)
            .count();
        assert!(n >= 5, "{n} LiDAR points at 24×32");
    }
}
