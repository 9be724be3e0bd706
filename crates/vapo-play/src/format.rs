//! The on-disk play-data format: a dataset folder with a manifest, one compressed npz per episode
//! and, apart from it, the evaluation-only ground truth (docs/data-format.md, "Play data").
//!
//! ```text
//! DIR/manifest.json                      dataset: calibrations, scene, seed, config, episode list
//! DIR/episodes/episode_000000.npz        what a real robot records
//! DIR/ground_truth/episode_000000.npz    segmentation, object poses (evaluation only)
//! DIR/ground_truth/episode_000000.json   segment names, object names, the teleoperator's log
//! ```
//!
//! Every file is written to a temporary name and renamed into place. The episode npz is written
//! last: an episode whose npz exists is complete. Files are byte-reproducible: zip entries carry
//! a fixed timestamp and the arrays are written in the fixed order of the schema below. The
//! manifest records each episode file's SHA-256, checked on read.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use ndarray::{ArrayView, IxDyn};
use ndarray_npy::{NpzWriter, WritableElement, WriteNpzError};
use serde::{Deserialize, Serialize};
use zip::write::SimpleFileOptions;
use zip::{CompressionMethod, DateTime};

use crate::episode::{Calibration, Episode, FrameState, GroundTruth, TeleopEvent};

/// `manifest.json`'s `format` value.
pub const FORMAT_NAME: &str = "vapo-play";
/// Bumped whenever a key, shape, dtype or unit changes. Version 2 added the episode
/// checksums; version 1 datasets are read without them.
pub const FORMAT_VERSION: u32 = 2;
/// The oldest version the reader reads.
pub const OLDEST_FORMAT_VERSION: u32 = 1;
pub const MANIFEST_FILE: &str = "manifest.json";
pub const EPISODES_DIR: &str = "episodes";
pub const GROUND_TRUTH_DIR: &str = "ground_truth";
/// Depth is stored as whole millimetres in u16 (about half the size and twice the write speed
/// of f32 metres; 0.5 mm rounding error, 65.5 m range).
pub const DEPTH_UNITS_PER_METRE: f32 = 1000.0;

/// Everything that can go wrong reading or writing play data; each variant names the file and,
/// where there is one, the field.
#[derive(Debug, thiserror::Error)]
pub enum FormatError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a complete npz archive ({reason}); the file is truncated or corrupt")]
    Archive { path: PathBuf, reason: String },
    #[error("{path}: field `{field}` is missing")]
    MissingField { path: PathBuf, field: String },
    #[error(
        "{path}: unexpected field `{field}` (format version {FORMAT_VERSION} has no such key)"
    )]
    UnknownField { path: PathBuf, field: String },
    #[error("{path}: field `{field}` has dtype {actual}, expected {expected}")]
    Dtype {
        path: PathBuf,
        field: String,
        expected: &'static str,
        actual: String,
    },
    #[error("{path}: field `{field}` has shape {actual:?}, expected {expected}")]
    Shape {
        path: PathBuf,
        field: String,
        expected: String,
        actual: Vec<usize>,
    },
    #[error("{path}: field `{field}` cannot be read ({reason}); the file is truncated or corrupt")]
    Corrupt {
        path: PathBuf,
        field: String,
        reason: String,
    },
    #[error("{path}: field `{field}`: {reason}")]
    Invalid {
        path: PathBuf,
        field: String,
        reason: String,
    },
    #[error("{path}: {source}")]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("{path}: writing field `{field}`: {reason}")]
    Write {
        path: PathBuf,
        field: String,
        reason: String,
    },
    #[error("{path}: {source}")]
    Checksum {
        path: PathBuf,
        source: vapo_io::io::ChecksumMismatch,
    },
}

impl FormatError {
    pub(crate) fn invalid(path: &Path, field: &str, reason: impl Into<String>) -> FormatError {
        FormatError::Invalid {
            path: path.to_path_buf(),
            field: field.to_string(),
            reason: reason.into(),
        }
    }

