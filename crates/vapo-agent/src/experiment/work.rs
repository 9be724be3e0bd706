//! What each stage does, as one call that returns its figures: the experiment's stages wrap
//! these with their reuse checks ([`super::stages`]), and the demo runs them once. Each takes
//! the stage's name for its errors and reports (done, total) through `progress`.

use std::path::Path;

use vapo_affordance::labels::{label_play_data, read_split, LabelConfig, LabelSummary, Split};
use vapo_affordance::model::DeviceChoice;
use vapo_affordance::run::{DataInfo, TrainingRun};
use vapo_play::reader::Dataset;
use vapo_play::recorder::{collect, CollectSummary};

use super::config::{ModelStage, PlayStage};
use super::{stage_error, ExperimentError};
use crate::eval::{EvalEpisode, EvalReport};
use crate::policy_run::{EvalScenes, Models, PolicyConfig, PolicyRun, Summary};

/// Progress of a stage: (done, total) in its own unit (episodes, frames, batches, steps).
pub type StageProgress<'a> = &'a mut dyn FnMut(u64, u64);

/// Collects `stage`'s play data into `dir` (continuing a collection of the same settings).
pub fn play(
    name: &str,
    dir: &Path,
    stage: &PlayStage,
    progress: StageProgress,
) -> Result<CollectSummary, ExperimentError> {
    collect(dir, &stage.collect, stage.episodes, stage.seed, &mut |p| {
        progress(p.done as u64, p.episodes as u64)
    })
    .map_err(|e| stage_error(name, e))
}

/// Labels the play data in `play` into `dir`.
pub fn labels(
    name: &str,
    dir: &Path,
    play: &Path,
    config: &LabelConfig,
    progress: StageProgress,
) -> Result<LabelSummary, ExperimentError> {
    let dataset = Dataset::open(play).map_err(|e| stage_error(name, e))?;
    let total = dataset.frames() as u64;
    label_play_data(&dataset, dir, config, &mut |p| {
        progress(p.frames_done as u64, total)
    })
    .map_err(|e| stage_error(name, e))
}

/// The labelled dataset a model trains on.
pub struct Labels<'a> {
    pub dir: &'a Path,
    /// The dataset as the run records it.
    pub source: String,
}

/// Trains `stage`'s affordance model on `labels` into `dir`, a new run or (`continued`) the
/// one there, to `stage.epochs` epochs in all.
pub fn model(
    name: &str,
    dir: &Path,
    labels: Labels,
    stage: &ModelStage,
    device: DeviceChoice,
    continued: bool,
    progress: StageProgress,
) -> Result<TrainingRun, ExperimentError> {
    let device = device.resolve().map_err(|e| stage_error(name, e))?;
    let camera = stage.run.model.camera;
    let read = |split| {
        read_split(labels.dir, camera, split, stage.run.read_frame_stride)
            .map_err(|e| stage_error(name, e))
    };
    let (training, validation) = (read(Split::Training)?, read(Split::Validation)?);
    let data = DataInfo::of(labels.source, &training, &validation);
    let mut run = if continued {
        TrainingRun::resume(dir, camera, &data, device)
    } else {
        TrainingRun::create(dir, stage.run.clone(), data, device)
    }
    .map_err(|e| stage_error(name, e))?;
    let batches = run.batches_per_epoch(training.len()) as u64;
    let total = batches * stage.epochs as u64;
    run.train_epochs(
        &training,
        &validation,
        stage.epochs,
        None,
        |step| progress((step.epoch as u64 - 1) * batches + step.batch as u64, total),
        |_| {},
    )
    .map_err(|e| stage_error(name, e))?;
    Ok(run)
}

/// Trains the policy run in `dir`, a new one of `config` on `models` or (`continued`) the
/// one there, to `steps` env steps in all.
pub fn policy(
    name: &str,
    dir: &Path,
    config: PolicyConfig,
    models: Models,
    steps: u64,
    continued: bool,
    progress: StageProgress,
) -> Result<Summary, ExperimentError> {
    let fail = |e| stage_error(name, e);
    let mut run = if continued {
        PolicyRun::open(dir)
    } else {
        PolicyRun::create(dir, config, models)
    }
    .map_err(fail)?;
    run.train(steps, &mut |p| progress(p.step.min(steps), steps))
        .map_err(fail)
}

/// The final evaluation of the policy run in `dir`: `episodes` deterministic episodes per
/// object of `selection` (the lift), or, without a selection, `episodes` drawer scenes.
pub fn evaluation(
    name: &str,
    dir: &Path,
    selection: Option<&str>,
    episodes: usize,
    seed: u64,
    progress: StageProgress,
) -> Result<EvalReport, ExperimentError> {
    let fail = |e| stage_error(name, e);
    let mut run = PolicyRun::open_to_read(dir).map_err(fail)?;
    let mut on_episode = |e: &EvalEpisode| progress(e.done as u64, e.total as u64);
    let scenes = match selection {
        Some(selection) => EvalScenes::Lift {
            selection,
            episodes_per_object: episodes,
        },
        None => EvalScenes::Drawer { episodes },
    };
    run.evaluate(scenes, seed, &mut on_episode).map_err(fail)
}
