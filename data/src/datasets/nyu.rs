//! NYU Depth v2 in the DenseDepth layout (the `nyu_data.zip` GuideDepth trains on).
//!
//! `<root>/data/nyu2_train.csv` and `<root>/data/nyu2_test.csv` list one sample per line as
//! `rgb_path,depth_path`, relative to `<root>`. Training RGB is JPEG (PNG accepted) and training
//! depth an **8-bit** PNG holding `d / 10 m · 255`; test depth is a **16-bit** PNG in millimetres.
//! The unit is chosen from the PNG's bit depth, so either kind of file may appear in either list.
//! The test list serves as validation (as GuideDepth does).

use std::path::{Path, PathBuf};

use fathom_tensor::{Error, Result, Tensor};

use super::{check_same_size, create_dir, relative_name};
use crate::dataset::{Dataset, Split};
use crate::io::{read_gray_png, read_rgb, write_depth_png, write_gray8_png, write_rgb_png};
use crate::sample::{Intrinsics, Sample};

/// NYU's maximum depth, the full scale of the 8-bit training depth (metres).
pub const NYU_MAX_DEPTH: f32 = 10.0;

/// NYU Depth v2 Kinect intrinsics at 480×640 (the values of the NYU toolbox).
pub const NYU_INTRINSICS: Intrinsics = Intrinsics {
    fx: 518.857_9,
    fy: 519.469_6,
    cx: 325.582_4,
    cy: 253.736_2,
};

/// NYU's intrinsics rescaled from 480×640 to an `h × w` image.
pub fn nyu_intrinsics(h: usize, w: usize) -> Intrinsics {
    NYU_INTRINSICS.scaled(w as f64 / 640.0, h as f64 / 480.0)
}

/// The split list file of `split` under `root`.
fn list_path(root: &Path, split: Split) -> PathBuf {
    root.join("data").join(match split {
        Split::Train => "nyu2_train.csv",
        Split::Val | Split::Test => "nyu2_test.csv",
    })
}

/// NYU Depth v2 from the DenseDepth CSV + PNG layout.
pub struct NyuCsv {
    root: PathBuf,
    pairs: Vec<(PathBuf, PathBuf)>,
}

impl NyuCsv {
    /// Reads the split's list. A missing list, a line without two fields or a listed file that does
    /// not exist is an error naming the list and line.
    pub fn open(root: impl AsRef<Path>, split: Split) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        let list = list_path(&root, split);
        let text = std::fs::read_to_string(&list).map_err(|e| {
            Error::invalid(
                "NyuCsv::open",
                format!("{}: cannot read the NYU split list: {e}", list.display()),
            )
        })?;
        let mut pairs = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() {
                continue;
            }
            let mut fields = line.split(',').map(str::trim);
            let (Some(rgb), Some(depth)) = (fields.next(), fields.next()) else {
                return Err(Error::invalid(
                    "NyuCsv::open",
                    format!(
                        "{}:{}: expected `rgb_path,depth_path`",
                        list.display(),
                        n + 1
                    ),
                ));
            };
            let (rgb, depth) = (root.join(rgb), root.join(depth));
            for p in [&rgb, &depth] {
                if !p.is_file() {
                    return Err(Error::invalid(
                        "NyuCsv::open",
                        format!(
                            "{}:{}: listed file {} does not exist",
                            list.display(),
                            n + 1,
                            p.display()
                        ),
                    ));
                }
            }
            pairs.push((rgb, depth));
        }
        if pairs.is_empty() {
            return Err(Error::invalid(
                "NyuCsv::open",
                format!("{}: the split list is empty", list.display()),
            ));
        }
        Ok(NyuCsv { root, pairs })
    }
}

/// Reads a DenseDepth depth PNG: 8-bit → `v / 255 · 10` m, 16-bit → `v / 1000` m; 0 = invalid.
pub fn read_nyu_depth_png(path: &Path) -> Result<(Tensor<f32>, Tensor<f32>)> {
    let (raw, bits) = read_gray_png(path)?;
    let scale = if bits == 8 {
        NYU_MAX_DEPTH / 255.0
    } else {
        1e-3
    };
    let depth = raw.map(|v| v * scale);
    let mask = raw.map(|v| if v > 0.0 { 1.0 } else { 0.0 });
    Ok((depth, mask))
}

impl Dataset for NyuCsv {
    fn len(&self) -> usize {
        self.pairs.len()
    }

    fn get(&self, index: usize) -> Result<Sample> {
        let (rgb_path, depth_path) = &self.pairs[index];
        let rgb = read_rgb(rgb_path)?;
        let (depth, mask) = read_nyu_depth_png(depth_path)?;
        check_same_size(rgb_path, &rgb, depth_path, &depth)?;
        let (h, w) = (rgb.shape()[1], rgb.shape()[2]);
        let mut s = Sample::new(self.describe(index), rgb, depth, mask);
        s.intrinsics = Some(nyu_intrinsics(h, w));
        Ok(s)
    }

    fn describe(&self, index: usize) -> String {
        relative_name(&self.root, &self.pairs[index].0)
    }
}

/// Writes samples in the DenseDepth layout under `root` and appends them to the split's list:
/// training samples as `data/nyu2_train/<scene>/<i>.png` + 8-bit depth, test samples as
/// `data/nyu2_test/<i>_colors.png` + 16-bit millimetre depth, as the real zip has them (training
/// RGB is PNG here rather than JPEG). Depth beyond 10 m is clipped in 8-bit files.
pub fn write_split(root: &Path, split: Split, scene: &str, samples: &[Sample]) -> Result<()> {
    let list = list_path(root, split);
    create_dir(list.parent().unwrap_or(root))?;
    let mut lines = String::new();
    for (i, s) in samples.iter().enumerate() {
        let (rgb_rel, depth_rel) = match split {
            Split::Train => (
                format!("data/nyu2_train/{scene}/{i}.png"),
                format!("data/nyu2_train/{scene}/{i}_depth.png"),
            ),
            Split::Val | Split::Test => (
                format!("data/nyu2_test/{scene}_{i:05}_colors.png"),
                format!("data/nyu2_test/{scene}_{i:05}_depth.png"),
            ),
        };
        let (rgb_path, depth_path) = (root.join(&rgb_rel), root.join(&depth_rel));
        create_dir(rgb_path.parent().unwrap_or(root))?;
        write_rgb_png(&rgb_path, &s.rgb)?;
        let depth = s.depth.mul(&s.mask)?;
        match split {
            Split::Train => {
                // 0 stays "invalid"; a valid depth never rounds to 0.
                let q = depth.map(|d| {
                    if d > 0.0 {
                        (d / NYU_MAX_DEPTH * 255.0).round().clamp(1.0, 255.0)
                    } else {
                        0.0
                    }
                });
                write_gray8_png(&depth_path, &q)?
            }
            Split::Val | Split::Test => write_depth_png(&depth_path, &depth, 1e-3)?,
        }
        lines.push_str(&format!("{rgb_rel},{depth_rel}\n"));
    }
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&list)
        .map_err(|e| Error::invalid("nyu::write_split", format!("{}: {e}", list.display())))?;
    f.write_all(lines.as_bytes())
        .map_err(|e| Error::invalid("nyu::write_split", format!("{}: {e}", list.display())))
}
