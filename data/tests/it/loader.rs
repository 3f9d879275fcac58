//! Loader semantics: batch counts, per-epoch seeded order, deterministic per-sample streams,
//! exact resume mid-epoch.

use std::sync::Arc;

use fathom_data::tensor::{Result, Rng, Tensor};
use fathom_data::{Dataset, Loader, LoaderConfig, Sample};

/// A dataset whose sample `i` is a 1×2×2 image filled with `i`.
struct Counting(usize);

impl Dataset for Counting {
    fn len(&self) -> usize {
        self.0
    }
    fn get(&self, i: usize) -> Result<Sample> {
        let v = i as f32;
        Ok(Sample::new(
            format!("c{i}"),
            Tensor::full(&[3, 2, 2], v),
            Tensor::full(&[1, 2, 2], v + 1.0),
            Tensor::ones(&[1, 2, 2]),
        ))
    }
    fn describe(&self, i: usize) -> String {
        format!("c{i}")
    }
}

fn epoch_indices(loader: &Loader, epoch: u64) -> Vec<Vec<usize>> {
    loader.epoch(epoch).map(|b| b.unwrap().indices).collect()
}

#[test]
fn batch_counts_follow_drop_last() {
    let ds = Arc::new(Counting(10));
    let keep = Loader::new(ds.clone(), LoaderConfig::eval(4)).unwrap();
    let sizes: Vec<usize> = keep.epoch(0).map(|b| b.unwrap().len()).collect();
    assert_eq!(sizes, vec![4, 4, 2]);
    assert_eq!(keep.batches_per_epoch(), 3);
    let drop = Loader::new(
        ds,
        LoaderConfig {
            shuffle: false,
            ..LoaderConfig::train(4)
        },
    )
    .unwrap();
    let sizes: Vec<usize> = drop.epoch(0).map(|b| b.unwrap().len()).collect();
    assert_eq!(sizes, vec![4, 4]);
}

#[test]
fn batches_stack_samples_in_order() {
    let loader = Loader::new(Arc::new(Counting(5)), LoaderConfig::eval(2)).unwrap();
    let b = loader.epoch(0).next().unwrap().unwrap();
    assert_eq!(b.rgb.shape(), &[2, 3, 2, 2]);
    assert_eq!(b.depth.shape(), &[2, 1, 2, 2]);
    assert_eq!(b.rgb.data()[0], 0.0);
    assert_eq!(b.rgb.data()[12], 1.0);
    assert_eq!(b.names, vec!["c0", "c1"]);
}

#[test]
fn shuffle_is_seeded_per_epoch_and_covers_every_sample() {
    let ds = Arc::new(Counting(37));
    let a = Loader::new(
        ds.clone(),
        LoaderConfig {
            seed: 5,
            ..LoaderConfig::train(4)
        },
    )
    .unwrap();
    let b = Loader::new(
        ds.clone(),
        LoaderConfig {
            seed: 5,
            prefetch: 1,
            ..LoaderConfig::train(4)
        },
    )
    .unwrap();
    let c = Loader::new(
        ds,
        LoaderConfig {
            seed: 6,
            ..LoaderConfig::train(4)
        },
    )
    .unwrap();
    assert_eq!(epoch_indices(&a, 0), epoch_indices(&b, 0));
    assert_ne!(epoch_indices(&a, 0), epoch_indices(&a, 1));
    assert_ne!(epoch_indices(&a, 0), epoch_indices(&c, 0));
    let mut order = a.order(3);
    order.sort();
    assert_eq!(order, (0..37).collect::<Vec<_>>());
}

#[test]
fn transforms_get_a_stream_per_sample_and_resume_exactly() {
    let ds = Arc::new(Counting(12));
    let noisy = |s: Sample, rng: &mut Rng| -> Result<Sample> {
        let r = rng.uniform(0.0, 1.0) as f32;
        Ok(Sample {
            rgb: s.rgb.add_scalar(r),
            ..s
        })
    };
    let loader = Loader::new(
        ds,
        LoaderConfig {
            seed: 9,
            ..LoaderConfig::train(3)
        },
    )
    .unwrap()
    .with_transform(Arc::new(noisy));
    let full: Vec<Vec<f32>> = loader
        .epoch(2)
        .map(|b| b.unwrap().rgb.data().to_vec())
        .collect();
    let again: Vec<Vec<f32>> = loader
        .epoch(2)
        .map(|b| b.unwrap().rgb.data().to_vec())
        .collect();
    assert_eq!(full, again);
    let tail: Vec<Vec<f32>> = loader
        .epoch_from(2, 2)
        .map(|b| b.unwrap().rgb.data().to_vec())
        .collect();
    assert_eq!(tail, full[2..].to_vec());
    // `load` reproduces one sample exactly as the epoch transformed it.
    let order = loader.order(2);
    let one = loader.load(2, order[0]).unwrap();
    assert_eq!(one.rgb.data(), &full[0][..12]);
}

