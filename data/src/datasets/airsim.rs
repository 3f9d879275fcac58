//! AirSim captures (the UAV paper's neighbourhood flights): scene images with planar depth.
//!
//! Layout: `rgb/<name>.png` with `depth/<name>.pfm` (float metres, AirSim's `DepthPlanar`) or
//! `depth/<name>.png` (uint16, `value · depth_png_scale` metres). Depth that is not finite, ≤ 0, or
//! beyond `max_depth` (AirSim's sky is a huge value) is invalid. The paper shuffles its 1,963 pairs
//! and splits them 70 % train / 20 % validation / 10 % test; here that split is seeded.

use std::path::{Path, PathBuf};

use fathom_tensor::{Error, Result};

use super::{check_same_size, create_dir, list_files, random_split, relative_name};
use crate::dataset::{Dataset, Split};
use crate::io::{read_depth_png, read_pfm, read_rgb_png, write_pfm, write_rgb_png, Endian};
use crate::sample::Sample;

/// How to read an AirSim folder.
#[derive(Clone, Copy, Debug)]
pub struct AirSimOptions {
    /// Metres per unit of a 16-bit depth PNG (default 1/1000: millimetres).
    pub depth_png_scale: f32,
    /// Depth beyond this is invalid (default 1000 m).
    pub max_depth: f32,
    /// Seed of the 70/20/10 split.
    pub seed: u64,
    /// Drop a depth map without its RGB image (listed in [`Dataset::notes`]) instead of failing.
    pub skip_bad: bool,
}

impl Default for AirSimOptions {
    fn default() -> Self {
        AirSimOptions {
            depth_png_scale: 1e-3,
            max_depth: 1000.0,
            seed: 0,
            skip_bad: false,
        }
    }
}

/// An AirSim capture folder.
pub struct AirSim {
    root: PathBuf,
    pairs: Vec<(PathBuf, PathBuf)>,
    options: AirSimOptions,
    notes: Vec<String>,
}

impl AirSim {
    /// Pairs every `rgb/<name>.png` with its depth and keeps the split's part.
    pub fn open(root: impl AsRef<Path>, split: Split, options: AirSimOptions) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        let mut all = Vec::new();
        for rgb in list_files(&root.join("rgb"), "AirSim scene images", |n| {
            n.ends_with(".png")
        })? {
            let stem = rgb
                .file_stem()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned();
            let pfm = root.join("depth").join(format!("{stem}.pfm"));
            let png = root.join("depth").join(format!("{stem}.png"));
            let depth = if pfm.is_file() {
                pfm
            } else if png.is_file() {
                png
            } else {
                return Err(Error::invalid(
                    "AirSim::open",
                    format!(
                        "{}: no depth at {} or {}",
                        rgb.display(),
                        pfm.display(),
                        png.display()
                    ),
                ));
            };
            all.push((rgb, depth));
        }
        // A depth map whose RGB image is missing (deleted, renamed) would be dropped without a
        // word by pairing from rgb/ alone.
        let mut notes = Vec::new();
        for depth in list_files(&root.join("depth"), "AirSim depth maps", |n| {
            n.ends_with(".pfm") || n.ends_with(".png")
        })? {
            let stem = depth
                .file_stem()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned();
            let rgb = root.join("rgb").join(format!("{stem}.png"));
            if !rgb.is_file() {
                let msg = format!(
                    "{}: no RGB image at {}; the pair is dropped",
                    depth.display(),
                    rgb.display()
                );
                if !options.skip_bad {
                    return Err(Error::invalid(
                        "AirSim::open",
                        format!("{msg} (set data.skip_bad = true to go on without it)"),
                    ));
                }
                notes.push(msg);
            }
        }
        if all.is_empty() {
            return Err(Error::invalid(
                "AirSim::open",
                format!("{}: no images in rgb/", root.display()),
            ));
        }
        let parts = random_split(all.len(), &[0.7, 0.2, 0.1], options.seed);
        let part = match split {
            Split::Train => &parts[0],
            Split::Val => &parts[1],
            Split::Test => &parts[2],
        };
        let pairs = part.iter().map(|&i| all[i].clone()).collect();
        Ok(AirSim {
            root,
            pairs,
            options,
            notes,
        })
    }
}

impl Dataset for AirSim {
    fn len(&self) -> usize {
        self.pairs.len()
    }

    fn get(&self, index: usize) -> Result<Sample> {
        let (rgb_path, depth_path) = &self.pairs[index];
        let rgb = read_rgb_png(rgb_path)?;
        let depth = if depth_path.extension().is_some_and(|e| e == "pfm") {
            let (d, _) = read_pfm(depth_path)?;
            if d.shape()[0] != 1 {
                return Err(Error::invalid(
                    "AirSim::get",
                    format!(
                        "{}: expected a 1-channel PFM, found {:?}",
                        depth_path.display(),
                        d.shape()
                    ),
                ));
            }
            d
        } else {
            read_depth_png(depth_path, self.options.depth_png_scale)?.0
        };
        check_same_size(rgb_path, &rgb, depth_path, &depth)?;
        let cap = self.options.max_depth;
        let mask = depth.map(|d| {
            if d.is_finite() && d > 0.0 && d <= cap {
                1.0
            } else {
                0.0
            }
        });
        let depth = depth
            .map(|d| if d.is_finite() { d } else { 0.0 })
            .mul(&mask)?;
        Ok(Sample::new(self.describe(index), rgb, depth, mask))
    }

    fn describe(&self, index: usize) -> String {
        relative_name(&self.root, &self.pairs[index].0)
    }
    fn notes(&self) -> Vec<String> {
        self.notes.clone()
    }
}

/// Writes samples as `rgb/<prefix>_<i>.png` and `depth/<prefix>_<i>.pfm` (little-endian float
/// metres, invalid = 0) under `root`.
pub fn write_samples(root: &Path, prefix: &str, samples: &[Sample]) -> Result<()> {
    create_dir(&root.join("rgb"))?;
    create_dir(&root.join("depth"))?;
    for (i, s) in samples.iter().enumerate() {
        write_rgb_png(
            root.join("rgb").join(format!("{prefix}_{i:05}.png")),
            &s.rgb,
        )?;
        write_pfm(
            root.join("depth").join(format!("{prefix}_{i:05}.pfm")),
            &s.depth.mul(&s.mask)?,
            Endian::Little,
        )?;
    }
    Ok(())
}
