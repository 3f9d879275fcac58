//! Builds a run's training and validation loaders from its `[data]` section: the synthetic
//! default (generated once, in its real layout, then read by the real loader) or a dataset on
//! disk, with the augmentation pipeline and the evaluation protocol.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use fathom_data::augment::{pipelines, ColorJitter, Compose, HFlip, ImageInterp, Resize};
use fathom_data::datasets::{airsim, flsea, kitti, nyu, transcg};
use fathom_data::export::{open_layout, write_synthetic, SynthSpec};
use fathom_data::synth::SceneKind;
use fathom_data::{Dataset, Loader, LoaderConfig, Split};
use fathom_nn::metrics::{Crop, EvalOptions};
use fathom_tensor::{Error, Result};

use super::config::{DataConfig, ExperimentConfig};
use crate::train::TrainData;

/// What the data builder decided, for the model and the report.
#[derive(Clone, Debug)]
pub struct DataInfo {
    /// Evaluation protocol.
    pub eval: EvalOptions,
    /// Protocol name (`nyu`, `kitti`, …).
    pub protocol: String,
    /// Where the data was read from.
    pub root: PathBuf,
    /// Maximum depth of the data (metres), for targets that normalise by it.
    pub max_depth: f64,
    /// What opening the data dropped or ignored under `data.skip_bad` ([`Dataset::notes`]).
    pub notes: Vec<String>,
}

impl DataInfo {
    /// `model.max_depth` when it is set (> 0), else the data's maximum depth; an error unless
    /// the result is a positive number of metres.
    pub fn model_max_depth(&self, model_max_depth: f64) -> Result<f64> {
        let d = if model_max_depth > 0.0 {
            model_max_depth
        } else {
            self.max_depth
        };
        if !(d.is_finite() && d > 0.0) {
            return Err(Error::invalid(
                "model",
                format!("model.max_depth must be a positive number of metres, got {d}"),
            ));
        }
        Ok(d)
    }
}

/// Says each of the datasets' notes (what opening them dropped or ignored) and returns them.
fn collect_notes(sets: &[&Arc<dyn Dataset>], say: &dyn Fn(&str)) -> Vec<String> {
    // Splits of one folder can report the same file (AirSim lists the folder's orphans in each).
    let mut notes: Vec<String> = Vec::new();
    for n in sets.iter().flat_map(|d| d.notes()) {
        if !notes.contains(&n) {
            notes.push(n);
        }
    }
    for n in &notes {
        say(&format!("data: {n}"));
    }
    notes
}

fn data_err(msg: String) -> Error {
    Error::invalid("data", msg)
}

/// The scene kind a dataset resembles (for the protocol and default depth range).
fn kind_of(d: &DataConfig) -> Result<SceneKind> {
    let k = match d.dataset.as_str() {
        "synthetic" => d.kind.as_str(),
        "nyu" | "nyu-h5" => "indoor",
        "kitti" => "driving",
        "airsim" => "aerial",
        "flsea" => "underwater",
        "transcg" => "transparent",
        other => {
            return Err(data_err(format!(
                "unknown data.dataset {other:?}; use synthetic, nyu, nyu-h5, kitti, flsea, transcg or airsim"
            )))
        }
    };
    SceneKind::parse(k).ok_or_else(|| {
        data_err(format!(
            "unknown data.kind {k:?}; use indoor, driving, aerial, underwater or transparent"
        ))
    })
}

/// The evaluation protocol of `d`.
pub fn protocol(d: &DataConfig) -> Result<(String, EvalOptions)> {
    let name = if d.protocol == "auto" {
        match kind_of(d)? {
            SceneKind::Indoor => "nyu",
            SceneKind::Driving => "kitti",
            SceneKind::Aerial => "uav",
            SceneKind::Underwater => "flsea",
            SceneKind::Transparent => "transcg",
        }
        .to_string()
    } else {
        d.protocol.clone()
    };
    let mut o = match name.as_str() {
        "nyu" => EvalOptions::nyu(),
        "kitti" => EvalOptions::kitti(),
        "transcg" => EvalOptions::transcg(),
        "flsea" => EvalOptions {
            max_depth: 12.0,
            crop: Crop::None,
            ..EvalOptions::nyu()
        },
        "uav" => EvalOptions {
            max_depth: 200.0,
            clip_pred: false,
            crop: Crop::None,
            ..EvalOptions::kitti()
        },
        other => {
            return Err(data_err(format!(
                "unknown data.protocol {other:?}; use auto, nyu, kitti, flsea, transcg or uav"
            )))
        }
    };
    if d.max_depth > 0.0 {
        o.max_depth = d.max_depth;
    }
    o.crop = crop_of(&name, &d.crop, d.dataset == "synthetic")?;
    Ok((name, o))
}

