//! `vapo demo`: the pipeline end to end on a small preset of the experiment
//! ([`DemoConfig::experiment`]), each stage run once, in-process, through the experiment's own
//! stage calls ([`super::work`]), beside what only the demo shows: the ground-truth oracles,
//! the detections of the brief models and of the pretrained static model on fresh scenes, the
//! pretrained lift policy and the scripted row evaluated on the seen and the unseen objects,
//! and a GIF of the pretrained policy clearing a table.
//!
//! A few minutes of play cannot give a static model that finds objects (that takes hundreds
//! of scenes), so the policy stage uses [`Pretrained`] affordance models. [`run`] writes
//! `DIR/summary.json` ([`DemoReport`]) and `DIR/report.md`; progress goes through a callback.

mod report;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use vapo_affordance::camera::Camera;
use vapo_affordance::inference::AffordanceDetector;
use vapo_affordance::labels::viz::write_visualisations;
use vapo_affordance::scenes::draw_detections;
use vapo_play::recorder::{CollectConfig, Scenes};
use vapo_sim::env::{EnvConfig, TaskKind};
use vapo_sim::oracle;
use vapo_sim::scene::SceneKind;

pub use report::{
    rate, BriefRow, Columns, DemoFiles, DemoReport, Labelled, Overlay, PolicyRows, ShippedRow,
};

use super::config::{
    EvaluationStage, ExperimentConfig, GivenModels, ModelStage, ObjectSets, PlayStage, PolicyStage,
    Seeds,
};
use super::stages::{write_file, write_json};
use super::{stage_error, work, Action, Event, ExperimentError};
use crate::eval::EvalEpisode;
use crate::policy_run::{Models, PolicyConfig};
use crate::task::Method;
use crate::tidy::{TidyConfig, TidyProgress, TidyUp};
use crate::trained::{evaluate_scripted_row, EvalSettings, Evaluated, Trained};
use crate::AgentError;

/// What the demo runs, on the command line `vapo demo`'s flags.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DemoConfig {
    /// The seed of every stage.
    pub seed: u64,
    /// Play episodes of 300 frames (a quarter of them validate).
    pub episodes: usize,
    /// Epochs of the static model; the gripper model, thirty times cheaper, gets four times as
    /// many. 0 trains neither (the pretrained static model's detections are still drawn).
    pub epochs: usize,
    /// Env steps of the brief VAPO training; 0 skips it (the pretrained policy and the
    /// scripted row are still evaluated).
    pub policy_steps: u64,
    /// The objects of the lift oracle, the brief training, the first evaluation column and
    /// the GIF (the play always has every seen object).
    pub seen_objects: String,
    /// The objects of the second evaluation column.
    pub unseen_objects: String,
    /// Tables the pretrained policy clears in its GIF (0: no GIF).
    pub video_scenes: usize,
}

impl Default for DemoConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            episodes: 4,
            epochs: 3,
            policy_steps: 1000,
            seen_objects: "seen".into(),
            unseen_objects: "unseen".into(),
            video_scenes: 1,
        }
    }
}

/// Frames of a demo play episode (10 s).
const PLAY_FRAMES: usize = 300;
/// Drawer scenes the oracle opens.
const ORACLE_DRAWERS: usize = 3;
/// Label figures per camera.
const LABEL_FIGURES: usize = 4;
/// Fresh scenes each model's detections are drawn on.
const OVERLAY_SCENES: u64 = 2;
/// Validation frames of each epoch of the brief models.
const MAX_VALIDATION_FRAMES: usize = 200;

impl DemoConfig {
    /// The experiment's settings that the demo's stages run with: tabletop and drawer play
    /// of the seen objects, the default labels, each camera's default model with
    /// [`MAX_VALIDATION_FRAMES`], the policy preset on the lift of `seen_objects` with two
    /// periodic evaluations, and final evaluations of one episode per object. With `epochs` 0
    /// the model stages hold 0 epochs, which the demo skips.
    pub fn experiment(&self) -> ExperimentConfig {
        let mut collect = CollectConfig {
            scenes: Scenes::Mixed,
            frames_per_episode: PLAY_FRAMES,
            ..CollectConfig::default()
        };
        collect.env.scene.objects = "seen".into();
        let model = |camera, epochs| {
            let mut run = vapo_affordance::run::RunConfig::for_camera(camera);
            run.max_validation_frames = MAX_VALIDATION_FRAMES;
            ModelStage { epochs, run }
        };
        let mut run = PolicyConfig::default().on_task(TaskKind::Lift);
        run.method = Method::Vapo;
        run.seed = self.seed;
        run.objects = Some(self.seen_objects.clone());
        run.eval_every_steps = (self.policy_steps / 2).max(1);
        ExperimentConfig {
            seeds: Seeds::one(self.seed),
            objects: ObjectSets {
                seen: self.seen_objects.clone(),
                unseen: self.unseen_objects.clone(),
            },
            play: PlayStage {
                episodes: self.episodes,
                seed: self.seed,
                collect,
            },
            static_model: model(Camera::Static, self.epochs),
            gripper_model: model(Camera::Gripper, 4 * self.epochs),
            policy: PolicyStage {
                steps: self.policy_steps,
                run,
            },
            evaluation: EvaluationStage {
                episodes_per_object: 1,
                seed: self.seed,
            },
            ..ExperimentConfig::default()
        }
    }

