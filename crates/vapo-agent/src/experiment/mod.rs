//! `vapo experiment`: the paper's claims (section V) as one resumable chain of stages, and the
//! report that sets vapo's figures beside the paper's.
//!
//! Stages, each in a directory of `DIR` and each also a single `vapo` command: play
//! (`DIR/play`), labels (`DIR/labels`), the static and gripper affordance models
//! (`DIR/static_model`, `DIR/gripper_model`), then per claim a policy run for each method and
//! seed (`DIR/CLAIM/METHOD-seedS`) and its evaluation (`DIR/CLAIM/eval/METHOD-seedS.json`).
//!
//! - lift-seen: the policies train and are evaluated on the seen objects, which the play data
//!   shows.
//! - lift-unseen: the same affordance models (trained on play with the seen objects); the
//!   policies train and are evaluated on the unseen objects, which the affordance models never
//!   saw (the paper's first generalisation setting).
//! - zero-shot: the lift-seen policies evaluated on the unseen objects (and on meshes a user
//!   brings), `zero_shot.attempts` attempts per object.
//! - drawer: its own play data (drawer scenes), labels and models under `DIR/drawer/`, then
//!   the policies on the drawer task (`env.task = drawer`, the play's scene settings), each
//!   evaluated on `drawer.evaluation_episodes` drawer scenes.
//!
//! With `lift_models` (`--static-model` and `--gripper-model`), the lift claims use models
//! trained elsewhere instead of the play, labels and model stages.
//!
//! [`plan`] makes the stages before the policy runs, then leaves the policy runs and final
//! evaluations to other processes (`vapo experiment --plan` prints them as single commands,
//! which `python -m vapo.experiment` runs as Ray tasks); [`run`] then adopts what they made.
//!
//! [`work`] is what each stage does; [`stages`] decides what is reused; [`report`] computes the
//! figures; [`markdown`] writes `DIR/report.md`; [`demo`] runs a small preset of the stages
//! once. Progress goes through a callback.

pub mod config;
pub mod demo;
mod markdown;
pub mod report;
pub mod stages;
pub mod work;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde::{Deserialize, Serialize};
use vapo_affordance::camera::Camera;
use vapo_affordance::labels;
use vapo_affordance::run::{run_config, run_record, CHECKPOINT_FILE, RUN_FILE};
use vapo_play::reader::read_manifest;
use vapo_play::recorder::CollectConfig;

pub use config::{
    DrawerStage, EvaluationStage, ExperimentConfig, GivenModels, ModelStage, ObjectSets, PlayStage,
    PolicyStage, Scale, Seeds, ZeroShotStage,
};
use report::{object_table, Comparison, MethodResult, ObjectRow, Spread};
use stages::{
    decide, hand_out, hash_files, read_json, run_stages, same_path, same_settings, write_file,
    write_json, Decided, Found, Records, Stage,
};
pub use stages::{Action, Refusal, Reruns, StageRecord};

use crate::curve_stats::{
    bootstrap_mean, mean_curve, paired_differences, standing, Interval, SpeedUp, Standing,
    BOOTSTRAP_SEED,
};
use crate::eval::EvalReport;
use crate::policy_run::{
    read_curve, record_files, recorded_setup, write_success_curves, EvalPoint, Models, PolicyConfig,
};
use crate::task::Method;
use crate::AgentError;

#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error("invalid experiment setting `{field}`: {reason}")]
    Config { field: String, reason: String },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {reason}", path.display())]
    Record { path: PathBuf, reason: String },
    #[error("stage {stage}: {source}")]
    Stage {
        stage: String,
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error("{}", would_rerun(.0))]
    WouldRerun(Vec<Refusal>),
}

/// The message of [`ExperimentError::WouldRerun`].
fn would_rerun(refused: &[Refusal]) -> String {
    let stages: Vec<String> = refused
        .iter()
        .map(|r| {
            let made = r.wall_s.map_or(
                "not made by the experiment, or its time is not known".to_string(),
                |s| format!("made in {:.0} min", s / 60.0),
            );
            format!("{} ({}; {made})", r.stage, r.reason)
        })
        .collect();
    let names: Vec<&str> = refused.iter().map(|r| r.stage.as_str()).collect();
    format!(
        "stopped, nothing changed: rerunning would remove outputs that took more than a minute \
         to make: {}. Allow it with `--rerun {}` (or a claim, such as `--rerun lift-seen`; \
         `--force` for every stage), or set the experiment's settings back to theirs",
        stages.join(", "),
        names.join(" --rerun ")
    )
}

/// Which of the paper's claims to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Claim {
    LiftSeen,
    LiftUnseen,
    ZeroShot,
    Drawer,
    All,
}

impl Claim {
    pub fn name(self) -> &'static str {
        vapo_io::config::serde_name(&self)
    }

    fn includes(self, claim: Claim) -> bool {
        self == Claim::All || self == claim
    }

    /// Whether it needs the lift-seen runs (zero-shot evaluates them).
    fn needs_seen(self) -> bool {
        self.includes(Claim::LiftSeen) || self.includes(Claim::ZeroShot)
    }
}

vapo_io::named_by_serde!(Claim, "claim");

/// What the experiment reports as it goes.
#[derive(Clone, Debug, PartialEq)]
pub enum Event<'a> {
    /// A stage is about to run, continue or be reused; `reason` says why an earlier output
    /// is not kept.
    Stage {
        name: &'a str,
        action: Action,
        reason: Option<&'a str>,
    },
    /// Progress inside a stage (episodes, batches, env steps).
    Progress {
        stage: &'a str,
        done: u64,
        total: u64,
    },
}

pub struct Options {
    pub claim: Claim,
    pub dir: PathBuf,
    pub config: ExperimentConfig,
    /// The command line that started it, for the record.
    pub command: String,
    /// Policy runs of a claim trained at once (each on its own thread); the results are those
    /// of one at a time.
    pub jobs: usize,
    /// Out-of-date stages whose outputs may be removed though they took more than a minute to
    /// make.
    pub reruns: Reruns,
}

