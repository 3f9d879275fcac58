//! `fathom synth`: synthetic scenes written in the real dataset layout of their kind, so training
//! on the embedded default data goes through the same loaders as a real download.
//!
//! | kind | layout | splits written |
//! |---|---|---|
//! | indoor | NYU DenseDepth CSV + PNG | `nyu2_train.csv` / `nyu2_test.csv` |
//! | driving | KITTI raw + annotated | `depth/train`, `depth/val`, drives of 20 annotated frames (+5 unannotated at each end) |
//! | aerial | AirSim `rgb/` + `depth/*.pfm` | the loader's seeded 70/20/10 |
//! | underwater | FLSea sequence + UwDepth feature CSVs | `dataset_with_matched_features.csv` / `test_with_matched_features.csv` |
//! | transparent | TransCG | `metadata.json` train / test scenes of 10 perspectives |
//!
//! Samples are numbered so the training and validation parts never share a scene: training uses
//! indices `0..n_train`, validation `1_000_000..`.

use std::path::Path;
use std::sync::Arc;

use fathom_tensor::{Error, Result};
use rayon::prelude::*;

use crate::dataset::{Dataset, Split};
use crate::datasets::{airsim, flsea, kitti, nyu, transcg};
use crate::sample::Sample;
use crate::synth::{render, SceneKind};

/// First index of validation samples.
pub const VAL_OFFSET: u64 = 1_000_000;
/// Frames per synthetic KITTI drive with ground truth.
const DRIVE_FRAMES: usize = 20;
/// Unannotated frames at each end of a drive (as KITTI has).
const DRIVE_BOUNDARY: usize = 5;
/// Perspectives per synthetic TransCG scene.
const SCENE_VIEWS: usize = 10;

/// What to generate.
#[derive(Clone, Copy, Debug)]
pub struct SynthSpec {
    /// Scene family.
    pub kind: SceneKind,
    /// Training samples.
    pub train: usize,
    /// Validation samples.
    pub val: usize,
    /// Generator seed.
    pub seed: u64,
    /// Image height.
    pub height: usize,
    /// Image width.
    pub width: usize,
}

fn render_range(spec: &SynthSpec, first: u64, n: usize) -> Vec<Sample> {
    (0..n as u64)
        .into_par_iter()
        .map(|i| render(spec.kind, spec.seed, first + i, spec.height, spec.width))
        .collect()
}

/// Renders and writes `spec` under `out` in its kind's layout; `progress(done, total)` is called
/// as parts are written. Returns the number of samples written (with KITTI's unannotated
/// boundary frames not counted).
pub fn write_synthetic(
    out: &Path,
    spec: &SynthSpec,
    progress: &dyn Fn(usize, usize),
) -> Result<usize> {
    if spec.train == 0 || spec.height < 8 || spec.width < 8 {
        return Err(Error::invalid(
            "synth",
            format!(
                "need at least 1 training sample of at least 8×8 pixels, got {} of {}×{}",
                spec.train, spec.height, spec.width
            ),
        ));
    }
    std::fs::create_dir_all(out).map_err(|e| {
        Error::invalid(
            "synth",
            format!("{}: cannot create folder: {e}", out.display()),
        )
    })?;
    let total = spec.train + spec.val;
    match spec.kind {
        SceneKind::Indoor => {
            let train = render_range(spec, 0, spec.train);
            nyu::write_split(out, Split::Train, "synthetic_room", &train)?;
            progress(spec.train, total);
            let val = render_range(spec, VAL_OFFSET, spec.val);
            if !val.is_empty() {
                nyu::write_split(out, Split::Test, "synthetic", &val)?;
            }
        }
        SceneKind::Aerial => {
            let all: Vec<Sample> = render_range(spec, 0, total);
            airsim::write_samples(out, "neighbourhood", &all)?;
        }
        SceneKind::Underwater => {
            let mut all = render_range(spec, 0, spec.train);
            all.extend(render_range(spec, VAL_OFFSET, spec.val));
            let train: Vec<bool> = (0..all.len()).map(|i| i < spec.train).collect();
            flsea::write_sequence(&out.join("synthetic/seabed"), &all, &train)?;
        }
        SceneKind::Driving => {
            let paths = kitti::KittiPaths::under(out);
            let mut done = 0;
            for (split, n, first) in [
                (Split::Train, spec.train, 0u64),
                (Split::Val, spec.val, VAL_OFFSET),
            ] {
                let drives = n.div_ceil(DRIVE_FRAMES);
                for d in 0..drives {
                    let annotated = DRIVE_FRAMES.min(n - d * DRIVE_FRAMES);
                    let frames = render_range(
                        spec,
                        first + (d * (DRIVE_FRAMES + 2 * DRIVE_BOUNDARY)) as u64,
                        annotated + 2 * DRIVE_BOUNDARY,
                    );
                    let id = if split == Split::Train {
                        d + 1
                    } else {
                        5000 + d
                    };
                    kitti::write_drive(
                        &paths,
                        split,
                        &format!("2011_09_26_drive_{id:04}_sync"),
                        &frames,
                        DRIVE_BOUNDARY,
                    )?;
                    done += annotated;
                    progress(done, total);
                }
            }
        }
        SceneKind::Transparent => {
            let mut scenes_data = vec![];
            for (split, n, first) in [
                (Split::Train, spec.train, 0u64),
                (Split::Test, spec.val, VAL_OFFSET),
            ] {
                for s in 0..n.div_ceil(SCENE_VIEWS) {
                    let views = SCENE_VIEWS.min(n - s * SCENE_VIEWS);
                    let samples = render_range(spec, first + (s * SCENE_VIEWS) as u64, views);
                    scenes_data.push((split, samples));
                }
            }
            let scenes: Vec<transcg::SceneToWrite> = scenes_data
                .iter()
                .enumerate()
                .map(|(i, (split, samples))| transcg::SceneToWrite {
                    id: i as u32 + 1,
                    split: *split,
                    kind: if i % 3 == 0 { "isolated" } else { "cluttered" },
                    perspectives: samples,
                })
                .collect();
            transcg::write_dataset(out, &scenes)?;
        }
    }
    progress(total, total);
    Ok(total)
}

/// Opens a folder written by [`write_synthetic`] for `kind` with the kind's real loader.
pub fn open_layout(
    kind: SceneKind,
    root: &Path,
    split: Split,
    seed: u64,
) -> Result<Arc<dyn Dataset>> {
    Ok(match kind {
        SceneKind::Indoor => Arc::new(nyu::NyuCsv::open(root, split)?),
        SceneKind::Driving => Arc::new(kitti::KittiDepth::open(
            kitti::KittiPaths::under(root),
            split,
            kitti::Cameras::Left,
        )?),
        SceneKind::Aerial => Arc::new(airsim::AirSim::open(
            root,
            split,
            airsim::AirSimOptions {
                seed,
                ..Default::default()
            },
        )?),
        SceneKind::Underwater => Arc::new(flsea::Flsea::open(root, split, seed)?),
        SceneKind::Transparent => Arc::new(transcg::TransCg::open(root, split)?),
    })
}
