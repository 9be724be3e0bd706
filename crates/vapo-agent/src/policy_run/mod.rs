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
//!
//! This file is the run and its schedule ([`PolicyRun`]); [`config`] holds its settings,
//! [`records`] its files and their checks, [`training_env`] the env it trains on,
//! [`evaluation`] the deterministic evaluations and the scripted rows, [`curves`] the PNG.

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
use crate::eval::{
    evaluate, evaluate_drawer, EvalEpisode, EvalReport, SacPolicy, ScriptedGrasp, ScriptedPull,
};
use crate::run::{reset_seed, Trainer};
use crate::sac::SacConfig;
use crate::targets::TargetDetector;
use crate::task::{LocalTask, Method, TaskConfig, TrainingTarget, TrainingTask};
use crate::AgentError;

/// The seed stream of the periodic evaluations.
const EVAL_STREAM: u64 = 5;

/// The scene seed of periodic evaluation `index` (0, 1, ...) of a run seeded `run_seed`, on a
/// stream its training resets never draw from; another learner evaluated with it sees the
/// run's evaluation scenes.
pub fn periodic_eval_seed(run_seed: u64, index: u64) -> u64 {
    reset_seed(run_seed, EVAL_STREAM, index)
}

pub const CHECKPOINT_FILE: &str = "checkpoint.json";
const RUN_FILE: &str = "run.json";
const EVALS_FILE: &str = "evals.json";
const METRICS_FILE: &str = "metrics.csv";
/// SHA-256 by file name.
type Checksums = BTreeMap<String, String>;

mod config;
mod curves;
mod evaluation;
mod records;
mod training_env;

pub use config::{task_name, Models, PolicyConfig};
pub use curves::write_success_curves;
pub use evaluation::{evaluate_in, evaluate_scripted, EvalScenes};
use records::*;
pub(crate) use records::{changed_model, model_checksums};
pub use records::{read_curve, record_files, recorded_setup, EvalPoint, RunCurve};
pub use training_env::{build_env, build_task};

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
        if let Some((field, recorded, now)) =
            changed_model(&file.model_sha256, file.config.method, &file.models)?
        {
            return Err(run_error(
                &path,
                format!(
                    "{field}'s weights had SHA-256 {recorded} when this run began, now {now}: the \
                     affordance run was trained further or replaced; train a new policy run"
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

    /// Evaluates the deterministic policy on `scenes`.
    pub fn evaluate(
        &mut self,
        scenes: EvalScenes<'_>,
        seed: u64,
        on_episode: &mut dyn FnMut(&EvalEpisode),
    ) -> Result<EvalReport, AgentError> {
        let policy = &mut SacPolicy(&mut self.trainer.sac);
        evaluate_in(&mut self.env, scenes, seed, policy, on_episode)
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
        let seed = periodic_eval_seed(self.file.config.seed, index);
        let episodes = self.file.config.eval_episodes_per_object;
        let selection = self.file.config.lift_objects().to_string();
        let scenes = EvalScenes::of_task(self.file.config.env.task, &selection, episodes, episodes);
        let report = self.evaluate(scenes, seed, &mut |_| {})?;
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

fn fresh_trainer(file: &RunFile, env: &TrainingTask) -> Result<Trainer, AgentError> {
    Trainer::new(
        file.config.sac.clone(),
        env.obs_spec(),
        env.action_spec(),
        file.config.seed,
    )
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
        let lift = EvalScenes::Lift {
            selection: "seen",
            episodes_per_object: 1,
        };
        let pull = EvalScenes::Drawer { episodes: 1 };
        let lift = evaluate_scripted(&drawer(), &models, lift, 0, &mut |_| {});
        let pull = evaluate_scripted(&PolicyConfig::default(), &models, pull, 0, &mut |_| {});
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
    fn on_the_handles_true_centre_the_scripted_pull_opens_every_drawer() {
        // `vapo eval --scripted --task drawer --agent local-sac --episodes 2` (seed 0), with
        // ground truth in place of the static model: this checks the approach, the hand-over
        // and the pull, not a model.
        let config = PolicyConfig {
            method: Method::LocalSac,
            ..PolicyConfig::default()
        }
        .on_task(TaskKind::Drawer);
        let mut env =
            build_task(&config, Box::new(crate::targets::GroundTruthTargets), None).unwrap();
        let scenes = EvalScenes::Drawer { episodes: 2 };
        let report = evaluation::script_in(&mut env, scenes, 0, &mut |_| {}).unwrap();
        assert_eq!(report.episodes, 2);
        assert_eq!(
            (report.successes, report.success_rate),
            (2, 1.0),
            "{report:?}"
        );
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