/// The evaluation crop `data.crop` names under protocol `protocol`. `auto` is the protocol's
/// benchmark crop on real data — Garg's for `kitti`, Eigen's for `nyu`, none for the others —
/// and no crop on synthetic scenes, which have none of the sensor borders and sky the crops cut
/// away.
pub fn crop_of(protocol: &str, crop: &str, synthetic: bool) -> Result<Crop> {
    Ok(match (protocol, crop) {
        (_, "none") => Crop::None,
        (_, "auto") if synthetic => Crop::None,
        ("kitti", "auto" | "garg") => Crop::Garg,
        ("kitti", "eigen") => Crop::KittiEigen,
        ("nyu", "auto" | "eigen") => Crop::NyuEigen,
        ("nyu", "guidedepth") => Crop::GuideDepthNyu,
        (_, "auto") => Crop::None,
        (p, c) => {
            let choices = match p {
                "kitti" => "auto, garg, eigen or none",
                "nyu" => "auto, eigen, guidedepth or none",
                _ => "auto or none",
            };
            return Err(data_err(format!(
                "data.crop {c:?} is not a crop of the {p} protocol; use {choices}"
            )));
        }
    })
}

/// The evaluation protocols by name (`data.protocol`, `fathom eval --protocol`), besides `auto`.
pub const PROTOCOLS: [&str; 5] = ["nyu", "kitti", "flsea", "transcg", "uav"];

/// The evaluation crops by name (`data.crop`, `fathom eval --crop`); which apply to which
/// protocol, [`crop_of`] says.
pub const CROPS: [&str; 5] = ["auto", "garg", "eigen", "guidedepth", "none"];

/// The training augmentation named by `data.augment`, ending at the network size.
pub fn train_pipeline(d: &DataConfig) -> Result<Compose> {
    let size = Some((d.height, d.width));
    let resize = Resize::new(d.height, d.width, ImageInterp::Bilinear);
    Ok(match d.augment.as_str() {
        "none" => Compose::new().then(resize),
        "basic" => Compose::new()
            .then(resize)
            .then(HFlip::new(0.5))
            .then(ColorJitter::new(0.2, 0.2, 0.2, 0.0)),
        "fastdepth_nyu" => pipelines::fastdepth_nyu_train(size),
        "fastdepth_kitti" => pipelines::fastdepth_kitti_train(size),
        "guidedepth_nyu" => pipelines::guidedepth_train(pipelines::GuideDepthData::Nyu, size),
        "guidedepth_kitti" => pipelines::guidedepth_train(pipelines::GuideDepthData::Kitti, size),
        "uwdepth" => pipelines::uwdepth_train(size),
        "kd_student" => pipelines::kd_student_train(size),
        "unet_kitti" => pipelines::unet_kitti_train(size),
        other => {
            return Err(data_err(format!(
                "unknown data.augment {other:?}; use basic, none, fastdepth_nyu, fastdepth_kitti, guidedepth_nyu, guidedepth_kitti, uwdepth, kd_student or unet_kitti"
            )))
        }
    })
}

/// The validation transform matching the training pipeline (no randomness).
fn val_pipeline(d: &DataConfig) -> Compose {
    let size = Some((d.height, d.width));
    match d.augment.as_str() {
        "fastdepth_nyu" => pipelines::fastdepth_nyu_val(size),
        "fastdepth_kitti" => pipelines::fastdepth_kitti_val(size),
        "guidedepth_nyu" => pipelines::guidedepth_val(pipelines::GuideDepthData::Nyu, size),
        "guidedepth_kitti" => pipelines::guidedepth_val(pipelines::GuideDepthData::Kitti, size),
        "uwdepth" | "kd_student" => pipelines::uwdepth_val(size),
        "unet_kitti" => pipelines::unet_kitti_val(size),
        _ => Compose::new().then(Resize::new(d.height, d.width, ImageInterp::Bilinear)),
    }
}