/// The figures the paper reports for a lift claim.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PaperLift {
    pub text: &'static str,
    pub vapo_success: Option<f64>,
    /// Env steps to evaluation success 0.6: (VAPO, local-SAC).
    pub steps_to_0_6: Option<(u64, u64)>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LiftResult {
    pub claim: Claim,
    pub objects: String,
    pub steps: u64,
    pub paper: PaperLift,
    pub vapo: MethodResult,
    pub local_sac: MethodResult,
    pub speed_up: Vec<SpeedUp>,
    pub comparison: Comparison,
    /// VAPO's mean curve against local-SAC's.
    pub standing: Standing,
    pub per_object: Vec<ObjectRow>,
    pub learning_curves: PathBuf,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ZeroShotMethod {
    pub objects_lifted: Option<Spread>,
    pub success: Option<Spread>,
}

/// The lift-seen policies on one object selection.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ZeroShotSet {
    pub selection: String,
    pub objects: usize,
    pub vapo: ZeroShotMethod,
    pub local_sac: ZeroShotMethod,
    /// VAPO's objects lifted less local-SAC's, seed by seed, with a bootstrap 95 % interval
    /// over the seed pairs.
    pub lifted_difference: Option<Interval>,
    pub per_object: Vec<ObjectRow>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ZeroShotResult {
    pub attempts: usize,
    /// Unseen objects lifted at least once of 15: (VAPO, local-SAC).
    pub paper: (usize, usize),
    pub sets: Vec<ZeroShotSet>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DrawerResult {
    /// Success over 100 episodes: (VAPO, local-SAC).
    pub paper: (f64, f64),
    /// Episodes of each policy's final evaluation.
    pub episodes: usize,
    pub steps: u64,
    pub vapo: MethodResult,
    pub local_sac: MethodResult,
    pub speed_up: Vec<SpeedUp>,
    pub comparison: Comparison,
    pub learning_curves: PathBuf,
}

/// One stage of an invocation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StageRow {
    pub name: String,
    #[serde(flatten)]
    pub record: StageRecord,
}

/// `DIR/summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub claim: Claim,
    pub out: PathBuf,
    pub lift: Vec<LiftResult>,
    pub zero_shot: Option<ZeroShotResult>,
    pub drawer: Option<DrawerResult>,
    /// The stages this invocation ran or reused, in order.
    pub stages: Vec<StageRow>,
    /// The command that ran it, and the one that reruns it exactly.
    pub command: String,
    pub rerun: String,
    pub report: PathBuf,
}

const LIFT_SEEN_PAPER: PaperLift = PaperLift {
    text: "VAPO learns about 4x faster than local-SAC (0.6 success at 100k steps against 400k) \
           and reaches 0.90",
    vapo_success: Some(0.90),
    steps_to_0_6: Some((100_000, 400_000)),
};
const LIFT_UNSEEN_PAPER: PaperLift = PaperLift {
    text: "VAPO outperforms local-SAC by a large margin in objects lifted and sample efficiency \
           (a figure only, no number in the text)",
    vapo_success: None,
    steps_to_0_6: None,
};

/// Runs `options.claim` in `options.dir`, reusing every stage whose output is up to date, and
/// writes `report.md`, `summary.json`, `experiment.toml` and the learning curves there.
pub fn run(
    options: &Options,
    progress: &mut (dyn FnMut(&Event) + Send),
) -> Result<Summary, ExperimentError> {
    let progress = Mutex::new(progress);
    let mut runner = Runner::open(options, &progress)?;
    let toml = toml::to_string(&options.config).map_err(|e| ExperimentError::Config {
        field: "(the whole configuration)".into(),
        reason: e.to_string(),
    })?;
    let dir = runner.dir.clone();
    let config_file = dir.join("experiment.toml");
    let claim = options.claim;
    let mut lift = Vec::new();
    let mut seen_runs = Vec::new();
    if let Some(models) = runner.lift_models(claim)? {
        if claim.needs_seen() {
            let (result, runs) = runner.lift(Claim::LiftSeen, &models)?;
            lift.push(result);
            seen_runs = runs;
        }
        if claim.includes(Claim::LiftUnseen) {
            lift.push(runner.lift(Claim::LiftUnseen, &models)?.0);
        }
    }
    let zero_shot = if claim.includes(Claim::ZeroShot) {
        Some(runner.zero_shot(&seen_runs)?)
    } else {
        None
    };
    let drawer = if claim.includes(Claim::Drawer) {
        Some(runner.drawer()?)
    } else {
        None
    };
    let rerun = format!(
        "vapo experiment {} --out {} --config {}",
        claim.name(),
        dir.display(),
        config_file.display()
    );
    let summary = Summary {
        claim,
        out: dir.clone(),
        lift,
        zero_shot,
        drawer,
        stages: runner
            .touched
            .iter()
            .map(|name| StageRow {
                name: name.clone(),
                record: runner.records.stages[name].clone(),
            })
            .collect(),
        command: options.command.clone(),
        rerun,
        report: dir.join("report.md"),
    };
    // Written last: a stopped experiment leaves the settings of its last finished invocation.
    write_file(&config_file, toml.as_bytes())?;
    write_json(&dir.join("summary.json"), &summary)?;
    write_file(
        &summary.report,
        markdown::report(&summary, &options.config).as_bytes(),
    )?;
    Ok(summary)
}

/// The policy runs and final evaluations of an experiment that [`plan`] leaves to other
/// processes, each the work of one `vapo train-policy` or `vapo eval`.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    pub out: PathBuf,
    pub runs: Vec<PlannedRun>,
    pub evaluations: Vec<PlannedEvaluation>,
}

/// A policy run to train to `steps` env steps, or to continue there when its directory holds
/// a run (one stopped short, or interrupted).
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedRun {
    pub stage: String,
    pub dir: PathBuf,
    /// The run's settings; `config_file` holds them but for the method and seed.
    pub config: PolicyConfig,
    /// `DIR/CLAIM/policy.toml`, the settings the claim's runs share.
    pub config_file: PathBuf,
    pub models: Models,
    pub steps: u64,
}

