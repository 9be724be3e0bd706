//! `vapo import`: converts recordings of a real robot from a plain layout into the play-data format,
//! so that real play goes through the same labelling and training as simulated play.
//!
//! ```text
//! IN/calibration.json          {"static": Calibration, "gripper": Calibration}
//!                              (extrinsics: static world_T_cam, gripper tcp_T_cam)
//! IN/<episode>/                one folder per episode, taken in name order
//!                              (or IN itself holds a single episode)
//!     static_rgb/*.png         RGB frames, in file-name order
//!     gripper_rgb/*.png
//!     static_depth/*.png       optional: 16-bit grey, millimetres (0 = no return)
//!     gripper_depth/*.png      optional
//!     robot.csv | robot.jsonl  one row per frame (see [`RobotRow`])
//! ```
//!
//! The absolute action of a frame is the next frame's TCP pose with the frame's gripper command
//! (the authors' convention; the last frame repeats its own pose); the relative action follows
//! from it with [`crate::episode::relative_action`].

use std::path::{Path, PathBuf};

use nalgebra::Quaternion;
use serde::{Deserialize, Serialize};
use vapo_sim::math::{Iso, Translation3, UnitQuaternion};

use crate::episode::{
    absolute_action, frame_time, relative_action, CameraFrames, Episode, FrameState, FPS,
};
use crate::format::{
    create_dataset_dirs, depth_from_mm, write_episode_files, write_manifest, Cameras, Compression,
    FormatError, Manifest, FORMAT_NAME, FORMAT_VERSION,
};

pub const CALIBRATION_FILE: &str = "calibration.json";
const ROBOT_CSV: &str = "robot.csv";
const ROBOT_JSONL: &str = "robot.jsonl";
/// Largest accepted deviation of an input quaternion's norm from 1 (it is then normalised).
const QUATERNION_NORM_TOLERANCE: f64 = 1e-2;

#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error(transparent)]
    Format(#[from] FormatError),
    #[error("{path}: {reason}")]
    Layout { path: PathBuf, reason: String },
    #[error("{path}: {source}")]
    Image {
        path: PathBuf,
        source: image::ImageError,
    },
    #[error("{path}, row {row}: {reason}")]
    Row {
        path: PathBuf,
        row: usize,
        reason: String,
    },
}

fn layout(path: &Path, reason: impl Into<String>) -> ImportError {
    ImportError::Layout {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// One frame of `robot.csv` (header: these names; `joint_0`..`joint_6` optional) or of
/// `robot.jsonl` (one JSON object per line, the same names).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotRow {
    /// TCP position in the world (robot base) frame, metres.
    pub tcp_x: f64,
    pub tcp_y: f64,
    pub tcp_z: f64,
    /// TCP orientation, world_T_tcp, as a unit quaternion.
    pub qx: f64,
    pub qy: f64,
    pub qz: f64,
    pub qw: f64,
    /// Distance between the finger pads, metres.
    pub gripper_width: f64,
    /// The gripper command sent at this frame: 1 = close, 0 = open.
    pub gripper_closed: u8,
    pub joint_0: Option<f64>,
    pub joint_1: Option<f64>,
    pub joint_2: Option<f64>,
    pub joint_3: Option<f64>,
    pub joint_4: Option<f64>,
    pub joint_5: Option<f64>,
    pub joint_6: Option<f64>,
}

impl RobotRow {
    fn validate(&self) -> Result<(Iso, bool), String> {
        let values = [
            self.tcp_x,
            self.tcp_y,
            self.tcp_z,
            self.qx,
            self.qy,
            self.qz,
            self.qw,
            self.gripper_width,
        ];
        if values.iter().any(|v| !v.is_finite()) {
            return Err(format!("non-finite pose or width in {values:?}"));
        }
        if self.gripper_width < 0.0 {
            return Err(format!("gripper_width {} < 0", self.gripper_width));
        }
        let q = Quaternion::new(self.qw, self.qx, self.qy, self.qz);
        if (q.norm() - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(format!("quaternion norm {:.4} is not 1", q.norm()));
        }
        let closed = match self.gripper_closed {
            0 => false,
            1 => true,
            other => return Err(format!("gripper_closed must be 0 or 1, got {other}")),
        };
        let pose = Iso::from_parts(
            Translation3::new(self.tcp_x, self.tcp_y, self.tcp_z),
            UnitQuaternion::new_normalize(q),
        );
        Ok((pose, closed))
    }

    /// The joint angles, NaN where not recorded.
    fn joints(&self) -> [f64; 7] {
        [
            self.joint_0,
            self.joint_1,
            self.joint_2,
            self.joint_3,
            self.joint_4,
            self.joint_5,
            self.joint_6,
        ]
        .map(|j| j.unwrap_or(f64::NAN))
    }
}

/// What an import produced.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ImportSummary {
    pub episodes: usize,
    pub frames: usize,
}