/// The synthetic cache folder of `d`.
pub fn synthetic_root(d: &DataConfig) -> PathBuf {
    if !d.root.is_empty() {
        return PathBuf::from(&d.root);
    }
    let (h, w) = render_size(d);
    PathBuf::from(format!(
        "synthetic/{}-{h}x{w}-s{}-{}+{}",
        d.kind, d.seed, d.train_samples, d.val_samples
    ))
}

fn render_size(d: &DataConfig) -> (usize, usize) {
    (
        if d.render_height > 0 {
            d.render_height
        } else {
            d.height
        },
        if d.render_width > 0 {
            d.render_width
        } else {
            d.width
        },
    )
}

/// Generates the synthetic data of `d` into its cache folder unless a complete copy is there.
pub fn ensure_synthetic(d: &DataConfig, say: &dyn Fn(&str)) -> Result<PathBuf> {
    let root = synthetic_root(d);
    let kind = kind_of(d)?;
    let (h, w) = render_size(d);
    let spec = SynthSpec {
        kind,
        train: d.train_samples,
        val: d.val_samples,
        seed: d.seed,
        height: h,
        width: w,
    };
    let stamp = format!("{spec:?}");
    let marker = root.join(".fathom-synth");
    if std::fs::read_to_string(&marker).ok().as_deref() == Some(stamp.as_str()) {
        return Ok(root);
    }
    if root.exists() {
        std::fs::remove_dir_all(&root).map_err(|e| {
            data_err(format!(
                "{}: cannot clear stale synthetic data: {e}",
                root.display()
            ))
        })?;
    }
    say(&format!(
        "generating {} synthetic {} scenes ({h}×{w}) into {}",
        d.train_samples + d.val_samples,
        kind.name(),
        root.display()
    ));
    let t = std::time::Instant::now();
    write_synthetic(&root, &spec, &|_, _| {})?;
    std::fs::write(&marker, stamp).map_err(|e| data_err(format!("{}: {e}", marker.display())))?;
    say(&format!("  done in {:.1} s", t.elapsed().as_secs_f64()));
    Ok(root)
}

/// Opens one split of a dataset on disk (or of the synthetic cache).
pub fn open_split(d: &DataConfig, root: &Path, split: Split) -> Result<Arc<dyn Dataset>> {
    if !root.exists() {
        return Err(data_err(format!(
            "{}: dataset folder does not exist (set data.root, or use data.dataset = \"synthetic\")",
            root.display()
        )));
    }
    Ok(match d.dataset.as_str() {
        "synthetic" => open_layout(kind_of(d)?, root, split, d.seed)?,
        "nyu" => Arc::new(nyu::NyuCsv::open(root, split)?),
        #[cfg(feature = "hdf5")]
        "nyu-h5" => Arc::new(fathom_data::datasets::nyu_h5::NyuH5::open(root, split)?),
        #[cfg(not(feature = "hdf5"))]
        "nyu-h5" => {
            return Err(data_err(
                "data.dataset = \"nyu-h5\" needs fathom built with `--features hdf5` (and libhdf5-dev installed)".into(),
            ))
        }
        "kitti" => Arc::new(kitti::KittiDepth::open_with(kitti::KittiPaths::under(root), split, kitti::Cameras::Both, d.skip_bad)?),
        "flsea" => Arc::new(flsea::Flsea::open(root, split, d.seed)?),
        "transcg" => Arc::new(transcg::TransCg::open(root, split)?),
        "airsim" => Arc::new(airsim::AirSim::open(root, split, airsim::AirSimOptions { seed: d.seed, skip_bad: d.skip_bad, ..Default::default() })?),
        other => return Err(data_err(format!("unknown data.dataset {other:?}"))),
    })
}

/// The data root of `d` (generating synthetic data if needed).
pub fn data_root(d: &DataConfig, say: &dyn Fn(&str)) -> Result<PathBuf> {
    if d.dataset == "synthetic" {
        ensure_synthetic(d, say)
    } else if d.root.is_empty() {
        Err(data_err(format!(
            "data.root is empty: set it to the {} folder (--set data.root=PATH)",
            d.dataset
        )))
    } else {
        Ok(PathBuf::from(&d.root))
    }
}