/// A final evaluation of the policy run in `run`, written with its settings to `file`.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedEvaluation {
    pub stage: String,
    pub file: PathBuf,
    pub run: PathBuf,
    /// The stage of the planned run it evaluates, which must finish first; none when that run
    /// is up to date.
    pub after: Option<String>,
    /// The lift's objects; none for the drawer.
    pub selection: Option<String>,
    /// Lift: per object; drawer: in all.
    pub episodes: usize,
    pub seed: u64,
}

/// Makes the stages before the policy runs (play, labels, models) as [`run`] does, then leaves
/// the policy runs and final evaluations that are not up to date to other processes: it
/// removes their out-of-date outputs (with the leave [`run`] would need), forgets their
/// records, and writes each claim's policy settings to `DIR/CLAIM/policy.toml`. A later [`run`]
/// adopts what those processes made, whose records match, and writes the report.
pub fn plan(
    options: &Options,
    progress: &mut (dyn FnMut(&Event) + Send),
) -> Result<Plan, ExperimentError> {
    let progress = Mutex::new(progress);
    let mut runner = Runner::open(options, &progress)?;
    let claim = options.claim;
    let mut claims = Vec::new();
    if let Some(models) = runner.lift_models(claim)? {
        if claim.needs_seen() {
            claims.push((runner.lift_runs(Claim::LiftSeen), models.clone()));
        }
        if claim.includes(Claim::LiftUnseen) {
            claims.push((runner.lift_runs(Claim::LiftUnseen), models));
        }
    }
    if claim.includes(Claim::Drawer) {
        let play = runner.config.drawer.play.clone();
        let models = runner.affordance("drawer/", &play)?;
        claims.push((runner.drawer_runs(), models));
    }
    runner.plan(&claims, claim.includes(Claim::ZeroShot))
}

/// A trained policy run of a claim.
struct PolicyOut {
    method: Method,
    seed: u64,
    dir: PathBuf,
    fingerprint: String,
}

/// The affordance models of a chain.
#[derive(Clone)]
struct Affordance {
    static_dir: PathBuf,
    gripper_dir: PathBuf,
    static_fingerprint: String,
    gripper_fingerprint: String,
}

/// Models trained elsewhere, each checked to be a model of its camera and fingerprinted by its
/// records: a model trained further reruns the policies that use it.
fn given_models(given: &GivenModels) -> Result<Affordance, ExperimentError> {
    let check = |field: &str, dir: &Path, camera: Camera| {
        let bad = |reason: String| ExperimentError::Config {
            field: format!("lift_models.{field}"),
            reason,
        };
        let config = run_config(dir).map_err(|e| bad(e.to_string()))?;
        if config.model.camera != camera {
            return Err(bad(format!(
                "{} holds a {} camera model, not a {camera} one",
                dir.display(),
                config.model.camera
            )));
        }
        let dir = std::path::absolute(dir).map_err(|source| ExperimentError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let fingerprint = stages::hash_files(&[dir.join(RUN_FILE), dir.join(CHECKPOINT_FILE)])?;
        Ok((dir, fingerprint))
    };
    let (static_dir, static_fingerprint) =
        check("static_model", &given.static_model, Camera::Static)?;
    let (gripper_dir, gripper_fingerprint) =
        check("gripper_model", &given.gripper_model, Camera::Gripper)?;
    Ok(Affordance {
        static_dir,
        gripper_dir,
        static_fingerprint,
        gripper_fingerprint,
    })
}

/// Stages that run at once report through the one callback in turn.
type Progress<'p> = Mutex<&'p mut (dyn FnMut(&Event) + Send)>;

fn tell(progress: &Progress, event: &Event) {
    // Poisoned only by a callback that panicked, and that panic ends the experiment.
    (progress
        .lock()
        .expect("the progress callback did not panic"))(event)
}

/// The (done, total) progress of stage `stage`, told through `progress`.
fn told<'a, 'p>(progress: &'a Progress<'p>, stage: &'a str) -> impl FnMut(u64, u64) + use<'a, 'p> {
    move |done, total| tell(progress, &Event::Progress { stage, done, total })
}

struct Runner<'a, 'p> {
    records: Records,
    /// The stages of this invocation, in order.
    touched: Vec<String>,
    dir: PathBuf,
    config: &'a ExperimentConfig,
    progress: &'a Progress<'p>,
    jobs: usize,
    reruns: &'a Reruns,
}

fn stage_error<E: std::error::Error + Send + Sync + 'static>(
    stage: &str,
    error: E,
) -> ExperimentError {
    ExperimentError::Stage {
        stage: stage.to_string(),
        source: Box::new(error),
    }
}

pub fn method_name(method: Method) -> &'static str {
    match method {
        Method::Vapo => "vapo",
        Method::LocalSac => "local-sac",
    }
}

/// One final evaluation of a policy run, into `file`: on the lift of the objects of
/// `selection`, or (None) on `episodes_per_object` drawer scenes.
struct Evaluation<'r> {
    name: String,
    file: PathBuf,
    run: &'r PolicyOut,
    selection: Option<String>,
    episodes_per_object: usize,
    seed: u64,
}

impl Evaluation<'_> {
    fn settings(&self, report: EvalReport) -> EvalFile {
        EvalFile {
            selection: self.selection.clone(),
            episodes_per_object: self.episodes_per_object,
            seed: self.seed,
            report,
        }
    }
}

