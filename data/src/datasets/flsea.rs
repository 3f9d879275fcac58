//! FLSea (underwater, stereo-derived depth) with UwDepth's per-image sparse feature points.
//!
//! A sequence folder (e.g. `red_sea/pier_path`) holds
//! - `imgs/<timestamp>.tiff` — 8-bit RGB (LZW),
//! - `depth/<timestamp>_SeaErra_abs_depth.tif` — float32 metres, 0 = invalid (LZW),
//! - optionally `features/<timestamp>_features.csv` — UwDepth's points, header `row,column,depth`,
//!   in **240×320** pixel coordinates (rescaled here to the image size).
//!
//! Splits, in this order of precedence:
//! 1. UwDepth's `imgs/dataset_with_matched_features.csv` (train) and
//!    `imgs/test_with_matched_features.csv` (validation and test) when a sequence has them — lines
//!    `rgb,depth,features` relative to the sequence folder (absolute paths are accepted too);
//! 2. **by sequence** when no sequence has lists and there are at least three: seed 000 trains on
//!    10 of FLSea's 12 videos and evaluates on the other 2. The held-out sequences are the last
//!    `round(n/6)` (at least one) in sorted path order — the seed does not name its two — and
//!    they form both the validation and the test split (the paper has no separate validation
//!    set); every other sequence is training data;
//! 3. otherwise a seeded random 80/10/10 split within each sequence, as UwDepth's early split
//!    script did (the published lists do not exist, so the paper's exact test list cannot be
//!    reproduced).

use std::path::{Path, PathBuf};

use fathom_tensor::{Error, Result, Tensor};

use super::{check_same_size, create_dir, list_dirs, list_files, random_split, relative_name};
use crate::dataset::{Dataset, Split};
use crate::io::{
    read_depth_tiff, read_points_csv, read_rgb_tiff, write_depth_tiff, write_points_csv,
    write_rgb_tiff, SparsePoint,
};
use crate::sample::Sample;

/// The resolution UwDepth's feature coordinates refer to (rows, columns).
pub const FEATURE_GRID: (f32, f32) = (240.0, 320.0);

/// Train list name inside `imgs/`.
const TRAIN_LIST: &str = "dataset_with_matched_features.csv";
/// Test list name inside `imgs/`.
const TEST_LIST: &str = "test_with_matched_features.csv";

#[derive(Clone, Debug)]
struct Entry {
    rgb: PathBuf,
    depth: PathBuf,
    features: Option<PathBuf>,
}

/// FLSea sequences under one root.
pub struct Flsea {
    root: PathBuf,
    entries: Vec<Entry>,
}

/// The sequence folders under `root` (any folder, up to three levels deep, with an `imgs/`).
fn find_sequences(root: &Path) -> Result<Vec<PathBuf>> {
    let mut found = Vec::new();
    let mut frontier = vec![root.to_path_buf()];
    for _ in 0..=3 {
        let mut next = Vec::new();
        for dir in frontier {
            if dir.join("imgs").is_dir() {
                found.push(dir);
            } else if let Ok(subs) = list_dirs(&dir, "FLSea sequences", |_| true) {
                next.extend(subs);
            }
        }
        frontier = next;
    }
    found.sort();
    Ok(found)
}

/// Resolves a path from a split list: absolute, or relative to the sequence folder.
fn resolve(seq: &Path, p: &str) -> PathBuf {
    let p = Path::new(p);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        seq.join(p)
    }
}

/// Reads a sequence's split list (`rgb,depth[,features]` per line; a header line starting with
/// `rgb` is skipped).
fn read_list(seq: &Path, list: &Path) -> Result<Vec<Entry>> {
    let text = std::fs::read_to_string(list).map_err(|e| {
        Error::invalid(
            "Flsea::open",
            format!("{}: cannot read split list: {e}", list.display()),
        )
    })?;
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with("rgb") {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() < 2 {
            return Err(Error::invalid(
                "Flsea::open",
                format!(
                    "{}:{}: expected `rgb,depth[,features]`",
                    list.display(),
                    n + 1
                ),
            ));
        }
        out.push(Entry {
            rgb: resolve(seq, f[0]),
            depth: resolve(seq, f[1]),
            features: f.get(2).filter(|s| !s.is_empty()).map(|s| resolve(seq, s)),
        });
    }
    Ok(out)
}

