//! Each dataset layout written by its writer and read back by its loader, plus the errors a user
//! meets with a broken download.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use fathom_data::datasets::{airsim, flsea, kitti, nyu, random_split, transcg};
use fathom_data::tensor::Tensor;
use fathom_data::{scan, Dataset, Intrinsics, Loader, LoaderConfig, Sample, Split};

struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("fathom-ds-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
    fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A sample whose values encode `id` and the pixel position; every 7th pixel has no depth.
/// Depths lie in `[lo, lo + span)` and are multiples of `quantum` so lossy formats round-trip.
fn sample(id: usize, h: usize, w: usize, lo: f32, span: f32, quantum: f32) -> Sample {
    let n = h * w;
    let rgb: Vec<f32> = (0..3 * n)
        .map(|i| ((i * 31 + id * 17) % 256) as f32 / 255.0)
        .collect();
    let mut depth = vec![0.0f32; n];
    let mut mask = vec![0.0f32; n];
    for i in 0..n {
        if (i + id) % 7 != 0 {
            let steps = (span / quantum) as usize;
            depth[i] = lo + ((i * 13 + id * 5) % steps) as f32 * quantum;
            mask[i] = 1.0;
        }
    }
    let mut s = Sample::new(
        format!("s{id}"),
        Tensor::from_vec(rgb, &[3, h, w]).unwrap(),
        Tensor::from_vec(depth, &[1, h, w]).unwrap(),
        Tensor::from_vec(mask, &[1, h, w]).unwrap(),
    );
    s.intrinsics = Some(Intrinsics {
        fx: 100.0,
        fy: 101.0,
        cx: w as f64 / 2.0,
        cy: h as f64 / 2.0,
    });
    s
}

fn with_sparse(mut s: Sample, every: usize) -> Sample {
    let sparse = s
        .depth
        .data()
        .iter()
        .enumerate()
        .map(|(i, &d)| if i % every == 3 { d } else { 0.0 })
        .collect();
    s.sparse = Some(Tensor::from_vec(sparse, s.depth.shape()).unwrap());
    s
}

fn assert_close(what: &str, a: &Tensor<f32>, b: &Tensor<f32>, tol: f32) {
    assert_eq!(a.shape(), b.shape(), "{what}: shape");
    for (i, (x, y)) in a.data().iter().zip(b.data()).enumerate() {
        assert!((x - y).abs() <= tol, "{what}[{i}]: {x} vs {y}");
    }
}

#[test]
fn kitti_pairs_annotations_and_skips_boundary_frames() {
    let dir = TempDir::new("kitti");
    let paths = kitti::KittiPaths::under(dir.path());
    let frames: Vec<Sample> = (0..14)
        .map(|i| with_sparse(sample(i, 5, 9, 1.0, 70.0, 1.0 / 256.0), 5))
        .collect();
    kitti::write_drive(
        &paths,
        Split::Train,
        "2011_09_26_drive_0001_sync",
        &frames,
        5,
    )
    .unwrap();
    let ds = kitti::KittiDepth::open(paths.clone(), Split::Train, kitti::Cameras::Left).unwrap();
    assert_eq!(ds.len(), 4, "14 frames minus 5 at each end");
    for k in 0..ds.len() {
        let s = ds.get(k).unwrap();
        let f = &frames[k + 5];
        assert_close("rgb", &s.rgb, &f.rgb, 0.5 / 255.0);
        assert_close("depth", &s.depth, &f.depth, 1e-6);
        assert_close("mask", &s.mask, &f.mask, 0.0);
        assert_close(
            "sparse",
            s.sparse.as_ref().unwrap(),
            f.sparse.as_ref().unwrap(),
            1e-6,
        );
        let k_in = s.intrinsics.unwrap();
        assert!((k_in.fx - 100.0).abs() < 1e-9 && (k_in.cy - 2.5).abs() < 1e-9);
        assert!(ds.describe(k).contains("proj_depth/groundtruth/image_02"));
    }
    // The validation split of this download does not exist: the error names the folder.
    let err = kitti::KittiDepth::open(paths.clone(), Split::Val, kitti::Cameras::Left)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("depth/val"), "{err}");
    // A ground truth without its raw image is an error naming both.
    std::fs::remove_file(
        paths
            .raw
            .join("2011_09_26/2011_09_26_drive_0001_sync/image_02/data/0000000006.png"),
    )
    .unwrap();
    let err = kitti::KittiDepth::open(paths, Split::Train, kitti::Cameras::Left)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("0000000006.png") && err.contains("no raw image"),
        "{err}"
    );
}