    pub(crate) fn io(path: &Path, source: std::io::Error) -> FormatError {
        FormatError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Element types used by the format, with their numpy descriptors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    U8,
    U16,
    I64,
    F64,
    Bool,
}

impl Dtype {
    pub fn descriptor(self) -> &'static str {
        match self {
            Dtype::U8 => "|u1",
            Dtype::U16 => "<u2",
            Dtype::I64 => "<i8",
            Dtype::F64 => "<f8",
            Dtype::Bool => "|b1",
        }
    }
}

/// One axis of a field's shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dim {
    Frames,
    StaticHeight,
    StaticWidth,
    GripperHeight,
    GripperWidth,
    /// Movable objects in the scene (ground truth only).
    Objects,
    Fixed(usize),
}

/// One key of an npz file.
#[derive(Clone, Copy, Debug)]
pub struct Field {
    pub name: &'static str,
    pub dtype: Dtype,
    pub dims: &'static [Dim],
    /// Optional fields may be absent (the drawer opening in a scene without a drawer).
    pub optional: bool,
}

const fn field(name: &'static str, dtype: Dtype, dims: &'static [Dim]) -> Field {
    Field {
        name,
        dtype,
        dims,
        optional: false,
    }
}

use Dim::{Fixed, Frames, GripperHeight, GripperWidth, Objects, StaticHeight, StaticWidth};

/// The keys of an episode npz, in the order they are written.
pub const EPISODE_FIELDS: &[Field] = &[
    field("frame_index", Dtype::I64, &[Frames]),
    field("time", Dtype::F64, &[Frames]),
    field("tcp_pos", Dtype::F64, &[Frames, Fixed(3)]),
    field("tcp_quat_xyzw", Dtype::F64, &[Frames, Fixed(4)]),
    field("tcp_euler", Dtype::F64, &[Frames, Fixed(3)]),
    field("gripper_width", Dtype::F64, &[Frames]),
    field("gripper_closed", Dtype::Bool, &[Frames]),
    field("joints", Dtype::F64, &[Frames, Fixed(7)]),
    field("actions", Dtype::F64, &[Frames, Fixed(7)]),
    field("rel_actions", Dtype::F64, &[Frames, Fixed(7)]),
    field(
        "rgb_static",
        Dtype::U8,
        &[Frames, StaticHeight, StaticWidth, Fixed(3)],
    ),
    field(
        "depth_static_mm",
        Dtype::U16,
        &[Frames, StaticHeight, StaticWidth],
    ),
    field(
        "rgb_gripper",
        Dtype::U8,
        &[Frames, GripperHeight, GripperWidth, Fixed(3)],
    ),
    field(
        "depth_gripper_mm",
        Dtype::U16,
        &[Frames, GripperHeight, GripperWidth],
    ),
];

/// The keys of a ground-truth npz, in the order they are written.
pub const GROUND_TRUTH_FIELDS: &[Field] = &[
    field(
        "seg_static",
        Dtype::U16,
        &[Frames, StaticHeight, StaticWidth],
    ),
    field(
        "seg_gripper",
        Dtype::U16,
        &[Frames, GripperHeight, GripperWidth],
    ),
    field("object_poses", Dtype::F64, &[Frames, Objects, Fixed(7)]),
    field("object_in_grip", Dtype::Bool, &[Frames, Objects]),
    Field {
        optional: true,
        ..field("drawer_opening", Dtype::F64, &[Frames])
    },
];

/// The sizes a file's shapes are checked against.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Extents {
    pub frames: usize,
    pub static_hw: (usize, usize),
    pub gripper_hw: (usize, usize),
    pub objects: usize,
}

impl Extents {
    pub fn resolve(&self, dim: Dim) -> usize {
        match dim {
            Frames => self.frames,
            StaticHeight => self.static_hw.0,
            StaticWidth => self.static_hw.1,
            GripperHeight => self.gripper_hw.0,
            GripperWidth => self.gripper_hw.1,
            Objects => self.objects,
            Fixed(n) => n,
        }
    }

