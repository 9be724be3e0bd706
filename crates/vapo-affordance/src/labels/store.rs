//! The labelled dataset on disk (documented in docs/data-format.md, `## Labels`): per camera
//! one compressed npz per episode, and `split.json` with the train/validation split. The
//! manifest is written last and removed first, so a dataset with a manifest is complete.

use super::config::LabelConfig;
use super::error::LabelError;
use super::labeller::CameraLabels;
use crate::camera::Camera;
use crate::sample::LabelledFrame;
use ndarray::{Array1, Array2, Array3, Axis};
use ndarray_npy::{NpzReader, NpzWriter};
use rand::seq::SliceRandom;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::fs::{self, File};
use std::io::{BufReader, Cursor};
use std::path::{Path, PathBuf};

/// Name of the manifest inside a label directory.
pub const MANIFEST_FILE: &str = "split.json";
/// `format` value of the manifest.
pub const FORMAT_NAME: &str = "vapo-labels";
pub const FORMAT_VERSION: u32 = 1;

/// `split.json`: what a label directory holds and how it is split.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelManifest {
    pub format: String,
    pub version: u32,
    #[serde(rename = "static")]
    pub static_camera: CameraInfo,
    #[serde(rename = "gripper")]
    pub gripper_camera: CameraInfo,
    /// Episode indices of each split, ascending.
    pub training: Vec<usize>,
    pub validation: Vec<usize>,
    pub episodes: Vec<EpisodeEntry>,
    /// The configuration the labels were made with.
    pub config: LabelConfig,
    /// SHA-256 of what the labelled play data was recorded from: its manifest.json without
    /// the episode list (absent in labels written before it was, and in labels of episodes
    /// given one by one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub play_sha256: Option<String>,
}

/// Image size of one camera's labelled frames and the label radius they were made with.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraInfo {
    pub height: usize,
    pub width: usize,
    pub radius_px: f32,
}

/// Labelled frame counts of one episode.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeEntry {
    pub index: usize,
    pub static_frames: usize,
    pub gripper_frames: usize,
}

/// A train/validation split.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Training,
    Validation,
}

impl LabelManifest {
    pub fn camera(&self, kind: Camera) -> &CameraInfo {
        match kind {
            Camera::Static => &self.static_camera,
            Camera::Gripper => &self.gripper_camera,
        }
    }

    pub fn split(&self, split: Split) -> &[usize] {
        match split {
            Split::Training => &self.training,
            Split::Validation => &self.validation,
        }
    }
}

/// Chooses `max(1, round(fraction * n))` validation episodes (never all of them) by a seeded
/// shuffle; returns (training, validation), each ascending.
pub fn split_episodes(
    episodes: &[usize],
    fraction: f64,
    seed: u64,
) -> Result<(Vec<usize>, Vec<usize>), LabelError> {
    let n = episodes.len();
    if n < 2 {
        return Err(LabelError::TooFewEpisodes { found: n });
    }
    let n_validation = ((fraction * n as f64).round() as usize).clamp(1, n - 1);
    let mut shuffled = episodes.to_vec();
    shuffled.sort_unstable();
    shuffled.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let (validation, training) = shuffled.split_at(n_validation);
    let (mut training, mut validation) = (training.to_vec(), validation.to_vec());
    training.sort_unstable();
    validation.sort_unstable();
    Ok((training, validation))
}

/// `dir/<camera>/episode_<index>.npz`.
pub fn episode_path(dir: &Path, kind: Camera, episode: usize) -> PathBuf {
    dir.join(kind.name())
        .join(format!("episode_{episode:06}.npz"))
}

/// Writes `bytes` through a temporary file renamed into place.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), LabelError> {
    vapo_io::io::write_atomic(path, bytes).map_err(|source| LabelError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Removes the manifest so that a half-rewritten directory never looks complete.
pub(super) fn begin_dataset(dir: &Path) -> Result<(), LabelError> {
    for kind in Camera::BOTH {
        let sub = dir.join(kind.name());
        fs::create_dir_all(&sub).map_err(|source| LabelError::Io { path: sub, source })?;
    }
    let manifest = dir.join(MANIFEST_FILE);
    match fs::remove_file(&manifest) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(LabelError::Io {
            path: manifest,
            source: e,
        }),
        _ => Ok(()),
    }
}