/// The stage that writes `evaluation.file`, or finds it there with the same settings.
fn evaluation_stage<'s>(progress: &'s Progress, evaluation: &'s Evaluation) -> Stage<'s> {
    let Evaluation {
        name, file, run, ..
    } = evaluation;
    let check = move || {
        if !file.exists() {
            return Ok(Found::Missing);
        }
        let recorded: EvalFile = read_json(file)?;
        Ok(
            if recorded == evaluation.settings(recorded.report.clone()) {
                Found::Complete
            } else {
                Found::Different("evaluated with other settings".into())
            },
        )
    };
    let evaluate = move |_| {
        let report = work::evaluation(
            name,
            &run.dir,
            evaluation.selection.as_deref(),
            evaluation.episodes_per_object,
            evaluation.seed,
            &mut told(progress, name),
        )?;
        evaluation.settings(report).write(file)
    };
    Stage {
        name: name.clone(),
        output: file.clone(),
        inputs: vec![run.fingerprint.clone()],
        check: Box::new(check),
        run: Box::new(evaluate),
        identity: vec![file.clone()],
    }
}

/// A final evaluation's output with the settings it ran with (`DIR/CLAIM/eval/RUN.json`,
/// `DIR/zero-shot/SET/RUN.json`; `vapo eval --record` writes one).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalFile {
    /// The lift's objects; none for the drawer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub selection: Option<String>,
    /// Lift: per object; drawer: in all.
    pub episodes_per_object: usize,
    pub seed: u64,
    pub report: EvalReport,
}

impl EvalFile {
    pub fn write(&self, file: &Path) -> Result<(), ExperimentError> {
        write_json(file, self)
    }
}

impl<'a, 'p> Runner<'a, 'p> {
    /// Checks the options and opens the experiment's directory and records.
    fn open(options: &'a Options, progress: &'a Progress<'p>) -> Result<Self, ExperimentError> {
        options.config.validate()?;
        if options.jobs == 0 {
            return Err(ExperimentError::Config {
                field: "jobs".into(),
                reason: "at least one policy run must train at a time".into(),
            });
        }
        let dir = std::path::absolute(&options.dir).map_err(|source| ExperimentError::Io {
            path: options.dir.clone(),
            source,
        })?;
        std::fs::create_dir_all(&dir).map_err(|source| ExperimentError::Io {
            path: dir.clone(),
            source,
        })?;
        Ok(Runner {
            records: Records::open(&dir)?,
            touched: Vec::new(),
            dir,
            config: &options.config,
            progress,
            jobs: options.jobs,
            reruns: &options.reruns,
        })
    }

    fn stage(&mut self, stage: Stage) -> Result<String, ExperimentError> {
        let mut fingerprints = self.stages(vec![stage], 1)?;
        Ok(fingerprints.pop().expect("one stage, one fingerprint"))
    }

    /// Stages whose outputs do not depend on each other, `jobs` at once; their fingerprints.
    fn stages(&mut self, stages: Vec<Stage>, jobs: usize) -> Result<Vec<String>, ExperimentError> {
        self.touched.extend(stages.iter().map(|s| s.name.clone()));
        let progress = self.progress;
        let outcomes = run_stages(
            &mut self.records,
            stages,
            jobs,
            self.reruns,
            &|name, action, reason| {
                tell(
                    progress,
                    &Event::Stage {
                        name,
                        action,
                        reason,
                    },
                )
            },
        )?;
        Ok(outcomes.into_iter().map(|o| o.fingerprint).collect())
    }

    /// Play, labels and both models under `DIR/PREFIX`.
    fn affordance(
        &mut self,
        prefix: &str,
        play: &PlayStage,
    ) -> Result<Affordance, ExperimentError> {
        let base = self.dir.join(prefix);
        let (play_dir, labels_dir) = (base.join("play"), base.join("labels"));
        let play_fp = self.play(&format!("{prefix}play"), &play_dir, play)?;
        let labels_fp = self.labels(&format!("{prefix}labels"), &labels_dir, &play_dir, play_fp)?;
        let config = self.config;
        let mut model = |name: &str, stage: &ModelStage| {
            let dir = base.join(name);
            let fp = self.model(
                &format!("{prefix}{name}"),
                &dir,
                &labels_dir,
                labels_fp.clone(),
                stage,
            )?;
            Ok::<_, ExperimentError>((dir, fp))
        };
        let (static_dir, static_fingerprint) = model("static_model", &config.static_model)?;
        let (gripper_dir, gripper_fingerprint) = model("gripper_model", &config.gripper_model)?;
        Ok(Affordance {
            static_dir,
            gripper_dir,
            static_fingerprint,
            gripper_fingerprint,
        })
    }

    fn play(
        &mut self,
        name: &str,
        dir: &Path,
        stage: &PlayStage,
    ) -> Result<String, ExperimentError> {
        let manifest_path = dir.join(vapo_play::format::MANIFEST_FILE);
        let check = {
            let manifest_path = manifest_path.clone();
            move || {
                if !manifest_path.exists() {
                    // An interrupted collection continues; its manifest is written after
                    // every episode.
                    return Ok(if dir.exists() {
                        Found::Short
                    } else {
                        Found::Missing
                    });
                }
                let manifest = read_manifest(&manifest_path).map_err(|e| stage_error(name, e))?;
                if manifest.seed != Some(stage.seed) {
                    let recorded = manifest
                        .seed
                        .map_or("without a seed (imported)".into(), |s| {
                            format!("with seed {s}")
                        });
                    return Ok(Found::Different(format!(
                        "collected {recorded}, the experiment's seed is {}",
                        stage.seed
                    )));
                }
                let recorded: Option<CollectConfig> =
                    serde_json::from_value(manifest.config.clone()).ok();
                if !recorded.is_some_and(|r| same_settings(&r, &stage.collect)) {
                    return Ok(Found::Different("collected with other settings".into()));
                }
                Ok(match manifest.episodes.len().cmp(&stage.episodes) {
                    std::cmp::Ordering::Equal => Found::Complete,
                    std::cmp::Ordering::Less => Found::Short,
                    std::cmp::Ordering::Greater => Found::Different(format!(
                        "holds {} episodes, the experiment asks for {}",
                        manifest.episodes.len(),
                        stage.episodes
                    )),
                })
            }
        };
        let progress = self.progress;
        let run = move |_| work::play(name, dir, stage, &mut told(progress, name)).map(|_| ());
        let stage = Stage {
            name: name.into(),
            output: dir.to_path_buf(),
            inputs: Vec::new(),
            check: Box::new(check),
            run: Box::new(run),
            identity: vec![manifest_path],
        };
        self.stage(stage)
    }