    pub fn shape_of(&self, field: &Field) -> Vec<usize> {
        field.dims.iter().map(|&d| self.resolve(d)).collect()
    }
}

/// Both cameras' calibrations, stored once per dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cameras {
    /// Extrinsic = world_T_cam.
    #[serde(rename = "static")]
    pub static_camera: Calibration,
    /// Extrinsic = tcp_T_cam.
    pub gripper: Calibration,
}

impl Cameras {
    /// The extents of a file with `frames` frames and `objects` objects seen by these cameras.
    pub fn extents(&self, frames: usize, objects: usize) -> Extents {
        Extents {
            frames,
            static_hw: (self.static_camera.height, self.static_camera.width),
            gripper_hw: (self.gripper.height, self.gripper.width),
            objects,
        }
    }
}

/// One line of the manifest's episode list.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeEntry {
    pub index: usize,
    pub frames: usize,
    /// Relative to the dataset folder.
    pub file: String,
    /// The ground-truth npz, relative to the dataset folder (simulated data only).
    pub ground_truth: Option<String>,
    /// The seed the episode was simulated with (simulated data only).
    pub seed: Option<u64>,
    /// SHA-256 of each of the episode's files at write time (its npz, and for simulated data
    /// its ground-truth npz and JSON), by path relative to the dataset folder. Absent in format
    /// version 1.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub sha256: BTreeMap<String, String>,
}

impl EpisodeEntry {
    /// The episode's files, relative to the dataset folder: its npz, then (simulated data)
    /// the ground-truth npz and its JSON companion.
    pub fn files(&self) -> Vec<String> {
        let mut files = vec![self.file.clone()];
        if let Some(npz) = &self.ground_truth {
            files.push(npz.clone());
            files.push(ground_truth_info_of(npz));
        }
        files
    }
}

/// The ground-truth JSON beside a ground-truth npz (relative or absolute).
pub fn ground_truth_info_of(npz: &str) -> String {
    Path::new(npz)
        .with_extension("json")
        .to_string_lossy()
        .into_owned()
}

/// `manifest.json`: everything that holds for the whole dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub format: String,
    pub format_version: u32,
    pub fps: f64,
    /// "simulation" or "import".
    pub source: String,
    pub cameras: Cameras,
    /// What was on the table (scene kind, object selection and names); free-form JSON.
    pub scene: serde_json::Value,
    pub seed: Option<u64>,
    /// The full configuration the data was produced with; free-form JSON.
    pub config: serde_json::Value,
    pub episodes: Vec<EpisodeEntry>,
}

/// One segment of the ground-truth segmentation maps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    pub id: u32,
    pub name: String,
}

/// The ground-truth JSON beside the ground-truth npz: names and the teleoperator's log.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundTruthInfo {
    pub episode: usize,
    pub frames: usize,
    /// The seed the episode's scene was built from.
    pub seed: Option<u64>,
    pub objects: Vec<String>,
    pub segments: Vec<Segment>,
    pub events: Vec<TeleopEvent>,
}

/// Episode file names, relative to the dataset folder.
pub fn episode_file(index: usize) -> String {
    format!("{EPISODES_DIR}/episode_{index:06}.npz")
}

pub fn ground_truth_file(index: usize) -> String {
    format!("{GROUND_TRUTH_DIR}/episode_{index:06}.npz")
}

pub fn ground_truth_info_file(index: usize) -> String {
    format!("{GROUND_TRUTH_DIR}/episode_{index:06}.json")
}

/// Metres to stored millimetres: rounded, saturating at the u16 range; non-finite or negative
/// depth (no return) becomes 0.
pub fn depth_to_mm(depth_m: f32) -> u16 {
    if depth_m.is_finite() && depth_m > 0.0 {
        (depth_m * DEPTH_UNITS_PER_METRE)
            .round()
            .min(u16::MAX as f32) as u16
    } else {
        0
    }
}

pub fn depth_from_mm(depth_mm: u16) -> f32 {
    depth_mm as f32 / DEPTH_UNITS_PER_METRE
}

