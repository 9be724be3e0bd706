//! A VAPO or local-SAC training run on the simulator's lift or drawer task (`env.task`): its
//! directory, periodic deterministic evaluation, metrics.csv and the learning-curve PNG, and
//! exact resume.
//!
//! `RUN/run.json` holds the configuration, the affordance model runs and the SHA-256 of their
//! weights; `RUN/checkpoint_EEEEEE.safetensors` the whole trainer after E episodes (agent,
//! optimisers, replay, counters, episode records); `RUN/checkpoint.json` which checkpoint is
//! current and the SHA-256 of it, of `RUN/evals.json` (the evaluation points) and of
//! `RUN/metrics.csv`, all checked before a run opens. They are rewritten after the first
//! episode to end past each multiple of `checkpoint_every_steps` env steps and at the end:
//! evaluations, then the trainer, then metrics.csv, then checkpoint.json, the commit point
//! (the previous trainer file is removed after it). A run stopped anywhere resumes from its
//! last checkpoint and then repeats the uninterrupted run step for step: the files it writes
//! are byte-identical. A run trains whole episodes: it stops at the first episode end at or
//! after the requested step count. Every file a checkpoint commits is checked against the
//! SHA-256 its checkpoint.json records; a record without them is refused.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use vapo_affordance::camera::Camera;
use vapo_affordance::inference::AffordanceDetector;
use vapo_affordance::plot::{write_seed_curves, SeedCurves};
use vapo_io::lock::{DirLock, LockError};
use vapo_sim::control::ActionMode;
use vapo_sim::env::{Env, EnvConfig, LiftConfig, TaskKind};
use vapo_sim::objects;
use vapo_sim::scene::SceneKind;

use crate::env::Environment;
use crate::eval::{evaluate, evaluate_drawer, EvalReport, SacPolicy, ScriptedGrasp, ScriptedPull};
use crate::run::{episode_seed, Trainer};
use crate::sac::{Sac, SacConfig};
use crate::task::{LocalTask, Method, TargetSource, TaskConfig, TrainingTarget, TrainingTask};
use crate::AgentError;

/// The seed stream of the periodic evaluations.
const EVAL_STREAM: u64 = 5;
pub const CHECKPOINT_FILE: &str = "checkpoint.json";
const RUN_FILE: &str = "run.json";
const EVALS_FILE: &str = "evals.json";
const METRICS_FILE: &str = "metrics.csv";
/// SHA-256 by file name.
type Checksums = BTreeMap<String, String>;

/// Everything a run is made of besides its models.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicyConfig {
    pub method: Method,
    pub seed: u64,
    /// The lift task's objects, of the training scenes and of the periodic evaluation
    /// (`seen`, `unseen`, names, OBJ paths; unset: `seen`). The drawer task takes none: its
    /// target is the handle, and the objects standing beside the cabinet are
    /// `env.scene.objects`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub objects: Option<String>,
    /// `task` lift (the scene `tabletop`) or drawer (the scene `drawer`); the action mode is
    /// the task's own (pickup, relative).
    pub env: EnvConfig,
    pub task: TaskConfig,
    pub sac: SacConfig,
    /// A deterministic evaluation after the first episode to end at or past each multiple of
    /// this many env steps, and at step 0.
    pub eval_every_steps: u64,
    /// Episodes of each evaluation with each object as the target (lift), or in all (drawer,
    /// whose one target is the handle).
    pub eval_episodes_per_object: usize,
    /// A checkpoint after the first episode to end at or past each multiple of this many env
    /// steps (counted in steps, not episodes: early episodes last a step or two, and a
    /// checkpoint holds the replay buffer).
    pub checkpoint_every_steps: u64,
}

/// vapo's preset, the settings that measured best on a CPU (docs/agent.md, "The preset"): the
/// paper's, but R_aff paid as a change of potential weighted 20, a twentieth of the training
/// grippers drawn uniformly, and 30-episode periodic evaluations.
impl Default for PolicyConfig {
    fn default() -> Self {
        let mut config = Self::paper();
        config.task.reward.potential = true;
        config.task.reward.lambda_affordance = 20.0;
        config.sac.gripper_epsilon = 0.05;
        config.eval_episodes_per_object = 2;
        config
    }
}

