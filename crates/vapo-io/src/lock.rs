//! The lock of a dataset or run folder: one writer, or any number of readers, at a time.
//!
//! The lock is an advisory `flock` on `DIR/.vapo.lock`, exclusive for a writer and shared for
//! a reader. A writer names itself in the file (pid, host, command, start time) for the
//! message a refused process gets; readers, being many, empty it instead, and the last
//! process out removes it. The kernel drops the lock when its process dies, however it dies,
//! so a dead process never leaves a stale lock: the file it leaves behind is taken over by
//! the next one.

use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// The lock file's name inside the locked folder.
pub const LOCK_FILE: &str = ".vapo.lock";

/// Who holds a lock, as written into the lock file.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Holder {
    pub pid: u32,
    pub host: String,
    pub command: String,
    /// Seconds since the Unix epoch.
    pub started_unix_s: u64,
}

impl Holder {
    fn of_this_process() -> Holder {
        Holder {
            pid: std::process::id(),
            host: hostname(),
            command: std::env::args().collect::<Vec<_>>().join(" "),
            started_unix_s: unix_now(),
        }
    }
}

impl std::fmt::Display for Holder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let age = unix_now().saturating_sub(self.started_unix_s);
        write!(
            f,
            "pid {} on {}, started {age} s ago (unix time {}): {}",
            self.pid, self.host, self.started_unix_s, self.command
        )
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{dir} is in use by another writer ({holder}); wait for it to finish or stop it, or \
         write to another folder"
    )]
    Held { dir: PathBuf, holder: String },
    #[error(
        "{dir} is being read by another process (or its writer is still starting); wait for \
         it to finish or stop it"
    )]
    Read { dir: PathBuf },
}

/// A lock on a folder, exclusive or shared, released when dropped.
#[derive(Debug)]
pub struct DirLock {
    file: File,
    path: PathBuf,
    shared: bool,
}

impl DirLock {
    /// Creates `dir` if needed and locks it for writing, or says who holds it.
    pub fn acquire(dir: &Path) -> Result<DirLock, LockError> {
        std::fs::create_dir_all(dir).map_err(|source| LockError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        Self::lock(dir, false)
    }

    /// Locks the existing folder `dir` for reading beside other readers, or names the writer
    /// that holds it.
    pub fn share(dir: &Path) -> Result<DirLock, LockError> {
        Self::lock(dir, true)
    }

    /// Whether this is a reader's lock.
    pub fn is_shared(&self) -> bool {
        self.shared
    }

    fn lock(dir: &Path, shared: bool) -> Result<DirLock, LockError> {
        let path = dir.join(LOCK_FILE);
        let io = |source| LockError::Io {
            path: path.clone(),
            source,
        };
        loop {
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(io)?;
            let locked = if shared {
                file.try_lock_shared()
            } else {
                file.try_lock()
            };
            match locked {
                Ok(()) => {}
                Err(TryLockError::WouldBlock) => {
                    let mut text = String::new();
                    let writer = match file.read_to_string(&mut text) {
                        Ok(_) => serde_json::from_str::<Holder>(&text)
                            .ok()
                            .map(|h| h.to_string()),
                        Err(_) => Some("a process whose lock file cannot be read".into()),
                    };
                    let dir = dir.to_path_buf();
                    return Err(match writer {
                        Some(holder) => LockError::Held { dir, holder },
                        None if shared => LockError::Held {
                            dir,
                            holder: "a process still starting".into(),
                        },
                        None => LockError::Read { dir },
                    });
                }
                Err(TryLockError::Error(e)) => return Err(io(e)),
            }
            // A releasing writer unlinks the file before unlocking it: a lock won on an
            // unlinked file guards nothing, so take the one now at the path instead.
            if !same_file(&file, &path) {
                continue;
            }
            // While any lock is held the file names a writer or nobody: a reader empties what
            // a dead writer left, so that a refused writer is not told of it.
            file.set_len(0).map_err(io)?;
            if !shared {
                let holder = serde_json::to_vec(&Holder::of_this_process()).expect("plain struct");
                file.rewind().map_err(io)?;
                file.write_all(&holder).map_err(io)?;
            }
            return Ok(DirLock { file, path, shared });
        }
    }
}

impl Drop for DirLock {
    fn drop(&mut self) {
        // The last one out unlinks the file while holding it exclusively (see `lock`): a
        // reader that cannot take it so leaves it to the readers beside it. The lock goes
        // with the handle.
        if !self.shared || self.file.try_lock().is_ok() {
            let _ = std::fs::remove_file(&self.path);
        }
        let _ = self.file.unlock();
    }
}

#[cfg(unix)]
fn same_file(file: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn same_file(_file: &File, path: &Path) -> bool {
    path.is_file()
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "an unknown host".into())
}

fn unix_now() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_writer_is_refused_with_the_holder_named_until_the_first_lets_go() {
        let dir = tempfile::tempdir().unwrap();
        let first = DirLock::acquire(dir.path()).unwrap();
        let message = DirLock::acquire(dir.path()).unwrap_err().to_string();
        assert!(
            message.contains(&format!("pid {}", std::process::id())),
            "{message}"
        );
        assert!(message.contains("in use by another writer"), "{message}");
        drop(first);
        assert!(!dir.path().join(LOCK_FILE).exists());
        DirLock::acquire(dir.path()).unwrap();
    }

    #[test]
    fn readers_share_a_folder_and_keep_a_writer_out_until_the_last_lets_go() {
        let dir = tempfile::tempdir().unwrap();
        let first = DirLock::share(dir.path()).unwrap();
        let second = DirLock::share(dir.path()).unwrap();
        assert!(first.is_shared() && second.is_shared());
        let message = DirLock::acquire(dir.path()).unwrap_err().to_string();
        assert!(message.contains("is being read"), "{message}");
        drop(first);
        assert!(DirLock::acquire(dir.path()).is_err());
        assert!(dir.path().join(LOCK_FILE).exists());
        drop(second);
        assert!(!dir.path().join(LOCK_FILE).exists());
        let writer = DirLock::acquire(dir.path()).unwrap();
        assert!(!writer.is_shared());
        let message = DirLock::share(dir.path()).unwrap_err().to_string();
        assert!(
            message.contains("in use by another writer")
                && message.contains(&format!("pid {}", std::process::id())),
            "{message}"
        );
        drop(writer);
        assert!(!dir.path().join(LOCK_FILE).exists());
    }

    #[test]
    fn a_lock_file_left_by_a_dead_process_is_taken_over() {
        let dir = tempfile::tempdir().unwrap();
        let dead = Holder {
            pid: u32::MAX,
            host: hostname(),
            command: "vapo collect".into(),
            started_unix_s: 0,
        };
        std::fs::write(
            dir.path().join(LOCK_FILE),
            serde_json::to_vec(&dead).unwrap(),
        )
        .unwrap();
        let lock = DirLock::acquire(dir.path()).unwrap();
        let text = std::fs::read_to_string(dir.path().join(LOCK_FILE)).unwrap();
        let holder: Holder = serde_json::from_str(&text).unwrap();
        assert_eq!(holder.pid, std::process::id());
        drop(lock);

        // A reader takes it over too, and a writer it refuses is not told of the dead one.
        std::fs::write(
            dir.path().join(LOCK_FILE),
            serde_json::to_vec(&dead).unwrap(),
        )
        .unwrap();
        let reader = DirLock::share(dir.path()).unwrap();
        let message = DirLock::acquire(dir.path()).unwrap_err().to_string();
        assert!(
            message.contains("is being read") && !message.contains("vapo collect"),
            "{message}"
        );
        drop(reader);
    }
}