/// Pairs `imgs/<ts>.tiff` with `depth/<ts>_SeaErra_abs_depth.tif` (and features when present).
fn scan_sequence(seq: &Path) -> Result<Vec<Entry>> {
    let imgs = list_files(&seq.join("imgs"), "FLSea images", |n| {
        n.ends_with(".tiff") || n.ends_with(".tif")
    })?;
    let mut out = Vec::new();
    for rgb in imgs {
        let stem = rgb
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        let depth = seq
            .join("depth")
            .join(format!("{stem}_SeaErra_abs_depth.tif"));
        if !depth.is_file() {
            continue; // frames without depth are not samples
        }
        let features = seq.join("features").join(format!("{stem}_features.csv"));
        out.push(Entry {
            rgb,
            depth,
            features: features.is_file().then_some(features),
        });
    }
    Ok(out)
}

impl Flsea {
    /// Lists the samples of `split` over every sequence under `root`; `seed` drives the random
    /// split of sequences that have no split lists.
    pub fn open(root: impl AsRef<Path>, split: Split, seed: u64) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        let mut entries = Vec::new();
        let sequences = find_sequences(&root)?;
        if sequences.is_empty() {
            return Err(Error::invalid(
                "Flsea::open",
                format!(
                    "{}: no FLSea sequence found (a folder with imgs/ and depth/)",
                    root.display()
                ),
            ));
        }
        if let Some(held_out) = held_out_count(&sequences) {
            for (i, seq) in sequences.iter().enumerate() {
                if (split == Split::Train) != (i >= sequences.len() - held_out) {
                    entries.extend(scan_sequence(seq)?);
                }
            }
            return Self::checked(root, split, entries);
        }
        for seq in &sequences {
            if has_split_lists(seq) {
                let list = seq.join("imgs").join(if split == Split::Train {
                    TRAIN_LIST
                } else {
                    TEST_LIST
                });
                if list.is_file() {
                    entries.extend(read_list(seq, &list)?);
                }
                continue;
            }
            let all = scan_sequence(seq)?;
            let parts = random_split(all.len(), &[0.8, 0.1, 0.1], seed);
            let part = match split {
                Split::Train => &parts[0],
                Split::Val => &parts[1],
                Split::Test => &parts[2],
            };
            entries.extend(part.iter().map(|&i| all[i].clone()));
        }
        Self::checked(root, split, entries)
    }

    /// The sequences (sorted paths relative to the root) that the by-sequence split holds out for
    /// validation and testing; empty when the split is by lists or random.
    pub fn held_out(root: impl AsRef<Path>) -> Result<Vec<String>> {
        let root = root.as_ref();
        let sequences = find_sequences(root)?;
        let k = held_out_count(&sequences).unwrap_or(0);
        Ok(sequences[sequences.len() - k..]
            .iter()
            .map(|s| relative_name(root, s))
            .collect())
    }

    fn checked(root: PathBuf, split: Split, entries: Vec<Entry>) -> Result<Self> {
        for e in &entries {
            for p in [&e.rgb, &e.depth] {
                if !p.is_file() {
                    return Err(Error::invalid(
                        "Flsea::open",
                        format!("{}: listed file does not exist", p.display()),
                    ));
                }
            }
        }
        if entries.is_empty() {
            return Err(Error::invalid(
                "Flsea::open",
                format!("{}: the {split:?} split has no samples", root.display()),
            ));
        }
        Ok(Flsea { root, entries })
    }
}

/// Whether sequence folder `seq` has UwDepth's split lists.
fn has_split_lists(seq: &Path) -> bool {
    seq.join("imgs").join(TRAIN_LIST).is_file() || seq.join("imgs").join(TEST_LIST).is_file()
}

/// How many of the (sorted) `sequences` the by-sequence split holds out — 2 of 12 as seed 000,
/// `round(n/6)` in general, at least one — or `None` when the split is not by sequence (fewer
/// than three sequences, or split lists present).
fn held_out_count(sequences: &[PathBuf]) -> Option<usize> {
    let n = sequences.len();
    (n >= 3 && !sequences.iter().any(|s| has_split_lists(s)))
        .then(|| ((n as f64 / 6.0).round() as usize).clamp(1, n - 1))
}