    fn labels(
        &mut self,
        name: &str,
        dir: &Path,
        play: &Path,
        play_fp: String,
    ) -> Result<String, ExperimentError> {
        let config = &self.config.labels;
        let check = move || {
            if !dir.join(labels::MANIFEST_FILE).exists() {
                // An interrupted labelling: labelling again into the folder replaces its
                // episodes one by one.
                return Ok(if dir.exists() {
                    Found::Short
                } else {
                    Found::Missing
                });
            }
            let manifest = labels::read_manifest(dir).map_err(|e| stage_error(name, e))?;
            if !same_settings(&manifest.config, config) {
                return Ok(Found::Different("labelled with other settings".into()));
            }
            let play_manifest = read_manifest(&play.join(vapo_play::format::MANIFEST_FILE))
                .map_err(|e| stage_error(name, e))?;
            if manifest.episodes.len() != play_manifest.episodes.len() {
                return Ok(Found::Different(format!(
                    "labels {} episodes, the play data holds {}",
                    manifest.episodes.len(),
                    play_manifest.episodes.len()
                )));
            }
            Ok(Found::Complete)
        };
        let progress = self.progress;
        let run =
            move |_| work::labels(name, dir, play, config, &mut told(progress, name)).map(|_| ());
        self.stage(Stage {
            name: name.into(),
            output: dir.to_path_buf(),
            inputs: vec![play_fp],
            check: Box::new(check),
            run: Box::new(run),
            identity: vec![dir.join(labels::MANIFEST_FILE)],
        })
    }

    fn model(
        &mut self,
        name: &str,
        dir: &Path,
        labels_dir: &Path,
        labels_fp: String,
        stage: &ModelStage,
    ) -> Result<String, ExperimentError> {
        // Recorded relative to the experiment, which is then reused where it is copied or moved.
        let experiment = self.dir.clone();
        let source = labels_dir
            .strip_prefix(&experiment)
            .unwrap_or(labels_dir)
            .display()
            .to_string();
        let check = {
            let source = source.clone();
            move || {
                let run_path = dir.join(RUN_FILE);
                if !run_path.exists() {
                    return Ok(if dir.exists() {
                        Found::Different(format!("holds no {RUN_FILE}"))
                    } else {
                        Found::Missing
                    });
                }
                let record = run_record(dir).map_err(|e| stage_error(name, e))?;
                if !same_settings(&record.config, &stage.run) {
                    return Ok(Found::Different("trained with other settings".into()));
                }
                // An adopted run records its source as its command was given it.
                let recorded = Path::new(&record.data.source);
                let same_source = same_path(&experiment.join(recorded), labels_dir)
                    || same_path(recorded, labels_dir);
                if !same_source {
                    return Ok(Found::Different(format!(
                        "trained on {}, not {source}",
                        record.data.source
                    )));
                }
                Ok(if record.epochs_done >= stage.epochs {
                    Found::Complete
                } else {
                    Found::Short
                })
            }
        };
        let device = self.config.device;
        let progress = self.progress;
        let run = move |continued: bool| {
            let mut progress = told(progress, name);
            let labels = work::Labels {
                dir: labels_dir,
                source,
            };
            work::model(name, dir, labels, stage, device, continued, &mut progress).map(|_| ())
        };
        self.stage(Stage {
            name: name.into(),
            output: dir.to_path_buf(),
            inputs: vec![labels_fp],
            check: Box::new(check),
            run: Box::new(run),
            identity: vec![dir.join(RUN_FILE), dir.join(CHECKPOINT_FILE)],
        })
    }

    /// Runs the evaluations not up to date, `jobs` at once (they only read their policy
    /// runs), and reads every one's report.
    fn evaluations(
        &mut self,
        evaluations: &[Evaluation],
    ) -> Result<Vec<EvalReport>, ExperimentError> {
        let progress = self.progress;
        let stages = evaluations
            .iter()
            .map(|e| evaluation_stage(progress, e))
            .collect();
        self.stages(stages, self.jobs)?;
        evaluations
            .iter()
            .map(|e| Ok(read_json::<EvalFile>(&e.file)?.report))
            .collect()
    }

    /// The policy runs of `spec` on `models`, both methods, seed by seed (so that the runs of
    /// a stopped experiment are pairs).
    fn planned_policies(&self, spec: &ClaimRuns, models: &Affordance) -> Vec<PlannedPolicy> {
        let mut planned = Vec::new();
        for &seed in self.config.seeds.as_slice() {
            for method in [Method::Vapo, Method::LocalSac] {
                let label = run_label(method, seed);
                let mut config = spec.template.clone();
                config.method = method;
                config.seed = seed;
                config.sac.device = self.config.device;
                let (gripper_model, inputs) = match method {
                    Method::Vapo => (
                        Some(models.gripper_dir.clone()),
                        vec![
                            models.static_fingerprint.clone(),
                            models.gripper_fingerprint.clone(),
                        ],
                    ),
                    Method::LocalSac => (None, vec![models.static_fingerprint.clone()]),
                };
                planned.push(PlannedPolicy {
                    method,
                    seed,
                    name: format!("{}/{label}", spec.claim),
                    dir: self.dir.join(spec.claim).join(&label),
                    config,
                    models: Models {
                        static_model: models.static_dir.clone(),
                        gripper_model,
                    },
                    inputs,
                });
            }
        }
        planned
    }

