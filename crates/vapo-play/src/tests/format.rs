//! Writing episodes and reading them back, and the reader's errors on damaged files.

use std::io::{Cursor, Read};
use std::path::Path;

use ndarray::{Array1, Array2};
use ndarray_npy::WriteNpyExt;
use zip::write::SimpleFileOptions;
use zip::{ZipArchive, ZipWriter};

use super::{scratch_dir, small_cameras, synthetic_episode, ScratchDir};
use crate::episode::Episode;
use crate::format::{
    depth_from_mm, depth_to_mm, encode_episode, episode_file, ground_truth_info_file,
    write_episode_files, write_manifest, Compression, FormatError, Manifest, FORMAT_NAME,
    FORMAT_VERSION, MANIFEST_FILE,
};
use crate::reader::{read_manifest, Dataset};

const FRAMES: usize = 6;

fn write_dataset(dir: &Path, episodes: &[Episode]) -> Manifest {
    let entries = episodes
        .iter()
        .map(|e| write_episode_files(dir, e, Some(7), Compression::default()).unwrap())
        .collect();
    let manifest = Manifest {
        format: FORMAT_NAME.into(),
        format_version: FORMAT_VERSION,
        fps: 30.0,
        source: "simulation".into(),
        cameras: small_cameras(),
        scene: serde_json::json!({"kind": "test"}),
        seed: Some(7),
        config: serde_json::json!({}),
        episodes: entries,
    };
    write_manifest(dir, &manifest).unwrap();
    manifest
}

fn new_dataset(name: &str) -> (ScratchDir, Episode) {
    let dir = scratch_dir(name);
    crate::format::create_dataset_dirs(&dir).unwrap();
    let episode = synthetic_episode(0, FRAMES, 11);
    write_dataset(&dir, std::slice::from_ref(&episode));
    (dir, episode)
}

fn quantised(mut episode: Episode) -> Episode {
    for cam in [&mut episode.static_cam, &mut episode.gripper_cam] {
        for d in &mut cam.depth {
            *d = depth_from_mm(depth_to_mm(*d));
        }
    }
    episode
}

#[test]
fn episode_and_ground_truth_round_trip() {
    let (dir, episode) = new_dataset("round-trip");
    let dataset = Dataset::open(&dir).unwrap();
    assert_eq!(dataset.len(), 1);
    assert_eq!(dataset.frames(), FRAMES);
    let read = dataset.episode(0).unwrap();
    let ground_truth = dataset.ground_truth(0).unwrap();
    let expected = quantised(episode);
    assert_eq!(Some(ground_truth), expected.ground_truth);
    assert_eq!(
        read,
        Episode {
            ground_truth: None,
            ..expected
        }
    );
}

#[test]
fn depth_is_stored_to_the_millimetre() {
    assert_eq!(depth_to_mm(0.12345), 123);
    assert_eq!(depth_to_mm(0.1235), 124);
    assert_eq!(depth_to_mm(f32::NAN), 0);
    assert_eq!(depth_to_mm(-1.0), 0);
    assert_eq!(depth_to_mm(1e6), u16::MAX);
    assert!((depth_from_mm(depth_to_mm(1.2345)) - 1.2345).abs() <= 0.0005);
}

#[test]
fn encoding_is_byte_reproducible_and_level_dependent() {
    let episode = synthetic_episode(0, FRAMES, 3);
    let path = Path::new("episode.npz");
    let fast = encode_episode(path, &episode, Compression { level: 1 }).unwrap();
    assert_eq!(
        fast,
        encode_episode(path, &episode, Compression { level: 1 }).unwrap()
    );
    let stored = encode_episode(path, &episode, Compression { level: 0 }).unwrap();
    assert!(stored.len() > fast.len());
    let bad = encode_episode(path, &episode, Compression { level: 12 }).unwrap_err();
    assert!(bad.to_string().contains("compression level"), "{bad}");
}