/// How npz entries are compressed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Compression {
    /// Deflate level 1 (fastest) ..= 9 (smallest); 0 stores the arrays uncompressed.
    pub level: u32,
}

impl Default for Compression {
    /// Level 1: at 30 Hz with both cameras it writes about 960 frames/s against 565 at zlib's
    /// default 6, for 1.9x the size (plumbing-measurements.md).
    fn default() -> Self {
        Compression { level: 1 }
    }
}

impl Compression {
    /// Whether the level is one deflate knows (0 ..= 9).
    pub fn check(self) -> Result<(), String> {
        self.file_options().map(|_| ())
    }

    fn file_options(self) -> Result<SimpleFileOptions, String> {
        let fixed_time = SimpleFileOptions::default().last_modified_time(DateTime::default());
        match self.level {
            0 => Ok(fixed_time.compression_method(CompressionMethod::Stored)),
            1..=9 => Ok(fixed_time
                .compression_method(CompressionMethod::Deflated)
                .compression_level(Some(self.level as i64))),
            other => Err(format!("compression level must be 0..=9, got {other}")),
        }
    }
}

/// Adds arrays to an in-memory npz in schema order, checking each shape against the schema.
struct NpzBuilder<'a> {
    path: &'a Path,
    extents: Extents,
    writer: NpzWriter<Cursor<Vec<u8>>>,
}

impl<'a> NpzBuilder<'a> {
    fn new(
        path: &'a Path,
        extents: Extents,
        compression: Compression,
    ) -> Result<Self, FormatError> {
        let options = compression
            .file_options()
            .map_err(|reason| FormatError::invalid(path, "compression.level", reason))?;
        Ok(NpzBuilder {
            path,
            extents,
            writer: NpzWriter::new_with_options(Cursor::new(Vec::new()), options),
        })
    }

    fn add<T: WritableElement>(&mut self, field: &Field, data: &[T]) -> Result<(), FormatError> {
        let shape = self.extents.shape_of(field);
        let view = ArrayView::from_shape(IxDyn(&shape), data).map_err(|_| FormatError::Write {
            path: self.path.to_path_buf(),
            field: field.name.to_string(),
            reason: format!("{} values do not fill the shape {shape:?}", data.len()),
        })?;
        self.writer
            .add_array(field.name, &view)
            .map_err(|e| write_error(self.path, field.name, e))
    }

    fn finish(self) -> Result<Vec<u8>, FormatError> {
        self.writer
            .finish()
            .map(Cursor::into_inner)
            .map_err(|e| write_error(self.path, "(archive)", e))
    }
}

fn write_error(path: &Path, field: &str, error: WriteNpzError) -> FormatError {
    FormatError::Write {
        path: path.to_path_buf(),
        field: field.to_string(),
        reason: error.to_string(),
    }
}

fn episode_field(name: &str) -> &'static Field {
    EPISODE_FIELDS
        .iter()
        .find(|f| f.name == name)
        .expect("field name from the schema")
}

fn ground_truth_field(name: &str) -> &'static Field {
    GROUND_TRUTH_FIELDS
        .iter()
        .find(|f| f.name == name)
        .expect("field name from the schema")
}

/// The extents of an in-memory episode (its camera sizes come from its images).
pub fn episode_extents(episode: &Episode) -> Extents {
    Extents {
        frames: episode.len(),
        static_hw: (episode.static_cam.height, episode.static_cam.width),
        gripper_hw: (episode.gripper_cam.height, episode.gripper_cam.width),
        objects: episode
            .ground_truth
            .as_ref()
            .map_or(0, |gt| gt.object_names.len()),
    }
}

