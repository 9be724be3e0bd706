//! Reading play data back, checking every key, dtype, shape and value range against the schema in
//! [`crate::format`] and each file against the checksum the manifest recorded; every error names
//! the file and the field.

use std::collections::BTreeSet;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use ndarray::{ArrayD, IxDyn, OwnedRepr};
use ndarray_npy::{NpzReader, ReadNpyError, ReadNpzError, ReadableElement};
use vapo_sim::env::RobotState;

use crate::episode::{CameraFrames, Episode, FrameState, GroundTruth};
use crate::format::{
    depth_from_mm, ground_truth_from_parts, ground_truth_info_of, Cameras, EpisodeEntry, Extents,
    Field, FormatError, GroundTruthInfo, Manifest, EPISODE_FIELDS, FORMAT_NAME, FORMAT_VERSION,
    GROUND_TRUTH_FIELDS, MANIFEST_FILE, OLDEST_FORMAT_VERSION,
};

/// Largest accepted deviation of a stored quaternion's norm from 1.
const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;
/// Relative actions are clipped to [-1, 1]; this allows for rounding.
const REL_ACTION_TOLERANCE: f64 = 1e-9;

/// A play-data folder opened through its manifest.
#[derive(Clone, Debug)]
pub struct Dataset {
    dir: PathBuf,
    manifest: Manifest,
}

impl Dataset {
    /// Reads and checks `dir/manifest.json`; episodes are read on demand.
    pub fn open(dir: impl AsRef<Path>) -> Result<Dataset, FormatError> {
        let dir = dir.as_ref().to_path_buf();
        let manifest = read_manifest(&dir.join(MANIFEST_FILE))?;
        Ok(Dataset { dir, manifest })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.manifest.episodes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.manifest.episodes.is_empty()
    }

    /// Total number of frames over all episodes.
    pub fn frames(&self) -> usize {
        self.manifest.episodes.iter().map(|e| e.frames).sum()
    }

    /// Episode `index` (its recorded part, without ground truth), with both calibrations.
    pub fn episode(&self, index: usize) -> Result<Episode, FormatError> {
        let entry = self.entry(index)?;
        let path = self.dir.join(&entry.file);
        decode_episode(
            &path,
            self.read_checked(entry, &entry.file)?,
            &self.manifest.cameras,
            Some(entry.frames),
            entry.index,
        )
    }

    /// Checks every file of episode `index` against the checksums the manifest recorded
    /// (format version 2; a version 1 dataset has none to check).
    pub fn verify_episode(&self, index: usize) -> Result<(), FormatError> {
        let entry = self.entry(index)?;
        for file in entry.files() {
            self.read_checked(entry, &file)?;
        }
        Ok(())
    }

    /// The bytes of `file`, one of `entry`'s files, checked against its recorded checksum.
    fn read_checked(&self, entry: &EpisodeEntry, file: &str) -> Result<Vec<u8>, FormatError> {
        let path = self.dir.join(file);
        let bytes = std::fs::read(&path).map_err(|e| FormatError::io(&path, e))?;
        if let Some(expected) = entry.sha256.get(file) {
            let record = self.dir.join(MANIFEST_FILE);
            vapo_io::io::check_sha256(&bytes, expected, &record.to_string_lossy())
                .map_err(|source| FormatError::Checksum { path, source })?;
        }
        Ok(bytes)
    }

    /// The ground truth of episode `index` (evaluation only: never feed it to a learner).
    pub fn ground_truth(&self, index: usize) -> Result<GroundTruth, FormatError> {
        let entry = self.entry(index)?;
        let manifest_path = self.dir.join(MANIFEST_FILE);
        let file = entry.ground_truth.as_ref().ok_or_else(|| {
            FormatError::invalid(
                &manifest_path,
                &format!("episodes[{index}].ground_truth"),
                "this dataset has no ground truth (imported data)",
            )
        })?;
        let info_file = ground_truth_info_of(file);
        decode_ground_truth(
            (&self.dir.join(file), self.read_checked(entry, file)?),
            (
                &self.dir.join(&info_file),
                self.read_checked(entry, &info_file)?,
            ),
            &self.manifest.cameras,
            entry.frames,
            entry.index,
        )
    }