/// Rebuilds the npz at `path` without the entries named in `drop`, then lets `add` append more.
fn rewrite_npz(path: &Path, drop: &[&str], add: impl FnOnce(&mut ZipWriter<Cursor<Vec<u8>>>)) {
    let bytes = std::fs::read(path).unwrap();
    let mut archive = ZipArchive::new(Cursor::new(bytes)).unwrap();
    let mut writer = ZipWriter::new(Cursor::new(Vec::new()));
    for i in 0..archive.len() {
        let file = archive.by_index_raw(i).unwrap();
        let name = file.name().unwrap().to_string();
        if !drop.iter().any(|d| name == format!("{d}.npy")) {
            writer.raw_copy_file(file).unwrap();
        }
    }
    add(&mut writer);
    std::fs::write(path, writer.finish().unwrap().into_inner()).unwrap();
}

fn add_array<A: WriteNpyExt>(writer: &mut ZipWriter<Cursor<Vec<u8>>>, name: &str, array: &A) {
    writer
        .start_file(format!("{name}.npy"), SimpleFileOptions::default())
        .unwrap();
    array.write_npy(writer).unwrap();
}

/// Rewrites the manifest of `dir` as format version 1, which records no checksums: the damage
/// a test made then reaches the decoder, whose checks hold for such datasets.
fn as_version_1(dir: &Path) {
    let mut manifest = read_manifest(&dir.join(MANIFEST_FILE)).unwrap();
    manifest.format_version = 1;
    for entry in &mut manifest.episodes {
        entry.sha256.clear();
    }
    write_manifest(dir, &manifest).unwrap();
}

fn episode_error(dir: &Path) -> FormatError {
    as_version_1(dir);
    Dataset::open(dir).unwrap().episode(0).unwrap_err()
}

fn episode_path(dir: &Path) -> std::path::PathBuf {
    dir.join(episode_file(0))
}

#[test]
fn truncated_file_is_reported_with_its_path() {
    let (dir, _) = new_dataset("truncated");
    let path = episode_path(&dir);
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let error = episode_error(&dir);
    assert!(
        matches!(&error, FormatError::Archive { path: p, .. } if *p == path),
        "{error}"
    );
    assert!(error.to_string().contains("truncated"), "{error}");
}

#[test]
fn corrupt_field_is_named() {
    let (dir, _) = new_dataset("corrupt");
    let path = episode_path(&dir);
    let mut bytes = std::fs::read(&path).unwrap();
    let (start, len) = {
        let mut archive = ZipArchive::new(Cursor::new(bytes.clone())).unwrap();
        let file = archive.by_name("rgb_static.npy").unwrap();
        (
            file.data_start().unwrap() as usize,
            file.compressed_size() as usize,
        )
    };
    for b in &mut bytes[start + len / 3..start + len / 3 + 16] {
        *b ^= 0x5a;
    }
    std::fs::write(&path, bytes).unwrap();
    let error = episode_error(&dir);
    assert!(
        matches!(&error, FormatError::Corrupt { field, .. } if field == "rgb_static"),
        "{error}"
    );
    assert!(error.to_string().contains(&path.display().to_string()));
}

#[test]
fn wrong_shape_is_named() {
    let (dir, _) = new_dataset("shape");
    rewrite_npz(&episode_path(&dir), &["tcp_pos"], |w| {
        add_array(w, "tcp_pos", &Array2::<f64>::zeros((FRAMES, 2)))
    });
    let error = episode_error(&dir);
    assert!(
        matches!(&error, FormatError::Shape { field, actual, .. }
            if field == "tcp_pos" && *actual == vec![FRAMES, 2]),
        "{error}"
    );
}

#[test]
fn frame_count_differing_from_the_manifest_is_a_shape_error() {
    let (dir, _) = new_dataset("frames");
    rewrite_npz(&episode_path(&dir), &["frame_index"], |w| {
        add_array(
            w,
            "frame_index",
            &Array1::<i64>::from_iter(0..FRAMES as i64 - 1),
        )
    });
    let error = episode_error(&dir);
    assert!(
        matches!(&error, FormatError::Shape { field, .. } if field == "frame_index"),
        "{error}"
    );
}

#[test]
fn wrong_dtype_is_named() {
    let (dir, _) = new_dataset("dtype");
    rewrite_npz(&episode_path(&dir), &["gripper_width"], |w| {
        add_array(w, "gripper_width", &Array1::<f32>::zeros(FRAMES))
    });
    let error = episode_error(&dir);
    assert!(
        matches!(&error, FormatError::Dtype { field, actual, .. }
            if field == "gripper_width" && actual.contains("f4")),
        "{error}"
    );
}