impl PolicyConfig {
    /// The paper's protocol on the lift task: its reward and plain SAC in the CPU layout
    /// ([`SacConfig::default`]; [`SacConfig::paper`] is the paper's own layout), one
    /// evaluation episode per object.
    pub fn paper() -> Self {
        let task = TaskConfig::default();
        let mut env = EnvConfig {
            task: TaskKind::Lift,
            max_steps: task.env_max_steps(),
            ..EnvConfig::default()
        };
        env.render.static_camera = true;
        env.render.gripper_camera = true;
        Self {
            method: Method::Vapo,
            seed: 0,
            objects: None,
            env,
            task,
            sac: SacConfig::default(),
            eval_every_steps: 2000,
            eval_episodes_per_object: 1,
            checkpoint_every_steps: 1000,
        }
    }

    /// These settings on `task`, the one place that says what a task implies: the lift in
    /// the tabletop scene with the pickup action; the drawer in the drawer scene with the
    /// relative action, no object selection and no scripted lift, training from the most
    /// robust centre (its scenes hold objects the static model also finds, and a random pick
    /// among the centres is the handle 29 % of the time, docs/ablations.md).
    pub fn on_task(mut self, task: TaskKind) -> Self {
        self.env.task = task;
        self.env.action_mode = None;
        match task {
            TaskKind::Drawer => {
                self.env.scene.kind = SceneKind::Drawer;
                self.env.lift = LiftConfig::default();
                self.objects = None;
                self.task.training_target = TrainingTarget::MostRobust;
            }
            TaskKind::Lift | TaskKind::Play => self.env.scene.kind = SceneKind::Tabletop,
        }
        self
    }

    pub fn validate(&self) -> Result<(), AgentError> {
        let bad = |field: &'static str, reason: String| Err(AgentError::Config { field, reason });
        self.sac.validate()?;
        if let Err(reason) = self.task.validate() {
            return bad("task", reason);
        }
        // Checked here too, so that a bad env setting is refused before a model is read.
        if let Err(e) = self.env.validate() {
            return bad("env", e.to_string());
        }
        let mode = match self.env.task {
            TaskKind::Lift => ActionMode::Pickup,
            TaskKind::Drawer => ActionMode::Relative,
            TaskKind::Play => {
                return bad(
                    "env.task",
                    "a policy run trains the lift or the drawer task".into(),
                )
            }
        };
        if self.env.action_mode() != mode {
            return bad(
                "env.action_mode",
                format!(
                    "the {} policy acts with {mode} actions, not {}",
                    task_name(self.env.task),
                    self.env.action_mode()
                ),
            );
        }
        if self.env.task == TaskKind::Drawer {
            if let Some(objects) = &self.objects {
                return bad(
                    "objects",
                    format!(
                        "is {objects:?}, but the drawer task's target is the handle: no object \
                         selection applies (the objects beside the cabinet are \
                         env.scene.objects)"
                    ),
                );
            }
            if self.env.scene.kind != SceneKind::Drawer {
                return bad(
                    "env.scene.kind",
                    "the drawer task needs the drawer scene".into(),
                );
            }
            if self.env.lift != LiftConfig::default() {
                return bad(
                    "env.lift",
                    "lift-only settings: the drawer task has no scripted lift".into(),
                );
            }
        }
        if self.env.task == TaskKind::Lift && self.env.scene.n_objects == 0 {
            return bad(
                "env.scene.n_objects",
                "is 0, but the lift task needs an object in the scene to lift".into(),
            );
        }
        if self.eval_every_steps == 0 {
            return bad("eval_every_steps", "must be at least 1".into());
        }
        if self.eval_episodes_per_object == 0 {
            return bad("eval_episodes_per_object", "must be at least 1".into());
        }
        if self.checkpoint_every_steps == 0 {
            return bad("checkpoint_every_steps", "must be at least 1".into());
        }
        Ok(())
    }

    /// The lift task's object selection (`objects`, unset: seen).
    pub fn lift_objects(&self) -> &str {
        self.objects.as_deref().unwrap_or("seen")
    }
}

/// The task's name on the command line.
pub fn task_name(task: TaskKind) -> &'static str {
    match task {
        TaskKind::Play => "play",
        TaskKind::Lift => "lift",
        TaskKind::Drawer => "drawer",
    }
}

