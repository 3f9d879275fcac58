//! KITTI depth: the raw recordings plus the depth-completion/prediction annotations.
//!
//! Layout (two downloads, two roots):
//! - raw: `<raw>/<date>/<date>_drive_<n>_sync/image_0{2,3}/data/<frame>.png` (8-bit RGB) and
//!   `<raw>/<date>/calib_cam_to_cam.txt` (the intrinsics `P_rect_0{2,3}`; a missing or bad file is an
//!   error unless opened with `skip_bad`);
//! - annotated: `<depth>/{train,val}/<drive>_sync/proj_depth/{groundtruth,velodyne_raw}/image_0{2,3}/<frame>.png`,
//!   uint16 PNG with metres = value / 256 and 0 = no depth.
//!
//! The first and last 5 frames of every drive have RGB but no annotation; pairing is driven by the
//! annotation files, so those frames are skipped, and every listed annotation must have its raw
//! image (a missing one is an error at open time naming both paths).

use std::path::{Path, PathBuf};

use fathom_tensor::{Error, Result, Tensor};

use super::{check_same_size, create_dir, list_dirs, list_files, relative_name, require_sparse};
use crate::dataset::{Dataset, Split};
use crate::io::{read_depth_png, read_rgb_png, write_depth_png, write_rgb_png};
use crate::sample::{Intrinsics, Sample};

/// KITTI stores depth as `value / 256` metres.
pub const KITTI_DEPTH_SCALE: f32 = 1.0 / 256.0;

/// Which cameras of the stereo rig to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cameras {
    /// `image_02` only.
    Left,
    /// `image_03` only.
    Right,
    /// Both, left then right for every drive.
    Both,
}

impl Cameras {
    fn folders(self) -> &'static [&'static str] {
        match self {
            Cameras::Left => &["image_02"],
            Cameras::Right => &["image_03"],
            Cameras::Both => &["image_02", "image_03"],
        }
    }
}

/// The two roots of a KITTI depth installation.
#[derive(Clone, Debug)]
pub struct KittiPaths {
    /// Root of the raw recordings (holds the `<date>` folders).
    pub raw: PathBuf,
    /// Root of the depth annotations (holds `train/` and `val/`).
    pub depth: PathBuf,
}

impl KittiPaths {
    /// Both roots under one folder: `<root>/raw` and `<root>/depth` (what `fathom synth` writes).
    pub fn under(root: impl AsRef<Path>) -> Self {
        let root = root.as_ref();
        KittiPaths {
            raw: root.join("raw"),
            depth: root.join("depth"),
        }
    }
}

#[derive(Clone, Debug)]
struct Entry {
    rgb: PathBuf,
    gt: PathBuf,
    sparse: Option<PathBuf>,
    intrinsics: Option<Intrinsics>,
}

/// KITTI depth annotations paired with their raw images.
pub struct KittiDepth {
    paths: KittiPaths,
    entries: Vec<Entry>,
    notes: Vec<String>,
}

/// Drive folder name to its date: `2011_09_26_drive_0001_sync` → `2011_09_26`.
fn drive_date(drive: &str) -> Option<&str> {
    (drive.len() > 10 && drive.as_bytes()[10] == b'_').then(|| &drive[..10])
}