#[test]
fn missing_and_unknown_keys_are_named() {
    let (dir, _) = new_dataset("keys");
    let path = episode_path(&dir);
    let original = std::fs::read(&path).unwrap();
    rewrite_npz(&path, &["joints"], |_| {});
    let error = episode_error(&dir);
    assert!(
        matches!(&error, FormatError::MissingField { field, .. } if field == "joints"),
        "{error}"
    );
    std::fs::write(&path, &original).unwrap();
    rewrite_npz(&path, &[], |w| {
        add_array(w, "extra", &Array1::<f64>::zeros(1))
    });
    let error = episode_error(&dir);
    assert!(
        matches!(&error, FormatError::UnknownField { field, .. } if field == "extra"),
        "{error}"
    );
}

#[test]
fn non_finite_state_is_named() {
    let (dir, _) = new_dataset("nan");
    let mut tcp = Array2::<f64>::zeros((FRAMES, 3));
    tcp[[2, 1]] = f64::NAN;
    rewrite_npz(&episode_path(&dir), &["tcp_pos"], |w| {
        add_array(w, "tcp_pos", &tcp)
    });
    let error = episode_error(&dir);
    assert!(
        matches!(&error, FormatError::Invalid { field, reason, .. }
            if field == "tcp_pos" && reason.contains("element 7")),
        "{error}"
    );
}

#[test]
fn corrupt_ground_truth_is_named() {
    let (dir, _) = new_dataset("gt");
    let path = dir.join(crate::format::ground_truth_file(0));
    rewrite_npz(&path, &["object_in_grip"], |w| {
        add_array(w, "object_in_grip", &Array2::<u8>::zeros((FRAMES, 2)))
    });
    as_version_1(&dir);
    let error = Dataset::open(&dir).unwrap().ground_truth(0).unwrap_err();
    assert!(
        matches!(&error, FormatError::Dtype { field, .. } if field == "object_in_grip"),
        "{error}"
    );
}

#[test]
fn a_file_changed_after_writing_is_refused_naming_it_and_the_manifest() {
    let (dir, _) = new_dataset("checksum");
    let dataset = Dataset::open(&dir).unwrap();
    dataset.verify_episode(0).unwrap();
    let path = episode_path(&dir);
    let pristine = std::fs::read(&path).unwrap();
    // 64 bytes flipped in the middle of the file.
    let mut bytes = pristine.clone();
    let middle = bytes.len() / 2;
    for b in &mut bytes[middle..middle + 64] {
        *b ^= 0xff;
    }
    std::fs::write(&path, &bytes).unwrap();
    for error in [
        dataset.episode(0).unwrap_err(),
        dataset.verify_episode(0).unwrap_err(),
    ] {
        assert!(
            matches!(&error, FormatError::Checksum { path: p, .. } if *p == path),
            "{error}"
        );
        let message = error.to_string();
        assert!(
            message.contains("manifest.json") && message.contains("SHA-256"),
            "{message}"
        );
    }
    std::fs::write(&path, &pristine).unwrap();
    let info = dir.join(ground_truth_info_file(0));
    let text = std::fs::read_to_string(&info).unwrap();
    std::fs::write(&info, text.replacen("\"seed\": 7", "\"seed\": 8", 1)).unwrap();
    let error = dataset.ground_truth(0).unwrap_err();
    assert!(
        matches!(&error, FormatError::Checksum { path, .. } if *path == info),
        "{error}"
    );
    assert!(dataset.episode(0).is_ok());
}