#[test]
fn samples_of_different_sizes_give_a_clear_error() {
    struct Mixed;
    impl Dataset for Mixed {
        fn len(&self) -> usize {
            2
        }
        fn get(&self, i: usize) -> Result<Sample> {
            let h = 2 + i;
            Ok(Sample::new(
                format!("m{i}"),
                Tensor::zeros(&[3, h, 2]),
                Tensor::zeros(&[1, h, 2]),
                Tensor::zeros(&[1, h, 2]),
            ))
        }
        fn describe(&self, i: usize) -> String {
            format!("m{i}")
        }
    }
    let loader = Loader::new(Arc::new(Mixed), LoaderConfig::eval(2)).unwrap();
    let err = loader.epoch(0).next().unwrap().err().unwrap().to_string();
    assert!(
        err.contains("m1 is 3×2") && err.contains("resize or crop"),
        "{err}"
    );
}

#[test]
fn non_finite_depth_becomes_invalid_pixels_and_is_named() {
    struct Corrupt;
    impl Dataset for Corrupt {
        fn len(&self) -> usize {
            4
        }
        fn get(&self, i: usize) -> Result<Sample> {
            let mut s = Counting(4).get(i)?;
            if i == 2 {
                s.depth = Tensor::from_vec(vec![f32::NAN, 3.0, f32::INFINITY, 3.0], &[1, 2, 2])?;
                s.sparse = Some(Tensor::from_vec(vec![0.0, f32::NAN, 1.0, 0.0], &[1, 2, 2])?);
            }
            Ok(s)
        }
        fn describe(&self, i: usize) -> String {
            format!("file{i}.tif")
        }
    }
    let loader = Loader::new(Arc::new(Corrupt), LoaderConfig::eval(4)).unwrap();
    let mut epoch = loader.epoch(0);
    let b = epoch.next().unwrap().unwrap();
    assert!(b.depth.data().iter().all(|v| v.is_finite()));
    let img2 = |t: &Tensor<f32>| t.narrow(0, 2, 1).unwrap().data().to_vec();
    assert_eq!(img2(&b.depth), vec![0.0, 3.0, 0.0, 3.0]);
    assert_eq!(img2(&b.mask), vec![0.0, 1.0, 0.0, 1.0]);
    let bad = epoch.non_finite_depth();
    assert_eq!(bad.len(), 1);
    assert_eq!(
        (bad[0].index, bad[0].name.as_str(), bad[0].pixels),
        (2, "file2.tif", 2)
    );
    // `load` repairs the same way, sparse depth included (a batch mixing samples with and
    // without sparse depth drops it).
    let s = loader.load(0, 2).unwrap();
    assert_eq!(s.mask.data(), &[0.0, 1.0, 0.0, 1.0]);
    assert_eq!(s.sparse.unwrap().data(), &[0.0, 0.0, 1.0, 0.0]);
}

#[test]
fn a_batch_from_maps_checks_their_shapes() {
    use fathom_data::Batch;
    let rgb = Tensor::<f32>::zeros(&[2, 3, 4, 5]);
    let b = Batch::from_maps(
        rgb.clone(),
        Tensor::ones(&[2, 1, 4, 5]),
        Tensor::ones(&[2, 1, 4, 5]),
    )
    .unwrap();
    assert_eq!(
        (b.len(), b.names[1].as_str(), b.indices.clone()),
        (2, "input1", vec![0, 1])
    );
    let e = Batch::from_maps(
        rgb,
        Tensor::ones(&[2, 1, 4, 6]),
        Tensor::ones(&[2, 1, 4, 5]),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("depth") && e.contains("[2, 1, 4, 6]"), "{e}");
}