#[test]
fn nyu_csv_reads_8_bit_train_and_16_bit_test_depth() {
    let dir = TempDir::new("nyu");
    let train: Vec<Sample> = (0..3)
        .map(|i| sample(i, 6, 8, 0.0, 10.0, 10.0 / 255.0))
        .collect();
    let test: Vec<Sample> = (0..2)
        .map(|i| sample(i + 10, 6, 8, 0.5, 9.0, 1e-3))
        .collect();
    nyu::write_split(dir.path(), Split::Train, "living_room_0001", &train).unwrap();
    nyu::write_split(dir.path(), Split::Test, "test", &test).unwrap();
    let ds = nyu::NyuCsv::open(dir.path(), Split::Train).unwrap();
    assert_eq!(ds.len(), 3);
    for (k, want) in train.iter().enumerate() {
        let s = ds.get(k).unwrap();
        // Depth 0 is a valid-looking multiple of the 8-bit step here; the writer maps any valid
        // depth to at least 1, so compare only where the source depth is ≥ one step.
        for i in 0..s.depth.numel() {
            let d = want.depth.data()[i];
            if d >= 10.0 / 255.0 {
                assert!((s.depth.data()[i] - d).abs() < 1e-5, "train depth[{i}]");
            }
        }
        assert_close("rgb", &s.rgb, &want.rgb, 0.5 / 255.0);
    }
    let ds = nyu::NyuCsv::open(dir.path(), Split::Val).unwrap();
    assert_eq!(ds.len(), 2);
    let s = ds.get(1).unwrap();
    assert_close("test depth", &s.depth, &test[1].depth, 1e-6);
    assert_close("test mask", &s.mask, &test[1].mask, 0.0);
    // Intrinsics scale with the image: 8 columns of 640.
    assert!((s.intrinsics.unwrap().fx - nyu::NYU_INTRINSICS.fx * 8.0 / 640.0).abs() < 1e-9);
    // A listed file that is missing is an error naming the list line.
    std::fs::write(
        dir.path().join("data/nyu2_test.csv"),
        "data/x.png,data/y.png\n",
    )
    .unwrap();
    let err = nyu::NyuCsv::open(dir.path(), Split::Test)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("nyu2_test.csv:1") && err.contains("data/x.png"),
        "{err}"
    );
}

#[test]
fn flsea_round_trips_images_depth_and_feature_points() {
    let dir = TempDir::new("flsea");
    let seq = dir.path().join("red_sea/pier_path");
    let samples: Vec<Sample> = (0..5)
        .map(|i| with_sparse(sample(i, 12, 16, 0.5, 9.0, 0.01), 11))
        .collect();
    flsea::write_sequence(&seq, &samples, &[true, true, false, true, false]).unwrap();
    let train = flsea::Flsea::open(dir.path(), Split::Train, 0).unwrap();
    let test = flsea::Flsea::open(dir.path(), Split::Test, 0).unwrap();
    assert_eq!((train.len(), test.len()), (3, 2));
    let s = test.get(1).unwrap();
    let want = &samples[4];
    assert_close("rgb", &s.rgb, &want.rgb, 0.5 / 255.0);
    assert_close("depth", &s.depth, &want.depth, 0.0);
    assert_close("mask", &s.mask, &want.mask, 0.0);
    // Points go through the 240×320 feature grid and come back to their pixels.
    assert_close(
        "sparse",
        s.sparse.as_ref().unwrap(),
        want.sparse.as_ref().unwrap(),
        1e-5,
    );
    assert!(train.describe(0).starts_with("red_sea/pier_path/imgs/"));
}

#[test]
fn flsea_without_lists_splits_80_10_10_per_sequence() {
    let dir = TempDir::new("flsea-scan");
    let seq = dir.path().join("canyons/u_canyon");
    let samples: Vec<Sample> = (0..20).map(|i| sample(i, 4, 4, 1.0, 5.0, 0.25)).collect();
    flsea::write_sequence(&seq, &samples, &[true; 20]).unwrap();
    for list in [
        "dataset_with_matched_features.csv",
        "test_with_matched_features.csv",
    ] {
        std::fs::remove_file(seq.join("imgs").join(list)).unwrap();
    }
    let n: Vec<usize> = [Split::Train, Split::Val, Split::Test]
        .iter()
        .map(|&s| flsea::Flsea::open(dir.path(), s, 7).unwrap().len())
        .collect();
    assert_eq!(n, vec![16, 2, 2]);
}