/// The affordance models a run uses (training-run directories of `vapo train-affordance`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Models {
    pub static_model: PathBuf,
    /// VAPO only.
    pub gripper_model: Option<PathBuf>,
}

/// `RUN/run.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RunFile {
    config: PolicyConfig,
    models: Models,
    /// SHA-256 of each affordance model's weights when the run began, by `Models` field: a
    /// resume refuses models trained further or replaced since.
    model_sha256: BTreeMap<String, String>,
    /// Whether a relative path in `models` is relative to the run directory (runs recorded
    /// before it was hold them relative to where the training ran).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    models_relative_to_run: bool,
}

impl RunFile {
    fn read(dir: &Path) -> Result<Self, AgentError> {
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
    fn recorded(&self, dir: &Path) -> Result<Self, AgentError> {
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
struct CheckpointRecord {
    episodes: u64,
    step: u64,
    /// The trainer file, a plain name inside the run directory.
    file: String,
    sha256: String,
    /// SHA-256 of evals.json and metrics.csv as written with this checkpoint, by file name.
    records_sha256: Checksums,
}

/// One periodic evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalPoint {
    pub step: u64,
    pub episode: u64,
    pub success_rate: f64,
    pub approach_failures: usize,
}

/// Writes evaluation-success curves over env steps as a PNG: for each method, the mean and
/// spread of its seeds' evaluations. A run's own curve, `vapo compare`'s and the experiment's.
pub fn write_success_curves(
    path: &Path,
    title: &str,
    series: &[(&str, Vec<&[EvalPoint]>)],
) -> Result<(), String> {
    let series: Vec<SeedCurves> = series
        .iter()
        .map(|(name, seeds)| SeedCurves {
            name,
            seeds: seeds
                .iter()
                .map(|evals| {
                    evals
                        .iter()
                        .map(|e| (e.step as f64, e.success_rate))
                        .collect()
                })
                .collect(),
        })
        .collect();
    write_seed_curves(
        path,
        title,
        "env steps",
        "success rate",
        (0.0, 1.0),
        &series,
    )
}

/// Where a run stands, for progress reports.
#[derive(Clone, Debug, PartialEq)]
pub struct Progress {
    pub step: u64,
    pub episodes: u64,
    /// Success over the last 50 attempts (approach failures count as failed attempts).
    pub train_success_rate: f64,
    pub last_eval: Option<EvalPoint>,
}

/// What a finished `train` call reports.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub steps: u64,
    pub episodes: u64,
    pub train_success_rate: f64,
    pub eval_success_rate: Option<f64>,
    pub approach_failures: u64,
}

pub struct PolicyRun {
    /// Held while the run is open: exclusive for training, shared for using the policy, so
    /// that evaluations run side by side and none beside training.
    lock: DirLock,
    dir: PathBuf,
    file: RunFile,
    trainer: Trainer,
    env: TrainingTask,
    evals: Vec<EvalPoint>,
}

impl PolicyRun {
    /// A new run in `dir`, which must not hold a run already.
    pub fn create(dir: &Path, config: PolicyConfig, models: Models) -> Result<Self, AgentError> {
        config.validate()?;
        vapo_io::artifact::check_output(dir, vapo_io::artifact::Artifact::PolicyRun, &[])
            .map_err(|reason| run_error(dir, reason))?;
        if dir.join(RUN_FILE).exists() {
            return Err(run_error(
                dir,
                "holds a run already: resume it, or choose another directory".into(),
            ));
        }
        // The models are read before the directory is made, so that a missing or broken one
        // leaves nothing behind.
        let mut file = RunFile {
            config,
            models,
            model_sha256: BTreeMap::new(),
            models_relative_to_run: false,
        };
        file.model_sha256 = model_checksums(file.config.method, &file.models)?;
        let env = build_env(&file.config, &file.models)?;
        let trainer = fresh_trainer(&file, &env)?;
        std::fs::create_dir_all(dir).map_err(|e| run_error(dir, e.to_string()))?;
        let lock = DirLock::acquire(dir).map_err(|e| run_error(dir, e.to_string()))?;
        if dir.join(RUN_FILE).exists() {
            return Err(run_error(dir, "another process created a run here".into()));
        }
        let json = serde_json::to_vec_pretty(&file.recorded(dir)?).expect("a run file serialises");
        write(&dir.join(RUN_FILE), &json)?;
        Ok(Self {
            lock,
            dir: dir.to_path_buf(),
            file,
            trainer,
            env,
            evals: Vec::new(),
        })
    }