/// Encodes an episode's recorded part (not its ground truth) as npz bytes; `path` is only used
/// in error messages.
pub fn encode_episode(
    path: &Path,
    episode: &Episode,
    compression: Compression,
) -> Result<Vec<u8>, FormatError> {
    let extents = episode_extents(episode);
    let mut npz = NpzBuilder::new(path, extents, compression)?;
    let frames = &episode.frames;
    let column = |name: &str| episode_field(name);
    let indices: Vec<i64> = frames.iter().map(|f| f.frame_index as i64).collect();
    npz.add(column("frame_index"), &indices)?;
    npz.add(column("time"), &per_frame(frames, |f| [f.time]))?;
    npz.add(column("tcp_pos"), &per_frame(frames, |f| f.robot.tcp_pos))?;
    npz.add(
        column("tcp_quat_xyzw"),
        &per_frame(frames, |f| f.robot.tcp_quat_xyzw),
    )?;
    npz.add(
        column("tcp_euler"),
        &per_frame(frames, |f| f.robot.tcp_euler),
    )?;
    npz.add(
        column("gripper_width"),
        &per_frame(frames, |f| [f.robot.gripper_width]),
    )?;
    npz.add(
        column("gripper_closed"),
        &per_frame(frames, |f| [f.robot.gripper_closed]),
    )?;
    npz.add(column("joints"), &per_frame(frames, |f| f.robot.joints))?;
    npz.add(column("actions"), &per_frame(frames, |f| f.action_abs))?;
    npz.add(column("rel_actions"), &per_frame(frames, |f| f.action_rel))?;
    let to_mm = |depth: &[f32]| depth.iter().map(|&d| depth_to_mm(d)).collect::<Vec<u16>>();
    npz.add(column("rgb_static"), &episode.static_cam.rgb)?;
    npz.add(column("depth_static_mm"), &to_mm(&episode.static_cam.depth))?;
    npz.add(column("rgb_gripper"), &episode.gripper_cam.rgb)?;
    npz.add(
        column("depth_gripper_mm"),
        &to_mm(&episode.gripper_cam.depth),
    )?;
    npz.finish()
}

/// One row per frame, concatenated.
fn per_frame<T: Copy, const N: usize>(
    frames: &[FrameState],
    row: impl Fn(&FrameState) -> [T; N],
) -> Vec<T> {
    frames.iter().flat_map(row).collect()
}

/// Encodes an episode's ground truth as npz bytes and its JSON companion.
pub fn encode_ground_truth(
    path: &Path,
    episode: &Episode,
    seed: Option<u64>,
    compression: Compression,
) -> Result<(Vec<u8>, GroundTruthInfo), FormatError> {
    let gt = episode
        .ground_truth
        .as_ref()
        .ok_or_else(|| FormatError::invalid(path, "ground_truth", "the episode has none"))?;
    let extents = episode_extents(episode);
    let mut npz = NpzBuilder::new(path, extents, compression)?;
    let to_u16 = |field: &str, seg: &[u32]| -> Result<Vec<u16>, FormatError> {
        seg.iter()
            .map(|&id| {
                u16::try_from(id).map_err(|_| {
                    FormatError::invalid(path, field, format!("segment id {id} exceeds u16"))
                })
            })
            .collect()
    };
    npz.add(
        ground_truth_field("seg_static"),
        &to_u16("seg_static", &gt.static_seg)?,
    )?;
    npz.add(
        ground_truth_field("seg_gripper"),
        &to_u16("seg_gripper", &gt.gripper_seg)?,
    )?;
    let poses: Vec<f64> = gt.object_poses.iter().flatten().copied().collect();
    npz.add(ground_truth_field("object_poses"), &poses)?;
    npz.add(ground_truth_field("object_in_grip"), &gt.object_in_grip)?;
    if !gt.drawer_opening.is_empty() {
        npz.add(ground_truth_field("drawer_opening"), &gt.drawer_opening)?;
    }
    let info = GroundTruthInfo {
        episode: episode.index,
        frames: episode.len(),
        seed,
        objects: gt.object_names.clone(),
        segments: gt
            .seg_names
            .iter()
            .map(|(id, name)| Segment {
                id: *id,
                name: name.clone(),
            })
            .collect(),
        events: gt.events.clone(),
    };
    Ok((npz.finish()?, info))
}