/// Removes the episode files of `dir` that are not of `episodes` (left by an earlier
/// labelling of more episodes), so that the folder holds what its manifest says.
pub(super) fn remove_other_episodes(dir: &Path, episodes: &[usize]) -> Result<(), LabelError> {
    for kind in Camera::BOTH {
        let sub = dir.join(kind.name());
        let keep: Vec<PathBuf> = episodes
            .iter()
            .map(|&e| episode_path(dir, kind, e))
            .collect();
        let entries = fs::read_dir(&sub).map_err(|source| LabelError::Io {
            path: sub.clone(),
            source,
        })?;
        for entry in entries {
            let path = entry
                .map_err(|source| LabelError::Io {
                    path: sub.clone(),
                    source,
                })?
                .path();
            let name = path.file_name().unwrap_or_default().to_string_lossy();
            if name.starts_with("episode_") && name.ends_with(".npz") && !keep.contains(&path) {
                fs::remove_file(&path).map_err(|source| LabelError::Io { path, source })?;
            }
        }
    }
    Ok(())
}

pub(super) fn write_manifest(dir: &Path, manifest: &LabelManifest) -> Result<(), LabelError> {
    let path = dir.join(MANIFEST_FILE);
    let mut json = serde_json::to_vec_pretty(manifest).map_err(|source| LabelError::Json {
        path: path.clone(),
        source,
    })?;
    json.push(b'\n');
    write_atomically(&path, &json)
}

/// Writes one camera's labels of one episode: `gray` (N, H, W) u8, `frame_index` (N) u32,
/// `centre_offsets` (N + 1) u32 and `centres` (K, 2) f32 (row, col).
pub(super) fn write_camera_labels(path: &Path, labels: &CameraLabels) -> Result<(), LabelError> {
    let npz_error = |field: &str, e: ndarray_npy::WriteNpzError| LabelError::Npz {
        path: path.to_path_buf(),
        field: field.to_string(),
        reason: e.to_string(),
    };
    let n = labels.len();
    let gray = Array3::from_shape_vec((n, labels.height, labels.width), labels.gray.clone())
        .expect("labeller builds N x H x W pixels");
    let frame_index: Array1<u32> = labels.frame_index.iter().map(|&t| t as u32).collect();
    let mut offsets = Vec::with_capacity(n + 1);
    offsets.push(0u32);
    for frame in &labels.centres {
        offsets.push(offsets[offsets.len() - 1] + frame.len() as u32);
    }
    let flat: Vec<f32> = labels.centres.iter().flatten().flatten().copied().collect();
    let centres = Array2::from_shape_vec((flat.len() / 2, 2), flat).expect("pairs");
    // A fixed entry timestamp keeps runs byte-identical: zip stamps the current time once
    // its `time` feature is on, which tch turns on.
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated)
        .last_modified_time(zip::DateTime::default());
    let mut npz = NpzWriter::new_with_options(Cursor::new(Vec::new()), options);
    npz.add_array("gray", &gray)
        .map_err(|e| npz_error("gray", e))?;
    npz.add_array("frame_index", &frame_index)
        .map_err(|e| npz_error("frame_index", e))?;
    npz.add_array("centre_offsets", &Array1::from(offsets))
        .map_err(|e| npz_error("centre_offsets", e))?;
    npz.add_array("centres", &centres)
        .map_err(|e| npz_error("centres", e))?;
    let bytes = npz
        .finish()
        .map_err(|e| npz_error("(zip directory)", e))?
        .into_inner();
    write_atomically(path, &bytes)
}

/// Reads and checks `split.json`.
pub fn read_manifest(dir: &Path) -> Result<LabelManifest, LabelError> {
    let path = dir.join(MANIFEST_FILE);
    let file = File::open(&path).map_err(|source| LabelError::Io {
        path: path.clone(),
        source,
    })?;
    let manifest: LabelManifest =
        serde_json::from_reader(BufReader::new(file)).map_err(|source| LabelError::Json {
            path: path.clone(),
            source,
        })?;
    let format_error = |field: &str, reason: String| LabelError::Format {
        path: path.clone(),
        field: field.to_string(),
        reason,
    };
    if manifest.format != FORMAT_NAME || manifest.version != FORMAT_VERSION {
        return Err(format_error(
            "format/version",
            format!(
                "expected {FORMAT_NAME} version {FORMAT_VERSION}, got {} version {}",
                manifest.format, manifest.version
            ),
        ));
    }
    for split in [Split::Training, Split::Validation] {
        if let Some(missing) = manifest
            .split(split)
            .iter()
            .find(|e| !manifest.episodes.iter().any(|entry| entry.index == **e))
        {
            return Err(format_error(
                &format!("{split:?}").to_lowercase(),
                format!("episode {missing} is not listed in episodes"),
            ));
        }
    }
    if let Some(shared) = manifest
        .validation
        .iter()
        .find(|e| manifest.training.contains(e))
    {
        return Err(format_error(
            "validation",
            format!(
                "episode {shared} is also a training episode: validation would score the \
                 model on frames it trained on"
            ),
        ));
    }
    for split in [Split::Training, Split::Validation] {
        let episodes = manifest.split(split);
        if let Some(twice) = episodes
            .iter()
            .enumerate()
            .find(|(i, e)| episodes[..*i].contains(e))
        {
            return Err(format_error(
                &format!("{split:?}").to_lowercase(),
                format!("episode {} is listed twice", twice.1),
            ));
        }
    }
    Ok(manifest)
}