    /// Checks the settings; the error names the field.
    pub fn validate(&self) -> Result<(), ExperimentError> {
        let bad = |field: &str, reason: String| ExperimentError::Config {
            field: field.into(),
            reason,
        };
        if self.episodes < 2 {
            return Err(bad(
                "episodes",
                format!("labels split by episode: at least 2, got {}", self.episodes),
            ));
        }
        for (field, selection) in [
            ("seen_objects", &self.seen_objects),
            ("unseen_objects", &self.unseen_objects),
        ] {
            vapo_sim::objects::select(selection).map_err(|e| bad(field, e.to_string()))?;
        }
        Ok(())
    }
}

/// The pretrained artefacts of the policy stage: a static and a gripper affordance run, and
/// an exported VAPO lift policy trained on them when there is one.
#[derive(Clone, Debug, PartialEq)]
pub struct Pretrained {
    /// The directory that holds them, for the report.
    pub dir: PathBuf,
    pub models: GivenModels,
    pub lift_policy: Option<PathBuf>,
}

/// Reports the demo's stages through the caller's callback.
struct Teller<'a> {
    progress: &'a mut dyn FnMut(&Event),
}

impl<'a> Teller<'a> {
    fn stage(&mut self, name: &str) {
        (self.progress)(&Event::Stage {
            name,
            action: Action::Ran,
            reason: None,
        })
    }

    /// Tells that `stage` begins, and returns its (done, total) progress.
    fn begin<'s>(&'s mut self, stage: &'s str) -> impl FnMut(u64, u64) + use<'s, 'a> {
        self.stage(stage);
        move |done, total| (self.progress)(&Event::Progress { stage, done, total })
    }
}

/// Removes `dir` when it exists, so that a stage starts from nothing.
fn clear(dir: &Path) -> Result<(), ExperimentError> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|source| ExperimentError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    Ok(())
}

