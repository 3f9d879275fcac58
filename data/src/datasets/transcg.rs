//! TransCG: transparent-object depth completion (RealSense D435 and L515 captures).
//!
//! Layout:
//! - `metadata.json`: `total_scenes`, `perspective_num`, the scene-id lists `train` and `test`,
//!   and `train_samples` / `test_samples` (checked against what is listed);
//! - `scene<i>/metadata.json`: `type` (`cluttered` / `isolated`), `split`, and the valid
//!   perspectives per camera, `D435_valid_perspective_list` and `L515_valid_perspective_list`;
//! - `scene<i>/<pid>/rgb<c>.png`, `depth<c>.png` (raw sensor), `depth<c>-gt.png` (completed ground
//!   truth), `depth<c>-gt-mask.png` (transparent-object mask), with `c = 1` the D435 (depth / 1000 m)
//!   and `c = 2` the L515 (depth / 4000 m);
//! - `camera_intrinsics/camIntrinsics-{D435,L515}.npy` (also accepted with a `1-` / `2-`
//!   prefix): 3×3 K at the native 1280×720, rescaled here to the image size.
//!
//! A sample's `scene` carries its scene's type and TransCG's clipping coefficient of its
//! perspective. A sample's `depth` is the ground truth, valid where it is ≥ 0.01 m (TransCG's `zero_mask`);
//! `raw_depth` is the sensor's; `object_mask` the transparent objects. `Val` and `Test` are both
//! the test scenes.

use std::path::{Path, PathBuf};

use fathom_tensor::{Error, Result};
use serde_json::Value;

use super::{check_same_size, create_dir, relative_name};
use crate::dataset::{Dataset, Split};
use crate::io::{
    read_depth_png, read_intrinsics_npy, read_mask_png, read_rgb_png, write_depth_png,
    write_gray8_png, write_npy_f64, write_rgb_png,
};
use crate::sample::{Intrinsics, Sample, SceneMeta};

/// Native TransCG resolution (height, width) the intrinsics refer to.
pub const NATIVE_HW: (f64, f64) = (720.0, 1280.0);
/// Smallest valid ground-truth depth, metres.
pub const MIN_VALID_DEPTH: f32 = 0.01;

/// One of the two RealSense cameras.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Camera {
    /// Intel RealSense D435 (`c = 1`, millimetres).
    D435,
    /// Intel RealSense L515 (`c = 2`, quarter-millimetres).
    L515,
}

impl Camera {
    /// The file-name index `c`.
    pub fn index(self) -> u8 {
        match self {
            Camera::D435 => 1,
            Camera::L515 => 2,
        }
    }
    /// Metres per depth PNG unit.
    pub fn depth_scale(self) -> f32 {
        match self {
            Camera::D435 => 1.0 / 1000.0,
            Camera::L515 => 1.0 / 4000.0,
        }
    }
    fn name(self) -> &'static str {
        match self {
            Camera::D435 => "D435",
            Camera::L515 => "L515",
        }
    }
}

#[derive(Clone, Debug)]
struct Entry {
    dir: PathBuf,
    camera: Camera,
    scene: SceneMeta,
}

/// The TransCG dataset.
pub struct TransCg {
    root: PathBuf,
    entries: Vec<Entry>,
    intrinsics: [[[f64; 3]; 3]; 2],
}

/// Reads and parses a JSON file, naming it in the error.
fn read_json(path: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        Error::invalid(
            "TransCg::open",
            format!("{}: cannot read: {e}", path.display()),
        )
    })?;
    serde_json::from_str(&text).map_err(|e| {
        Error::invalid(
            "TransCg::open",
            format!("{}: not valid JSON: {e}", path.display()),
        )
    })
}

/// A list of integers under `key`, naming the file and key in the error.
fn int_list(v: &Value, key: &str, path: &Path) -> Result<Vec<u64>> {
    v.get(key)
        .and_then(Value::as_array)
        .map(|a| a.iter().filter_map(Value::as_u64).collect())
        .ok_or_else(|| {
            Error::invalid(
                "TransCg::open",
                format!("{}: missing integer list {key:?}", path.display()),
            )
        })
}

/// Finds a camera's intrinsics file under either naming.
fn intrinsics_path(root: &Path, camera: Camera) -> PathBuf {
    let dir = root.join("camera_intrinsics");
    let plain = dir.join(format!("camIntrinsics-{}.npy", camera.name()));
    if plain.is_file() {
        plain
    } else {
        dir.join(format!(
            "{}-camIntrinsics-{}.npy",
            camera.index(),
            camera.name()
        ))
    }
}