/// The labelled frames of one camera in one split, episode by episode, keeping every
/// `frame_stride`-th frame of each episode from its first (1: all). Every file is still
/// read and checked in full; the stride only bounds what stays in memory.
pub fn read_split(
    dir: &Path,
    kind: Camera,
    split: Split,
    frame_stride: usize,
) -> Result<Vec<LabelledFrame>, LabelError> {
    let manifest = read_manifest(dir)?;
    let stride = frame_stride.max(1);
    let mut frames = Vec::new();
    for &episode in manifest.split(split) {
        let file = read_episode(dir, &manifest, kind, episode)?;
        frames.extend(file.frames.into_iter().step_by(stride));
    }
    Ok(frames)
}

/// One camera's labels of one episode as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeFile {
    /// The recorded frame each labelled frame comes from.
    pub frame_index: Vec<usize>,
    pub frames: Vec<LabelledFrame>,
}

/// Reads and checks one camera's file of one episode against `split.json`.
pub fn read_episode(
    dir: &Path,
    manifest: &LabelManifest,
    kind: Camera,
    episode: usize,
) -> Result<EpisodeFile, LabelError> {
    let entry = manifest
        .episodes
        .iter()
        .find(|e| e.index == episode)
        .ok_or_else(|| LabelError::Format {
            path: dir.join(MANIFEST_FILE),
            field: "episodes".into(),
            reason: format!("episode {episode} is not listed"),
        })?;
    let path = episode_path(dir, kind, episode);
    let format_error = |field: &str, reason: String| LabelError::Format {
        path: path.clone(),
        field: field.to_string(),
        reason,
    };
    let file = File::open(&path).map_err(|source| LabelError::Io {
        path: path.clone(),
        source,
    })?;
    let mut npz = NpzReader::new(BufReader::new(file))
        .map_err(|e| format_error("(zip directory)", e.to_string()))?;
    let gray: Array3<u8> = npz
        .by_name("gray")
        .map_err(|e| format_error("gray", e.to_string()))?;
    let frame_index: Array1<u32> = npz
        .by_name("frame_index")
        .map_err(|e| format_error("frame_index", e.to_string()))?;
    let offsets: Array1<u32> = npz
        .by_name("centre_offsets")
        .map_err(|e| format_error("centre_offsets", e.to_string()))?;
    let centres: Array2<f32> = npz
        .by_name("centres")
        .map_err(|e| format_error("centres", e.to_string()))?;

    let info = manifest.camera(kind);
    let &[n, height, width] = gray.shape() else {
        unreachable!("Array3 has three axes")
    };
    if (height, width) != (info.height, info.width) {
        return Err(format_error(
            "gray",
            format!(
                "shape ({n}, {height}, {width}) but {MANIFEST_FILE} says {}x{} images",
                info.height, info.width
            ),
        ));
    }
    let expected_frames = match kind {
        Camera::Static => entry.static_frames,
        Camera::Gripper => entry.gripper_frames,
    };
    if expected_frames != n {
        return Err(format_error(
            "gray",
            format!("{n} frames but {MANIFEST_FILE} lists {expected_frames}"),
        ));
    }
    if frame_index.len() != n {
        return Err(format_error(
            "frame_index",
            format!("length {} but gray has {n} frames", frame_index.len()),
        ));
    }
    if offsets.len() != n + 1 {
        return Err(format_error(
            "centre_offsets",
            format!(
                "length {} but expected frames + 1 = {}",
                offsets.len(),
                n + 1
            ),
        ));
    }
    if centres.shape()[1] != 2 {
        return Err(format_error(
            "centres",
            format!("shape {:?}, expected (K, 2)", centres.shape()),
        ));
    }
    let k = centres.shape()[0];
    let offsets_ok = offsets[0] == 0
        && offsets.windows(2).into_iter().all(|w| w[0] <= w[1])
        && offsets[n] as usize == k;
    if !offsets_ok {
        return Err(format_error(
            "centre_offsets",
            format!("must rise from 0 to the {k} centres"),
        ));
    }
    if centres.iter().any(|c| !c.is_finite()) {
        return Err(format_error("centres", "non-finite value".into()));
    }

    let frames = (0..n)
        .map(|i| LabelledFrame {
            height,
            width,
            gray: gray.index_axis(Axis(0), i).iter().copied().collect(),
            centres: (offsets[i] as usize..offsets[i + 1] as usize)
                .map(|c| [centres[[c, 0]], centres[[c, 1]]])
                .collect(),
            episode,
        })
        .collect();
    Ok(EpisodeFile {
        frame_index: frame_index.iter().map(|&t| t as usize).collect(),
        frames,
    })
}