/// Parses `P_rect_0X: p00 … p23` from a `calib_cam_to_cam.txt` into intrinsics. A missing or
/// unreadable file, or one without the camera's line, is an error naming the file.
fn read_calib(path: &Path, camera: &str) -> Result<Intrinsics> {
    let key = format!("P_rect_{}:", &camera[camera.len() - 2..]);
    let text = std::fs::read_to_string(path).map_err(|e| {
        Error::invalid(
            "KittiDepth::open",
            format!(
                "{}: cannot read the calibration of {camera}: {e}",
                path.display()
            ),
        )
    })?;
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix(&key) {
            let v: Vec<f64> = rest
                .split_whitespace()
                .map(|t| t.parse::<f64>())
                .collect::<std::result::Result<_, _>>()
                .map_err(|e| {
                    Error::invalid(
                        "KittiDepth::open",
                        format!("{}: bad number in {key} line: {e}", path.display()),
                    )
                })?;
            if v.len() != 12 {
                return Err(Error::invalid(
                    "KittiDepth::open",
                    format!(
                        "{}: {key} has {} numbers, expected 12",
                        path.display(),
                        v.len()
                    ),
                ));
            }
            return Ok(Intrinsics {
                fx: v[0],
                fy: v[5],
                cx: v[2],
                cy: v[6],
            });
        }
    }
    Err(Error::invalid(
        "KittiDepth::open",
        format!(
            "{}: no {key} line (the calibration of {camera})",
            path.display()
        ),
    ))
}

impl KittiDepth {
    /// Lists the annotated frames of `split` (`Train` → `train/`, `Val`/`Test` → `val/`) for the
    /// chosen cameras. A drive's calibration that is missing, unreadable or incomplete is an
    /// error (see [`open_with`](Self::open_with) to go on without its intrinsics).
    pub fn open(paths: KittiPaths, split: Split, cameras: Cameras) -> Result<Self> {
        Self::open_with(paths, split, cameras, false)
    }

    /// [`open`](Self::open); with `skip_bad`, a bad calibration leaves that drive's frames
    /// without intrinsics and is listed in [`Dataset::notes`] instead of failing.
    pub fn open_with(
        paths: KittiPaths,
        split: Split,
        cameras: Cameras,
        skip_bad: bool,
    ) -> Result<Self> {
        let mut notes = Vec::new();
        let split_dir = paths.depth.join(match split {
            Split::Train => "train",
            Split::Val | Split::Test => "val",
        });
        let mut entries = Vec::new();
        for drive_dir in list_dirs(&split_dir, "KITTI annotated drives", |n| {
            n.ends_with("_sync")
        })? {
            let drive = drive_dir
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned();
            let date = drive_date(&drive).ok_or_else(|| {
                Error::invalid(
                    "KittiDepth::open",
                    format!(
                        "{}: drive folder name should start with a date like 2011_09_26_",
                        drive_dir.display()
                    ),
                )
            })?;
            let raw_drive = paths.raw.join(date).join(&drive);
            let calib = paths.raw.join(date).join("calib_cam_to_cam.txt");
            for &cam in cameras.folders() {
                let gt_dir = drive_dir.join("proj_depth/groundtruth").join(cam);
                if !gt_dir.is_dir() {
                    continue;
                }
                let intrinsics = match read_calib(&calib, cam) {
                    Ok(k) => Some(k),
                    Err(e) if skip_bad => {
                        notes.push(format!("{e}; {drive}/{cam} has no intrinsics"));
                        None
                    }
                    Err(e) => {
                        return Err(Error::invalid(
                            "KittiDepth::open",
                            format!("{e} (set data.skip_bad = true to go on without intrinsics)"),
                        ))
                    }
                };
                for gt in list_files(&gt_dir, "KITTI ground truth", |n| n.ends_with(".png"))? {
                    let frame = gt.file_name().unwrap_or_default().to_owned();
                    let rgb = raw_drive.join(cam).join("data").join(&frame);
                    if !rgb.is_file() {
                        return Err(Error::invalid(
                            "KittiDepth::open",
                            format!(
                                "{}: ground truth has no raw image at {}",
                                gt.display(),
                                rgb.display()
                            ),
                        ));
                    }
                    let sparse = drive_dir
                        .join("proj_depth/velodyne_raw")
                        .join(cam)
                        .join(&frame);
                    entries.push(Entry {
                        rgb,
                        gt,
                        sparse: sparse.is_file().then_some(sparse),
                        intrinsics,
                    });
                }
            }
        }
        if entries.is_empty() {
            return Err(Error::invalid(
                "KittiDepth::open",
                format!(
                    "{}: no annotated frames found (expected <drive>_sync/proj_depth/groundtruth/image_0X/*.png)",
                    split_dir.display()
                ),
            ));
        }
        Ok(KittiDepth {
            paths,
            entries,
            notes,
        })
    }
}

