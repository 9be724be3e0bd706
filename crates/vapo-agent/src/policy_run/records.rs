//! A run directory's records: run.json, checkpoint.json and the checks of everything a
//! checkpoint commits (the trainer file, evals.json, metrics.csv, the models' weights), and the
//! learning curve they hold.

use super::*;

/// `RUN/run.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RunFile {
    pub(super) config: PolicyConfig,
    pub(super) models: Models,
    /// SHA-256 of each affordance model's weights when the run began, by `Models` field: a
    /// resume refuses models trained further or replaced since.
    pub(super) model_sha256: BTreeMap<String, String>,
    /// Whether a relative path in `models` is relative to the run directory (runs recorded
    /// before it was hold them relative to where the training ran).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub(super) models_relative_to_run: bool,
}

impl RunFile {
    pub(super) fn read(dir: &Path) -> Result<Self, AgentError> {
        let path = dir.join(RUN_FILE);
        let text = std::fs::read(&path).map_err(|e| run_error(&path, e.to_string()))?;
        use vapo_io::artifact::{artifact_at, Artifact};
        if let Some(found) = artifact_at(dir).filter(|&a| a != Artifact::PolicyRun) {
            return Err(run_error(
                dir,
                format!("holds {found}, not a policy run of `vapo train-policy`"),
            ));
        }
        let mut file: RunFile =
            serde_json::from_slice(&text).map_err(|e| run_error(&path, e.to_string()))?;
        if file.models_relative_to_run {
            file.models = Models {
                static_model: dir.join(&file.models.static_model),
                gripper_model: file.models.gripper_model.as_ref().map(|m| dir.join(m)),
            };
        }
        Ok(file)
    }

    /// This run's record in `dir`: a model inside the run directory's grandparent (a
    /// sibling folder, or the experiment folder holding both) recorded relative to the run,
    /// so the two move together; any other absolute, so the run is read from anywhere.
    pub(super) fn recorded(&self, dir: &Path) -> Result<Self, AgentError> {
        let run = dir
            .canonicalize()
            .map_err(|e| run_error(dir, e.to_string()))?;
        let stored = |model: &Path| -> Result<PathBuf, AgentError> {
            let model = model
                .canonicalize()
                .map_err(|e| run_error(model, e.to_string()))?;
            Ok(relative_within(&model, &run, 2).unwrap_or(model))
        };
        Ok(Self {
            models: Models {
                static_model: stored(&self.models.static_model)?,
                gripper_model: self
                    .models
                    .gripper_model
                    .as_deref()
                    .map(stored)
                    .transpose()?,
            },
            models_relative_to_run: true,
            ..self.clone()
        })
    }
}

/// `path` relative to `base` (both canonical) when they share an ancestor at most `ups`
/// levels above `base` that is not the filesystem root.
fn relative_within(path: &Path, base: &Path, ups: usize) -> Option<PathBuf> {
    let (path_parts, base_parts): (Vec<_>, Vec<_>) =
        (path.components().collect(), base.components().collect());
    let common = path_parts
        .iter()
        .zip(&base_parts)
        .take_while(|(a, b)| a == b)
        .count();
    let up = base_parts.len() - common;
    // The root (and a Windows prefix) are not a shared folder.
    let shared_folders = base_parts[..common]
        .iter()
        .filter(|c| matches!(c, std::path::Component::Normal(_)))
        .count();
    if up > ups || shared_folders == 0 {
        return None;
    }
    let mut relative: PathBuf = std::iter::repeat_n(std::path::Component::ParentDir, up).collect();
    relative.extend(&path_parts[common..]);
    Some(relative)
}

/// The configuration and affordance models recorded in the policy run in `dir`, its model
/// paths resolved as the run resolves them.
pub fn recorded_setup(dir: &Path) -> Result<(PolicyConfig, Models), AgentError> {
    let file = RunFile::read(dir)?;
    Ok((file.config, file.models))
}

/// `RUN/checkpoint.json`: the commit point of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct CheckpointRecord {
    pub(super) episodes: u64,
    pub(super) step: u64,
    /// The trainer file, a plain name inside the run directory.
    pub(super) file: String,
    pub(super) sha256: String,
    /// SHA-256 of evals.json and metrics.csv as written with this checkpoint, by file name.
    pub(super) records_sha256: Checksums,
}

/// One periodic evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalPoint {
    pub step: u64,
    pub episode: u64,
    pub success_rate: f64,
    pub approach_failures: usize,
}