#[test]
fn flsea_without_lists_splits_by_sequence_when_there_are_several() {
    // Seven sequences of 3, 4, … 9 frames: one (round(7/6)) is held out, the last in path order,
    // and is both the validation and the test split; no frame of it is trained on.
    let dir = TempDir::new("flsea-seq");
    let names = ["a/s0", "a/s1", "b/s2", "b/s3", "c/s4", "c/s5", "c/s6"];
    for (k, name) in names.iter().enumerate() {
        let seq = dir.path().join(name);
        let samples: Vec<Sample> = (0..3 + k)
            .map(|i| sample(100 * k + i, 4, 4, 1.0, 5.0, 0.25))
            .collect();
        flsea::write_sequence(&seq, &samples, &vec![true; samples.len()]).unwrap();
        for list in [
            "dataset_with_matched_features.csv",
            "test_with_matched_features.csv",
        ] {
            std::fs::remove_file(seq.join("imgs").join(list)).unwrap();
        }
    }
    assert_eq!(
        flsea::Flsea::held_out(dir.path()).unwrap(),
        vec!["c/s6".to_string()]
    );
    let open = |s| flsea::Flsea::open(dir.path(), s, 7).unwrap();
    let (train, val, test) = (open(Split::Train), open(Split::Val), open(Split::Test));
    assert_eq!(
        (train.len(), val.len(), test.len()),
        (3 + 4 + 5 + 6 + 7 + 8, 9, 9)
    );
    for i in 0..val.len() {
        assert!(val.describe(i).starts_with("c/s6/"), "{}", val.describe(i));
        assert_eq!(val.describe(i), test.describe(i));
    }
    assert!((0..train.len()).all(|i| !train.describe(i).starts_with("c/s6/")));
    // Twelve sequences, as FLSea: two held out.
    let dir12 = TempDir::new("flsea-seq12");
    for k in 0..12 {
        let seq = dir12.path().join(format!("seq{k:02}"));
        flsea::write_sequence(&seq, &[sample(k, 4, 4, 1.0, 5.0, 0.25)], &[true]).unwrap();
        for list in [
            "dataset_with_matched_features.csv",
            "test_with_matched_features.csv",
        ] {
            std::fs::remove_file(seq.join("imgs").join(list)).unwrap();
        }
    }
    assert_eq!(
        flsea::Flsea::held_out(dir12.path()).unwrap(),
        vec!["seq10".to_string(), "seq11".to_string()]
    );
}

#[test]
fn transcg_reads_metadata_scales_and_masks() {
    let dir = TempDir::new("transcg");
    let mk = |i: usize| {
        let mut s = sample(i, 9, 16, 0.3, 1.2, 1e-3);
        let objects: Vec<f32> = (0..144)
            .map(|p| if p % 5 == 0 { 1.0 } else { 0.0 })
            .collect();
        let objects = Tensor::from_vec(objects, &[1, 9, 16]).unwrap();
        let keep = objects.map(|o| 1.0 - o);
        let raw = s.depth.mul(&keep).unwrap();
        s.raw_depth = Some(raw);
        s.object_mask = Some(objects);
        s
    };
    let a: Vec<Sample> = (0..3).map(mk).collect();
    let b: Vec<Sample> = (3..5).map(mk).collect();
    transcg::write_dataset(
        dir.path(),
        &[
            transcg::SceneToWrite {
                id: 1,
                split: Split::Train,
                kind: "cluttered",
                perspectives: &a,
            },
            transcg::SceneToWrite {
                id: 2,
                split: Split::Test,
                kind: "isolated",
                perspectives: &b,
            },
        ],
    )
    .unwrap();
    let train = transcg::TransCg::open(dir.path(), Split::Train).unwrap();
    let test = transcg::TransCg::open(dir.path(), Split::Test).unwrap();
    assert_eq!((train.len(), test.len()), (3, 2));
    let s = test.get(1).unwrap();
    let want = &b[1];
    assert_close("gt", &s.depth, &want.depth, 1e-6);
    assert_close(
        "raw",
        s.raw_depth.as_ref().unwrap(),
        want.raw_depth.as_ref().unwrap(),
        1e-6,
    );
    assert_close(
        "objects",
        s.object_mask.as_ref().unwrap(),
        want.object_mask.as_ref().unwrap(),
        0.0,
    );
    let k = s.intrinsics.unwrap();
    assert!(
        (k.fx - 100.0).abs() < 1e-9 && (k.cx - 8.0).abs() < 1e-9,
        "{k:?}"
    );
    // The scene type and TransCG's D435 clipping coefficient of perspective 1 (1 + ⌊1/20⌋/12).
    let meta = s.scene.unwrap();
    assert!(meta.isolated && meta.raw_sigma == 1.0, "{meta:?}");
    assert!(!train.get(0).unwrap().scene.unwrap().isolated);
    // A scene type other than cluttered / isolated is an error naming the file.
    let scene_meta = dir.path().join("scene1/metadata.json");
    let good = std::fs::read_to_string(&scene_meta).unwrap();
    std::fs::write(&scene_meta, good.replace("\"cluttered\"", "\"messy\"")).unwrap();
    let err = transcg::TransCg::open(dir.path(), Split::Train)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("scene1") && err.contains("messy"), "{err}");
    std::fs::write(&scene_meta, good).unwrap();
    // A sample count in metadata.json that disagrees with the scenes is an error.
    let meta = dir.path().join("metadata.json");
    let text = std::fs::read_to_string(&meta)
        .unwrap()
        .replace("\"test_samples\": 2", "\"test_samples\": 9");
    std::fs::write(&meta, text).unwrap();
    let err = transcg::TransCg::open(dir.path(), Split::Test)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("test_samples says 9"), "{err}");
}

