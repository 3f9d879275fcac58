//! NYU Depth v2 in the fast-depth / sparse-to-dense HDF5 layout (feature `hdf5`, links libhdf5).
//!
//! `<root>/{train,val}/<scene>/<n>.h5`, each file with datasets `rgb` (uint8, 3×H×W, 480×640 in
//! the release) and `depth` (float, H×W, metres; 0 = invalid). `Val` and `Test` read `val/`.
//! Following fast-depth's `nyu.py`, the training list leaves out `00001.h5` and `00201.h5`.

use std::path::{Path, PathBuf};

use fathom_tensor::{Error, Result, Tensor};

use super::{create_dir, list_dirs, list_files, relative_name};
use crate::dataset::{Dataset, Split};
use crate::sample::Sample;

/// Training files fast-depth holds out.
const HOLDOUT: [&str; 2] = ["00001.h5", "00201.h5"];

/// NYU Depth v2 `.h5` files.
pub struct NyuH5 {
    root: PathBuf,
    files: Vec<PathBuf>,
}

fn h5_err(path: &Path, what: &str, e: impl std::fmt::Display) -> Error {
    Error::invalid("NyuH5", format!("{}: {what}: {e}", path.display()))
}

impl NyuH5 {
    /// Lists `<root>/train` or `<root>/val`, every scene folder.
    pub fn open(root: impl AsRef<Path>, split: Split) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        let dir = root.join(if split == Split::Train {
            "train"
        } else {
            "val"
        });
        let mut files = Vec::new();
        for scene in list_dirs(&dir, "NYU h5 scenes", |_| true)? {
            files.extend(list_files(&scene, "NYU h5 files", |n| {
                n.ends_with(".h5") && !(split == Split::Train && HOLDOUT.contains(&n))
            })?);
        }
        if files.is_empty() {
            return Err(Error::invalid(
                "NyuH5::open",
                format!("{}: no <scene>/*.h5 files", dir.display()),
            ));
        }
        Ok(NyuH5 { root, files })
    }
}

/// Reads one fast-depth `.h5` file into a sample.
pub fn read_nyu_h5(path: &Path, name: String) -> Result<Sample> {
    let file = hdf5::File::open(path).map_err(|e| h5_err(path, "cannot open HDF5 file", e))?;
    let rgb_ds = file
        .dataset("rgb")
        .map_err(|e| h5_err(path, "no dataset 'rgb'", e))?;
    let depth_ds = file
        .dataset("depth")
        .map_err(|e| h5_err(path, "no dataset 'depth'", e))?;
    let (rs, ds) = (rgb_ds.shape(), depth_ds.shape());
    if rs.len() != 3 || rs[0] != 3 || ds.len() != 2 || ds[..] != rs[1..] {
        return Err(Error::invalid(
            "NyuH5",
            format!(
                "{}: 'rgb' is {rs:?} and 'depth' is {ds:?}; expected [3, H, W] and [H, W]",
                path.display()
            ),
        ));
    }
    let rgb: Vec<u8> = rgb_ds
        .read_raw()
        .map_err(|e| h5_err(path, "cannot read 'rgb'", e))?;
    let depth: Vec<f32> = depth_ds
        .read_raw()
        .map_err(|e| h5_err(path, "cannot read 'depth'", e))?;
    let (h, w) = (rs[1], rs[2]);
    let rgb = Tensor::from_vec(rgb.iter().map(|&v| v as f32 / 255.0).collect(), &[3, h, w])?;
    let mask: Vec<f32> = depth
        .iter()
        .map(|&d| if d.is_finite() && d > 0.0 { 1.0 } else { 0.0 })
        .collect();
    let depth: Vec<f32> = depth.iter().zip(&mask).map(|(&d, &m)| d * m).collect();
    let mut s = Sample::new(
        name,
        rgb,
        Tensor::from_vec(depth, &[1, h, w])?,
        Tensor::from_vec(mask, &[1, h, w])?,
    );
    s.intrinsics = Some(super::nyu::nyu_intrinsics(h, w));
    Ok(s)
}

/// Writes a sample as a fast-depth `.h5` file (`rgb` uint8 3×H×W, `depth` float32 H×W).
pub fn write_nyu_h5(path: &Path, s: &Sample) -> Result<()> {
    if let Some(dir) = path.parent() {
        create_dir(dir)?;
    }
    let (h, w) = s.hw();
    let file = hdf5::File::create(path).map_err(|e| h5_err(path, "cannot create HDF5 file", e))?;
    let rgb: Vec<u8> = s
        .rgb
        .data()
        .iter()
        .map(|&v| (v * 255.0).round().clamp(0.0, 255.0) as u8)
        .collect();
    let depth: Vec<f32> = s.depth.mul(&s.mask)?.data().to_vec();
    file.new_dataset::<u8>()
        .shape([3, h, w])
        .create("rgb")
        .and_then(|d| d.write_raw(&rgb))
        .map_err(|e| h5_err(path, "cannot write 'rgb'", e))?;
    file.new_dataset::<f32>()
        .shape([h, w])
        .create("depth")
        .and_then(|d| d.write_raw(&depth))
        .map_err(|e| h5_err(path, "cannot write 'depth'", e))?;
    Ok(())
}

impl Dataset for NyuH5 {
    fn len(&self) -> usize {
        self.files.len()
    }

    fn get(&self, index: usize) -> Result<Sample> {
        read_nyu_h5(&self.files[index], self.describe(index))
    }

    fn describe(&self, index: usize) -> String {
        relative_name(&self.root, &self.files[index])
    }
}