/// Converts the plain layout under `input` into a dataset in `out`; `progress(done, total)` is
/// called after each episode.
pub fn import(
    input: &Path,
    out: &Path,
    compression: Compression,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<ImportSummary, ImportError> {
    let cameras = read_calibration(&input.join(CALIBRATION_FILE))?;
    let episode_dirs = episode_dirs(input)?;
    create_dataset_dirs(out)?;
    let mut entries = Vec::with_capacity(episode_dirs.len());
    for (index, dir) in episode_dirs.iter().enumerate() {
        let episode = read_plain_episode(dir, &cameras, index)?;
        entries.push(write_episode_files(out, &episode, None, compression)?);
        progress(index + 1, episode_dirs.len());
    }
    let frames = entries.iter().map(|e| e.frames).sum();
    let names: Vec<String> = episode_dirs
        .iter()
        .map(|d| {
            d.file_name()
                .map_or(".".into(), |n| n.to_string_lossy().into())
        })
        .collect();
    let manifest = Manifest {
        format: FORMAT_NAME.into(),
        format_version: FORMAT_VERSION,
        fps: FPS,
        source: "import".into(),
        cameras,
        scene: serde_json::json!({ "kind": "real" }),
        seed: None,
        config: serde_json::json!({ "imported_episodes": names, "compression": compression }),
        episodes: entries,
    };
    write_manifest(out, &manifest)?;
    Ok(ImportSummary {
        episodes: manifest.episodes.len(),
        frames,
    })
}

fn read_calibration(path: &Path) -> Result<Cameras, ImportError> {
    let bytes = std::fs::read(path).map_err(|e| FormatError::io(path, e))?;
    let cameras: Cameras = serde_json::from_slice(&bytes).map_err(|source| FormatError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    for (name, c) in [
        ("static", &cameras.static_camera),
        ("gripper", &cameras.gripper),
    ] {
        c.camera(&Iso::identity())
            .map_err(|reason| layout(path, format!("{name}: {reason}")))?;
    }
    Ok(cameras)
}

fn has_robot_file(dir: &Path) -> bool {
    dir.join(ROBOT_CSV).is_file() || dir.join(ROBOT_JSONL).is_file()
}

/// `input` itself when it holds a robot file, otherwise its subfolders that do, by name.
fn episode_dirs(input: &Path) -> Result<Vec<PathBuf>, ImportError> {
    if has_robot_file(input) {
        return Ok(vec![input.to_path_buf()]);
    }
    let mut dirs = sorted_entries(input)?
        .into_iter()
        .filter(|p| p.is_dir() && has_robot_file(p))
        .collect::<Vec<_>>();
    dirs.sort();
    if dirs.is_empty() {
        return Err(layout(
            input,
            format!("holds no {ROBOT_CSV} or {ROBOT_JSONL}, nor episode folders with one"),
        ));
    }
    Ok(dirs)
}

fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>, ImportError> {
    let mut paths = std::fs::read_dir(dir)
        .map_err(|e| FormatError::io(dir, e))?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| FormatError::io(dir, e))?;
    paths.sort();
    Ok(paths)
}

fn read_robot_rows(dir: &Path) -> Result<(PathBuf, Vec<RobotRow>), ImportError> {
    let csv_path = dir.join(ROBOT_CSV);
    if csv_path.is_file() {
        let mut reader =
            csv::Reader::from_path(&csv_path).map_err(|e| layout(&csv_path, e.to_string()))?;
        let rows = reader
            .deserialize()
            .enumerate()
            .map(|(i, row)| {
                row.map_err(|e| ImportError::Row {
                    path: csv_path.clone(),
                    row: i + 1,
                    reason: e.to_string(),
                })
            })
            .collect::<Result<Vec<RobotRow>, _>>()?;
        return Ok((csv_path, rows));
    }
    let path = dir.join(ROBOT_JSONL);
    let text = std::fs::read_to_string(&path).map_err(|e| FormatError::io(&path, e))?;
    let rows = text
        .lines()
        .enumerate()
        .filter(|(_, line)| !line.trim().is_empty())
        .map(|(i, line)| {
            serde_json::from_str(line).map_err(|e| ImportError::Row {
                path: path.clone(),
                row: i + 1,
                reason: e.to_string(),
            })
        })
        .collect::<Result<Vec<RobotRow>, _>>()?;
    Ok((path, rows))
}

/// The PNG files of `dir/sub` in name order; an absent optional folder gives `None`.
fn frame_files(dir: &Path, sub: &str, required: bool) -> Result<Option<Vec<PathBuf>>, ImportError> {
    let folder = dir.join(sub);
    if !folder.is_dir() {
        return if required {
            Err(layout(&folder, "missing folder of PNG frames"))
        } else {
            Ok(None)
        };
    }
    let files: Vec<PathBuf> = sorted_entries(&folder)?
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")))
        .collect();
    Ok(Some(files))
}

fn open_image(path: &Path) -> Result<image::DynamicImage, ImportError> {
    image::open(path).map_err(|source| ImportError::Image {
        path: path.to_path_buf(),
        source,
    })
}

fn check_size(
    path: &Path,
    img: &image::DynamicImage,
    w: usize,
    h: usize,
) -> Result<(), ImportError> {
    if (img.width() as usize, img.height() as usize) != (w, h) {
        return Err(layout(
            path,
            format!(
                "image is {}x{}, the calibration says {w}x{h} (crop/resize the frames and \
                 adjust the intrinsics before importing)",
                img.width(),
                img.height()
            ),
        ));
    }
    Ok(())
}

/// One camera's frames: RGB from `<cam>_rgb`, depth from `<cam>_depth` or zeros.
fn read_camera(
    dir: &Path,
    cam: &str,
    width: usize,
    height: usize,
    frames: usize,
) -> Result<CameraFrames, ImportError> {
    let rgb_dir = format!("{cam}_rgb");
    let depth_dir = format!("{cam}_depth");
    let count_error = |folder: &str, n: usize| {
        layout(
            &dir.join(folder),
            format!("holds {n} PNG frames, the robot file has {frames} rows"),
        )
    };
    let rgb_files = frame_files(dir, &rgb_dir, true)?.expect("required");
    if rgb_files.len() != frames {
        return Err(count_error(&rgb_dir, rgb_files.len()));
    }
    let mut camera = CameraFrames::new(width, height);
    camera.rgb.reserve(frames * width * height * 3);
    for path in &rgb_files {
        let img = open_image(path)?;
        check_size(path, &img, width, height)?;
        camera.rgb.extend_from_slice(img.to_rgb8().as_raw());
    }
    match frame_files(dir, &depth_dir, false)? {
        Some(files) => {
            if files.len() != frames {
                return Err(count_error(&depth_dir, files.len()));
            }
            camera.depth.reserve(frames * width * height);
            for path in &files {
                let img = open_image(path)?;
                check_size(path, &img, width, height)?;
                let image::DynamicImage::ImageLuma16(depth) = img else {
                    return Err(layout(
                        path,
                        "depth frames must be 16-bit grey PNGs (millimetres)",
                    ));
                };
                camera
                    .depth
                    .extend(depth.as_raw().iter().map(|&mm| depth_from_mm(mm)));
            }
        }
        None => camera.depth = vec![0.0; frames * width * height],
    }
    Ok(camera)
}

/// Reads one plain-layout episode folder.
pub fn read_plain_episode(
    dir: &Path,
    cameras: &Cameras,
    index: usize,
) -> Result<Episode, ImportError> {
    let (robot_path, rows) = read_robot_rows(dir)?;
    if rows.is_empty() {
        return Err(layout(&robot_path, "has no frames"));
    }
    let states = rows
        .iter()
        .enumerate()
        .map(|(i, row)| {
            row.validate().map_err(|reason| ImportError::Row {
                path: robot_path.clone(),
                row: i + 1,
                reason,
            })
        })
        .collect::<Result<Vec<(Iso, bool)>, _>>()?;
    let frames = (0..rows.len())
        .map(|t| {
            let (pose, _) = &states[t];
            let (target, _) = &states[(t + 1).min(rows.len() - 1)];
            let closed_now = states[t].1;
            let previous_command = t > 0 && states[t - 1].1;
            let (roll, pitch, yaw) = pose.rotation.euler_angles();
            let tcp_pos: [f64; 3] = pose.translation.vector.into();
            let tcp_euler = [roll, pitch, yaw];
            let action_abs = absolute_action(target, closed_now);
            let q = pose.rotation;
            FrameState {
                frame_index: t,
                time: frame_time(t),
                tcp_pos,
                tcp_quat_xyzw: [q.i, q.j, q.k, q.w],
                tcp_euler,
                gripper_width: rows[t].gripper_width,
                gripper_closed: previous_command,
                joints: rows[t].joints(),
                action_abs,
                action_rel: relative_action(&tcp_pos, &tcp_euler, &action_abs),
            }
        })
        .collect::<Vec<_>>();
    let s = &cameras.static_camera;
    let g = &cameras.gripper;
    Ok(Episode {
        index,
        static_calibration: Some(s.clone()),
        gripper_calibration: Some(g.clone()),
        static_cam: read_camera(dir, "static", s.width, s.height, frames.len())?,
        gripper_cam: read_camera(dir, "gripper", g.width, g.height, frames.len())?,
        frames,
        ground_truth: None,
    })
}