impl Dataset for KittiDepth {
    fn len(&self) -> usize {
        self.entries.len()
    }

    fn get(&self, index: usize) -> Result<Sample> {
        let e = &self.entries[index];
        let rgb = read_rgb_png(&e.rgb)?;
        let (depth, mask) = read_depth_png(&e.gt, KITTI_DEPTH_SCALE)?;
        check_same_size(&e.rgb, &rgb, &e.gt, &depth)?;
        let mut s = Sample::new(self.describe(index), rgb, depth, mask);
        if let Some(p) = &e.sparse {
            let (sparse, _) = read_depth_png(p, KITTI_DEPTH_SCALE)?;
            check_same_size(&e.rgb, &s.rgb, p, &sparse)?;
            s.sparse = Some(sparse);
        }
        s.intrinsics = e.intrinsics;
        Ok(s)
    }

    fn describe(&self, index: usize) -> String {
        relative_name(&self.paths.depth, &self.entries[index].gt)
    }
    fn notes(&self) -> Vec<String> {
        self.notes.clone()
    }
}

/// Writes one drive in the KITTI layout under `paths`: RGB for every frame; ground truth (dense
/// depth where the mask is set) and `velodyne_raw` (the sparse map) for all but the first and
/// last `boundary` frames, as KITTI has (5). The left camera (`image_02`) is written, with a
/// `calib_cam_to_cam.txt` from the first frame's intrinsics. Frames are named `%010d.png`.
pub fn write_drive(
    paths: &KittiPaths,
    split: Split,
    drive: &str,
    frames: &[Sample],
    boundary: usize,
) -> Result<()> {
    let date = drive_date(drive).ok_or_else(|| {
        Error::invalid(
            "kitti::write_drive",
            format!("drive name {drive:?} should start with a date like 2011_09_26_"),
        )
    })?;
    let cam = "image_02";
    let rgb_dir = paths.raw.join(date).join(drive).join(cam).join("data");
    let split_dir = paths.depth.join(match split {
        Split::Train => "train",
        Split::Val | Split::Test => "val",
    });
    let gt_dir = split_dir
        .join(drive)
        .join("proj_depth/groundtruth")
        .join(cam);
    let lidar_dir = split_dir
        .join(drive)
        .join("proj_depth/velodyne_raw")
        .join(cam);
    for d in [&rgb_dir, &gt_dir, &lidar_dir] {
        create_dir(d)?;
    }
    if let Some(k) = frames.first().and_then(|f| f.intrinsics) {
        let p = format!(
            "P_rect_02: {:e} 0 {:e} 0 0 {:e} {:e} 0 0 0 1 0\n",
            k.fx, k.cx, k.fy, k.cy
        );
        std::fs::write(paths.raw.join(date).join("calib_cam_to_cam.txt"), p).map_err(|e| {
            Error::invalid(
                "kitti::write_drive",
                format!("cannot write calibration: {e}"),
            )
        })?;
    }
    for (i, s) in frames.iter().enumerate() {
        let name = format!("{i:010}.png");
        write_rgb_png(rgb_dir.join(&name), &s.rgb)?;
        if i < boundary || i + boundary >= frames.len() {
            continue;
        }
        write_depth_png(
            gt_dir.join(&name),
            &masked(&s.depth, &s.mask)?,
            KITTI_DEPTH_SCALE,
        )?;
        write_depth_png(
            lidar_dir.join(&name),
            require_sparse(s, "KITTI velodyne_raw")?,
            KITTI_DEPTH_SCALE,
        )?;
    }
    Ok(())
}

/// Depth with invalid pixels set to 0.
pub(crate) fn masked(depth: &Tensor<f32>, mask: &Tensor<f32>) -> Result<Tensor<f32>> {
    depth.mul(mask)
}