/// Runs the demo into `dir` and writes `dir/summary.json` and `dir/report.md`. The play data
/// continues a collection of the same settings there; every other stage runs afresh.
pub fn run(
    dir: &Path,
    config: &DemoConfig,
    pretrained: &Pretrained,
    progress: &mut dyn FnMut(&Event),
) -> Result<DemoReport, ExperimentError> {
    let started = Instant::now();
    config.validate()?;
    std::fs::create_dir_all(dir).map_err(|source| ExperimentError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let experiment = config.experiment();
    let mut tell = Teller { progress };
    let seed = config.seed;

    let env = EnvConfig::default();
    let name = "oracle/lift";
    let oracle_lift = oracle::lift_every_object(&env, &config.seen_objects, seed, &mut {
        let mut p = tell.begin(name);
        move |done, total| p(done as u64, total as u64)
    })
    .map_err(|e| stage_error(name, e))?;
    let name = "oracle/drawer";
    let oracle_drawer = oracle::open_every_drawer(&env, "all", ORACLE_DRAWERS, seed, &mut {
        let mut p = tell.begin(name);
        move |done, total| p(done as u64, total as u64)
    })
    .map_err(|e| stage_error(name, e))?;

    let (play, labels) = (dir.join("play"), dir.join("labels"));
    let collect = work::play("play", &play, &experiment.play, &mut tell.begin("play"))?;
    let summary = work::labels(
        "labels",
        &labels,
        &play,
        &experiment.labels,
        &mut tell.begin("labels"),
    )?;
    let viz_dir = labels.join("viz");
    let viz_files = write_visualisations(&labels, &viz_dir, LABEL_FIGURES)
        .map_err(|e| stage_error("labels", e))?
        .len();
    let label = Labelled {
        summary,
        labels: labels.clone(),
        viz_dir,
        viz_files,
    };

    let mut train = BTreeMap::new();
    let (static_run, gripper_run) = (dir.join("static_model"), dir.join("gripper_model"));
    let brief_models = [
        ("static_model", &experiment.static_model, &static_run),
        ("gripper_model", &experiment.gripper_model, &gripper_run),
    ];
    for (name, stage, run_dir) in brief_models.into_iter().filter(|_| config.epochs > 0) {
        clear(run_dir)?;
        let began = Instant::now();
        let source = work::Labels {
            dir: &labels,
            source: labels.display().to_string(),
        };
        let run = work::model(
            name,
            run_dir,
            source,
            stage,
            experiment.device,
            false,
            &mut tell.begin(name),
        )?;
        let camera = stage.run.model.camera.to_string();
        train.insert(camera, run.summary(0, began.elapsed().as_secs_f64()));
    }

    let overlays_dir = dir.join("overlays");
    let shipped_static = &pretrained.models.static_model;
    let brief_overlays = [
        ("static_model_seen", &config.seen_objects, &static_run),
        ("static_model_unseen", &config.unseen_objects, &static_run),
        ("gripper_model_unseen", &config.unseen_objects, &gripper_run),
    ];
    let shipped_overlays = [
        (
            "shipped_static_model_seen",
            &config.seen_objects,
            shipped_static,
        ),
        (
            "shipped_static_model_unseen",
            &config.unseen_objects,
            shipped_static,
        ),
    ];
    let device = experiment
        .device
        .resolve()
        .map_err(|e| stage_error("overlays", e))?;
    let mut overlays = BTreeMap::new();
    for (name, objects, model) in brief_overlays
        .into_iter()
        .filter(|_| config.epochs > 0)
        .chain(shipped_overlays)
    {
        let stage = format!("overlays/{name}");
        let detector =
            AffordanceDetector::from_run(model, device).map_err(|e| stage_error(&stage, e))?;
        let mut base = env.clone();
        base.scene.kind = SceneKind::Tabletop;
        base.scene.objects = objects.clone();
        let out = overlays_dir.join(name);
        let mut progress = tell.begin(&stage);
        let summary = draw_detections(&detector, &base, seed, OVERLAY_SCENES, &out, &mut progress)
            .map_err(|e| stage_error(&stage, e))?;
        overlays.insert(name.to_string(), Overlay { dir: out, summary });
    }

    let policy = policy_rows(dir, config, &experiment, pretrained, &mut tell)?;
    let report_file = dir.join("report.md");
    let files = DemoFiles {
        play_data: play,
        labels: labels.clone(),
        label_figures: labels.join("viz"),
        static_model: (config.epochs > 0).then_some(static_run),
        gripper_model: (config.epochs > 0).then_some(gripper_run),
        overlays: overlays_dir,
        pretrained: pretrained.dir.clone(),
        policy_run: policy.brief.as_ref().map(|b| b.run.clone()),
        shipped_policy_video: policy.shipped.as_ref().and_then(|s| s.video.clone()),
        report: report_file.clone(),
    };
    let summary = DemoReport {
        seconds: started.elapsed().as_secs_f64(),
        success_rate: policy
            .brief
            .as_ref()
            .map(|b| b.columns.seen.report.success_rate),
        pretrained_success_rate: policy.shipped.as_ref().map(|s| Columns {
            seen: s.columns.seen.report.success_rate,
            unseen: s.columns.unseen.report.success_rate,
        }),
        policy,
        oracle_lift,
        oracle_drawer,
        collect,
        label,
        train,
        overlays,
        files,
    };
    write_json(&dir.join("summary.json"), &summary)?;
    write_file(&report_file, summary.markdown(dir).as_bytes())?;
    Ok(summary)
}

/// An evaluation of a row on the settings given, reporting each episode.
type Evaluate<'a> =
    dyn FnMut(&EvalSettings, &mut dyn FnMut(&EvalEpisode)) -> Result<Evaluated, AgentError> + 'a;

/// Both columns of the row `row`: `evaluate` on the seen and on the unseen objects.
fn columns(
    tell: &mut Teller,
    row: &str,
    experiment: &ExperimentConfig,
    evaluate: &mut Evaluate,
) -> Result<Columns<Evaluated>, ExperimentError> {
    let mut column = |column: &str, objects: &str| {
        let stage = format!("eval/{row}-{column}");
        let settings = EvalSettings {
            objects: objects.to_string(),
            episodes_per_object: experiment.evaluation.episodes_per_object,
            seed: experiment.evaluation.seed,
            ..EvalSettings::default()
        };
        let mut p = tell.begin(&stage);
        evaluate(&settings, &mut |e| p(e.done as u64, e.total as u64))
            .map_err(|e| stage_error(&stage, e))
    };
    Ok(Columns {
        seen: column("seen", &experiment.objects.seen)?,
        unseen: column("unseen", &experiment.objects.unseen)?,
    })
}

/// The policy rows, every one on the pretrained affordance models and evaluated on the seen
/// and the unseen objects, one episode per object on the same scenes: a brief VAPO training
/// (unless `policy_steps` is 0), the pretrained lift policy when there is one (which also
/// clears tables for the GIF), and the scripted row. Each evaluation opens its policy afresh.
fn policy_rows(
    dir: &Path,
    config: &DemoConfig,
    experiment: &ExperimentConfig,
    pretrained: &Pretrained,
    tell: &mut Teller,
) -> Result<PolicyRows, ExperimentError> {
    let models = Models {
        static_model: pretrained.models.static_model.clone(),
        gripper_model: Some(pretrained.models.gripper_model.clone()),
    };
    let mut policy = experiment.policy.run.clone();
    policy.sac.device = experiment.device;
    let run = dir.join("policy");
    let brief = if config.policy_steps > 0 {
        clear(&run)?;
        let train = work::policy(
            "policy",
            &run,
            policy.clone(),
            models.clone(),
            experiment.policy.steps,
            false,
            &mut tell.begin("policy"),
        )?;
        let columns = columns(tell, "brief", experiment, &mut |settings, on_episode| {
            Trained::run(&run)?.evaluate(settings, on_episode)
        })?;
        Some(BriefRow {
            columns,
            train,
            learning_curve: run.join("learning_curve.png"),
            run,
        })
    } else {
        None
    };
    let shipped = match &pretrained.lift_policy {
        None => None,
        Some(policy_dir) => {
            let open = || Trained::exported(policy_dir, &models, experiment.device);
            let columns = columns(tell, "shipped", experiment, &mut |settings, on_episode| {
                open()?.evaluate(settings, on_episode)
            })?;
            let (mut tidy_up, mut video) = (None, None);
            if config.video_scenes > 0 {
                let dir = dir.join("shipped_policy_video");
                let tidy = TidyUp {
                    objects: &config.seen_objects,
                    scenes: config.video_scenes,
                    seed: config.seed,
                    config: &TidyConfig::default(),
                    video_dir: Some(&dir),
                };
                let stage = "tidy-up";
                let mut p = tell.begin(stage);
                let mut progress = |t: &TidyProgress| p(t.scene as u64, t.scenes as u64);
                let report = open()
                    .and_then(|mut trained| trained.tidy_up(&tidy, &mut progress))
                    .map_err(|e| stage_error(stage, e))?;
                tidy_up = Some(report);
                video = Some(dir);
            }
            Some(ShippedRow {
                steps: columns.seen.steps.unwrap_or_default(),
                columns,
                dir: policy_dir.clone(),
                tidy_up,
                video,
            })
        }
    };
    let scripted = columns(tell, "scripted", experiment, &mut |settings, progress| {
        evaluate_scripted_row(&policy, &models, settings, progress)
    })?;
    Ok(PolicyRows {
        pretrained: pretrained.dir.clone(),
        brief,
        shipped,
        scripted,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_demo_preset_is_a_valid_experiment_and_bad_settings_are_named() {
        let config = DemoConfig::default();
        config.validate().unwrap();
        let experiment = config.experiment();
        experiment.validate().unwrap();
        assert_eq!(experiment.seeds.as_slice(), [0]);
        assert_eq!(experiment.play.episodes, 4);
        assert_eq!(experiment.play.collect.scenes, Scenes::Mixed);
        assert_eq!(experiment.gripper_model.epochs, 12);
        assert_eq!(experiment.policy.run.eval_every_steps, 500);
        assert_eq!(experiment.policy.run.objects.as_deref(), Some("seen"));
        for (bad, field) in [
            (
                DemoConfig {
                    episodes: 1,
                    ..DemoConfig::default()
                },
                "episodes",
            ),
            (
                DemoConfig {
                    unseen_objects: "no_such_object".into(),
                    ..DemoConfig::default()
                },
                "unseen_objects",
            ),
        ] {
            let err = bad.validate().unwrap_err().to_string();
            assert!(err.contains(&format!("`{field}`")), "{err}");
        }
    }
}