    /// The final evaluation of each of `runs`, a claim's policy runs.
    fn final_evaluations<'r>(
        &self,
        spec: &ClaimRuns,
        runs: &'r [PolicyOut],
    ) -> Vec<Evaluation<'r>> {
        runs.iter()
            .map(|run| {
                let label = run_label(run.method, run.seed);
                Evaluation {
                    name: format!("{}/eval/{label}", spec.claim),
                    file: self
                        .dir
                        .join(spec.claim)
                        .join("eval")
                        .join(format!("{label}.json")),
                    run,
                    selection: spec.selection.clone(),
                    episodes_per_object: spec.episodes,
                    seed: self.config.evaluation.seed,
                }
            })
            .collect()
    }

    /// Both methods, every seed, of one claim: runs, final evaluations, curves.
    fn policies(
        &mut self,
        spec: &ClaimRuns,
        models: &Affordance,
    ) -> Result<(MethodResult, MethodResult, Vec<PolicyOut>, PathBuf), ExperimentError> {
        let planned = self.planned_policies(spec, models);
        // The runs train `jobs` at once; each is the same as when trained alone.
        let progress = self.progress;
        let stages = planned
            .iter()
            .map(|p| p.stage(progress, spec.steps))
            .collect();
        let fingerprints = self.stages(stages, self.jobs)?;
        let runs: Vec<PolicyOut> = planned
            .iter()
            .zip(fingerprints)
            .map(|(p, fingerprint)| p.out(fingerprint))
            .collect();
        let evaluations = self.final_evaluations(spec, &runs);
        let reports = self.evaluations(&evaluations)?;
        let mut results = Vec::new();
        for method in [Method::Vapo, Method::LocalSac] {
            let mut seeds = Vec::new();
            for (run, report) in runs.iter().zip(&reports) {
                if run.method == method {
                    let curve = read_curve(&run.dir).map_err(|e| ExperimentError::Record {
                        path: run.dir.clone(),
                        reason: e.to_string(),
                    })?;
                    seeds.push((run.seed, curve.evals, curve.steps, report.clone()));
                }
            }
            results.push(MethodResult::new(method, seeds, spec.steps));
        }
        let local_sac = results.pop().expect("two methods");
        let vapo = results.pop().expect("two methods");
        let curves = self.dir.join(spec.claim).join("learning_curves.png");
        fn seeds(m: &MethodResult) -> Vec<&[EvalPoint]> {
            m.curves.iter().map(Vec::as_slice).collect()
        }
        write_success_curves(
            &curves,
            &format!("{}: evaluation success", spec.claim),
            &[
                (Method::Vapo.label(), seeds(&vapo)),
                (Method::LocalSac.label(), seeds(&local_sac)),
            ],
        )
        .map_err(|reason| ExperimentError::Record {
            path: curves.clone(),
            reason,
        })?;
        Ok((vapo, local_sac, runs, curves))
    }

    /// The runs of a lift claim: the seen or the unseen objects.
    fn lift_runs(&self, claim: Claim) -> ClaimRuns {
        let objects = match claim {
            Claim::LiftSeen => self.config.objects.seen.clone(),
            _ => self.config.objects.unseen.clone(),
        };
        let mut template = self.config.policy.run.clone();
        template.objects = Some(objects.clone());
        ClaimRuns {
            claim: claim.name(),
            template,
            steps: self.config.policy.steps,
            selection: Some(objects),
            episodes: self.config.evaluation.episodes_per_object,
        }
    }

    fn drawer_runs(&self) -> ClaimRuns {
        ClaimRuns {
            claim: Claim::Drawer.name(),
            template: self.config.drawer_policy(),
            steps: self.config.drawer.steps,
            selection: None,
            episodes: self.config.drawer.evaluation_episodes,
        }
    }

    /// The lift claims' affordance models, given or made from the experiment's play; none when
    /// `claim` trains no lift policy.
    fn lift_models(&mut self, claim: Claim) -> Result<Option<Affordance>, ExperimentError> {
        let config = self.config;
        match &config.lift_models {
            _ if !claim.needs_seen() && !claim.includes(Claim::LiftUnseen) => Ok(None),
            Some(given) => given_models(given).map(Some),
            None => self.affordance("", &config.play).map(Some),
        }
    }

    fn lift(
        &mut self,
        claim: Claim,
        models: &Affordance,
    ) -> Result<(LiftResult, Vec<PolicyOut>), ExperimentError> {
        let paper = match claim {
            Claim::LiftSeen => LIFT_SEEN_PAPER,
            _ => LIFT_UNSEEN_PAPER,
        };
        let spec = self.lift_runs(claim);
        let (vapo, local_sac, runs, curves) = self.policies(&spec, models)?;
        let finals =
            |m: &MethodResult, runs: &[PolicyOut]| -> Result<Vec<EvalReport>, ExperimentError> {
                runs.iter()
                    .filter(|r| r.method == m.method)
                    .map(|r| {
                        let file = self
                            .dir
                            .join(spec.claim)
                            .join("eval")
                            .join(format!("{}.json", run_label(r.method, r.seed)));
                        Ok(read_json::<EvalFile>(&file)?.report)
                    })
                    .collect()
            };
        let (v, l) = (finals(&vapo, &runs)?, finals(&local_sac, &runs)?);
        let per_object = object_table(&v.iter().collect::<Vec<_>>(), &l.iter().collect::<Vec<_>>());
        let speed_up = speed_ups(&vapo, &local_sac);
        let comparison = Comparison::new(&vapo, &local_sac);
        let mean =
            |m: &MethodResult| mean_curve(&m.curves.iter().map(Vec::as_slice).collect::<Vec<_>>());
        let standing = standing(&mean(&vapo), &mean(&local_sac));
        let result = LiftResult {
            claim,
            objects: spec
                .selection
                .clone()
                .expect("a lift claim's runs have objects"),
            steps: spec.steps,
            paper,
            vapo,
            local_sac,
            speed_up,
            comparison,
            standing,
            per_object,
            learning_curves: curves,
        };
        Ok((result, runs))
    }

    /// The zero-shot evaluations of the lift-seen runs: on the unseen objects, and on the
    /// meshes a user brings; each set's label and selection.
    fn zero_shot_evaluations<'r>(
        &self,
        seen_runs: &'r [PolicyOut],
    ) -> Vec<(&'static str, String, Vec<Evaluation<'r>>)> {
        let zero_shot = &self.config.zero_shot;
        let mut selections = vec![("unseen", self.config.objects.unseen.clone())];
        if !zero_shot.meshes.trim().is_empty() {
            selections.push(("meshes", zero_shot.meshes.clone()));
        }
        selections
            .into_iter()
            .map(|(label, selection)| {
                let evaluations = seen_runs
                    .iter()
                    .map(|run| {
                        let name = run_label(run.method, run.seed);
                        Evaluation {
                            name: format!("zero-shot/{label}/{name}"),
                            file: self
                                .dir
                                .join("zero-shot")
                                .join(label)
                                .join(format!("{name}.json")),
                            run,
                            selection: Some(selection.clone()),
                            episodes_per_object: zero_shot.attempts,
                            seed: zero_shot.seed,
                        }
                    })
                    .collect();
                (label, selection, evaluations)
            })
            .collect()
    }

    fn zero_shot(&mut self, seen_runs: &[PolicyOut]) -> Result<ZeroShotResult, ExperimentError> {
        let mut sets = Vec::new();
        for (_, selection, evaluations) in self.zero_shot_evaluations(seen_runs) {
            let objects = vapo_sim::objects::select(&selection)
                .map_err(|e| stage_error("zero-shot", e))?
                .len();
            let mut reports: [Vec<EvalReport>; 2] = [Vec::new(), Vec::new()];
            let mut lifted: [Vec<(u64, f64)>; 2] = [Vec::new(), Vec::new()];
            for (run, report) in seen_runs.iter().zip(self.evaluations(&evaluations)?) {
                let side = usize::from(run.method == Method::LocalSac);
                lifted[side].push((run.seed, report.objects_lifted as f64));
                reports[side].push(report);
            }
            let [vapo_lifted, local_lifted] = lifted;
            let differences = paired_differences(vapo_lifted, local_lifted);
            let method = |reports: &[EvalReport]| ZeroShotMethod {
                objects_lifted: Spread::of(
                    &reports
                        .iter()
                        .map(|r| r.objects_lifted as f64)
                        .collect::<Vec<_>>(),
                ),
                success: Spread::of(&reports.iter().map(|r| r.success_rate).collect::<Vec<_>>()),
            };
            sets.push(ZeroShotSet {
                selection,
                objects,
                vapo: method(&reports[0]),
                local_sac: method(&reports[1]),
                lifted_difference: bootstrap_mean(&differences, BOOTSTRAP_SEED),
                per_object: object_table(
                    &reports[0].iter().collect::<Vec<_>>(),
                    &reports[1].iter().collect::<Vec<_>>(),
                ),
            });
        }
        Ok(ZeroShotResult {
            attempts: self.config.zero_shot.attempts,
            paper: (13, 8),
            sets,
        })
    }

    fn drawer(&mut self) -> Result<DrawerResult, ExperimentError> {
        let config = self.config;
        let models = self.affordance("drawer/", &config.drawer.play)?;
        let spec = self.drawer_runs();
        let (vapo, local_sac, _, curves) = self.policies(&spec, &models)?;
        Ok(DrawerResult {
            paper: (0.84, 0.52),
            episodes: spec.episodes,
            steps: spec.steps,
            speed_up: speed_ups(&vapo, &local_sac),
            comparison: Comparison::new(&vapo, &local_sac),
            vapo,
            local_sac,
            learning_curves: curves,
        })
    }

    /// The runs of `claims` (each on its models) and their final evaluations, and with
    /// `zero_shot` the zero-shot evaluations of the first claim's runs (lift-seen's), that
    /// are not up to date: left to other processes as [`plan`] says.
    fn plan(
        &mut self,
        claims: &[(ClaimRuns, Affordance)],
        zero_shot: bool,
    ) -> Result<Plan, ExperimentError> {
        let progress = self.progress;
        let planned: Vec<Vec<PlannedPolicy>> = claims
            .iter()
            .map(|(spec, models)| self.planned_policies(spec, models))
            .collect();
        let mut refused = Vec::new();
        let mut decided_runs = Vec::new();
        let mut outs: Vec<Vec<PolicyOut>> = Vec::new();
        // The runs made elsewhere, by directory: their stage names.
        let mut outside = BTreeMap::new();
        for ((spec, _), policies) in claims.iter().zip(&planned) {
            let mut claim_outs = Vec::new();
            for p in policies {
                let stage = p.stage(progress, spec.steps);
                let decided = decide(&self.records, stage, self.reruns, &mut refused)?;
                let fingerprint = if decided.up_to_date() {
                    hash_files(&decided.identity)?
                } else {
                    outside.insert(p.dir.clone(), p.name.clone());
                    String::new()
                };
                claim_outs.push(p.out(fingerprint));
                decided_runs.push(decided);
            }
            outs.push(claim_outs);
        }
        let mut evaluations = Vec::new();
        for ((spec, _), runs) in claims.iter().zip(&outs) {
            evaluations.extend(self.final_evaluations(spec, runs));
        }
        if let (true, Some(seen_runs)) = (zero_shot, outs.first()) {
            for (_, _, set) in self.zero_shot_evaluations(seen_runs) {
                evaluations.extend(set);
            }
        }
        let mut decided_evaluations = Vec::new();
        for evaluation in &evaluations {
            let mut stage = evaluation_stage(progress, evaluation);
            if outside.contains_key(&evaluation.run.dir) {
                // Whatever lies there scores an earlier state of the run.
                let file = &evaluation.file;
                stage.check = Box::new(move || {
                    Ok(if file.exists() {
                        Found::Different("its policy run is made again".into())
                    } else {
                        Found::Missing
                    })
                });
            }
            decided_evaluations.push(decide(&self.records, stage, self.reruns, &mut refused)?);
        }
        if !refused.is_empty() {
            return Err(ExperimentError::WouldRerun(refused));
        }
        let all: Vec<&Decided> = decided_runs.iter().chain(&decided_evaluations).collect();
        hand_out(&mut self.records, &all)?;
        for decided in all.iter().filter(|d| d.up_to_date()) {
            tell(
                progress,
                &Event::Stage {
                    name: &decided.name,
                    action: decided.action,
                    reason: None,
                },
            );
        }
        let mut runs = Vec::new();
        let mut decided_runs = decided_runs.iter();
        for ((spec, _), policies) in claims.iter().zip(&planned) {
            let config_file = self.dir.join(spec.claim).join("policy.toml");
            let mut written = false;
            for (p, decided) in policies.iter().zip(decided_runs.by_ref()) {
                if decided.up_to_date() {
                    continue;
                }
                if !written {
                    write_policy_settings(&config_file, &spec.template, self.config)?;
                    written = true;
                }
                runs.push(PlannedRun {
                    stage: p.name.clone(),
                    dir: p.dir.clone(),
                    config: p.config.clone(),
                    config_file: config_file.clone(),
                    models: p.models.clone(),
                    steps: spec.steps,
                });
            }
        }
        let evaluations = evaluations
            .iter()
            .zip(&decided_evaluations)
            .filter(|(_, decided)| !decided.up_to_date())
            .map(|(e, _)| PlannedEvaluation {
                stage: e.name.clone(),
                file: e.file.clone(),
                run: e.run.dir.clone(),
                after: outside.get(&e.run.dir).cloned(),
                selection: e.selection.clone(),
                episodes: e.episodes_per_object,
                seed: e.seed,
            })
            .collect();
        Ok(Plan {
            out: self.dir.clone(),
            runs,
            evaluations,
        })
    }
}

