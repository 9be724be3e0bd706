//! The artefacts shipped in `assets/pretrained`, compiled into the `vapo` binary (see
//! `build.rs`) so that `vapo demo` runs wherever the binary is installed or copied.
//!
//! Each artefact is a directory: the static and gripper affordance runs (what loading needs,
//! their `metrics.csv` and records, without the Adam state) and, when one is shipped, the
//! exported lift policy. [`write`] lays them out as ordinary directories, which `vapo
//! train-policy` and `vapo eval` then read like any other.

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use vapo_agent::experiment::{demo, GivenModels};

/// Every embedded file: its path inside assets/pretrained (`artefact/name`) and its contents.
const FILES: &[(&str, &[u8])] = include!(concat!(env!("OUT_DIR"), "/pretrained_files.rs"));

pub const STATIC_MODEL: &str = "static_model";
pub const GRIPPER_MODEL: &str = "gripper_model";
/// An exported VAPO policy for the lift task (`vapo export-policy`), trained on the two
/// shipped models.
pub const LIFT_POLICY: &str = "lift_policy";

/// A directory of pretrained artefacts, one subdirectory each.
pub struct Pretrained {
    pub dir: PathBuf,
}

impl Pretrained {
    /// The affordance runs in `dir` (as [`write`] lays them out), checked to be there; the
    /// error names what was looked for.
    pub fn at(dir: &Path) -> Result<Self> {
        for model in [STATIC_MODEL, GRIPPER_MODEL] {
            let record = dir.join(model).join("checkpoint.json");
            if !record.is_file() {
                bail!(
                    "{}: no trained affordance run there (looked for {}): a pretrained \
                     directory holds `{STATIC_MODEL}` and `{GRIPPER_MODEL}`, each a run of \
                     `vapo train-affordance`",
                    dir.display(),
                    record.display()
                );
            }
        }
        Ok(Self {
            dir: dir.to_path_buf(),
        })
    }

    pub fn static_model(&self) -> PathBuf {
        self.dir.join(STATIC_MODEL)
    }

    pub fn gripper_model(&self) -> PathBuf {
        self.dir.join(GRIPPER_MODEL)
    }

    /// The artefacts as the demo takes them.
    pub fn artefacts(&self) -> demo::Pretrained {
        demo::Pretrained {
            dir: self.dir.clone(),
            models: GivenModels {
                static_model: self.static_model(),
                gripper_model: self.gripper_model(),
            },
            lift_policy: self.lift_policy(),
        }
    }

    /// The exported lift policy, when the directory holds one.
    pub fn lift_policy(&self) -> Option<PathBuf> {
        let dir = self.dir.join(LIFT_POLICY);
        dir.join(vapo_agent::exported::RECORD_FILE)
            .is_file()
            .then_some(dir)
    }
}

/// Writes every shipped artefact into `dir/ARTEFACT/`, replacing what a previous write left
/// there (each file atomically; an artefact the binary does not ship is removed, so that the
/// directory holds exactly the binary's).
pub fn write(dir: &Path) -> Result<Pretrained> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).with_context(|| format!("clearing {}", dir.display()))?;
    }
    for (name, bytes) in FILES {
        let path = dir.join(name);
        let parent = path.parent().expect("an artefact file has a directory");
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
        vapo_io::io::write_atomic(&path, bytes)
            .with_context(|| format!("writing the shipped file {}", path.display()))?;
    }
    Pretrained::at(dir)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vapo_affordance::inference::AffordanceDetector;

    /// The repository's copy of the shipped artefacts.
    fn assets() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/pretrained")
    }

    /// The file names of `dir` (recursively, relative to it).
    fn files(dir: &Path) -> Vec<String> {
        let mut names = Vec::new();
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            if path.is_dir() {
                names.extend(files(&path).into_iter().map(|n| format!("{name}/{n}")));
            } else {
                names.push(name);
            }
        }
        names.sort();
        names
    }

    #[test]
    fn the_written_artefacts_are_the_shipped_files_less_the_adam_state() {
        let dir = tempfile::tempdir().unwrap();
        let written = dir.path().join("pretrained");
        let pretrained = write(&written).unwrap();
        let expected: Vec<String> = files(&assets())
            .into_iter()
            .filter(|name| name.contains('/') && !name.ends_with(".adam.safetensors"))
            .collect();
        assert!(expected.len() >= 10, "{expected:?}");
        assert_eq!(files(&written), expected);
        for name in &expected {
            assert_eq!(
                std::fs::read(written.join(name)).unwrap(),
                std::fs::read(assets().join(name)).unwrap(),
                "{name}"
            );
        }
        assert_eq!(
            pretrained.lift_policy().is_some(),
            assets().join(LIFT_POLICY).join("policy.json").is_file()
        );
    }

    #[test]
    fn a_second_write_leaves_no_stale_artefact() {
        let dir = tempfile::tempdir().unwrap();
        let stale = dir.path().join("no_such_artefact");
        std::fs::create_dir_all(&stale).unwrap();
        std::fs::write(stale.join("policy.json"), "{}").unwrap();
        write(dir.path()).unwrap();
        assert!(!stale.exists());
        assert!(dir.path().join(STATIC_MODEL).join("run.json").is_file());
    }

    #[test]
    fn the_written_runs_load_as_detectors() {
        let dir = tempfile::tempdir().unwrap();
        let pretrained = write(dir.path()).unwrap();
        for run in [pretrained.static_model(), pretrained.gripper_model()] {
            AffordanceDetector::from_run(&run, tch::Device::Cpu)
                .unwrap_or_else(|e| panic!("{}: {e}", run.display()));
        }
    }

    #[test]
    fn a_directory_without_the_runs_is_refused_naming_what_was_looked_for() {
        let dir = tempfile::tempdir().unwrap();
        let err = Pretrained::at(dir.path()).err().unwrap().to_string();
        assert!(err.contains("static_model/checkpoint.json"), "{err}");
    }
}