    /// The run in `dir` at its last checkpoint (or at its start when it has none yet), to
    /// train further.
    pub fn open(dir: &Path) -> Result<Self, AgentError> {
        Self::open_with(dir, DirLock::acquire)
    }

    /// The run in `dir` at its last checkpoint, to use its policy beside other readers;
    /// `train` refuses it.
    pub fn open_to_read(dir: &Path) -> Result<Self, AgentError> {
        Self::open_with(dir, DirLock::share)
    }

    fn open_with(
        dir: &Path,
        lock: fn(&Path) -> Result<DirLock, LockError>,
    ) -> Result<Self, AgentError> {
        let path = dir.join(RUN_FILE);
        std::fs::metadata(&path).map_err(|e| run_error(&path, e.to_string()))?;
        let lock = lock(dir).map_err(|e| run_error(dir, e.to_string()))?;
        let file = RunFile::read(dir)?;
        file.config.validate()?;
        let current = model_checksums(file.config.method, &file.models)?;
        if let Some((field, recorded)) = file
            .model_sha256
            .iter()
            .find(|(field, digest)| current.get(*field) != Some(*digest))
        {
            return Err(run_error(
                &path,
                format!(
                    "{field}'s weights had SHA-256 {recorded} when this run began, now {}: the \
                     affordance run was trained further or replaced; train a new policy run",
                    current.get(field).map_or("none", String::as_str)
                ),
            ));
        }
        let env = build_env(&file.config, &file.models)?;
        let (trainer, evals) = match committed_checkpoint(dir)? {
            Some((checkpoint, records)) => {
                let trainer = Trainer::load(
                    &checkpoint,
                    file.config.sac.clone(),
                    env.obs_spec(),
                    env.action_spec(),
                )?;
                let evals =
                    checked_records(dir, &records, trainer.step(), trainer.episodes().len())?;
                (trainer, evals)
            }
            None => (fresh_trainer(&file, &env)?, Vec::new()),
        };
        Ok(Self {
            lock,
            dir: dir.to_path_buf(),
            file,
            trainer,
            env,
            evals,
        })
    }

    pub fn config(&self) -> &PolicyConfig {
        &self.file.config
    }

    pub fn steps(&self) -> u64 {
        self.trainer.step()
    }

    pub fn evals(&self) -> &[EvalPoint] {
        &self.evals
    }

    /// The affordance model runs this run uses.
    pub fn models(&self) -> &Models {
        &self.file.models
    }

    /// The run's trained agent as a deterministic local policy.
    pub fn policy(&mut self) -> SacPolicy<'_> {
        SacPolicy(&mut self.trainer.sac)
    }

    /// Trains until the first episode end at or after `total_steps` env steps, evaluating and
    /// checkpointing as configured; `progress` is called after every episode.
    pub fn train(
        &mut self,
        total_steps: u64,
        progress: &mut dyn FnMut(&Progress),
    ) -> Result<Summary, AgentError> {
        if self.lock.is_shared() {
            return Err(run_error(
                &self.dir,
                "opened to read its policy, not to train it".into(),
            ));
        }
        let config = &self.file.config;
        let (eval_every, checkpoint_every) =
            (config.eval_every_steps, config.checkpoint_every_steps);
        if self.evals.is_empty() {
            self.evaluate_now()?;
        }
        while self.trainer.step() < total_steps {
            let before = self.trainer.step();
            self.trainer
                .run_episode(&mut self.env, u64::MAX)
                .map_err(|e| self.keep_last_good(e))?;
            let after = self.trainer.step();
            let last_eval = self.evals.last().map_or(0, |e| e.step / eval_every);
            if after / eval_every > last_eval {
                // A diverged agent's evaluation would fail on its actions.
                self.trainer
                    .check_finite()
                    .map_err(|e| self.keep_last_good(e))?;
                self.evaluate_now()?;
            }
            if after / checkpoint_every > before / checkpoint_every {
                self.checkpoint().map_err(|e| self.keep_last_good(e))?;
            }
            progress(&self.progress());
        }
        self.checkpoint().map_err(|e| self.keep_last_good(e))?;
        let progress = self.progress();
        Ok(Summary {
            steps: progress.step,
            episodes: progress.episodes,
            train_success_rate: progress.train_success_rate,
            eval_success_rate: self.evals.last().map(|e| e.success_rate),
            approach_failures: self
                .trainer
                .episodes()
                .iter()
                .map(|e| u64::from(e.failed_starts))
                .sum(),
        })
    }