/// A claim's policy runs: their settings but for the method and seed, their budget and their
/// final evaluation.
struct ClaimRuns {
    claim: &'static str,
    template: PolicyConfig,
    steps: u64,
    /// The lift's objects; none for the drawer.
    selection: Option<String>,
    /// Final evaluation episodes per object (lift) or in all (drawer).
    episodes: usize,
}

/// A policy run of a claim, before it is made.
struct PlannedPolicy {
    method: Method,
    seed: u64,
    name: String,
    dir: PathBuf,
    config: PolicyConfig,
    models: Models,
    inputs: Vec<String>,
}

impl PlannedPolicy {
    /// Its training stage, to `steps` env steps in all.
    fn stage<'s>(&'s self, progress: &'s Progress, steps: u64) -> Stage<'s> {
        policy_stage(
            progress,
            &self.name,
            &self.dir,
            self.config.clone(),
            self.models.clone(),
            self.inputs.clone(),
            steps,
        )
    }

    fn out(&self, fingerprint: String) -> PolicyOut {
        PolicyOut {
            method: self.method,
            seed: self.seed,
            dir: self.dir.clone(),
            fingerprint,
        }
    }
}

/// `METHOD-seedS`, a policy run's name within its claim.
fn run_label(method: Method, seed: u64) -> String {
    format!("{}-seed{seed}", method_name(method))
}

