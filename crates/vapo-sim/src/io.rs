//! Crash-safe file writing: a file appears complete or not at all.

use std::io::Write;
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

#[cfg(test)]
mod tests {
    use super::stays_inside;

    #[test]
    fn only_relative_paths_without_parent_steps_stay_inside() {
        assert!(stays_inside("episodes/episode_000000.npz"));
        assert!(stays_inside("epoch_0001.safetensors"));
        for outside in ["", "../x.npz", "/etc/passwd", "episodes/../../x", "./"] {
            assert!(!stays_inside(outside), "{outside}");
        }
    }
}
