//! NYU Depth v2 fast-depth `.h5` files (only with `--features hdf5`, which links libhdf5).

use fathom_data::datasets::nyu_h5::{write_nyu_h5, NyuH5};
use fathom_data::tensor::Tensor;
use fathom_data::{Dataset, Sample, Split};

#[test]
fn h5_round_trip_and_holdout() {
    let dir = std::env::temp_dir().join(format!("fathom-h5-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (h, w) = (5, 7);
    let rgb: Vec<f32> = (0..3 * h * w).map(|i| (i % 256) as f32 / 255.0).collect();
    let depth: Vec<f32> = (0..h * w)
        .map(|i| {
            if i % 4 == 0 {
                0.0
            } else {
                0.5 + i as f32 * 0.1
            }
        })
        .collect();
    let mask: Vec<f32> = depth
        .iter()
        .map(|&d| if d > 0.0 { 1.0 } else { 0.0 })
        .collect();
    let s = Sample::new(
        "x",
        Tensor::from_vec(rgb, &[3, h, w]).unwrap(),
        Tensor::from_vec(depth, &[1, h, w]).unwrap(),
        Tensor::from_vec(mask, &[1, h, w]).unwrap(),
    );
    for name in ["00001.h5", "00002.h5", "00201.h5", "00300.h5"] {
        write_nyu_h5(&dir.join("train/kitchen_0001").join(name), &s).unwrap();
    }
    write_nyu_h5(&dir.join("val/official/00001.h5"), &s).unwrap();
    let train = NyuH5::open(&dir, Split::Train).unwrap();
    assert_eq!(train.len(), 2, "00001 and 00201 are fast-depth's holdout");
    let val = NyuH5::open(&dir, Split::Val).unwrap();
    assert_eq!(val.len(), 1);
    let back = train.get(0).unwrap();
    assert_eq!(back.depth.data(), s.depth.data());
    assert_eq!(back.mask.data(), s.mask.data());
    for (a, b) in back.rgb.data().iter().zip(s.rgb.data()) {
        assert!((a - b).abs() < 0.5 / 255.0);
    }
    std::fs::write(dir.join("train/kitchen_0001/00002.h5"), b"not hdf5").unwrap();
    let err = train.get(0).err().unwrap().to_string();
    assert!(
        err.contains("00002.h5") && err.contains("cannot open"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