    fn entry(&self, index: usize) -> Result<&crate::format::EpisodeEntry, FormatError> {
        self.manifest.episodes.get(index).ok_or_else(|| {
            FormatError::invalid(
                &self.dir.join(MANIFEST_FILE),
                "episodes",
                format!(
                    "there is no episode {index} (the dataset has {})",
                    self.len()
                ),
            )
        })
    }
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, FormatError> {
    let bytes = std::fs::read(path).map_err(|e| FormatError::io(path, e))?;
    parse_json(path, &bytes)
}

fn parse_json<T: serde::de::DeserializeOwned>(path: &Path, bytes: &[u8]) -> Result<T, FormatError> {
    serde_json::from_slice(bytes).map_err(|source| FormatError::Json {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads a manifest and checks its format name and version, its calibrations and that the
/// episode list is numbered 0, 1, 2, ...
pub fn read_manifest(path: &Path) -> Result<Manifest, FormatError> {
    let manifest: Manifest = read_json(path)?;
    if manifest.format != FORMAT_NAME {
        return Err(FormatError::invalid(
            path,
            "format",
            format!("expected {FORMAT_NAME:?}, got {:?}", manifest.format),
        ));
    }
    if !(OLDEST_FORMAT_VERSION..=FORMAT_VERSION).contains(&manifest.format_version) {
        return Err(FormatError::invalid(
            path,
            "format_version",
            format!(
                "this reader reads versions {OLDEST_FORMAT_VERSION} to {FORMAT_VERSION}, the \
                 file is version {}",
                manifest.format_version
            ),
        ));
    }
    if !(manifest.fps.is_finite() && manifest.fps > 0.0) {
        return Err(FormatError::invalid(
            path,
            "fps",
            format!("must be > 0, got {}", manifest.fps),
        ));
    }
    for (name, calibration) in [
        ("cameras.static", &manifest.cameras.static_camera),
        ("cameras.gripper", &manifest.cameras.gripper),
    ] {
        calibration
            .camera(&vapo_sim::math::Iso::identity())
            .map_err(|reason| FormatError::invalid(path, name, reason))?;
    }
    for (position, entry) in manifest.episodes.iter().enumerate() {
        if entry.index != position {
            return Err(FormatError::invalid(
                path,
                &format!("episodes[{position}].index"),
                format!("expected {position}, got {}", entry.index),
            ));
        }
        let files = [
            ("file", Some(&entry.file)),
            ("ground_truth", entry.ground_truth.as_ref()),
        ];
        for (field, name) in files {
            if let Some(name) = name.filter(|n| !vapo_io::io::stays_inside(n)) {
                return Err(FormatError::invalid(
                    path,
                    &format!("episodes[{position}].{field}"),
                    format!("{name:?} points outside the dataset folder"),
                ));
            }
        }
        check_checksums(path, position, entry, manifest.format_version)?;
    }
    Ok(manifest)
}

/// Version 2 records a SHA-256 (64 hex digits) for exactly the files of each episode;
/// version 1 records none.
fn check_checksums(
    path: &Path,
    position: usize,
    entry: &EpisodeEntry,
    version: u32,
) -> Result<(), FormatError> {
    let field = format!("episodes[{position}].sha256");
    let recorded: Vec<&String> = entry.sha256.keys().collect();
    let files = entry.files();
    let expected: Vec<&String> = match version {
        1 => Vec::new(),
        _ => {
            let mut sorted: Vec<&String> = files.iter().collect();
            sorted.sort();
            sorted
        }
    };
    if recorded != expected {
        return Err(FormatError::invalid(
            path,
            &field,
            format!(
                "format version {version} records the checksums of {expected:?}, this entry \
                 of {recorded:?}"
            ),
        ));
    }
    match entry.sha256.iter().find(|(_, digest)| {
        !(digest.len() == 64
            && digest
                .bytes()
                .all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f')))
    }) {
        Some((file, digest)) => Err(FormatError::invalid(
            path,
            &field,
            format!("{file:?}: {digest:?} is not a SHA-256 (64 lowercase hex digits)"),
        )),
        None => Ok(()),
    }
}

/// An npz in memory whose key set has been checked against a schema.
struct CheckedNpz {
    path: PathBuf,
    npz: NpzReader<Cursor<Vec<u8>>>,
    names: BTreeSet<String>,
}

impl CheckedNpz {
    /// `bytes` are the contents of the file at `path` (named in errors).
    fn open(path: &Path, bytes: Vec<u8>, schema: &[Field]) -> Result<CheckedNpz, FormatError> {
        let archive_error = |e: ReadNpzError| FormatError::Archive {
            path: path.to_path_buf(),
            reason: e.to_string(),
        };
        let mut npz = NpzReader::new(Cursor::new(bytes)).map_err(archive_error)?;
        let names: BTreeSet<String> = npz.names().map_err(archive_error)?.into_iter().collect();
        if let Some(field) = schema
            .iter()
            .find(|f| !f.optional && !names.contains(f.name))
        {
            return Err(FormatError::MissingField {
                path: path.to_path_buf(),
                field: field.name.to_string(),
            });
        }
        if let Some(name) = names
            .iter()
            .find(|n| !schema.iter().any(|f| f.name == n.as_str()))
        {
            return Err(FormatError::UnknownField {
                path: path.to_path_buf(),
                field: name.clone(),
            });
        }
        Ok(CheckedNpz {
            path: path.to_path_buf(),
            npz,
            names,
        })
    }

    /// Reads a field, checking dtype and shape; `None` for an absent optional field.
    fn read<T: ReadableElement + Clone>(
        &mut self,
        field: &Field,
        extents: &Extents,
    ) -> Result<Option<Vec<T>>, FormatError> {
        if !self.names.contains(field.name) {
            return Ok(None);
        }
        let array = self.read_any_shape::<T>(field)?;
        let expected = extents.shape_of(field);
        if array.shape() != expected.as_slice() {
            return Err(self.shape_error(field, &expected, array.shape()));
        }
        Ok(Some(array.into_raw_vec_and_offset().0))
    }

    fn read_any_shape<T: ReadableElement + Clone>(
        &mut self,
        field: &Field,
    ) -> Result<ArrayD<T>, FormatError> {
        self.npz
            .by_name::<OwnedRepr<T>, IxDyn>(field.name)
            .map_err(|e| match e {
                ReadNpzError::Npy(ReadNpyError::WrongDescriptor(actual)) => FormatError::Dtype {
                    path: self.path.clone(),
                    field: field.name.to_string(),
                    expected: field.dtype.descriptor(),
                    actual: actual.to_string(),
                },
                other => FormatError::Corrupt {
                    path: self.path.clone(),
                    field: field.name.to_string(),
                    reason: other.to_string(),
                },
            })
            .map(|a| a.as_standard_layout().into_owned())
    }

    fn shape_error(&self, field: &Field, expected: &[usize], actual: &[usize]) -> FormatError {
        FormatError::Shape {
            path: self.path.clone(),
            field: field.name.to_string(),
            expected: format!("{:?} ({:?})", expected, field.dims),
            actual: actual.to_vec(),
        }
    }

    fn required<T: ReadableElement + Clone>(
        &mut self,
        name: &str,
        schema: &[Field],
        extents: &Extents,
    ) -> Result<Vec<T>, FormatError> {
        let field = schema_field(schema, name);
        Ok(self
            .read(field, extents)?
            .expect("required fields are checked to be present on open"))
    }
}

fn schema_field<'a>(schema: &'a [Field], name: &str) -> &'a Field {
    schema
        .iter()
        .find(|f| f.name == name)
        .expect("field name from the schema")
}

/// Reads one episode npz. Image sizes come from `cameras`; `expected_frames` (from the
/// manifest) is checked when given. The calibrations are copied into the episode.
pub fn read_episode(
    path: &Path,
    cameras: &Cameras,
    expected_frames: Option<usize>,
    index: usize,
) -> Result<Episode, FormatError> {
    let bytes = std::fs::read(path).map_err(|e| FormatError::io(path, e))?;
    decode_episode(path, bytes, cameras, expected_frames, index)
}

/// [`read_episode`] on the file's contents `bytes`.
fn decode_episode(
    path: &Path,
    bytes: Vec<u8>,
    cameras: &Cameras,
    expected_frames: Option<usize>,
    index: usize,
) -> Result<Episode, FormatError> {
    let schema = EPISODE_FIELDS;
    let mut npz = CheckedNpz::open(path, bytes, schema)?;
    let index_field = schema_field(schema, "frame_index");
    let frame_index: Vec<i64> = {
        let array = npz.read_any_shape::<i64>(index_field)?;
        let frames = match (array.shape(), expected_frames) {
            ([t], Some(expected)) if *t == expected => *t,
            ([t], None) => *t,
            (actual, expected) => {
                let expected = expected.map_or("[T]".to_string(), |t| format!("[{t}] (manifest)"));
                return Err(FormatError::Shape {
                    path: path.to_path_buf(),
                    field: index_field.name.to_string(),
                    expected,
                    actual: actual.to_vec(),
                });
            }
        };
        let values = array.into_raw_vec_and_offset().0;
        if let Some(t) = (0..frames).find(|&t| values[t] != t as i64) {
            return Err(FormatError::invalid(
                path,
                index_field.name,
                format!("frame {t} has index {}, expected {t}", values[t]),
            ));
        }
        values
    };
    let extents = cameras.extents(frame_index.len(), 0);
    let check = Checker { path };
    let time: Vec<f64> = npz.required("time", schema, &extents)?;
    check.finite("time", &time)?;
    let tcp_pos: Vec<f64> = npz.required("tcp_pos", schema, &extents)?;
    check.finite("tcp_pos", &tcp_pos)?;
    let tcp_quat: Vec<f64> = npz.required("tcp_quat_xyzw", schema, &extents)?;
    check.unit_quaternions("tcp_quat_xyzw", &tcp_quat)?;
    let tcp_euler: Vec<f64> = npz.required("tcp_euler", schema, &extents)?;
    check.finite("tcp_euler", &tcp_euler)?;
    let width: Vec<f64> = npz.required("gripper_width", schema, &extents)?;
    check.in_range("gripper_width", &width, 0.0, f64::INFINITY)?;
    let closed: Vec<bool> = npz.required("gripper_closed", schema, &extents)?;
    let joints: Vec<f64> = npz.required("joints", schema, &extents)?;
    check.no_infinity("joints", &joints)?;
    let actions: Vec<f64> = npz.required("actions", schema, &extents)?;
    check.finite("actions", &actions)?;
    let rel_actions: Vec<f64> = npz.required("rel_actions", schema, &extents)?;
    let bound = 1.0 + REL_ACTION_TOLERANCE;
    check.in_range("rel_actions", &rel_actions, -bound, bound)?;
    let static_cam = CameraFrames {
        width: cameras.static_camera.width,
        height: cameras.static_camera.height,
        rgb: npz.required("rgb_static", schema, &extents)?,
        depth: millimetres_to_metres(npz.required("depth_static_mm", schema, &extents)?),
    };
    let gripper_cam = CameraFrames {
        width: cameras.gripper.width,
        height: cameras.gripper.height,
        rgb: npz.required("rgb_gripper", schema, &extents)?,
        depth: millimetres_to_metres(npz.required("depth_gripper_mm", schema, &extents)?),
    };
    let row = |data: &[f64], t: usize, n: usize| -> Vec<f64> { data[t * n..(t + 1) * n].to_vec() };
    let frames = (0..extents.frames)
        .map(|t| FrameState {
            frame_index: t,
            time: time[t],
            robot: RobotState {
                tcp_pos: row(&tcp_pos, t, 3).try_into().expect("3 values"),
                tcp_quat_xyzw: row(&tcp_quat, t, 4).try_into().expect("4 values"),
                tcp_euler: row(&tcp_euler, t, 3).try_into().expect("3 values"),
                gripper_width: width[t],
                joints: row(&joints, t, 7).try_into().expect("7 values"),
                gripper_closed: closed[t],
            },
            action_abs: row(&actions, t, 7).try_into().expect("7 values"),
            action_rel: row(&rel_actions, t, 7).try_into().expect("7 values"),
        })
        .collect();
    Ok(Episode {
        index,
        static_calibration: Some(cameras.static_camera.clone()),
        gripper_calibration: Some(cameras.gripper.clone()),
        static_cam,
        gripper_cam,
        frames,
        ground_truth: None,
    })
}

fn millimetres_to_metres(depth_mm: Vec<u16>) -> Vec<f32> {
    depth_mm.into_iter().map(depth_from_mm).collect()
}

/// Reads an episode's ground truth: the npz and its JSON companion (`info_path`).
pub fn read_ground_truth(
    npz_path: &Path,
    info_path: &Path,
    cameras: &Cameras,
    frames: usize,
    episode: usize,
) -> Result<GroundTruth, FormatError> {
    let read = |path: &Path| std::fs::read(path).map_err(|e| FormatError::io(path, e));
    decode_ground_truth(
        (npz_path, read(npz_path)?),
        (info_path, read(info_path)?),
        cameras,
        frames,
        episode,
    )
}

/// [`read_ground_truth`] on the contents of the npz and the JSON, each with its path.
fn decode_ground_truth(
    (npz_path, npz_bytes): (&Path, Vec<u8>),
    (info_path, info_bytes): (&Path, Vec<u8>),
    cameras: &Cameras,
    frames: usize,
    episode: usize,
) -> Result<GroundTruth, FormatError> {
    let info: GroundTruthInfo = parse_json(info_path, &info_bytes)?;
    if info.episode != episode || info.frames != frames {
        return Err(FormatError::invalid(
            info_path,
            "episode/frames",
            format!(
                "describes episode {} with {} frames, the manifest says episode {episode} with \
                 {frames}",
                info.episode, info.frames
            ),
        ));
    }
    let schema = GROUND_TRUTH_FIELDS;
    let mut npz = CheckedNpz::open(npz_path, npz_bytes, schema)?;
    let extents = cameras.extents(frames, info.objects.len());
    let static_seg: Vec<u16> = npz.required("seg_static", schema, &extents)?;
    let gripper_seg: Vec<u16> = npz.required("seg_gripper", schema, &extents)?;
    let poses: Vec<f64> = npz.required("object_poses", schema, &extents)?;
    Checker { path: npz_path }.finite("object_poses", &poses)?;
    let in_grip: Vec<bool> = npz.required("object_in_grip", schema, &extents)?;
    let drawer_opening: Vec<f64> = npz
        .read(schema_field(schema, "drawer_opening"), &extents)?
        .unwrap_or_default();
    Ok(ground_truth_from_parts(
        info,
        static_seg,
        gripper_seg,
        poses,
        in_grip,
        drawer_opening,
    ))
}

/// Value checks that name the file, field and first offending element.
struct Checker<'a> {
    path: &'a Path,
}

impl Checker<'_> {
    fn first_bad(
        &self,
        field: &str,
        values: &[f64],
        bad: impl Fn(f64) -> bool,
        what: &str,
    ) -> Result<(), FormatError> {
        match values.iter().position(|&v| bad(v)) {
            Some(i) => Err(FormatError::invalid(
                self.path,
                field,
                format!("element {i} is {}, {what}", values[i]),
            )),
            None => Ok(()),
        }
    }

    fn finite(&self, field: &str, values: &[f64]) -> Result<(), FormatError> {
        self.first_bad(
            field,
            values,
            |v| !v.is_finite(),
            "expected a finite number",
        )
    }

    fn no_infinity(&self, field: &str, values: &[f64]) -> Result<(), FormatError> {
        self.first_bad(
            field,
            values,
            f64::is_infinite,
            "expected a finite number or NaN (not recorded)",
        )
    }

    fn in_range(&self, field: &str, values: &[f64], lo: f64, hi: f64) -> Result<(), FormatError> {
        self.first_bad(
            field,
            values,
            |v| !(v.is_finite() && v >= lo && v <= hi),
            &format!("expected a finite number in [{lo}, {hi}]"),
        )
    }

    fn unit_quaternions(&self, field: &str, values: &[f64]) -> Result<(), FormatError> {
        self.finite(field, values)?;
        for (t, q) in values.chunks_exact(4).enumerate() {
            let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
                return Err(FormatError::invalid(
                    self.path,
                    field,
                    format!("frame {t}: quaternion norm {norm:.6}, expected 1"),
                ));
            }
        }
        Ok(())
    }
}
