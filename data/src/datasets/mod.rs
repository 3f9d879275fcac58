//! Loaders for the on-disk layouts of the seeds' datasets, and writers of the same layouts (which
//! the synthetic generator uses, so training on synthetic data goes through the real loaders).
//!
//! | module | dataset | layout |
//! |---|---|---|
//! | [`kitti`] | KITTI depth (raw + annotated) | `<date>/<drive>_sync/image_0{2,3}/data/*.png`, `proj_depth/{groundtruth,velodyne_raw}/image_0{2,3}/*.png` |
//! | [`nyu`] | NYU Depth v2, DenseDepth zip | `data/nyu2_{train,test}.csv` listing RGB and depth PNG/JPEG |
//! | `nyu_h5` (feature `hdf5`) | NYU Depth v2, fast-depth | `{train,val}/<scene>/<n>.h5` with `rgb`, `depth` |
//! | [`flsea`] | FLSea (+ UwDepth features) | `<seq>/imgs/<ts>.tiff`, `<seq>/depth/<ts>_SeaErra_abs_depth.tif`, `<seq>/features/<ts>_features.csv` |
//! | [`transcg`] | TransCG | `metadata.json`, `scene<i>/<pid>/{rgb,depth,depth-gt,depth-gt-mask}{1,2}.png` |
//! | [`airsim`] | AirSim captures | `rgb/<name>.png`, `depth/<name>.{pfm,png}` |
//!
//! Each loader lists its samples when opened (so a missing folder fails at once, naming it) and
//! decodes a sample on [`Dataset::get`](crate::Dataset::get); every decode error names the file.

pub mod airsim;
pub mod flsea;
pub mod kitti;
pub mod nyu;
#[cfg(feature = "hdf5")]
pub mod nyu_h5;
pub mod transcg;

use std::path::{Path, PathBuf};

use fathom_tensor::{Error, Result, Rng, Tensor};

use crate::sample::Sample;

/// The entries of `dir` (not recursive, no hidden names) that are folders (`dirs`) or files and
/// whose name satisfies `keep`, sorted by name. A missing or unreadable folder is an error naming
/// it and `what` it should hold.
fn list_entries(
    dir: &Path,
    what: &str,
    dirs: bool,
    keep: impl Fn(&str) -> bool,
) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| {
        Error::invalid(
            "dataset",
            format!("{}: cannot read the folder of {what}: {e}", dir.display()),
        )
    })?;
    let mut out: Vec<PathBuf> = entries
        .flatten()
        .filter(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let path = e.path();
            !name.starts_with('.')
                && keep(&name)
                && if dirs { path.is_dir() } else { path.is_file() }
        })
        .map(|e| e.path())
        .collect();
    out.sort();
    Ok(out)
}

/// The files of `dir` whose name satisfies `keep`, sorted by name (see [`list_dirs`] for errors).
pub fn list_files(dir: &Path, what: &str, keep: impl Fn(&str) -> bool) -> Result<Vec<PathBuf>> {
    list_entries(dir, what, false, keep)
}

/// The sub-folders of `dir` whose name satisfies `keep`, sorted by name. A missing or unreadable
/// folder is an error naming it and `what` it should hold.
pub fn list_dirs(dir: &Path, what: &str, keep: impl Fn(&str) -> bool) -> Result<Vec<PathBuf>> {
    list_entries(dir, what, true, keep)
}

/// A random partition of `0..n` into consecutive parts of the given fractions (the last part takes
/// the rounding remainder), from a seeded Fisher–Yates shuffle: the UAV paper's 70/20/10 split is
/// `random_split(n, &[0.7, 0.2, 0.1], seed)`. Each part is sorted.
pub fn random_split(n: usize, fractions: &[f64], seed: u64) -> Vec<Vec<usize>> {
    let mut order: Vec<usize> = (0..n).collect();
    Rng::seed(seed).shuffle(&mut order);
    let total: f64 = fractions.iter().sum();
    let mut parts = Vec::with_capacity(fractions.len());
    let mut start = 0usize;
    let mut acc = 0.0;
    for (k, f) in fractions.iter().enumerate() {
        acc += f;
        let end = if k + 1 == fractions.len() {
            n
        } else {
            ((acc / total) * n as f64).round() as usize
        };
        let mut part = order[start..end.max(start)].to_vec();
        part.sort_unstable();
        parts.push(part);
        start = end.max(start);
    }
    parts
}

/// Checks that a decoded map has the RGB image's height and width; the error names both files.
pub fn check_same_size(
    rgb_path: &Path,
    rgb: &Tensor<f32>,
    other_path: &Path,
    other: &Tensor<f32>,
) -> Result<()> {
    let (a, b) = (rgb.shape(), other.shape());
    if a[1..] != b[1..] {
        return Err(Error::invalid(
            "dataset",
            format!(
                "{}: size {}×{} does not match the RGB image {} ({}×{})",
                other_path.display(),
                b[1],
                b[2],
                rgb_path.display(),
                a[1],
                a[2]
            ),
        ));
    }
    Ok(())
}

/// Creates `dir` and its parents, naming it in the error.
pub fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| {
        Error::invalid(
            "create_dir",
            format!("{}: cannot create folder: {e}", dir.display()),
        )
    })
}

/// Path of `p` relative to `root` as a string with `/` separators (for sample names).
pub fn relative_name(root: &Path, p: &Path) -> String {
    p.strip_prefix(root)
        .unwrap_or(p)
        .to_string_lossy()
        .replace('\\', "/")
}

/// The sample's sparse map, as an error naming the sample and `what` needs it when it is missing.
pub fn require_sparse<'a>(s: &'a Sample, what: &str) -> Result<&'a Tensor<f32>> {
    s.sparse.as_ref().ok_or_else(|| {
        Error::invalid(
            "dataset writer",
            format!("{}: {what} needs sparse depth, the sample has none", s.name),
        )
    })
}