/// The settings a claim's runs share (`template`, on the experiment's device), as the config
/// file of their `vapo train-policy` commands; each command gives its run's method and seed.
fn write_policy_settings(
    file: &Path,
    template: &PolicyConfig,
    config: &ExperimentConfig,
) -> Result<(), ExperimentError> {
    let mut settings = template.clone();
    settings.sac.device = config.device;
    let toml = toml::to_string(&settings).map_err(|e| ExperimentError::Config {
        field: "policy".into(),
        reason: e.to_string(),
    })?;
    let text = format!(
        "# The settings of this claim's policy runs, written by `vapo experiment --plan`; each \
         run's `vapo train-policy`\n# command gives its own --agent and --seed.\n{toml}"
    );
    write_file(file, text.as_bytes())
}

/// The training stage of one policy run (to `steps` env steps in all) into `dir`.
fn policy_stage<'s>(
    progress: &'s Progress,
    name: &'s str,
    dir: &'s Path,
    config: PolicyConfig,
    models: Models,
    inputs: Vec<String>,
    steps: u64,
) -> Stage<'s> {
    let check = {
        let (config, models) = (config.clone(), models.clone());
        move || {
            let run_path = dir.join("run.json");
            if !run_path.exists() {
                return Ok(if dir.exists() {
                    Found::Different("holds no run.json".into())
                } else {
                    Found::Missing
                });
            }
            let fail = |e: AgentError| stage_error(name, e);
            let (recorded, recorded_models) = recorded_setup(dir).map_err(fail)?;
            // Its evaluations and metrics are checked against their checkpoint record before
            // any stage after it reads them.
            let curve = read_curve(dir).map_err(fail)?;
            if !same_settings(&recorded, &config) {
                return Ok(Found::Different("trained with other settings".into()));
            }
            let same_models = same_path(&recorded_models.static_model, &models.static_model)
                && match (&recorded_models.gripper_model, &models.gripper_model) {
                    (Some(a), Some(b)) => same_path(a, b),
                    (a, b) => a == b,
                };
            if !same_models {
                return Ok(Found::Different(
                    "trained with other affordance models".into(),
                ));
            }
            Ok(if curve.steps >= steps {
                Found::Complete
            } else {
                Found::Short
            })
        }
    };
    let run = move |continued: bool| {
        let mut progress = told(progress, name);
        work::policy(name, dir, config, models, steps, continued, &mut progress).map(|_| ())
    };
    Stage {
        name: name.into(),
        output: dir.to_path_buf(),
        inputs,
        check: Box::new(check),
        run: Box::new(run),
        identity: record_files(dir),
    }
}

/// VAPO's speed-up over local-SAC at each success threshold.
fn speed_ups(vapo: &MethodResult, local_sac: &MethodResult) -> Vec<SpeedUp> {
    vapo.steps_to
        .iter()
        .zip(&local_sac.steps_to)
        .map(|(v, l)| SpeedUp::new(v, l))
        .collect()
}
