//! A run's TOML configuration: `name`, `[model]`, `[data]`, `[train]`, `[output]`. Every key has a
//! default, unknown keys are errors naming the key, and `--set section.key=value` overrides any key.

use std::path::{Path, PathBuf};

use fathom_tensor::{Error, Result};
use serde::{Deserialize, Serialize};

use crate::train::TrainConfig;

/// The model to train.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Registry name (`fathom info` lists them): `fastdepth`, `guidedepth`, `guidedepth-s`,
    /// `uwdepth`, `kd-student`, `unet-resnet34`, `unet-resnet50`, `pix2pix`, `cyclegan`,
    /// `multiscale`, `style-transfer`, `midas-small`, `dfnet`, `srnet-trans`.
    pub name: String,
    /// Initial weights (safetensors with the model's PyTorch names), loaded strictly; empty = none.
    pub weights: String,
    /// Model variant where the model has several (the KD student: `baseline`, `kd`, `kd-gtm`,
    /// `kd-gtm-glfm`, and `kd-gtm-paper`, `kd-gtm-glfm-paper` with the paper's module inputs;
    /// the multi-scale network: `coarse`, `fine`, `fine-dropout`, each with `-difference`; the
    /// style-transfer CNN: `autoencoder`, `transfer`).
    pub variant: String,
    /// Weight of the distillation term (KD student, eq. 7).
    pub alpha: f64,
    /// Teacher weights for distillation (safetensors; for the style-transfer CNN's transfer
    /// stage, the auto-encoder run's weights); empty = none.
    pub teacher: String,
    /// GuideDepth / GuideDepth-S: the depth scale D of the inverse-depth output (`D/d`), metres;
    /// 0 = the data's maximum depth (10 m under the NYU protocol, 80 m under KITTI's).
    pub max_depth: f64,
    /// CycleGAN: the cycle weight λ_A of X → Y → X (the original's `--lambda_A`, 10).
    pub lambda_a: f64,
    /// CycleGAN: the cycle weight λ_B of Y → X → Y (the original's `--lambda_B`, 10).
    pub lambda_b: f64,
    /// Score the predictions after per-image scale-and-shift alignment in disparity to the
    /// ground truth, capped at the protocol's maximum depth (MiDaS's evaluation; `fathom eval
    /// --align`). A relative model (`midas-small`) is always scored so.
    pub align: bool,
    /// Completion models: refine each prediction with the raw depth by the global
    /// colorization-style system of `fathom_data::refine` (beyond SRNet-Trans's paper; its
    /// ablation's "Re"). Needs the batch's raw depth.
    pub refine: bool,
    /// DFNet, SRNet-Trans (TransCG's preparation): depths outside `[depth_min, depth_max]`
    /// metres are missing,
    /// in the raw input and in the ground truth (TransCG's 0.3 and 1.0).
    pub depth_min: f64,
    /// See [`ModelConfig::depth_min`].
    pub depth_max: f64,
    /// DFNet, SRNet-Trans: c of the μ ± c·σ clipping of the raw depth for samples without their
    /// own (`SceneMeta`; the TransCG loader sets it per scene as TransCG: 1–1.92 by perspective
    /// on its D435, 1 on its L515); 1.5 by default.
    pub raw_sigma: f64,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            name: "fastdepth".into(),
            weights: String::new(),
            variant: String::new(),
            alpha: 0.2,
            teacher: String::new(),
            max_depth: 0.0,
            lambda_a: 10.0,
            lambda_b: 10.0,
            align: false,
            refine: false,
            depth_min: 0.3,
            depth_max: 1.0,
            raw_sigma: 1.5,
        }
    }
}

/// Where the data comes from and how it is prepared.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DataConfig {
    /// `synthetic` (the embedded default: generated once into `root` in its real layout), or a
    /// dataset on disk: `nyu` (DenseDepth CSV), `nyu-h5` (fast-depth HDF5; needs the `hdf5`
    /// feature), `kitti`, `flsea`, `transcg`, `airsim`.
    pub dataset: String,
    /// Scene family for `synthetic`: `indoor`, `driving`, `aerial`, `underwater`, `transparent`.
    pub kind: String,
    /// Dataset folder; for `synthetic` the cache folder (empty = `synthetic/<kind>-<h>x<w>-s<seed>-<train>+<val>`).
    pub root: String,
    /// Network input height.
    pub height: usize,
    /// Network input width.
    pub width: usize,
    /// Synthetic: training samples generated.
    pub train_samples: usize,
    /// Synthetic: validation samples generated.
    pub val_samples: usize,
    /// Synthetic: render height (0 = `height`).
    pub render_height: usize,
    /// Synthetic: render width (0 = `width`).
    pub render_width: usize,
    /// Seed of the synthetic scenes and of random splits.
    pub seed: u64,
    /// Training augmentation: `basic` (flip + colour jitter + resize), `none` (resize only), or a
    /// paper pipeline: `fastdepth_nyu`, `fastdepth_kitti`, `guidedepth_nyu`, `guidedepth_kitti`,
    /// `uwdepth`.
    pub augment: String,
    /// Evaluation protocol: `nyu`, `kitti`, `transcg`, `flsea`, `uav`, or `auto` (from the dataset).
    pub protocol: String,
    /// Maximum evaluated depth, metres (0 = the protocol's).
    pub max_depth: f64,
    /// Evaluation crop: `auto` (the protocol's benchmark crop on real data — Garg's for `kitti`,
    /// Eigen's for `nyu` — and none on synthetic scenes), `garg` or `eigen` (KITTI), `eigen` or
    /// `guidedepth` (NYU), `none`.
    pub crop: String,
    /// Skip samples whose files fail to decode (counted in the log) instead of stopping.
    pub skip_bad: bool,
}

