//! The affordance models the repository ships in `assets/pretrained`, compiled into the `vapo`
//! binary so that `vapo demo` runs wherever the binary is installed or copied.
//!
//! Each model is the part of its training run that loading needs (`run.json`, `checkpoint.json`,
//! the last epoch's weights and their model config) plus its `metrics.csv`; the Adam state, which
//! only resuming the training reads, is left out. [`write`] lays them out as ordinary run
//! directories, which `vapo train-policy` and `vapo eval` then read like any other.

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

/// One file of a shipped run: its directory (`static_model` or `gripper_model`), its name inside
/// it, and its contents.
struct Shipped {
    model: &'static str,
    name: &'static str,
    bytes: &'static [u8],
}

macro_rules! shipped {
    ($model:literal, $($name:literal),+ $(,)?) => {
        [$(Shipped {
            model: $model,
            name: $name,
            bytes: include_bytes!(concat!("../../../assets/pretrained/", $model, "/", $name)),
        }),+]
    };
}

const STATIC_MODEL: [Shipped; 5] = shipped!(
    "static_model",
    "run.json",
    "checkpoint.json",
    "epoch_0004.safetensors",
    "epoch_0004.json",
    "metrics.csv",
);

const GRIPPER_MODEL: [Shipped; 5] = shipped!(
    "gripper_model",
    "run.json",
    "checkpoint.json",
    "epoch_0006.safetensors",
    "epoch_0006.json",
    "metrics.csv",
);

/// The static and gripper runs written out by [`write`].
pub struct Models {
    pub static_model: PathBuf,
    pub gripper_model: PathBuf,
}

/// Writes both shipped runs into `dir/static_model` and `dir/gripper_model` (each file
/// atomically, replacing what a previous write left there).
pub fn write(dir: &Path) -> Result<Models> {
    for file in STATIC_MODEL.iter().chain(&GRIPPER_MODEL) {
        let run = dir.join(file.model);
        std::fs::create_dir_all(&run).with_context(|| format!("creating {}", run.display()))?;
        let path = run.join(file.name);
        vapo_sim::io::write_atomic(&path, file.bytes)
            .with_context(|| format!("writing the shipped model file {}", path.display()))?;
    }
    Ok(Models {
        static_model: dir.join("static_model"),
        gripper_model: dir.join("gripper_model"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use vapo_affordance::inference::AffordanceDetector;

    /// The repository's copy of the shipped runs.
    fn assets() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/pretrained")
    }

    #[test]
    fn the_written_runs_are_the_shipped_files_less_the_adam_state() {
        let dir = tempfile::tempdir().unwrap();
        let models = write(dir.path()).unwrap();
        for run in [&models.static_model, &models.gripper_model] {
            let model = run.file_name().unwrap();
            let mut expected: Vec<String> = std::fs::read_dir(assets().join(model))
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .filter(|name| !name.ends_with(".adam.safetensors"))
                .collect();
            let mut written: Vec<String> = std::fs::read_dir(run)
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            expected.sort();
            written.sort();
            assert_eq!(written, expected, "{}", run.display());
            for name in &written {
                assert_eq!(
                    std::fs::read(run.join(name)).unwrap(),
                    std::fs::read(assets().join(model).join(name)).unwrap(),
                    "{name} of {model:?}"
                );
            }
        }
    }

    #[test]
    fn the_written_runs_load_as_detectors() {
        let dir = tempfile::tempdir().unwrap();
        let models = write(dir.path()).unwrap();
        for run in [&models.static_model, &models.gripper_model] {
            AffordanceDetector::from_run(run, tch::Device::Cpu)
                .unwrap_or_else(|e| panic!("{}: {e}", run.display()));
        }
    }
}