/// A run's learning curve as its files hold it at its last checkpoint.
#[derive(Clone, Debug, PartialEq)]
pub struct RunCurve {
    pub method: Method,
    pub seed: u64,
    pub task: TaskKind,
    pub eval_every_steps: u64,
    /// The lift's objects (none for the drawer).
    pub objects: Option<String>,
    pub eval_episodes_per_object: usize,
    /// The run's configuration but its seed, flattened to dotted keys and their JSON values
    /// (`sac.hidden_dim` = `128`): runs with equal settings are seeds of one configuration.
    pub settings: BTreeMap<String, String>,
    /// Env steps trained to the last checkpoint (0 before the first).
    pub steps: u64,
    pub evals: Vec<EvalPoint>,
}

/// `config` but its seed as dotted keys and JSON values ([`RunCurve::settings`]).
pub(super) fn settings(config: &PolicyConfig) -> BTreeMap<String, String> {
    fn flatten(prefix: String, value: &serde_json::Value, out: &mut BTreeMap<String, String>) {
        match value {
            serde_json::Value::Object(fields) => {
                for (key, value) in fields {
                    let key = if prefix.is_empty() {
                        key.clone()
                    } else {
                        format!("{prefix}.{key}")
                    };
                    flatten(key, value, out);
                }
            }
            leaf => {
                out.insert(prefix, leaf.to_string());
            }
        }
    }
    let mut out = BTreeMap::new();
    let value = serde_json::to_value(config).expect("a config serialises");
    flatten(String::new(), &value, &mut out);
    out.remove("seed");
    out
}

/// The learning curve of the run in `dir`, read from run.json, checkpoint.json and
/// evals.json alone: no networks or affordance models are loaded and no lock is taken, so a
/// run being trained is read at its last checkpoint (its files are written before the
/// checkpoint record that names them, and checked against it as a resume checks them).
pub fn read_curve(dir: &Path) -> Result<RunCurve, AgentError> {
    let file = RunFile::read(dir)?;
    let (steps, evals) = match read_record(&dir.join(CHECKPOINT_FILE))? {
        Some(record) => {
            let episodes = usize::try_from(record.episodes).map_err(|_| {
                run_error(
                    &dir.join(CHECKPOINT_FILE),
                    format!("field `episodes` is {}: too many", record.episodes),
                )
            })?;
            let evals = checked_records(dir, &record.records_sha256, record.step, episodes)?;
            (record.step, evals)
        }
        None => {
            // Trainer files without their record are an error, not an untrained run.
            committed_checkpoint(dir)?;
            (0, Vec::new())
        }
    };
    let config = &file.config;
    Ok(RunCurve {
        method: config.method,
        seed: config.seed,
        task: config.env.task,
        eval_every_steps: config.eval_every_steps,
        objects: (config.env.task == TaskKind::Lift).then(|| config.lift_objects().to_string()),
        eval_episodes_per_object: config.eval_episodes_per_object,
        settings: settings(config),
        steps,
        evals,
    })
}

pub(super) fn read_record(path: &Path) -> Result<Option<CheckpointRecord>, AgentError> {
    match std::fs::read(path) {
        Ok(text) => serde_json::from_slice(&text)
            .map(Some)
            .map_err(|e| run_error(path, e.to_string())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(run_error(path, e.to_string())),
    }
}

/// The trainer file a resume loads, checked against checkpoint.json, with the record's
/// checksums of evals.json and metrics.csv; None for a run stopped before its first checkpoint. Trainer
/// files without their record are an error, never a fresh start.
pub(super) fn committed_checkpoint(dir: &Path) -> Result<Option<(PathBuf, Checksums)>, AgentError> {
    let record_path = dir.join(CHECKPOINT_FILE);
    if let Some(record) = read_record(&record_path)? {
        if !vapo_io::io::stays_inside(&record.file) || record.file.contains(['/', '\\']) {
            return Err(run_error(
                &record_path,
                format!(
                    "field `file` is {:?}: checkpoint files must be plain names inside the run \
                     directory",
                    record.file
                ),
            ));
        }
        let path = dir.join(&record.file);
        let bytes = std::fs::read(&path).map_err(|e| run_error(&path, e.to_string()))?;
        vapo_io::io::check_sha256(&bytes, &record.sha256, &record_path.to_string_lossy())
            .map_err(|e| run_error(&path, e.to_string()))?;
        return Ok(Some((path, record.records_sha256)));
    }
    let entries = std::fs::read_dir(dir).map_err(|e| run_error(dir, e.to_string()))?;
    let mut orphans: Vec<String> = entries
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("checkpoint_") && n.ends_with(".safetensors"))
        .collect();
    orphans.sort();
    match orphans.last() {
        None => Ok(None),
        Some(latest) => Err(run_error(
            &record_path,
            format!(
                "missing, yet {} checkpoint files are present (the latest {latest}): the run's \
                 record of which checkpoint is current was deleted; restore it, or train a new \
                 run in another directory",
                orphans.len()
            ),
        )),
    }
}

