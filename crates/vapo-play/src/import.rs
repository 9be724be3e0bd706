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

use image::GenericImageView;
use nalgebra::Quaternion;
use serde::{Deserialize, Serialize};
use vapo_sim::env::RobotState;
use vapo_sim::math::{Iso, Translation3, UnitQuaternion};

use crate::episode::{
    absolute_action, frame_time, relative_action, CameraFrames, Episode, FrameState, FPS,
};
use crate::format::{
    create_dataset_dirs, depth_from_mm, write_episode_files, write_manifest, Cameras, Compression,
    FormatError, Manifest, FORMAT_NAME, FORMAT_VERSION, MANIFEST_FILE,
};
use crate::reader::read_manifest;
use vapo_io::lock::{DirLock, LockError, LOCK_FILE};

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
    #[error(transparent)]
    Lock(#[from] LockError),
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
///
/// Everything that can be checked without decoding pixels (the compression level, the
/// calibration, the layout, every robot row, frame counts and image sizes) is checked before
/// anything is written. `out` must be empty or hold this same import (same episodes,
/// calibration and compression), which is then rewritten; an import that fails removes the
/// folder it created.
pub fn import(
    input: &Path,
    out: &Path,
    compression: Compression,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<ImportSummary, ImportError> {
    compression
        .check()
        .map_err(|reason| layout(out, format!("compression: {reason}")))?;
    let cameras = read_calibration(&input.join(CALIBRATION_FILE))?;
    let episode_dirs = episode_dirs(input)?;
    for dir in &episode_dirs {
        check_plain_episode(dir, &cameras)?;
    }
    let names: Vec<String> = episode_dirs
        .iter()
        .map(|d| {
            d.file_name()
                .map_or(".".into(), |n| n.to_string_lossy().into())
        })
        .collect();
    let mut manifest = Manifest {
        format: FORMAT_NAME.into(),
        format_version: FORMAT_VERSION,
        fps: FPS,
        source: "import".into(),
        cameras,
        scene: serde_json::json!({ "kind": "real" }),
        seed: None,
        config: serde_json::json!({
            "imported_episodes": names,
            "compression": compression,
            "input_sha256": input_sha256(input, &episode_dirs)?,
        }),
        episodes: Vec::new(),
    };
    let created = !out.exists();
    let lock = DirLock::acquire(out)?;
    let result = check_output(out, &manifest).and_then(|()| {
        create_dataset_dirs(out)?;
        for (index, dir) in episode_dirs.iter().enumerate() {
            let episode = read_plain_episode(dir, &manifest.cameras, index)?;
            let entry = write_episode_files(out, &episode, None, compression)?;
            manifest.episodes.push(entry);
            progress(index + 1, episode_dirs.len());
        }
        write_manifest(out, &manifest)?;
        Ok(())
    });
    drop(lock);
    if let Err(e) = result {
        if created {
            let _ = std::fs::remove_dir_all(out);
        }
        return Err(e);
    }
    Ok(ImportSummary {
        episodes: manifest.episodes.len(),
        frames: manifest.episodes.iter().map(|e| e.frames).sum(),
    })
}

/// SHA-256 of what an import reads: the calibration, then each episode folder's files
/// (hidden ones aside) by relative name and bytes, so that a rerun is known to be the same
/// import by content, not by folder names.
fn input_sha256(input: &Path, episode_dirs: &[PathBuf]) -> Result<String, ImportError> {
    let mut hasher = vapo_io::io::Sha256::default();
    let mut add = |name: &str, path: &Path| -> Result<(), ImportError> {
        let bytes = std::fs::read(path).map_err(|e| FormatError::io(path, e))?;
        for part in [name.as_bytes(), bytes.as_slice()] {
            hasher.update(&(part.len() as u64).to_le_bytes());
            hasher.update(part);
        }
        Ok(())
    };
    add(CALIBRATION_FILE, &input.join(CALIBRATION_FILE))?;
    for dir in episode_dirs {
        let mut stack = vec![dir.clone()];
        while let Some(folder) = stack.pop() {
            for path in sorted_entries(&folder)?.into_iter().rev() {
                let name = path.file_name().unwrap_or_default().to_string_lossy();
                if name.starts_with('.') {
                    continue;
                }
                if path.is_dir() {
                    stack.push(path);
                } else {
                    let relative = path.strip_prefix(input).unwrap_or(&path);
                    add(&relative.to_string_lossy(), &path)?;
                }
            }
        }
    }
    Ok(hasher.finish())
}

/// `out` may be empty (its lock file aside) or hold an earlier run of this same import.
fn check_output(out: &Path, fresh: &Manifest) -> Result<(), ImportError> {
    let others: Vec<PathBuf> = sorted_entries(out)?
        .into_iter()
        .filter(|p| p.file_name().is_none_or(|n| n != LOCK_FILE))
        .collect();
    if others.is_empty() {
        return Ok(());
    }
    let manifest_path = out.join(MANIFEST_FILE);
    let same_import = manifest_path.is_file()
        && read_manifest(&manifest_path).is_ok_and(|existing| {
            existing.source == fresh.source
                && existing.cameras == fresh.cameras
                && existing.config == fresh.config
        });
    if same_import {
        return Ok(());
    }
    let holds = vapo_io::artifact::artifact_at(out).map_or_else(
        || "is not empty".to_string(),
        |found| format!("holds {found}"),
    );
    Err(layout(
        out,
        format!(
            "{holds} and not this same import (same calibration, compression and episode \
             files): import into a new folder"
        ),
    ))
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

/// The robot file of an episode folder: None if it has neither, an error if it has both.
fn robot_file(dir: &Path) -> Result<Option<PathBuf>, ImportError> {
    match (dir.join(ROBOT_CSV), dir.join(ROBOT_JSONL)) {
        (csv, jsonl) if csv.is_file() && jsonl.is_file() => Err(layout(
            dir,
            format!("holds both {ROBOT_CSV} and {ROBOT_JSONL}: keep the one to import"),
        )),
        (csv, _) if csv.is_file() => Ok(Some(csv)),
        (_, jsonl) if jsonl.is_file() => Ok(Some(jsonl)),
        _ => Ok(None),
    }
}

/// `input` itself when it holds a robot file, otherwise its subfolders, in natural name
/// order (`ep2` before `ep10`); each must hold a robot file. Hidden folders are skipped.
fn episode_dirs(input: &Path) -> Result<Vec<PathBuf>, ImportError> {
    if robot_file(input)?.is_some() {
        return Ok(vec![input.to_path_buf()]);
    }
    let dirs = sorted_entries(input)?
        .into_iter()
        .filter(|p| {
            p.is_dir()
                && !p
                    .file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with('.'))
        })
        .collect::<Vec<_>>();
    if dirs.is_empty() {
        return Err(layout(
            input,
            format!("holds no {ROBOT_CSV} or {ROBOT_JSONL}, nor episode folders with one"),
        ));
    }
    for dir in &dirs {
        if robot_file(dir)?.is_none() {
            return Err(layout(
                dir,
                format!("episode folder without {ROBOT_CSV} or {ROBOT_JSONL}"),
            ));
        }
    }
    Ok(dirs)
}

/// The entries of `dir` in natural order: runs of digits compare as numbers, so frames named
/// `0.png, 1.png, ..., 10.png` come in recording order, as do zero-padded names.
fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>, ImportError> {
    let mut paths = std::fs::read_dir(dir)
        .map_err(|e| FormatError::io(dir, e))?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| FormatError::io(dir, e))?;
    paths.sort_by_cached_key(|p| natural_key(&p.file_name().unwrap_or_default().to_string_lossy()));
    Ok(paths)
}

/// A sort key for natural order: text runs as they are, digit runs as numbers (then by
/// length, so `01` and `1` keep a fixed order).
fn natural_key(name: &str) -> Vec<(String, u128, usize)> {
    let mut key = Vec::new();
    let mut rest = name;
    while !rest.is_empty() {
        let digits = rest
            .find(|c: char| !c.is_ascii_digit())
            .unwrap_or(rest.len());
        if digits > 0 {
            let (run, tail) = rest.split_at(digits);
            key.push((String::new(), run.parse().unwrap_or(u128::MAX), run.len()));
            rest = tail;
        } else {
            let text = rest
                .find(|c: char| c.is_ascii_digit())
                .unwrap_or(rest.len());
            let (run, tail) = rest.split_at(text);
            key.push((run.to_string(), 0, 0));
            rest = tail;
        }
    }
    key
}

fn read_robot_rows(dir: &Path) -> Result<(PathBuf, Vec<RobotRow>), ImportError> {
    let robot = robot_file(dir)?
        .ok_or_else(|| layout(dir, format!("holds no {ROBOT_CSV} or {ROBOT_JSONL}")))?;
    let csv_path = dir.join(ROBOT_CSV);
    if robot == csv_path {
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
    (width, height): (u32, u32),
    w: usize,
    h: usize,
) -> Result<(), ImportError> {
    if (width as usize, height as usize) != (w, h) {
        return Err(layout(
            path,
            format!(
                "image is {width}x{height}, the calibration says {w}x{h} (crop/resize the \
                 frames and adjust the intrinsics before importing)"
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
        check_size(path, img.dimensions(), width, height)?;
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
                check_size(path, img.dimensions(), width, height)?;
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

/// The robot rows of an episode folder with each row's pose and gripper command.
#[allow(clippy::type_complexity)]
fn validated_rows(dir: &Path) -> Result<(Vec<RobotRow>, Vec<(Iso, bool)>), ImportError> {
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
    Ok((rows, states))
}

/// Checks an episode folder without decoding its pixels: robot rows, frame counts and every
/// image's size.
fn check_plain_episode(dir: &Path, cameras: &Cameras) -> Result<(), ImportError> {
    let (rows, _) = validated_rows(dir)?;
    for (cam, calibration) in [
        ("static", &cameras.static_camera),
        ("gripper", &cameras.gripper),
    ] {
        for (sub, required) in [
            (format!("{cam}_rgb"), true),
            (format!("{cam}_depth"), false),
        ] {
            let Some(files) = frame_files(dir, &sub, required)? else {
                continue;
            };
            if files.len() != rows.len() {
                return Err(layout(
                    &dir.join(&sub),
                    format!(
                        "holds {} PNG frames, the robot file has {} rows",
                        files.len(),
                        rows.len()
                    ),
                ));
            }
            for path in &files {
                let (w, h) =
                    image::image_dimensions(path).map_err(|source| ImportError::Image {
                        path: path.clone(),
                        source,
                    })?;
                check_size(path, (w, h), calibration.width, calibration.height)?;
            }
        }
    }
    Ok(())
}

/// Reads one plain-layout episode folder.
pub fn read_plain_episode(
    dir: &Path,
    cameras: &Cameras,
    index: usize,
) -> Result<Episode, ImportError> {
    let (rows, states) = validated_rows(dir)?;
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
                robot: RobotState {
                    tcp_pos,
                    tcp_quat_xyzw: [q.i, q.j, q.k, q.w],
                    tcp_euler,
                    gripper_width: rows[t].gripper_width,
                    joints: rows[t].joints(),
                    gripper_closed: previous_command,
                },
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
