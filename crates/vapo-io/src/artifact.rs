//! What kind of vapo output a folder holds, told by the record file each kind keeps there,
//! so that a writer given another kind's folder (or an unrelated one) as its output refuses
//! it by name instead of writing into it.

use std::path::Path;

use crate::io::is_temporary;
use crate::lock::LOCK_FILE;

/// A kind of folder that vapo writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Artifact {
    /// `vapo experiment`: `stages.json`.
    Experiment,
    /// `vapo collect` or `vapo import`: `manifest.json`.
    Play,
    /// `vapo label`: `split.json`.
    Labels,
    /// `vapo train-affordance`: `run.json` with a `model`.
    AffordanceRun,
    /// `vapo train-policy`: `run.json` with `models`.
    PolicyRun,
}

impl std::fmt::Display for Artifact {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Artifact::Experiment => "an experiment (stages.json)",
            Artifact::Play => "play data (manifest.json)",
            Artifact::Labels => "labels (split.json)",
            Artifact::AffordanceRun => "an affordance training run (run.json)",
            Artifact::PolicyRun => "a policy run (run.json)",
        })
    }
}

/// The kind of output `dir` holds, if its record tells one.
pub fn artifact_at(dir: &Path) -> Option<Artifact> {
    if dir.join("stages.json").is_file() {
        return Some(Artifact::Experiment);
    }
    if dir.join("manifest.json").is_file() {
        return Some(Artifact::Play);
    }
    if dir.join("split.json").is_file() {
        return Some(Artifact::Labels);
    }
    // A run.json that does not parse tells no kind: its reader names the damage.
    let run: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("run.json")).ok()?).ok()?;
    if run.get("models").is_some() {
        Some(Artifact::PolicyRun)
    } else if run["config"].get("model").is_some() {
        Some(Artifact::AffordanceRun)
    } else {
        None
    }
}

/// Whether `out` may receive a `kind` output: it is missing, empty, holds `kind` already
/// (its writer then decides whether it continues or refuses it), or holds only what a
/// `kind` writer makes (`own`: names of its files and folders before its record exists),
/// the lock file and temporary files. Otherwise the error says what is there.
pub fn check_output(out: &Path, kind: Artifact, own: &[&str]) -> Result<(), String> {
    let Ok(link) = std::fs::symlink_metadata(out) else {
        return Ok(());
    };
    let meta = match std::fs::metadata(out) {
        Ok(meta) => meta,
        Err(e) if link.file_type().is_symlink() => {
            return Err(format!("is a link that leads to nothing readable ({e})"))
        }
        Err(e) => return Err(e.to_string()),
    };
    if !meta.is_dir() {
        return Err(format!("is a file, not a folder: {kind} is a folder"));
    }
    match artifact_at(out) {
        Some(found) if found == kind => return Ok(()),
        Some(found) => {
            return Err(format!(
                "holds {found}: refusing to write {kind} there; choose another folder"
            ))
        }
        None => {}
    }
    let entries = std::fs::read_dir(out).map_err(|e| e.to_string())?;
    let mut foreign = Vec::new();
    for entry in entries {
        let name = entry.map_err(|e| e.to_string())?.file_name();
        let name = name.to_string_lossy();
        if name != LOCK_FILE && !is_temporary(&name) && !own.contains(&name.as_ref()) {
            foreign.push(name.into_owned());
        }
    }
    if foreign.is_empty() {
        return Ok(());
    }
    foreign.sort();
    foreign.truncate(5);
    Err(format!(
        "is not empty and holds no {kind} (it holds {}): choose an empty or new folder",
        foreign.join(", ")
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_is_told_by_its_record_and_another_kind_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let play = dir.path().join("play");
        std::fs::create_dir(&play).unwrap();
        std::fs::write(play.join("manifest.json"), "{}").unwrap();
        assert_eq!(artifact_at(&play), Some(Artifact::Play));
        assert!(check_output(&play, Artifact::Play, &[]).is_ok());
        let refused = check_output(&play, Artifact::Labels, &[]).unwrap_err();
        assert_eq!(
            refused,
            "holds play data (manifest.json): refusing to write labels (split.json) there; \
             choose another folder"
        );
        let run = dir.path().join("run");
        std::fs::create_dir(&run).unwrap();
        std::fs::write(run.join("run.json"), r#"{"config": {}, "models": {}}"#).unwrap();
        assert_eq!(artifact_at(&run), Some(Artifact::PolicyRun));
        std::fs::write(run.join("run.json"), r#"{"config": {"model": {}}}"#).unwrap();
        assert_eq!(artifact_at(&run), Some(Artifact::AffordanceRun));
        assert!(check_output(&run, Artifact::PolicyRun, &[])
            .unwrap_err()
            .contains("affordance training run"));
    }

    #[test]
    fn an_unrelated_folder_or_a_file_is_refused_and_a_writers_own_leftovers_are_not() {
        let dir = tempfile::tempdir().unwrap();
        assert!(check_output(&dir.path().join("new"), Artifact::Play, &[]).is_ok());
        let own = dir.path().join("own");
        std::fs::create_dir(&own).unwrap();
        for name in [LOCK_FILE, "episodes", "manifest.json.tmp123"] {
            std::fs::write(own.join(name), "").unwrap();
        }
        assert!(check_output(&own, Artifact::Play, &["episodes"]).is_ok());
        std::fs::write(own.join("thesis.tex"), "").unwrap();
        let refused = check_output(&own, Artifact::Play, &["episodes"]).unwrap_err();
        assert!(refused.contains("holds thesis.tex"), "{refused}");
        let file = dir.path().join("file");
        std::fs::write(&file, "").unwrap();
        assert!(check_output(&file, Artifact::Play, &[])
            .unwrap_err()
            .contains("is a file"));
        #[cfg(unix)]
        {
            let looped = dir.path().join("loop");
            std::os::unix::fs::symlink(&looped, &looped).unwrap();
            assert!(check_output(&looped, Artifact::Play, &[])
                .unwrap_err()
                .contains("is a link"));
        }
    }
}