#[test]
fn version_1_is_read_without_checksums_and_version_2_requires_them() {
    let (dir, episode) = new_dataset("versions");
    let path = dir.join(MANIFEST_FILE);
    let checksummed = read_manifest(&path).unwrap();
    assert_eq!(checksummed.format_version, 2);
    let files: Vec<&String> = checksummed.episodes[0].sha256.keys().collect();
    assert_eq!(
        files,
        [
            "episodes/episode_000000.npz",
            "ground_truth/episode_000000.json",
            "ground_truth/episode_000000.npz"
        ]
    );
    as_version_1(&dir);
    let old = Dataset::open(&dir).unwrap();
    assert_eq!(old.episode(0).unwrap().frames, quantised(episode).frames);
    old.verify_episode(0).unwrap();

    let mut stripped = checksummed.clone();
    stripped.episodes[0].sha256.clear();
    write_manifest(&dir, &stripped).unwrap();
    let error = Dataset::open(&dir).unwrap_err();
    assert!(
        matches!(&error, FormatError::Invalid { field, .. } if field == "episodes[0].sha256"),
        "{error}"
    );
    let mut not_hex = checksummed.clone();
    for digest in not_hex.episodes[0].sha256.values_mut() {
        *digest = digest.to_uppercase();
    }
    write_manifest(&dir, &not_hex).unwrap();
    let error = Dataset::open(&dir).unwrap_err().to_string();
    assert!(error.contains("64 lowercase hex digits"), "{error}");
}

#[test]
fn manifest_with_a_foreign_format_is_rejected() {
    let (dir, _) = new_dataset("manifest");
    let path = dir.join(crate::format::MANIFEST_FILE);
    let mut text = String::new();
    std::fs::File::open(&path)
        .unwrap()
        .read_to_string(&mut text)
        .unwrap();
    std::fs::write(
        &path,
        text.replace(
            &format!("\"format_version\": {FORMAT_VERSION}"),
            "\"format_version\": 99",
        ),
    )
    .unwrap();
    let error = Dataset::open(&dir).unwrap_err();
    assert!(
        matches!(&error, FormatError::Invalid { field, .. } if field == "format_version"),
        "{error}"
    );
}

mod fuzz {
    //! Byte mutations of every file a reader opens (episode npz, ground-truth npz and JSON,
    //! manifest, its checksums included): each read ends in the data or an error naming the
    //! damaged file, never a panic. Half the cases read a version 1 manifest, which records no
    //! checksums, so that the damage reaches the decoders.

    use super::*;
    use proptest::prelude::*;

    /// Flips, overwrites with 0xff, or truncates bytes of `bytes`.
    fn mutate(mut bytes: Vec<u8>, edits: &[(usize, u8, u8)]) -> Vec<u8> {
        for &(at, kind, value) in edits {
            if bytes.is_empty() {
                break;
            }
            let at = at % bytes.len();
            match kind % 4 {
                0 => bytes[at] ^= value.max(1),
                1 => bytes[at] = 0xff,
                2 => bytes.truncate(at),
                _ => bytes[at] = value,
            }
        }
        bytes
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, rng_seed: proptest::test_runner::RngSeed::Fixed(0), ..ProptestConfig::default() })]

        #[test]
        fn mutated_play_data_files_give_the_data_or_an_error_naming_the_file(
            file in 0usize..4,
            level in 0u32..2,
            version_1 in any::<bool>(),
            edits in proptest::collection::vec((0usize..1 << 20, 0u8..4, any::<u8>()), 1..6),
        ) {
            let dir = scratch_dir("fuzz");
            crate::format::create_dataset_dirs(&dir).unwrap();
            let episode = synthetic_episode(0, 3, 5);
            write_episode_files(&dir, &episode, Some(7), Compression { level }).unwrap();
            let mut manifest = write_dataset(&dir, std::slice::from_ref(&episode));
            manifest.episodes.truncate(1);
            if version_1 {
                as_version_1(&dir);
            }
            let name = [
                episode_file(0),
                crate::format::ground_truth_file(0),
                crate::format::ground_truth_info_file(0),
                "manifest.json".to_string(),
            ][file].clone();
            let path = dir.join(&name);
            let damaged = mutate(std::fs::read(&path).unwrap(), &edits);
            std::fs::write(&path, damaged).unwrap();
            let file_name = path.file_name().unwrap().to_string_lossy().into_owned();
            let result = Dataset::open(&dir).and_then(|d| {
                d.episode(0)?;
                d.ground_truth(0)
            });
            if let Err(e) = result {
                prop_assert!(e.to_string().contains(&file_name), "{name}: {e}");
            }
        }
    }
}