    fn progress(&self) -> Progress {
        // The last 50 attempts: each episode and the failed approaches before it.
        let mut attempts = 0;
        let mut successes = 0;
        for record in self.trainer.episodes().iter().rev() {
            if attempts >= 50 {
                break;
            }
            attempts += 1 + record.failed_starts as usize;
            successes += usize::from(record.success);
        }
        Progress {
            step: self.trainer.step(),
            episodes: self.trainer.episodes().len() as u64,
            train_success_rate: if attempts == 0 {
                0.0
            } else {
                successes as f64 / attempts as f64
            },
            last_eval: self.evals.last().cloned(),
        }
    }

    /// Evaluates the deterministic policy on the lift of every object of `selection`.
    pub fn evaluate_objects(
        &mut self,
        selection: &str,
        episodes_per_object: usize,
        seed: u64,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<EvalReport, AgentError> {
        evaluate_lift_with(
            &mut self.env,
            &mut self.trainer.sac,
            selection,
            episodes_per_object,
            seed,
            progress,
        )
    }

    /// Evaluates the deterministic policy on `episodes` drawer scenes.
    pub fn evaluate_drawer(
        &mut self,
        episodes: usize,
        seed: u64,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<EvalReport, AgentError> {
        evaluate_drawer_with(
            &mut self.env,
            &mut self.trainer.sac,
            episodes,
            seed,
            progress,
        )
    }

    /// Writes the policy of the last checkpoint, without what only training reads, into `dir`
    /// (see [`crate::exported`]); returns its record's path.
    pub fn export(&self, dir: &Path) -> Result<PathBuf, AgentError> {
        if self.trainer.step() == 0 {
            return Err(run_error(
                &self.dir,
                "no checkpoint of a trained policy yet (0 env steps trained)".into(),
            ));
        }
        crate::exported::export(
            dir,
            &self.dir,
            &self.file.config,
            (self.trainer.step(), self.trainer.episodes().len() as u64),
            model_checksums(self.file.config.method, &self.file.models)?,
            &self.trainer.sac,
        )
    }

    fn evaluate_now(&mut self) -> Result<(), AgentError> {
        let index = self.evals.len() as u64;
        let seed = episode_seed(self.file.config.seed, EVAL_STREAM, index);
        let episodes = self.file.config.eval_episodes_per_object;
        let report = match self.file.config.env.task {
            TaskKind::Drawer => self.evaluate_drawer(episodes, seed, &mut |_, _| {})?,
            _ => {
                let selection = self.file.config.lift_objects().to_string();
                self.evaluate_objects(&selection, episodes, seed, &mut |_, _| {})?
            }
        };
        self.evals.push(EvalPoint {
            step: self.trainer.step(),
            episode: self.trainer.episodes().len() as u64,
            success_rate: report.success_rate,
            approach_failures: report.approach_failures,
        });
        Ok(())
    }

    /// `error`, and for a divergence the checkpoint the run keeps.
    fn keep_last_good(&self, error: AgentError) -> AgentError {
        if !matches!(error, AgentError::Diverged { .. }) {
            return error;
        }
        let kept = read_record(&self.dir.join(CHECKPOINT_FILE))
            .ok()
            .flatten()
            .map_or(0, |r| r.step);
        run_error(
            &self.dir,
            format!(
                "{error}; nothing of it was saved: the run stays at its last good checkpoint, \
                 step {kept}"
            ),
        )
    }

    /// Evaluations, the trainer and metrics.csv, then their record, then the curve.
    fn checkpoint(&self) -> Result<(), AgentError> {
        // A diverged agent leaves every file of the last good checkpoint as it was.
        self.trainer.check_finite()?;
        let evals = serde_json::to_vec_pretty(&self.evals).expect("evaluations serialise");
        write(&self.dir.join(EVALS_FILE), &evals)?;
        let episodes = self.trainer.episodes().len() as u64;
        let name = format!("checkpoint_{episodes:06}.safetensors");
        let path = self.dir.join(&name);
        self.trainer.save(&path)?;
        let metrics = self.metrics_csv();
        write(&self.dir.join(METRICS_FILE), metrics.as_bytes())?;
        let record_path = self.dir.join(CHECKPOINT_FILE);
        let run_path = self.dir.join(RUN_FILE);
        let run_sha256 =
            vapo_io::io::sha256_file(&run_path).map_err(|e| run_error(&run_path, e.to_string()))?;
        let record = CheckpointRecord {
            episodes,
            step: self.trainer.step(),
            file: name,
            sha256: vapo_io::io::sha256_file(&path).map_err(|e| run_error(&path, e.to_string()))?,
            records_sha256: BTreeMap::from([
                (EVALS_FILE.to_string(), vapo_io::io::sha256_hex(&evals)),
                (
                    METRICS_FILE.to_string(),
                    vapo_io::io::sha256_hex(metrics.as_bytes()),
                ),
                (RUN_FILE.to_string(), run_sha256),
            ]),
        };
        let json = serde_json::to_vec_pretty(&record).expect("a checkpoint record serialises");
        write(&record_path, &json)?;
        self.remove_leftovers(&record.file)
            .map_err(|e| run_error(&self.dir, e.to_string()))?;
        let curve = self.dir.join("learning_curve.png");
        write_success_curves(
            &curve,
            "evaluation success",
            &[(self.file.config.method.label(), vec![self.evals.as_slice()])],
        )
        .map_err(|reason| run_error(&curve, reason))
    }

    /// Removes the trainer files other than `current` and the temporary files of writes
    /// that never finished (an interrupted run's); the run's exclusive lock means no other
    /// process is writing them.
    fn remove_leftovers(&self, current: &str) -> std::io::Result<()> {
        for entry in std::fs::read_dir(&self.dir)? {
            let entry = entry?;
            let name = entry.file_name().to_string_lossy().into_owned();
            let trainer = name.starts_with("checkpoint_") && name.ends_with(".safetensors");
            if (trainer && name != current) || vapo_io::io::is_temporary(&name) {
                std::fs::remove_file(entry.path())?;
            }
        }
        Ok(())
    }

    /// One row per episode; the evaluation columns are filled on the episode after which an
    /// evaluation ran.
    fn metrics_csv(&self) -> String {
        let mut csv = String::from(
            "step,episode,length,return,success,approach_failures,eval_success_rate\n",
        );
        let mut evals = self.evals.iter().filter(|e| e.episode > 0).peekable();
        for record in self.trainer.episodes() {
            let eval = match evals.peek() {
                Some(e) if e.episode == record.episode + 1 => {
                    evals.next().map(|e| e.success_rate.to_string())
                }
                _ => None,
            };
            csv.push_str(&format!(
                "{},{},{},{},{},{},{}\n",
                record.step,
                record.episode,
                record.length,
                record.episode_return,
                u8::from(record.success),
                record.failed_starts,
                eval.unwrap_or_default()
            ));
        }
        csv
    }
}

/// `sac`'s deterministic policy on the lift of every object of `selection` in `env`.
pub(crate) fn evaluate_lift_with(
    env: &mut TrainingTask,
    sac: &mut Sac,
    selection: &str,
    episodes_per_object: usize,
    seed: u64,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<EvalReport, AgentError> {
    let pool = objects::select(selection).map_err(AgentError::env)?;
    evaluate(
        &mut env.task,
        &pool,
        episodes_per_object,
        seed,
        &mut SacPolicy(sac),
        progress,
    )
    .map_err(AgentError::env)
}

/// `sac`'s deterministic policy on `episodes` drawer scenes of `env`.
pub(crate) fn evaluate_drawer_with(
    env: &mut TrainingTask,
    sac: &mut Sac,
    episodes: usize,
    seed: u64,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<EvalReport, AgentError> {
    evaluate_drawer(&mut env.task, episodes, seed, &mut SacPolicy(sac), progress)
        .map_err(AgentError::env)
}

/// The scripted row of the lift task: no learning, the affordance alone. The episodes of
/// [`evaluate`] with [`ScriptedGrasp`] acting after the approach: VAPO's gripper-camera
/// refinement of the target when `config.method` is VAPO, the static camera's target alone
/// for local-SAC.
pub fn evaluate_scripted(
    config: &PolicyConfig,
    models: &Models,
    selection: &str,
    episodes_per_object: usize,
    seed: u64,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<EvalReport, AgentError> {
    let mut env = scripted_env(config, models, TaskKind::Lift)?;
    let pool = objects::select(selection).map_err(AgentError::env)?;
    evaluate(
        &mut env.task,
        &pool,
        episodes_per_object,
        seed,
        &mut ScriptedGrasp::default(),
        progress,
    )
    .map_err(AgentError::env)
}

/// The scripted row of the drawer task: the episodes of [`evaluate_drawer`] with
/// [`ScriptedPull`] acting after the approach, the target refined as for
/// [`evaluate_scripted`].
pub fn evaluate_scripted_drawer(
    config: &PolicyConfig,
    models: &Models,
    episodes: usize,
    seed: u64,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<EvalReport, AgentError> {
    let mut env = scripted_env(config, models, TaskKind::Drawer)?;
    evaluate_drawer(
        &mut env.task,
        episodes,
        seed,
        &mut ScriptedPull::default(),
        progress,
    )
    .map_err(AgentError::env)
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
    pub target_source: TargetSource,
    /// The run's configuration but its seed, flattened to dotted keys and their JSON values
    /// (`sac.hidden_dim` = `128`): runs with equal settings are seeds of one configuration.
    pub settings: BTreeMap<String, String>,
    /// Env steps trained to the last checkpoint (0 before the first).
    pub steps: u64,
    pub evals: Vec<EvalPoint>,
}

/// `config` but its seed as dotted keys and JSON values ([`RunCurve::settings`]).
fn settings(config: &PolicyConfig) -> BTreeMap<String, String> {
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
        target_source: config.task.target_source,
        settings: settings(config),
        steps,
        evals,
    })
}

/// The env of a scripted row, whose script is `task`'s.
fn scripted_env(
    config: &PolicyConfig,
    models: &Models,
    task: TaskKind,
) -> Result<TrainingTask, AgentError> {
    config.validate()?;
    if config.env.task != task {
        return Err(AgentError::Config {
            field: "env.task",
            reason: format!(
                "is {}: this scripted row is the {} task's",
                task_name(config.env.task),
                task_name(task)
            ),
        });
    }
    build_env(config, models)
}

fn read_record(path: &Path) -> Result<Option<CheckpointRecord>, AgentError> {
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
fn committed_checkpoint(dir: &Path) -> Result<Option<(PathBuf, Checksums)>, AgentError> {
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
fn checked_records(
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

fn fresh_trainer(file: &RunFile, env: &TrainingTask) -> Result<Trainer, AgentError> {
    Trainer::new(
        file.config.sac.clone(),
        env.obs_spec(),
        env.action_spec(),
        file.config.seed,
    )
}

/// The records that identify what a run in `dir` has trained: its settings, its evaluations
/// and its metrics (a run trained further, or otherwise, differs in them).
pub fn record_files(dir: &Path) -> Vec<PathBuf> {
    [RUN_FILE, EVALS_FILE, METRICS_FILE]
        .map(|name| dir.join(name))
        .to_vec()
}

/// The training env of `config` with the affordance models of `models` loaded.
pub fn build_env(config: &PolicyConfig, models: &Models) -> Result<TrainingTask, AgentError> {
    let device = config.sac.device.resolve()?;
    let load = |field: &'static str,
                dir: &Path,
                camera: Camera|
     -> Result<AffordanceDetector, AgentError> {
        let detector =
            AffordanceDetector::from_run(dir, device).map_err(|e| AgentError::Config {
                field,
                reason: e.to_string(),
            })?;
        let found = detector.model().config().camera;
        if found != camera {
            return Err(AgentError::Config {
                field,
                reason: format!(
                    "{} holds a {found}-camera model: give the {camera}-camera affordance run",
                    dir.display()
                ),
            });
        }
        Ok(detector)
    };
    let static_detector = load("static_model", &models.static_model, Camera::Static)?;
    let gripper_detector = match (config.method, &models.gripper_model) {
        (Method::Vapo, Some(dir)) => Some(load("gripper_model", dir, Camera::Gripper)?),
        (Method::Vapo, None) => {
            return Err(AgentError::Config {
                field: "gripper_model",
                reason: "VAPO needs a gripper-camera affordance model".into(),
            })
        }
        (Method::LocalSac, _) => None,
    };
    build_task(config, static_detector, gripper_detector)
}

/// The training env of `config` around loaded detectors (`gripper_detector` for VAPO).
pub fn build_task(
    config: &PolicyConfig,
    static_detector: AffordanceDetector,
    gripper_detector: Option<AffordanceDetector>,
) -> Result<TrainingTask, AgentError> {
    let mut env_config = config.env.clone();
    if config.env.task == TaskKind::Lift {
        env_config.scene.objects = config.lift_objects().to_string();
    }
    let env = Env::new(env_config).map_err(AgentError::env)?;
    let task = LocalTask::new(
        env,
        config.method,
        config.task.clone(),
        config.sac.gamma,
        static_detector,
        gripper_detector,
    )
    .map_err(AgentError::env)?;
    Ok(TrainingTask::new(task))
}

pub(crate) fn write(path: &Path, bytes: &[u8]) -> Result<(), AgentError> {
    vapo_io::io::write_atomic(path, bytes).map_err(|e| run_error(path, e.to_string()))
}

pub(crate) fn run_error(path: &Path, reason: String) -> AgentError {
    AgentError::Checkpoint {
        path: path.to_path_buf(),
        reason,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drawer() -> PolicyConfig {
        let mut config = PolicyConfig::default();
        config.env.task = TaskKind::Drawer;
        config.env.scene.kind = SceneKind::Drawer;
        config
    }

    fn refused_field(config: PolicyConfig) -> &'static str {
        match config.validate() {
            Err(AgentError::Config { field, .. }) => field,
            other => panic!("not refused by field: {other:?}"),
        }
    }

    #[test]
    fn a_scripted_row_of_the_other_task_is_refused_before_a_model_loads() {
        let models = Models {
            static_model: PathBuf::from("/nonexistent/static_model"),
            gripper_model: None,
        };
        let lift = evaluate_scripted(&drawer(), &models, "seen", 1, 0, &mut |_, _| {});
        let pull =
            evaluate_scripted_drawer(&PolicyConfig::default(), &models, 1, 0, &mut |_, _| {});
        for (result, task) in [(lift, "drawer"), (pull, "lift")] {
            match result {
                Err(AgentError::Config { field, reason }) => {
                    assert_eq!(field, "env.task");
                    assert!(reason.starts_with(&format!("is {task}")), "{reason}");
                }
                other => panic!("not refused by env.task: {other:?}"),
            }
        }
    }

    #[test]
    fn a_drawer_config_names_each_lift_only_setting_it_refuses() {
        drawer().validate().unwrap();
        let mut config = drawer();
        config.objects = Some("marker".into());
        assert_eq!(refused_field(config), "objects");
        let mut config = drawer();
        config.env.scene.kind = SceneKind::Tabletop;
        assert_eq!(refused_field(config), "env.scene.kind");
        let mut config = drawer();
        config.env.action_mode = Some(ActionMode::Pickup);
        assert_eq!(refused_field(config), "env.action_mode");
        let mut config = drawer();
        config.env.lift.hold_seconds = 1.0;
        assert_eq!(refused_field(config), "env.lift");
        let mut config = PolicyConfig::default();
        config.env.task = TaskKind::Play;
        assert_eq!(refused_field(config), "env.task");
        // The lift takes an object list, and reads `seen` without one.
        let mut config = PolicyConfig::default();
        assert_eq!(config.lift_objects(), "seen");
        config.objects = Some("marker".into());
        config.validate().unwrap();
        assert_eq!(config.lift_objects(), "marker");
    }
}