impl Default for DataConfig {
    fn default() -> Self {
        DataConfig {
            dataset: "synthetic".into(),
            kind: "indoor".into(),
            root: String::new(),
            height: 224,
            width: 224,
            train_samples: 2000,
            val_samples: 200,
            render_height: 0,
            render_width: 0,
            seed: 0,
            augment: "basic".into(),
            protocol: "auto".into(),
            max_depth: 0.0,
            crop: "auto".into(),
            skip_bad: false,
        }
    }
}

/// Where runs go.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {
    /// Parent folder of run folders.
    pub runs: String,
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig {
            runs: "runs".into(),
        }
    }
}

/// A whole run configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExperimentConfig {
    /// Run name: the run folder is `<output.runs>/<name>`.
    pub name: String,
    /// The model.
    pub model: ModelConfig,
    /// The data.
    pub data: DataConfig,
    /// The training loop.
    pub train: TrainConfig,
    /// Output locations.
    pub output: OutputConfig,
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        ExperimentConfig {
            name: "run".into(),
            model: ModelConfig::default(),
            data: DataConfig::default(),
            train: TrainConfig::default(),
            output: OutputConfig::default(),
        }
    }
}

fn cfg_err(msg: String) -> Error {
    Error::invalid("config", msg)
}

/// Parses `value` of a `--set` as TOML (number, bool, string in quotes, array), falling back to a
/// plain string.
fn parse_value(value: &str) -> toml::Value {
    let doc = format!("v = {value}");
    match doc.parse::<toml::Table>() {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(value.into())),
        Err(_) => toml::Value::String(value.into()),
    }
}

impl ExperimentConfig {
    /// Reads a TOML file and applies `overrides` (`section.key=value`). Errors name the file and
    /// the offending key.
    pub fn load(path: Option<&Path>, overrides: &[String]) -> Result<Self> {
        match path {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .map_err(|e| cfg_err(format!("{}: cannot read config: {e}", p.display())))?;
                Self::from_toml(&text, &p.display().to_string(), overrides)
            }
            None => Self::from_toml("", "(defaults)", overrides),
        }
    }

    /// Parses TOML `text` (named `source` in errors, e.g. a file name) and applies `overrides`;
    /// for example binaries that embed a config with `include_str!`.
    pub fn from_toml(text: &str, source: &str, overrides: &[String]) -> Result<Self> {
        let src = source;
        let mut table: toml::Table = text
            .parse()
            .map_err(|e| cfg_err(format!("{src}: not valid TOML: {e}")))?;
        for o in overrides {
            let (key, value) = o
                .split_once('=')
                .ok_or_else(|| cfg_err(format!("--set {o:?}: expected section.key=value")))?;
            let mut parts: Vec<&str> = key.trim().split('.').collect();
            let last = parts.pop().unwrap_or_default();
            let mut node = &mut table;
            for p in parts {
                node = node
                    .entry(p.to_string())
                    .or_insert_with(|| toml::Value::Table(Default::default()))
                    .as_table_mut()
                    .ok_or_else(|| cfg_err(format!("--set {key}: {p} is not a section")))?;
            }
            node.insert(last.to_string(), parse_value(value.trim()));
        }
        let cfg: ExperimentConfig = toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| cfg_err(format!("{src}: {}", e.message())))?;
        cfg.check()?;
        Ok(cfg)
    }

    /// Sanity checks that need more than one key.
    pub fn check(&self) -> Result<()> {
        if self.name.is_empty() || self.name.contains(['/', '\\']) {
            return Err(cfg_err(format!(
                "name {:?} must be a non-empty folder name",
                self.name
            )));
        }
        if self.train.batch_size == 0 {
            return Err(cfg_err("train.batch_size must be at least 1".into()));
        }
        if self.data.height == 0 || self.data.width == 0 {
            return Err(cfg_err(
                "data.height and data.width must be positive".into(),
            ));
        }
        Ok(())
    }

    /// The resolved configuration as TOML (what the run folder's `config.toml` holds).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string_pretty(self).map_err(|e| cfg_err(format!("cannot serialise config: {e}")))
    }

    /// The run folder.
    pub fn run_dir(&self) -> PathBuf {
        Path::new(&self.output.runs).join(&self.name)
    }
}