/// Ground truth rebuilt from its npz arrays and JSON companion (see [`crate::reader`]).
pub(crate) fn ground_truth_from_parts(
    info: GroundTruthInfo,
    static_seg: Vec<u16>,
    gripper_seg: Vec<u16>,
    poses: Vec<f64>,
    in_grip: Vec<bool>,
    drawer_opening: Vec<f64>,
) -> GroundTruth {
    GroundTruth {
        static_seg: static_seg.into_iter().map(u32::from).collect(),
        gripper_seg: gripper_seg.into_iter().map(u32::from).collect(),
        seg_names: info.segments.into_iter().map(|s| (s.id, s.name)).collect(),
        object_names: info.objects,
        object_poses: poses
            .chunks_exact(7)
            .map(|c| c.try_into().expect("chunks of 7"))
            .collect(),
        object_in_grip: in_grip,
        drawer_opening,
        events: info.events,
    }
}

/// Pretty JSON with a trailing newline.
pub fn to_json_bytes<T: Serialize>(path: &Path, value: &T) -> Result<Vec<u8>, FormatError> {
    let mut bytes = serde_json::to_vec_pretty(value).map_err(|source| FormatError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    bytes.push(b'\n');
    Ok(bytes)
}

/// Writes `bytes` to a temporary sibling of `path`, syncs it and renames it over `path`
/// ([`vapo_io::io::write_atomic`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FormatError> {
    vapo_io::io::write_atomic(path, bytes).map_err(|e| FormatError::io(path, e))
}

/// Removes temporaries a crashed writer left in `dir`; returns how many.
pub fn remove_stale_temporaries(dir: &Path) -> Result<usize, FormatError> {
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(FormatError::io(dir, e)),
    };
    let mut removed = 0;
    for entry in entries {
        let entry = entry.map_err(|e| FormatError::io(dir, e))?;
        if vapo_io::io::is_temporary(&entry.file_name().to_string_lossy()) {
            std::fs::remove_file(entry.path()).map_err(|e| FormatError::io(&entry.path(), e))?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// Creates `dir/episodes` and `dir/ground_truth`.
pub fn create_dataset_dirs(dir: &Path) -> Result<(), FormatError> {
    for sub in [EPISODES_DIR, GROUND_TRUTH_DIR] {
        let path = dir.join(sub);
        std::fs::create_dir_all(&path).map_err(|e| FormatError::io(&path, e))?;
    }
    Ok(())
}

/// Writes an episode's files into the dataset folder `dir` (ground truth first, the episode npz
/// last) and returns its manifest entry, with the files' checksums.
pub fn write_episode_files(
    dir: &Path,
    episode: &Episode,
    seed: Option<u64>,
    compression: Compression,
) -> Result<EpisodeEntry, FormatError> {
    let mut sha256 = BTreeMap::new();
    let mut write = |name: String, bytes: Vec<u8>| -> Result<(), FormatError> {
        write_atomic(&dir.join(&name), &bytes)?;
        sha256.insert(name, vapo_io::io::sha256_hex(&bytes));
        Ok(())
    };
    let file = episode_file(episode.index);
    let ground_truth = match &episode.ground_truth {
        Some(_) => {
            let npz_name = ground_truth_file(episode.index);
            let (bytes, info) =
                encode_ground_truth(&dir.join(&npz_name), episode, seed, compression)?;
            write(npz_name.clone(), bytes)?;
            let info_name = ground_truth_info_file(episode.index);
            let info_bytes = to_json_bytes(&dir.join(&info_name), &info)?;
            write(info_name, info_bytes)?;
            Some(npz_name)
        }
        None => None,
    };
    write(
        file.clone(),
        encode_episode(&dir.join(&file), episode, compression)?,
    )?;
    Ok(EpisodeEntry {
        index: episode.index,
        frames: episode.len(),
        file,
        ground_truth,
        seed,
        sha256,
    })
}

pub fn write_manifest(dir: &Path, manifest: &Manifest) -> Result<(), FormatError> {
    let path = dir.join(MANIFEST_FILE);
    write_atomic(&path, &to_json_bytes(&path, manifest)?)
}