#[test]
fn airsim_splits_70_20_10_and_reads_pfm_depth() {
    let dir = TempDir::new("airsim");
    let samples: Vec<Sample> = (0..20).map(|i| sample(i, 5, 7, 2.0, 60.0, 0.125)).collect();
    airsim::write_samples(dir.path(), "nbh", &samples).unwrap();
    let opts = airsim::AirSimOptions::default();
    let sizes: Vec<usize> = [Split::Train, Split::Val, Split::Test]
        .iter()
        .map(|&s| airsim::AirSim::open(dir.path(), s, opts).unwrap().len())
        .collect();
    assert_eq!(sizes, vec![14, 4, 2]);
    let parts = random_split(20, &[0.7, 0.2, 0.1], opts.seed);
    let test = airsim::AirSim::open(dir.path(), Split::Test, opts).unwrap();
    let s = test.get(0).unwrap();
    assert_close("depth", &s.depth, &samples[parts[2][0]].depth, 0.0);
    assert_close("mask", &s.mask, &samples[parts[2][0]].mask, 0.0);
}

#[test]
fn random_split_is_a_seeded_partition() {
    let p = random_split(103, &[0.7, 0.2, 0.1], 3);
    let mut all: Vec<usize> = p.concat();
    all.sort();
    assert_eq!(all, (0..103).collect::<Vec<_>>());
    assert_eq!(p.iter().map(Vec::len).collect::<Vec<_>>(), vec![72, 21, 10]);
    assert_eq!(p, random_split(103, &[0.7, 0.2, 0.1], 3));
    assert_ne!(p, random_split(103, &[0.7, 0.2, 0.1], 4));
}

#[test]
fn bad_files_are_named_and_can_be_skipped() {
    let dir = TempDir::new("bad");
    let samples: Vec<Sample> = (0..10).map(|i| sample(i, 4, 6, 2.0, 30.0, 0.5)).collect();
    airsim::write_samples(dir.path(), "x", &samples).unwrap();
    let opts = airsim::AirSimOptions {
        seed: 1,
        ..Default::default()
    };
    let all = Arc::new(airsim::AirSim::open(dir.path(), Split::Train, opts).unwrap());
    // Truncate one image and give another a depth map of the wrong size.
    let victim = all.describe(2);
    let bytes = std::fs::read(dir.path().join(&victim)).unwrap();
    std::fs::write(dir.path().join(&victim), &bytes[..bytes.len() / 2]).unwrap();
    let other = all.describe(4);
    let depth_of_other = dir
        .path()
        .join("depth")
        .join(Path::new(&other).with_extension("pfm").file_name().unwrap());
    fathom_data::io::write_pfm(
        &depth_of_other,
        &Tensor::zeros(&[1, 3, 3]),
        fathom_data::io::Endian::Little,
    )
    .unwrap();

    let report = scan(all.as_ref(), &|_, _| {});
    assert_eq!(report.ok, all.len() - 2);
    assert_eq!(
        report.bad.iter().map(|b| b.index).collect::<Vec<_>>(),
        vec![2, 4]
    );
    assert!(
        report.bad[0].error.contains(&victim),
        "{}",
        report.bad[0].error
    );
    assert!(
        report.bad[1].error.contains("does not match"),
        "{}",
        report.bad[1].error
    );

    let mut cfg = LoaderConfig::eval(3);
    let strict = Loader::new(all.clone(), cfg.clone()).unwrap();
    let results: Vec<_> = strict.epoch(0).collect();
    assert!(
        results.last().unwrap().is_err(),
        "the epoch ends with the error"
    );
    cfg.skip_bad = true;
    let lenient = Loader::new(all.clone(), cfg).unwrap();
    let mut epoch = lenient.epoch(0);
    let seen: usize = epoch.by_ref().map(|b| b.unwrap().len()).sum();
    assert_eq!(seen, all.len() - 2);
    assert_eq!(epoch.skipped().len(), 2);
}