/// Rasterises points given in the 240×320 feature grid into a `1×H×W` sparse map (nearest pixel;
/// points with depth ≤ 0 or outside the image are dropped; the nearer depth wins a shared pixel).
pub fn points_to_sparse(points: &[SparsePoint], h: usize, w: usize) -> Result<Tensor<f32>> {
    let (sy, sx) = (h as f32 / FEATURE_GRID.0, w as f32 / FEATURE_GRID.1);
    let mut map = vec![0.0f32; h * w];
    for p in points {
        if !(p.depth > 0.0 && p.depth.is_finite()) {
            continue;
        }
        let (r, c) = ((p.row * sy).round(), (p.col * sx).round());
        if r < 0.0 || c < 0.0 || r >= h as f32 || c >= w as f32 {
            continue;
        }
        let i = r as usize * w + c as usize;
        if map[i] == 0.0 || p.depth < map[i] {
            map[i] = p.depth;
        }
    }
    Tensor::from_vec(map, &[1, h, w])
}

/// The non-zero pixels of a `1×H×W` sparse map as points in the 240×320 feature grid.
pub fn sparse_to_points(sparse: &Tensor<f32>) -> Vec<SparsePoint> {
    let (h, w) = (sparse.shape()[1], sparse.shape()[2]);
    let (sy, sx) = (FEATURE_GRID.0 / h as f32, FEATURE_GRID.1 / w as f32);
    let mut out = Vec::new();
    for (i, &d) in sparse.data().iter().enumerate() {
        if d > 0.0 {
            out.push(SparsePoint {
                row: (i / w) as f32 * sy,
                col: (i % w) as f32 * sx,
                depth: d,
            });
        }
    }
    out
}

impl Dataset for Flsea {
    fn len(&self) -> usize {
        self.entries.len()
    }

    fn get(&self, index: usize) -> Result<Sample> {
        let e = &self.entries[index];
        let rgb = read_rgb_tiff(&e.rgb)?;
        let (depth, mask) = read_depth_tiff(&e.depth)?;
        check_same_size(&e.rgb, &rgb, &e.depth, &depth)?;
        let (h, w) = (rgb.shape()[1], rgb.shape()[2]);
        let mut s = Sample::new(self.describe(index), rgb, depth, mask);
        if let Some(f) = &e.features {
            s.sparse = Some(points_to_sparse(&read_points_csv(f)?, h, w)?);
        }
        Ok(s)
    }

    fn describe(&self, index: usize) -> String {
        relative_name(&self.root, &self.entries[index].rgb)
    }
}

/// Writes samples as one FLSea sequence folder `seq` (created), with feature CSVs from each
/// sample's sparse map (if any) and split lists: `train[i]` says whether sample `i` goes to the
/// train list or the test list. Timestamps are `16233000000000000 + i` (17 digits).
pub fn write_sequence(seq: &Path, samples: &[Sample], train: &[bool]) -> Result<()> {
    for d in ["imgs", "depth", "features"] {
        create_dir(&seq.join(d))?;
    }
    let (mut train_list, mut test_list) = (String::new(), String::new());
    for (i, s) in samples.iter().enumerate() {
        let ts = 16_233_000_000_000_000u64 + i as u64;
        let rgb = format!("imgs/{ts}.tiff");
        let depth = format!("depth/{ts}_SeaErra_abs_depth.tif");
        write_rgb_tiff(seq.join(&rgb), &s.rgb)?;
        write_depth_tiff(seq.join(&depth), &s.depth.mul(&s.mask)?)?;
        let mut line = format!("{rgb},{depth}");
        if let Some(sp) = &s.sparse {
            let features = format!("features/{ts}_features.csv");
            write_points_csv(seq.join(&features), &sparse_to_points(sp))?;
            line.push(',');
            line.push_str(&features);
        }
        line.push('\n');
        if train.get(i).copied().unwrap_or(true) {
            train_list.push_str(&line);
        } else {
            test_list.push_str(&line);
        }
    }
    let write = |name: &str, body: &str| {
        let p = seq.join("imgs").join(name);
        std::fs::write(&p, format!("rgb,depth,features\n{body}"))
            .map_err(|e| Error::invalid("flsea::write_sequence", format!("{}: {e}", p.display())))
    };
    write(TRAIN_LIST, &train_list)?;
    write(TEST_LIST, &test_list)
}
