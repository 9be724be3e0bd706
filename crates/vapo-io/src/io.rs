//! Crash-safe file writing (a file appears complete or not at all) and the SHA-256 checksums
//! that datasets and checkpoints record of their files, so a file damaged after it was written
//! is refused by name instead of read.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// The temporary name a file is written under before it is renamed into place.
pub fn temp_path(path: &Path) -> PathBuf {
    let mut name = path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(format!(".tmp{}", std::process::id()));
    path.with_file_name(name)
}

/// Whether `name` is a [`temp_path`] name, `<name>.tmp<pid>`: a write that never finished
/// when its process has gone.
pub fn is_temporary(name: &str) -> bool {
    name.rsplit_once(".tmp").is_some_and(|(stem, pid)| {
        !stem.is_empty() && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit())
    })
}

/// Writes `bytes` to a temporary file beside `path`, syncs it, then renames it over `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |tmp| {
        let mut file = std::fs::File::create(tmp)?;
        file.write_all(bytes)
    })
}

/// Lets `write` create the file at a temporary path beside `path` (for writers that take a
/// path, such as libtorch's), syncs it, then renames it over `path`; on failure the temporary
/// file is removed and `path` is untouched.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&Path) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let tmp = temp_path(path);
    let result = (|| {
        write(&tmp)?;
        std::fs::File::open(&tmp)?.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Whether `name`, a path recorded inside a folder's own index file (a manifest, a
/// checkpoint record), stays inside that folder: relative, with no `..` and no root or drive.
pub fn stays_inside(name: &str) -> bool {
    let path = Path::new(name);
    !name.is_empty()
        && path
            .components()
            .all(|c| matches!(c, std::path::Component::Normal(_)))
}

/// SHA-256 fed piece by piece, finished as 64 lowercase hex digits.
#[derive(Clone, Debug, Default)]
pub struct Sha256(sha2::Sha256);

impl Sha256 {
    pub fn update(&mut self, bytes: &[u8]) {
        sha2::Digest::update(&mut self.0, bytes);
    }

    pub fn finish(self) -> String {
        sha2::Digest::finalize(self.0)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }
}

/// SHA-256 of `bytes` as 64 lowercase hex digits: what `sha256sum FILE` and Python's
/// `hashlib.sha256(open(FILE, "rb").read()).hexdigest()` print for the file.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let mut hasher = Sha256::default();
    hasher.update(bytes);
    hasher.finish()
}

/// SHA-256 of a file's contents, read in pieces.
pub fn sha256_file(path: &Path) -> std::io::Result<String> {
    let mut file = std::fs::File::open(path)?;
    let mut hasher = Sha256::default();
    let mut buffer = vec![0u8; 1 << 20];
    loop {
        match file.read(&mut buffer)? {
            0 => break,
            n => hasher.update(&buffer[..n]),
        }
    }
    Ok(hasher.finish())
}

/// A file whose contents are not those recorded when it was written.
#[derive(Debug, thiserror::Error)]
#[error(
    "its SHA-256 is {actual}, not the {expected} recorded in {record} when it was written: \
     the file was damaged or changed since"
)]
pub struct ChecksumMismatch {
    pub expected: String,
    pub actual: String,
    /// The file holding the record (`manifest.json`, `checkpoint.json`).
    pub record: String,
}

/// Checks `bytes` (a file's contents) against the checksum `expected` that `record` holds.
pub fn check_sha256(bytes: &[u8], expected: &str, record: &str) -> Result<(), ChecksumMismatch> {
    let actual = sha256_hex(bytes);
    if actual == expected {
        Ok(())
    } else {
        Err(ChecksumMismatch {
            expected: expected.to_string(),
            actual,
            record: record.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;

    /// A reader polling the file while it is rewritten over and over sees one whole version
    /// or the other, never a mixture or a prefix: a plain `std::fs::write` (truncate, then
    /// write) fails this.
    #[test]
    fn a_reader_never_sees_a_half_written_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("checkpoint.bin");
        let versions: [Vec<u8>; 2] = [vec![b'a'; 1 << 20], vec![b'b'; 1 << 20]];
        write_atomic(&path, &versions[0]).unwrap();
        let done = Arc::new(AtomicBool::new(false));
        let reader = {
            let (path, done, versions) = (path.clone(), done.clone(), versions.clone());
            std::thread::spawn(move || {
                let mut reads = 0;
                while !done.load(Ordering::Relaxed) {
                    let bytes = std::fs::read(&path).unwrap();
                    assert!(
                        versions.contains(&bytes),
                        "read {} bytes that are neither version",
                        bytes.len()
                    );
                    reads += 1;
                }
                reads
            })
        };
        for i in 0..200 {
            write_atomic(&path, &versions[i % 2]).unwrap();
        }
        done.store(true, Ordering::Relaxed);
        assert!(reader.join().unwrap() > 0);
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(left.len(), 1, "temporary files were left behind");
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.safetensors");
        write_atomic(&path, b"old").unwrap();
        let error = write_atomic_with(&path, |tmp| {
            std::fs::write(tmp, b"half")?;
            Err(std::io::Error::other("disk full"))
        })
        .unwrap_err();
        assert_eq!(error.to_string(), "disk full");
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn sha256_matches_the_standard_test_vector_for_bytes_and_files() {
        let abc = "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad";
        assert_eq!(sha256_hex(b"abc"), abc);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("abc");
        std::fs::write(&path, b"abc").unwrap();
        assert_eq!(sha256_file(&path).unwrap(), abc);
        assert!(check_sha256(b"abc", abc, "manifest.json").is_ok());
        let error = check_sha256(b"abd", abc, "manifest.json").unwrap_err();
        assert!(error.to_string().contains("manifest.json"), "{error}");
        assert!(error.to_string().contains(abc), "{error}");
    }

    #[test]
    fn only_relative_paths_without_parent_steps_stay_inside() {
        assert!(stays_inside("episodes/episode_000000.npz"));
        assert!(stays_inside("epoch_0001.safetensors"));
        for outside in ["", "../x.npz", "/etc/passwd", "episodes/../../x", "./"] {
            assert!(!stays_inside(outside), "{outside}");
        }
    }
}