/// The corruption cases that used to pass without a word: a deleted AirSim RGB image and a
/// KITTI calibration that is empty, random bytes or deleted. Each is an error naming the file,
/// and with `skip_bad` a note naming it.
#[test]
fn dropped_or_ignored_files_are_errors_or_notes_never_silent() {
    // AirSim: the depth map whose RGB image was deleted.
    let dir = TempDir::new("airsim-orphan");
    let samples: Vec<Sample> = (0..6).map(|i| sample(i, 4, 6, 2.0, 30.0, 0.5)).collect();
    airsim::write_samples(dir.path(), "x", &samples).unwrap();
    let rgb_dir = dir.path().join("rgb");
    let mut rgbs: Vec<_> = std::fs::read_dir(&rgb_dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    rgbs.sort();
    std::fs::remove_file(&rgbs[3]).unwrap();
    let stem = rgbs[3].file_stem().unwrap().to_string_lossy().into_owned();
    let err = airsim::AirSim::open(dir.path(), Split::Train, airsim::AirSimOptions::default())
        .err()
        .expect("an orphan depth map must not pass silently")
        .to_string();
    assert!(
        err.contains(&stem) && err.contains("no RGB image") && err.contains("skip_bad"),
        "{err}"
    );
    let opts = airsim::AirSimOptions {
        skip_bad: true,
        ..Default::default()
    };
    let sizes: usize = [Split::Train, Split::Val, Split::Test]
        .iter()
        .map(|&s| airsim::AirSim::open(dir.path(), s, opts).unwrap().len())
        .sum();
    assert_eq!(sizes, 5);
    let notes = airsim::AirSim::open(dir.path(), Split::Train, opts)
        .unwrap()
        .notes();
    assert_eq!(notes.len(), 1);
    assert!(notes[0].contains(&stem), "{notes:?}");

    // KITTI: empty, random bytes, deleted calibration.
    let dir = TempDir::new("kitti-calib");
    let paths = kitti::KittiPaths::under(dir.path());
    let frames: Vec<Sample> = (0..12)
        .map(|i| with_sparse(sample(i, 5, 9, 1.0, 70.0, 1.0 / 256.0), 5))
        .collect();
    kitti::write_drive(
        &paths,
        Split::Train,
        "2011_09_26_drive_0001_sync",
        &frames,
        5,
    )
    .unwrap();
    let calib = paths.raw.join("2011_09_26/calib_cam_to_cam.txt");
    let random: Vec<u8> = (0..200u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    for (what, bytes) in [
        ("empty", Some(vec![])),
        ("random bytes", Some(random)),
        ("deleted", None),
    ] {
        match &bytes {
            Some(b) => std::fs::write(&calib, b).unwrap(),
            None => {
                let _ = std::fs::remove_file(&calib);
            }
        }
        let err = kitti::KittiDepth::open(paths.clone(), Split::Train, kitti::Cameras::Left)
            .err()
            .unwrap_or_else(|| panic!("{what} calibration must not pass silently"))
            .to_string();
        assert!(
            err.contains("calib_cam_to_cam.txt") && err.contains("skip_bad"),
            "{what}: {err}"
        );
        let ds =
            kitti::KittiDepth::open_with(paths.clone(), Split::Train, kitti::Cameras::Left, true)
                .unwrap();
        assert_eq!(ds.len(), 2);
        assert!(ds.get(0).unwrap().intrinsics.is_none());
        let notes = ds.notes();
        assert!(
            notes.len() == 1
                && notes[0].contains("calib_cam_to_cam.txt")
                && notes[0].contains("no intrinsics"),
            "{what}: {notes:?}"
        );
    }
}