impl TransCg {
    /// Lists the samples of `split` from `metadata.json`, both cameras.
    pub fn open(root: impl AsRef<Path>, split: Split) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        let meta_path = root.join("metadata.json");
        let meta = read_json(&meta_path)?;
        let key = if split == Split::Train {
            "train"
        } else {
            "test"
        };
        let scenes = int_list(&meta, key, &meta_path)?;
        let mut entries = Vec::new();
        for id in scenes {
            let scene_dir = root.join(format!("scene{id}"));
            let scene_meta_path = scene_dir.join("metadata.json");
            let scene_meta = read_json(&scene_meta_path)?;
            let isolated = match scene_meta.get("type").and_then(Value::as_str) {
                Some("isolated") => true,
                Some("cluttered") => false,
                other => {
                    return Err(Error::invalid(
                        "TransCg::open",
                        format!(
                            "{}: `type` must be \"cluttered\" or \"isolated\", got {other:?}",
                            scene_meta_path.display()
                        ),
                    ))
                }
            };
            for camera in [Camera::D435, Camera::L515] {
                let list_key = format!("{}_valid_perspective_list", camera.name());
                for pid in int_list(&scene_meta, &list_key, &scene_meta_path)? {
                    // TransCG's `depth_coeff` (datasets/transcg.py).
                    let raw_sigma = match camera {
                        Camera::D435 => 1.0 + (pid / 20) as f64 / 12.0,
                        Camera::L515 => 1.0,
                    };
                    entries.push(Entry {
                        dir: scene_dir.join(pid.to_string()),
                        camera,
                        scene: SceneMeta {
                            isolated,
                            raw_sigma,
                        },
                    });
                }
            }
        }
        let count_key = format!("{key}_samples");
        if let Some(n) = meta.get(&count_key).and_then(Value::as_u64) {
            if n as usize != entries.len() {
                return Err(Error::invalid(
                    "TransCg::open",
                    format!(
                        "{}: {count_key} says {n} samples but the scenes list {}",
                        meta_path.display(),
                        entries.len()
                    ),
                ));
            }
        }
        if entries.is_empty() {
            return Err(Error::invalid(
                "TransCg::open",
                format!("{}: the {key} split has no samples", meta_path.display()),
            ));
        }
        let intrinsics = [
            read_intrinsics_npy(intrinsics_path(&root, Camera::D435))?,
            read_intrinsics_npy(intrinsics_path(&root, Camera::L515))?,
        ];
        Ok(TransCg {
            root,
            entries,
            intrinsics,
        })
    }
}

impl Dataset for TransCg {
    fn len(&self) -> usize {
        self.entries.len()
    }

    fn get(&self, index: usize) -> Result<Sample> {
        let e = &self.entries[index];
        let c = e.camera.index();
        let rgb_path = e.dir.join(format!("rgb{c}.png"));
        let raw_path = e.dir.join(format!("depth{c}.png"));
        let gt_path = e.dir.join(format!("depth{c}-gt.png"));
        let mask_path = e.dir.join(format!("depth{c}-gt-mask.png"));
        let rgb = read_rgb_png(&rgb_path)?;
        let (gt, _) = read_depth_png(&gt_path, e.camera.depth_scale())?;
        let (raw, _) = read_depth_png(&raw_path, e.camera.depth_scale())?;
        let objects = read_mask_png(&mask_path)?;
        for (p, t) in [(&gt_path, &gt), (&raw_path, &raw), (&mask_path, &objects)] {
            check_same_size(&rgb_path, &rgb, p, t)?;
        }
        let mask = gt.map(|d| if d >= MIN_VALID_DEPTH { 1.0 } else { 0.0 });
        let depth = gt.mul(&mask)?;
        let (h, w) = (rgb.shape()[1] as f64, rgb.shape()[2] as f64);
        let k = Intrinsics::from_matrix(&self.intrinsics[c as usize - 1]);
        let mut s = Sample::new(self.describe(index), rgb, depth, mask);
        s.raw_depth = Some(raw);
        s.object_mask = Some(objects);
        s.intrinsics = Some(k.scaled(w / NATIVE_HW.1, h / NATIVE_HW.0));
        s.scene = Some(e.scene);
        Ok(s)
    }