/// The validation loader alone (for `fathom eval`).
pub fn build_val(
    cfg: &ExperimentConfig,
    split: Split,
    say: &dyn Fn(&str),
) -> Result<(Loader, DataInfo)> {
    let d = &cfg.data;
    let root = data_root(d, say)?;
    let (name, eval) = protocol(d)?;
    let val = open_split(d, &root, split)?;
    let notes = collect_notes(&[&val], say);
    let loader = Loader::new(
        val,
        LoaderConfig {
            skip_bad: d.skip_bad,
            ..LoaderConfig::eval(cfg.train.batch_size)
        },
    )?
    .with_augment(val_pipeline(d));
    let max_depth = eval.max_depth;
    Ok((
        loader,
        DataInfo {
            eval,
            protocol: name,
            root,
            max_depth,
            notes,
        },
    ))
}

/// Training and validation loaders of a run.
pub fn build_data(cfg: &ExperimentConfig, say: &dyn Fn(&str)) -> Result<(TrainData, DataInfo)> {
    let d = &cfg.data;
    let root = data_root(d, say)?;
    let (name, eval) = protocol(d)?;
    let train = open_split(d, &root, Split::Train)?;
    let val = open_split(d, &root, Split::Val)?;
    let notes = collect_notes(&[&train, &val], say);
    if d.dataset == "flsea" {
        let held = flsea::Flsea::held_out(&root)?;
        if !held.is_empty() {
            say(&format!(
                "FLSea split by sequence: {} held out for validation and test ({})",
                held.len(),
                held.join(", ")
            ));
        }
    }
    let train_cfg = LoaderConfig {
        seed: cfg.train.seed,
        prefetch: cfg.train.prefetch.max(1),
        skip_bad: d.skip_bad,
        ..LoaderConfig::train(cfg.train.batch_size)
    };
    let val_cfg = LoaderConfig {
        skip_bad: d.skip_bad,
        ..LoaderConfig::eval(cfg.train.batch_size)
    };
    let train = Loader::new(train, train_cfg)?.with_augment(train_pipeline(d)?);
    let val = Loader::new(val, val_cfg)?.with_augment(val_pipeline(d));
    let max_depth = eval.max_depth;
    Ok((
        TrainData { train, val },
        DataInfo {
            eval,
            protocol: name,
            root,
            max_depth,
            notes,
        },
    ))
}

#[cfg(test)]
mod crop_tests {
    use super::*;

    #[test]
    fn each_protocol_has_its_crops_and_synthetic_scenes_none_by_default() {
        assert_eq!(crop_of("kitti", "auto", false).unwrap(), Crop::Garg);
        assert_eq!(crop_of("kitti", "eigen", false).unwrap(), Crop::KittiEigen);
        assert_eq!(crop_of("nyu", "auto", false).unwrap(), Crop::NyuEigen);
        assert_eq!(crop_of("nyu", "eigen", true).unwrap(), Crop::NyuEigen);
        assert_eq!(
            crop_of("nyu", "guidedepth", false).unwrap(),
            Crop::GuideDepthNyu
        );
        assert_eq!(crop_of("flsea", "auto", false).unwrap(), Crop::None);
        assert_eq!(crop_of("kitti", "auto", true).unwrap(), Crop::None);
        assert_eq!(crop_of("kitti", "none", false).unwrap(), Crop::None);
        for (p, c) in [
            ("nyu", "garg"),
            ("kitti", "guidedepth"),
            ("flsea", "eigen"),
            ("nyu", "x"),
        ] {
            let e = crop_of(p, c, false).unwrap_err().to_string();
            assert!(
                e.contains("data.crop") && e.contains(c) && e.contains(p),
                "{e}"
            );
        }
        // Through a data config: a KITTI-layout folder gets Garg's crop, synthetic driving none.
        let mut d = DataConfig {
            dataset: "kitti".into(),
            ..DataConfig::default()
        };
        assert_eq!(protocol(&d).unwrap().1.crop, Crop::Garg);
        d.crop = "eigen".into();
        assert_eq!(protocol(&d).unwrap().1.crop, Crop::KittiEigen);
        let s = DataConfig {
            kind: "driving".into(),
            ..DataConfig::default()
        };
        let (name, o) = protocol(&s).unwrap();
        assert_eq!((name.as_str(), o.crop), ("kitti", Crop::None));
    }
}