/// The evaluations of the checkpoint at env step `step` after `episodes` episodes, with
/// evals.json and metrics.csv checked against the SHA-256 that checkpoint.json records
/// (`recorded`). Both are written before
/// checkpoint.json, so a run stopped between them, or still training, holds newer files than
/// its checkpoint: then their part up to the checkpoint (its evaluations, its episodes' rows)
/// must match instead.
pub(super) fn checked_records(
    dir: &Path,
    recorded: &Checksums,
    step: u64,
    episodes: usize,
) -> Result<Vec<EvalPoint>, AgentError> {
    let read = |name: &str| {
        let path = dir.join(name);
        std::fs::read(&path)
            .map(|bytes| (path.clone(), bytes))
            .map_err(|e| run_error(&path, e.to_string()))
    };
    let record = dir.join(CHECKPOINT_FILE);
    let check = |name: &str, bytes: &[u8], committed: Option<Vec<u8>>| {
        let expected = recorded.get(name).ok_or_else(|| {
            run_error(
                &record,
                format!("`records_sha256` holds no checksum of {name}: refusing it unchecked"),
            )
        })?;
        match vapo_io::io::check_sha256(bytes, expected, &record.to_string_lossy()) {
            Err(_)
                if committed
                    .as_deref()
                    .is_some_and(|c| vapo_io::io::sha256_hex(c) == *expected) =>
            {
                Ok(())
            }
            result => result.map_err(|e| run_error(&dir.join(name), e.to_string())),
        }
    };
    let (evals_path, bytes) = read(EVALS_FILE)?;
    let parsed = serde_json::from_slice::<Vec<EvalPoint>>(&bytes).map(|mut evals| {
        // Drop any evaluation taken after the checkpoint.
        evals.retain(|e| e.step <= step);
        evals
    });
    let committed = parsed
        .as_ref()
        .ok()
        .map(|evals| serde_json::to_vec_pretty(evals).expect("evaluations serialise"));
    check(EVALS_FILE, &bytes, committed)?;
    if recorded.contains_key(RUN_FILE) {
        let (_, run) = read(RUN_FILE)?;
        check(RUN_FILE, &run, None)?;
    }
    if recorded.contains_key(METRICS_FILE) {
        let (_, metrics) = read(METRICS_FILE)?;
        // The header and one row per episode of the checkpoint.
        let rows = 1 + episodes;
        let length: usize = metrics
            .split_inclusive(|&b| b == b'\n')
            .take(rows)
            .map(<[u8]>::len)
            .sum();
        check(METRICS_FILE, &metrics, Some(metrics[..length].to_vec()))?;
    }
    parsed.map_err(|e| run_error(&evals_path, e.to_string()))
}

/// The SHA-256 of the weights of each affordance model a run of `method` loads, by `Models`
/// field.
pub(crate) fn model_checksums(
    method: Method,
    models: &Models,
) -> Result<BTreeMap<String, String>, AgentError> {
    let mut dirs = vec![("static_model", &models.static_model)];
    if let (Method::Vapo, Some(dir)) = (method, &models.gripper_model) {
        dirs.push(("gripper_model", dir));
    }
    dirs.into_iter()
        .map(|(field, dir)| {
            vapo_affordance::run::trained_weights_sha256(dir)
                .map(|digest| (field.to_string(), digest))
                .map_err(|e| AgentError::Config {
                    field,
                    reason: e.to_string(),
                })
        })
        .collect()
}

/// The first model of `recorded` (SHA-256 by `Models` field) whose weights in `models` are
/// others: its field, the recorded digest and the current one ("none" for a model not given).
pub(crate) fn changed_model(
    recorded: &BTreeMap<String, String>,
    method: Method,
    models: &Models,
) -> Result<Option<(String, String, String)>, AgentError> {
    let current = model_checksums(method, models)?;
    Ok(recorded.iter().find_map(|(field, digest)| {
        let now = current.get(field).map_or("none", String::as_str);
        (now != digest).then(|| (field.clone(), digest.clone(), now.to_string()))
    }))
}

/// The records that identify what a run in `dir` has trained: its settings, its evaluations
/// and its metrics (a run trained further, or otherwise, differs in them).
pub fn record_files(dir: &Path) -> Vec<PathBuf> {
    [RUN_FILE, EVALS_FILE, METRICS_FILE]
        .map(|name| dir.join(name))
        .to_vec()
}