    fn describe(&self, index: usize) -> String {
        let e = &self.entries[index];
        format!(
            "{} (camera {})",
            relative_name(&self.root, &e.dir),
            e.camera.name()
        )
    }
}

/// One scene to write: its id, split, type (`cluttered`/`isolated`) and perspectives (D435 only).
pub struct SceneToWrite<'a> {
    /// Scene number (folder `scene<id>`).
    pub id: u32,
    /// `Train` or `Test`.
    pub split: Split,
    /// `"cluttered"` or `"isolated"`.
    pub kind: &'a str,
    /// One sample per perspective; each needs `raw_depth`, `object_mask` and `intrinsics`.
    pub perspectives: &'a [Sample],
}

/// Writes scenes in the TransCG layout under `root` (D435 camera; the L515 lists are empty),
/// with `metadata.json` files and the intrinsics rescaled to the native 1280×720.
pub fn write_dataset(root: &Path, scenes: &[SceneToWrite]) -> Result<()> {
    let need = |s: &Sample, what: &str| {
        Error::invalid(
            "transcg::write_dataset",
            format!("{}: needs {what}", s.name),
        )
    };
    let cam = Camera::D435;
    let mut k_written = false;
    let (mut train, mut test, mut n_train, mut n_test) = (vec![], vec![], 0usize, 0usize);
    for scene in scenes {
        let dir = root.join(format!("scene{}", scene.id));
        for (pid, s) in scene.perspectives.iter().enumerate() {
            let pdir = dir.join(pid.to_string());
            create_dir(&pdir)?;
            let raw = s.raw_depth.as_ref().ok_or_else(|| need(s, "raw_depth"))?;
            let objects = s
                .object_mask
                .as_ref()
                .ok_or_else(|| need(s, "object_mask"))?;
            write_rgb_png(pdir.join("rgb1.png"), &s.rgb)?;
            write_depth_png(pdir.join("depth1.png"), raw, cam.depth_scale())?;
            write_depth_png(
                pdir.join("depth1-gt.png"),
                &s.depth.mul(&s.mask)?,
                cam.depth_scale(),
            )?;
            write_gray8_png(pdir.join("depth1-gt-mask.png"), &objects.mul_scalar(255.0))?;
            if !k_written {
                let k = s.intrinsics.ok_or_else(|| need(s, "intrinsics"))?;
                let (h, w) = s.hw();
                let m = k
                    .scaled(NATIVE_HW.1 / w as f64, NATIVE_HW.0 / h as f64)
                    .matrix();
                let native: Vec<f64> = m.iter().flatten().copied().collect();
                create_dir(&root.join("camera_intrinsics"))?;
                for c in [Camera::D435, Camera::L515] {
                    write_npy_f64(intrinsics_path_plain(root, c), &native, &[3, 3])?;
                }
                k_written = true;
            }
        }
        let split_name = if scene.split == Split::Train {
            "train"
        } else {
            "test"
        };
        let n = scene.perspectives.len();
        let scene_meta = serde_json::json!({
            "type": scene.kind,
            "split": split_name,
            "D435_valid_perspective_list": (0..n).collect::<Vec<_>>(),
            "L515_valid_perspective_list": Vec::<usize>::new(),
        });
        write_json(&dir.join("metadata.json"), &scene_meta)?;
        if scene.split == Split::Train {
            train.push(scene.id);
            n_train += n;
        } else {
            test.push(scene.id);
            n_test += n;
        }
    }
    let meta = serde_json::json!({
        "total_scenes": scenes.len(),
        "perspective_num": scenes.iter().map(|s| s.perspectives.len()).max().unwrap_or(0),
        "train": train,
        "test": test,
        "train_samples": n_train,
        "test_samples": n_test,
    });
    write_json(&root.join("metadata.json"), &meta)
}

fn intrinsics_path_plain(root: &Path, camera: Camera) -> PathBuf {
    root.join("camera_intrinsics")
        .join(format!("camIntrinsics-{}.npy", camera.name()))
}

fn write_json(path: &Path, v: &Value) -> Result<()> {
    let text = serde_json::to_string_pretty(v)
        .map_err(|e| Error::invalid("transcg", format!("{}: {e}", path.display())))?;
    std::fs::write(path, text)
        .map_err(|e| Error::invalid("transcg", format!("{}: cannot write: {e}", path.display())))
}
