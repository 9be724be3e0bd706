//! A training run on disk: the epoch loop, per-epoch validation, metrics, checkpoints and
//! exact resumption.
//!
//! Layout of a run directory `RUN/`:
//! - `run.json`: the [`RunConfig`] and the dataset it trains on, written once;
//! - `epoch_NNNN.safetensors` + `epoch_NNNN.json`: the model after epoch NNNN (weights,
//!   [`crate::model::ModelConfig`]);
//! - `epoch_NNNN.adam.safetensors`: the optimiser's moments and step count then;
//! - `checkpoint.json`: which epoch files are current, their SHA-256 (checked before they are
//!   loaded) and the metrics of every epoch so far. It is written (atomically, like every file
//!   here) after the epoch files and is the commit point: a crash leaves the previous
//!   checkpoint intact, and the files of older epochs are removed only after it;
//! - `metrics.csv`, `metrics.png`: the history as a table and as curves, rewritten each epoch.
//!
//! Every random draw of epoch `e` (the shuffle, then the augmentation of each batch in order)
//! comes from ChaCha8 stream `e + 1` of the run seed (stream 0 initialises the weights), and
//! the optimiser state is checkpointed, so resuming after epoch `e` gives the same numbers as
//! never stopping (on the same device and thread count).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rand::seq::SliceRandom;
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::Device;
use vapo_io::lock::DirLock;

use crate::augment::Augmentation;
use crate::camera::Camera;
use crate::hough::{HoughConfig, HoughVoter};
use crate::inference::{AffordanceDetector, InferenceError};
use crate::labels::{read_split, Split};
use crate::model::{AffordanceModel, ModelConfig};
use crate::plot::{write_training_curves, Curve};
use crate::sample::LabelledFrame;
use crate::train::{
    evaluate, Batch, Evaluation, EvaluationFigures, EvaluationSettings, LossMean, LossValues,
    TrainConfig, TrainError, Trainer,
};

pub const RUN_FILE: &str = "run.json";
pub const CHECKPOINT_FILE: &str = "checkpoint.json";
pub const METRICS_CSV: &str = "metrics.csv";
pub const METRICS_PLOT: &str = "metrics.png";

/// Everything that defines a training run except its length.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    pub model: ModelConfig,
    pub optimizer: TrainConfig,
    pub batch_size: usize,
    pub seed: u64,
    /// Radius of the label discs the targets are rebuilt with from the stored centres.
    pub label_radius_px: f32,
    pub augmentation: Augmentation,
    /// Voting parameters for the centre metrics (and for inference with this model).
    pub hough: HoughConfig,
    /// A predicted centre this close to a label centre (inclusive) counts as a detection.
    pub centre_tolerance_px: f32,
    /// An epoch trains on every k-th training frame (1: all), from an offset drawn per epoch.
    /// Play data is recorded at 30 Hz, so neighbouring frames are near copies; a stride buys
    /// more epochs (and more validations and checkpoints) for the same compute.
    pub training_frame_stride: usize,
    /// Training and validation read only every k-th frame of each episode (1: all), so that
    /// a dataset of many episodes fits in memory (a static frame takes 40 kB): at 30 Hz the
    /// frames left out are near copies of those kept. `training_frame_stride` then applies
    /// to the frames read.
    #[serde(default = "one")]
    pub read_frame_stride: usize,
    /// Per-epoch validation uses at most this many frames, evenly spaced over the split
    /// (0: all). `vapo eval-affordance` always uses every frame.
    pub max_validation_frames: usize,
    /// 0: a constant learning rate. Otherwise it falls along a half cosine to 1 % of
    /// `optimizer.learning_rate` over this many epochs, and stays there.
    #[serde(default)]
    pub learning_rate_decay_epochs: usize,
}

impl RunConfig {
    /// The defaults of a camera: its model ([`ModelConfig::for_camera`]) and Hough
    /// parameters, the authors' training radii (static 14 px, gripper 10 px, which their
    /// Hough parameters are tuned for: smaller discs reach too few angle bins), the centre
    /// tolerances the docs report (static 8 px, gripper 5 px), and for the static camera
    /// 128 px training crops (the fixed camera's network otherwise learns image positions:
    /// docs/affordance.md).
    pub fn for_camera(camera: Camera) -> Self {
        let (label_radius_px, centre_tolerance_px, crop_px) = match camera {
            Camera::Static => (14.0, 8.0, 128),
            Camera::Gripper => (10.0, 5.0, 0),
        };
        let hough = HoughConfig::for_camera(camera);
        Self {
            model: ModelConfig::for_camera(camera),
            optimizer: TrainConfig::default(),
            batch_size: 16,
            seed: 0,
            label_radius_px,
            augmentation: Augmentation {
                crop_px,
                ..Augmentation::default()
            },
            hough,
            centre_tolerance_px,
            training_frame_stride: 1,
            read_frame_stride: 1,
            max_validation_frames: 600,
            learning_rate_decay_epochs: 0,
        }
    }

    pub fn validate(&self) -> Result<(), TrainError> {
        self.model.validate()?;
        self.optimizer.validate()?;
        self.augmentation.validate()?;
        HoughVoter::new(self.hough.clone())?;
        let invalid = |field, reason: String| Err(TrainError::InvalidSetting { field, reason });
        if self.batch_size == 0 {
            return invalid("batch_size", "must be at least 1".into());
        }
        if self.training_frame_stride == 0 {
            return invalid("training_frame_stride", "must be at least 1".into());
        }
        if self.read_frame_stride == 0 {
            return invalid("read_frame_stride", "must be at least 1".into());
        }
        if !(self.label_radius_px.is_finite() && self.label_radius_px > 0.0) {
            return invalid(
                "label_radius_px",
                format!("must be finite and positive, got {}", self.label_radius_px),
            );
        }
        if !(self.centre_tolerance_px.is_finite() && self.centre_tolerance_px >= 0.0) {
            return invalid(
                "centre_tolerance_px",
                format!("must be finite and >= 0, got {}", self.centre_tolerance_px),
            );
        }
        Ok(())
    }
}

/// The data a run trains on, recorded so that a resume on other data is refused.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataInfo {
    /// Where the labels were read from (for the record; not re-read by the library).
    pub source: String,
    pub training_frames: usize,
    pub validation_frames: usize,
    /// [`frames_sha256`] of the training and validation frames (absent in runs recorded
    /// before it was, whose resumes check the frame counts only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sha256: Option<String>,
}

impl DataInfo {
    /// The record of `training` and `validation`, read from `source`.
    pub fn of(
        source: impl Into<String>,
        training: &[LabelledFrame],
        validation: &[LabelledFrame],
    ) -> Self {
        Self {
            source: source.into(),
            training_frames: training.len(),
            validation_frames: validation.len(),
            sha256: Some(frames_sha256(&[training, validation])),
        }
    }
}

/// SHA-256 of labelled frames as read (so independent of how the label files were
/// compressed): per split its frame count, then per frame its episode, height, width,
/// pixels, centre count and centres, integers as u64 and centres as f32, little-endian.
pub fn frames_sha256(splits: &[&[LabelledFrame]]) -> String {
    let mut hasher = vapo_io::io::Sha256::default();
    let count = |n: usize, hasher: &mut vapo_io::io::Sha256| {
        hasher.update(&(n as u64).to_le_bytes());
    };
    for split in splits {
        count(split.len(), &mut hasher);
        for frame in *split {
            for n in [frame.episode, frame.height, frame.width] {
                count(n, &mut hasher);
            }
            hasher.update(&frame.gray);
            count(frame.centres.len(), &mut hasher);
            for value in frame.centres.iter().flatten() {
                hasher.update(&value.to_le_bytes());
            }
        }
    }
    hasher.finish()
}

/// `run.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RunFile {
    config: RunConfig,
    data: DataInfo,
}

/// The figures of one epoch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpochRecord {
    /// 1-based.
    pub epoch: usize,
    /// Optimiser steps taken by the end of the epoch.
    pub steps: u64,
    /// Mean training loss over the epoch's batches (train mode, augmented, before each step).
    pub train: LossValues,
    pub validation: Evaluation,
    pub train_seconds: f64,
    pub validation_seconds: f64,
}

/// `checkpoint.json`: the commit point of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CheckpointFile {
    epochs_done: usize,
    /// File names inside the run directory.
    model: String,
    optimizer: String,
    /// SHA-256 of the model's weights and config and of the optimiser state, by file name;
    /// a file without one is refused.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    sha256: BTreeMap<String, String>,
    history: Vec<EpochRecord>,
}

impl CheckpointFile {
    /// The weights, the model config beside them, and the optimiser state.
    fn files(&self) -> [String; 3] {
        [
            self.model.clone(),
            model_config_name(&self.model),
            self.optimizer.clone(),
        ]
    }

    /// The path of `name`, one of [`files`](Self::files), in `dir`, once its contents match
    /// the recorded checksum.
    fn verified(&self, dir: &Path, name: &str) -> Result<PathBuf, TrainError> {
        let path = dir.join(name);
        let expected = self.recorded_sha256(dir, name)?;
        let bytes = std::fs::read(&path).map_err(|source| TrainError::Io {
            path: path.clone(),
            source,
        })?;
        let record = dir.join(CHECKPOINT_FILE);
        vapo_io::io::check_sha256(&bytes, expected, &record.to_string_lossy()).map_err(
            |source| TrainError::Checksum {
                path: path.clone(),
                source,
            },
        )?;
        Ok(path)
    }

    /// The SHA-256 recorded of `name`; a record without one cannot vouch for the file.
    fn recorded_sha256(&self, dir: &Path, name: &str) -> Result<&String, TrainError> {
        self.sha256.get(name).ok_or_else(|| TrainError::Run {
            path: dir.join(CHECKPOINT_FILE),
            reason: format!(
                "records no SHA-256 of {name} under `sha256`, so the file cannot be checked: \
                 restore the record, or train the run again"
            ),
        })
    }

    /// The model of this checkpoint, its files checked first.
    fn load_model(
        &self,
        dir: &Path,
        camera: Camera,
        device: Device,
    ) -> Result<AffordanceModel, TrainError> {
        self.verified(dir, &model_config_name(&self.model))?;
        Ok(AffordanceModel::load(
            &self.verified(dir, &self.model)?,
            camera,
            device,
        )?)
    }
}

/// The model config file written beside weights `NAME.safetensors`: `NAME.json`.
fn model_config_name(weights: &str) -> String {
    Path::new(weights)
        .with_extension("json")
        .to_string_lossy()
        .into_owned()
}

/// Progress inside an epoch, for a progress bar.
#[derive(Clone, Copy, Debug)]
pub struct StepReport {
    /// 1-based epoch being trained.
    pub epoch: usize,
    pub batch: usize,
    pub batches: usize,
    pub loss: LossValues,
}

/// What an epoch produced.
#[derive(Clone, Debug)]
pub struct EpochOutcome {
    pub record: EpochRecord,
    /// Why `metrics.png` could not be drawn (the CSV is written regardless).
    pub plot_problem: Option<String>,
}

/// What a run reports after training: where it is, its data, and its last epoch's figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrainingSummary {
    pub run: PathBuf,
    pub camera: Camera,
    /// `cuda` or `cpu`.
    pub device: &'static str,
    /// Epochs done in all.
    pub epochs: usize,
    pub training_frames: usize,
    pub validation_frames: usize,
    /// Epochs done before this training (a resumed run's).
    pub epochs_before: usize,
    /// Wall time of this training.
    pub seconds: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub metrics_csv: Option<PathBuf>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub metrics_plot: Option<PathBuf>,
    /// None before the first epoch.
    #[serde(flatten)]
    pub last: Option<LastEpoch>,
}

/// The last finished epoch of a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LastEpoch {
    /// Optimiser steps by its end.
    pub steps: u64,
    pub train_loss: f64,
    #[serde(flatten)]
    pub validation: EvaluationFigures,
}

/// A run being trained: its directory, model, optimiser and history.
pub struct TrainingRun {
    /// Held for the run's lifetime: one writer per run directory.
    _lock: DirLock,
    dir: PathBuf,
    config: RunConfig,
    data: DataInfo,
    model: AffordanceModel,
    trainer: Trainer,
    voter: HoughVoter,
    history: Vec<EpochRecord>,
}

impl TrainingRun {
    /// Starts a new run in `dir` (created if needed); refuses a directory that already
    /// holds a run.
    pub fn create(
        dir: &Path,
        config: RunConfig,
        data: DataInfo,
        device: Device,
    ) -> Result<Self, TrainError> {
        config.validate()?;
        vapo_io::artifact::check_output(dir, vapo_io::artifact::Artifact::AffordanceRun, &[])
            .map_err(|reason| TrainError::Run {
                path: dir.to_path_buf(),
                reason,
            })?;
        // The model is made before anything is written, so that one that cannot be made
        // leaves nothing behind.
        let model = AffordanceModel::new(config.model.clone(), device, config.seed)?;
        let trainer = Trainer::new(&model, config.optimizer)?;
        let voter = HoughVoter::new(config.hough.clone())?;
        let lock = DirLock::acquire(dir)?;
        let run_path = dir.join(RUN_FILE);
        if run_path.exists() {
            return Err(TrainError::Run {
                path: run_path,
                reason: "already holds a run: resume it or choose another directory".into(),
            });
        }
        let run_file = RunFile {
            config: config.clone(),
            data: data.clone(),
        };
        write_json(&run_path, &run_file)?;
        Ok(Self {
            _lock: lock,
            dir: dir.to_path_buf(),
            voter,
            config,
            data,
            model,
            trainer,
            history: Vec::new(),
        })
    }

    /// Reopens the run in `dir` at its last checkpoint (or at the start, if no epoch has
    /// finished), checking that it trains `camera` and that `data` matches the recorded
    /// dataset.
    pub fn resume(
        dir: &Path,
        camera: Camera,
        data: &DataInfo,
        device: Device,
    ) -> Result<Self, TrainError> {
        let run_path = dir.join(RUN_FILE);
        if !run_path.is_file() {
            return Err(TrainError::Run {
                path: run_path,
                reason: "no such file: not a training run (train one with --out)".into(),
            });
        }
        let lock = DirLock::acquire(dir)?;
        let run_file: RunFile = read_json(&run_path)?;
        let config = run_file.config;
        config.validate().map_err(|e| TrainError::Run {
            path: run_path.clone(),
            reason: e.to_string(),
        })?;
        if config.model.camera != camera {
            return Err(TrainError::Run {
                path: run_path,
                reason: format!(
                    "this run trains the {} camera, not the {camera} camera",
                    config.model.camera
                ),
            });
        }
        let frame_counts = |d: &DataInfo| (d.training_frames, d.validation_frames);
        if let (Some(recorded), Some(given)) = (&run_file.data.sha256, &data.sha256) {
            if recorded != given && frame_counts(&run_file.data) == frame_counts(data) {
                return Err(TrainError::Run {
                    path: run_path,
                    reason: format!(
                        "the run was trained on other frames than those given, though as \
                         many ({} training, {} validation): their SHA-256 was {recorded} \
                         (from {}), the data given has {given}",
                        data.training_frames, data.validation_frames, run_file.data.source
                    ),
                });
            }
        }
        if frame_counts(&run_file.data) != frame_counts(data) {
            return Err(TrainError::Run {
                path: run_path,
                reason: format!(
                    "the run was trained on {} training and {} validation frames from {}, \
                     the data given has {} and {}",
                    run_file.data.training_frames,
                    run_file.data.validation_frames,
                    run_file.data.source,
                    data.training_frames,
                    data.validation_frames
                ),
            });
        }
        let checkpoint_path = dir.join(CHECKPOINT_FILE);
        let (model, trainer, history) = if let Some(checkpoint) = committed_checkpoint(dir)? {
            let model = checkpoint.load_model(dir, camera, device)?;
            if model.config() != &config.model {
                return Err(TrainError::Run {
                    path: dir.join(&checkpoint.model),
                    reason: format!(
                        "model config {} differs from the run's {}",
                        serde_json::json!(model.config()),
                        serde_json::json!(config.model)
                    ),
                });
            }
            let mut trainer = Trainer::new(&model, config.optimizer)?;
            trainer.load_state(&checkpoint.verified(dir, &checkpoint.optimizer)?)?;
            if checkpoint.history.len() != checkpoint.epochs_done {
                return Err(TrainError::Run {
                    path: checkpoint_path,
                    reason: format!(
                        "epochs_done is {} but the history has {} epochs",
                        checkpoint.epochs_done,
                        checkpoint.history.len()
                    ),
                });
            }
            (model, trainer, checkpoint.history)
        } else {
            let model = AffordanceModel::new(config.model.clone(), device, config.seed)?;
            let trainer = Trainer::new(&model, config.optimizer)?;
            (model, trainer, Vec::new())
        };
        Ok(Self {
            _lock: lock,
            dir: dir.to_path_buf(),
            voter: HoughVoter::new(config.hough.clone())?,
            config,
            data: run_file.data,
            model,
            trainer,
            history,
        })
    }

    pub fn config(&self) -> &RunConfig {
        &self.config
    }

    pub fn data(&self) -> &DataInfo {
        &self.data
    }

    pub fn model(&self) -> &AffordanceModel {
        &self.model
    }

    pub fn history(&self) -> &[EpochRecord] {
        &self.history
    }

    pub fn epochs_done(&self) -> usize {
        self.history.len()
    }

    /// The run's summary after a training that began at `epochs_before` epochs and took
    /// `seconds`.
    pub fn summary(&self, epochs_before: usize, seconds: f64) -> TrainingSummary {
        let file = |name: &str| Some(self.dir.join(name)).filter(|path| path.is_file());
        TrainingSummary {
            run: self.dir.clone(),
            camera: self.config.model.camera,
            device: if self.model.device().is_cuda() {
                "cuda"
            } else {
                "cpu"
            },
            epochs: self.epochs_done(),
            training_frames: self.data.training_frames,
            validation_frames: self.data.validation_frames,
            epochs_before,
            seconds,
            metrics_csv: file(METRICS_CSV),
            metrics_plot: file(METRICS_PLOT),
            last: self.history.last().map(|last| LastEpoch {
                steps: last.steps,
                train_loss: last.train.total,
                validation: EvaluationFigures::from(&last.validation),
            }),
        }
    }

    /// Trains one epoch over `training` (shuffled, augmented), validates on `validation`,
    /// checkpoints, and rewrites the metrics table and plot. `on_step` sees every batch.
    pub fn train_epoch(
        &mut self,
        training: &[LabelledFrame],
        validation: &[LabelledFrame],
        mut on_step: impl FnMut(StepReport),
    ) -> Result<EpochOutcome, TrainError> {
        if training.is_empty() {
            return Err(TrainError::NoFrames("train on"));
        }
        let epoch = self.history.len() + 1;
        let started = Instant::now();
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed);
        rng.set_stream(epoch as u64);
        // Every k-th frame from an offset drawn per epoch, so that epochs see different frames.
        let stride = self.config.training_frame_stride;
        let offset = rng.random_range(0..stride);
        let mut order: Vec<usize> = (0..training.len().div_ceil(stride))
            .map(|j| (offset + j * stride) % training.len())
            .collect();
        order.shuffle(&mut rng);
        let batches = self.batches_per_epoch(training.len());
        let mut train_loss = LossMean::default();
        for (batch_index, chunk) in order.chunks(self.config.batch_size).enumerate() {
            let frames: Vec<&LabelledFrame> = chunk.iter().map(|&i| &training[i]).collect();
            let batch = Batch::augmented(
                &self.config.model,
                &frames,
                self.config.label_radius_px,
                &self.config.augmentation,
                &mut rng,
                self.model.device(),
            )?;
            let scale = self.learning_rate_scale(training.len());
            self.trainer.set_learning_rate_scale(scale);
            let loss = self.trainer.step(&self.model, &batch)?;
            if !loss.total.is_finite() {
                return Err(TrainError::InvalidSetting {
                    field: "optimizer.learning_rate",
                    reason: format!(
                        "the loss became {} at epoch {epoch}, batch {}: training diverged",
                        loss.total,
                        batch_index + 1
                    ),
                });
            }
            train_loss.add(&loss, chunk.len());
            on_step(StepReport {
                epoch,
                batch: batch_index + 1,
                batches,
                loss,
            });
        }
        let train_seconds = started.elapsed().as_secs_f64();

        let validation_started = Instant::now();
        let subset = evenly_spaced(validation, self.config.max_validation_frames);
        let evaluation = evaluate(&self.model, &subset, &self.evaluation_settings())?;
        let record = EpochRecord {
            epoch,
            steps: self.trainer.steps(),
            train: train_loss.mean(),
            validation: evaluation,
            train_seconds,
            validation_seconds: validation_started.elapsed().as_secs_f64(),
        };
        self.checkpoint(record.clone())?;
        let plot_problem = self.write_metrics()?;
        Ok(EpochOutcome {
            record,
            plot_problem,
        })
    }

    /// Trains epochs until the run has `epochs` in total or, with a wall-clock `budget`, until
    /// the next epoch would end after it at the pace of the last one (the first epoch always
    /// starts). `on_step` sees every batch, `on_epoch` every finished epoch.
    pub fn train_epochs(
        &mut self,
        training: &[LabelledFrame],
        validation: &[LabelledFrame],
        epochs: usize,
        budget: Option<Duration>,
        mut on_step: impl FnMut(StepReport),
        mut on_epoch: impl FnMut(&EpochOutcome),
    ) -> Result<(), TrainError> {
        let started = Instant::now();
        let mut last_epoch = Duration::ZERO;
        while self.epochs_done() < epochs {
            if budget.is_some_and(|budget| started.elapsed() + last_epoch > budget) {
                break;
            }
            let epoch_started = Instant::now();
            let outcome = self.train_epoch(training, validation, &mut on_step)?;
            last_epoch = epoch_started.elapsed();
            on_epoch(&outcome);
        }
        Ok(())
    }

    /// The learning-rate factor of the next step under `learning_rate_decay_epochs`.
    fn learning_rate_scale(&self, training_frames: usize) -> f64 {
        match self.config.learning_rate_decay_epochs {
            0 => 1.0,
            epochs => cosine_decay(
                self.trainer.steps(),
                (epochs * self.batches_per_epoch(training_frames)) as u64,
            ),
        }
    }

    /// Optimiser steps per epoch over `training_frames` frames.
    pub fn batches_per_epoch(&self, training_frames: usize) -> usize {
        training_frames
            .div_ceil(self.config.training_frame_stride)
            .div_ceil(self.config.batch_size)
    }

    /// Settings for evaluating this run's model on any labelled frames.
    pub fn evaluation_settings(&self) -> EvaluationSettings<'_> {
        evaluation_settings(&self.config, &self.voter)
    }

    fn checkpoint(&mut self, record: EpochRecord) -> Result<(), TrainError> {
        let epoch = record.epoch;
        let model_name = format!("epoch_{epoch:04}.safetensors");
        let optimizer_name = format!("epoch_{epoch:04}.adam.safetensors");
        self.model.save(&self.dir.join(&model_name))?;
        self.trainer.save_state(&self.dir.join(&optimizer_name))?;
        let previous = read_checkpoint(&self.dir)?;
        self.history.push(record);
        let mut checkpoint = CheckpointFile {
            epochs_done: self.history.len(),
            model: model_name,
            optimizer: optimizer_name,
            sha256: BTreeMap::new(),
            history: self.history.clone(),
        };
        for name in checkpoint.files() {
            let path = self.dir.join(&name);
            let digest = vapo_io::io::sha256_file(&path)
                .map_err(|source| TrainError::Io { path, source })?;
            checkpoint.sha256.insert(name, digest);
        }
        write_json(&self.dir.join(CHECKPOINT_FILE), &checkpoint)?;
        if let Some(previous) = previous {
            for name in previous.files() {
                // Best effort: a leftover file of an older epoch harms nothing.
                let _ = std::fs::remove_file(self.dir.join(name));
            }
        }
        Ok(())
    }

    /// Rewrites metrics.csv (an error stops training) and metrics.png (a problem is
    /// returned, not raised: the curves are a convenience).
    fn write_metrics(&self) -> Result<Option<String>, TrainError> {
        let csv_path = self.dir.join(METRICS_CSV);
        vapo_io::io::write_atomic(&csv_path, metrics_csv(&self.history).as_bytes()).map_err(
            |source| TrainError::Io {
                path: csv_path.clone(),
                source,
            },
        )?;
        let column = |value: fn(&EpochRecord) -> Option<f64>| -> Vec<Option<f64>> {
            self.history.iter().map(value).collect()
        };
        let losses = [
            Curve {
                name: "train loss",
                values: column(|r| Some(r.train.total)),
            },
            Curve {
                name: "validation loss",
                values: column(|r| Some(r.validation.loss.total)),
            },
        ];
        let metrics = [
            Curve {
                name: "val_iou",
                values: column(|r| r.validation.metrics.iou),
            },
            Curve {
                name: "val_dice",
                values: column(|r| r.validation.metrics.dice),
            },
            Curve {
                name: "centre_precision",
                values: column(|r| r.validation.metrics.centre_precision),
            },
            Curve {
                name: "centre_recall",
                values: column(|r| r.validation.metrics.centre_recall),
            },
        ];
        Ok(write_training_curves(&self.dir.join(METRICS_PLOT), &losses, &metrics).err())
    }
}

/// Evaluation settings of a run config with its voter.
pub fn evaluation_settings<'a>(
    config: &RunConfig,
    voter: &'a HoughVoter,
) -> EvaluationSettings<'a> {
    EvaluationSettings {
        radius_px: config.label_radius_px,
        centre_tolerance_px: config.centre_tolerance_px,
        voter,
        loss: config.optimizer.loss,
        batch_size: config.batch_size,
    }
}

/// The config recorded in a run directory's `run.json`.
pub fn run_config(dir: &Path) -> Result<RunConfig, TrainError> {
    read_json::<RunFile>(&dir.join(RUN_FILE)).map(|run| run.config)
}

/// What a run directory says of itself: its settings, the data it trained on, and the epochs
/// its committed checkpoint holds (0 before the first).
#[derive(Clone, Debug, PartialEq)]
pub struct RunRecord {
    pub config: RunConfig,
    pub data: DataInfo,
    pub epochs_done: usize,
}

/// The record of the run in `dir`, its checkpoint checked as a resume checks it.
pub fn run_record(dir: &Path) -> Result<RunRecord, TrainError> {
    let run = read_json::<RunFile>(&dir.join(RUN_FILE))?;
    let epochs_done = committed_checkpoint(dir)?.map_or(0, |c| c.epochs_done);
    Ok(RunRecord {
        config: run.config,
        data: run.data,
        epochs_done,
    })
}

/// The frames of `splits` of the labelled dataset `data` for `camera`, every
/// `frame_stride`-th of each episode.
pub fn read_frames(
    data: &Path,
    camera: Camera,
    splits: &[Split],
    frame_stride: usize,
) -> Result<Vec<LabelledFrame>, TrainError> {
    let mut frames = Vec::new();
    for &split in splits {
        frames.extend(
            read_split(data, camera, split, frame_stride).map_err(|source| TrainError::Labels {
                path: data.to_path_buf(),
                camera,
                source: Box::new(source),
            })?,
        );
    }
    Ok(frames)
}

/// Which frames of a labelled dataset an evaluation scores.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SplitSelection {
    /// Both splits: for a dataset the model never trained on.
    All,
    Training,
    Validation,
}

vapo_io::named_by_serde!(SplitSelection, "split");

impl SplitSelection {
    pub fn splits(self) -> &'static [Split] {
        match self {
            Self::All => &[Split::Training, Split::Validation],
            Self::Training => &[Split::Training],
            Self::Validation => &[Split::Validation],
        }
    }
}

/// A trained run scored on a labelled dataset: what it was, on what, and the figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunEvaluation {
    pub model: PathBuf,
    pub data: PathBuf,
    pub camera: Camera,
    pub split: SplitSelection,
    pub label_radius_px: f32,
    pub centre_tolerance_px: f32,
    pub seconds: f64,
    #[serde(flatten)]
    pub figures: EvaluationFigures,
}

/// The run in `model` (its latest checkpoint, on `device`) scored on `split` of the labelled
/// dataset `data`, on at most `max_frames` frames evenly spaced over it (0: all).
pub fn evaluate_run(
    model: &Path,
    data: &Path,
    split: SplitSelection,
    max_frames: usize,
    device: Device,
) -> Result<RunEvaluation, TrainError> {
    let (config, trained) = load_trained(model, device)?;
    let camera = config.model.camera;
    let frames = read_frames(data, camera, split.splits(), 1)?;
    let voter = HoughVoter::new(config.hough.clone())?;
    let refs = evenly_spaced(&frames, max_frames);
    let started = Instant::now();
    let evaluation = evaluate(&trained, &refs, &evaluation_settings(&config, &voter))?;
    Ok(RunEvaluation {
        model: model.to_path_buf(),
        data: data.to_path_buf(),
        camera,
        split,
        label_radius_px: config.label_radius_px,
        centre_tolerance_px: config.centre_tolerance_px,
        seconds: started.elapsed().as_secs_f64(),
        figures: EvaluationFigures::from(&evaluation),
    })
}

/// A finished (or partly trained) run's config and latest model, for evaluation and
/// inference. Fails if no epoch has been checkpointed yet.
pub fn load_trained(
    dir: &Path,
    device: Device,
) -> Result<(RunConfig, AffordanceModel), TrainError> {
    let checkpoint = finished_checkpoint(dir)?;
    let config = run_config(dir)?;
    let model = checkpoint.load_model(dir, config.model.camera, device)?;
    Ok((config, model))
}

/// The committed checkpoint of the run in `dir`; an error says what `dir` holds when it is
/// no affordance run, or that no epoch has finished.
fn finished_checkpoint(dir: &Path) -> Result<CheckpointFile, TrainError> {
    use vapo_io::artifact::{artifact_at, Artifact};
    let holds = match artifact_at(dir) {
        Some(Artifact::AffordanceRun) => None,
        Some(found) => Some(format!("holds {found}")),
        None if !dir.join(RUN_FILE).is_file() => Some(format!("holds no {RUN_FILE}")),
        // A run.json that does not parse: reading it names the damage.
        None => None,
    };
    if let Some(holds) = holds {
        return Err(TrainError::Run {
            path: dir.to_path_buf(),
            reason: format!("{holds}, not an affordance training run"),
        });
    }
    committed_checkpoint(dir)?.ok_or_else(|| TrainError::Run {
        path: dir.join(CHECKPOINT_FILE),
        reason: "missing: no epoch of this run has finished yet".into(),
    })
}

/// The SHA-256 of the weights [`load_trained`] loads: what identifies a trained model to the
/// runs that use it.
pub fn trained_weights_sha256(dir: &Path) -> Result<String, TrainError> {
    let checkpoint = finished_checkpoint(dir)?;
    checkpoint.recorded_sha256(dir, &checkpoint.model).cloned()
}

impl AffordanceDetector {
    /// The latest model of a training run with the run's Hough parameters.
    pub fn from_run(dir: &Path, device: Device) -> Result<Self, InferenceError> {
        let (config, model) = load_trained(dir, device).map_err(|e| InferenceError::Load {
            path: dir.to_path_buf(),
            reason: e.to_string(),
        })?;
        AffordanceDetector::new(model, config.hough)
    }
}

fn read_checkpoint(dir: &Path) -> Result<Option<CheckpointFile>, TrainError> {
    let path = dir.join(CHECKPOINT_FILE);
    if !path.exists() {
        return Ok(None);
    }
    read_json(&path).map(Some)
}

/// The checkpoint a resume or an evaluation starts from, its file names checked to stay inside
/// the run; None only for a run with no epoch files at all (stopped before its first epoch).
fn committed_checkpoint(dir: &Path) -> Result<Option<CheckpointFile>, TrainError> {
    let path = dir.join(CHECKPOINT_FILE);
    let Some(checkpoint) = read_checkpoint(dir)? else {
        let entries = std::fs::read_dir(dir).map_err(|source| TrainError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let mut weights: Vec<String> = entries
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| {
                n.starts_with("epoch_") && n.ends_with(".safetensors") && !n.contains(".adam.")
            })
            .collect();
        weights.sort();
        return match weights.last() {
            None => Ok(None),
            Some(latest) => Err(TrainError::Run {
                path,
                reason: format!(
                    "missing, yet {} epoch weights are present (the latest {latest}): the \
                     run's record of which epoch is current was deleted; restore it, or train \
                     a new run in another directory",
                    weights.len()
                ),
            }),
        };
    };
    for (field, name) in [
        ("model", &checkpoint.model),
        ("optimizer", &checkpoint.optimizer),
    ] {
        if !vapo_io::io::stays_inside(name) || name.contains('/') || name.contains('\\') {
            return Err(TrainError::Run {
                path,
                reason: format!(
                    "field `{field}` is {name:?}: checkpoint files must be plain names inside \
                     the run directory"
                ),
            });
        }
    }
    let mut files = checkpoint.files().to_vec();
    files.sort();
    let recorded: Vec<&String> = checkpoint.sha256.keys().collect();
    if !recorded.is_empty() && recorded != files.iter().collect::<Vec<_>>() {
        return Err(TrainError::Run {
            path,
            reason: format!(
                "field `sha256` records the checksums of {recorded:?}, not of the checkpoint's \
                 files {files:?}"
            ),
        });
    }
    Ok(Some(checkpoint))
}

fn one() -> usize {
    1
}

/// A half cosine from 1 at step 0 to 1 % at step `total`, and 1 % after it.
fn cosine_decay(step: u64, total: u64) -> f64 {
    const FINAL: f64 = 0.01;
    let progress = (step as f64 / total.max(1) as f64).min(1.0);
    FINAL + (1.0 - FINAL) * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
}

/// At most `limit` frames (0: all), evenly spaced so every part of the split is seen.
pub fn evenly_spaced(frames: &[LabelledFrame], limit: usize) -> Vec<&LabelledFrame> {
    if limit == 0 || frames.len() <= limit {
        return frames.iter().collect();
    }
    (0..limit)
        .map(|i| &frames[i * frames.len() / limit])
        .collect()
}

/// The CSV header and one row per epoch; a missing ratio is an empty cell.
pub fn metrics_csv(history: &[EpochRecord]) -> String {
    let mut csv = String::from(
        "epoch,steps,train_loss,train_cross_entropy,train_dice_loss,train_direction_loss,\
         val_loss,val_cross_entropy,val_dice_loss,val_direction_loss,val_iou,val_dice,\
         centre_precision,centre_recall,val_frames,train_seconds,val_seconds\n",
    );
    let optional = |value: Option<f64>| value.map_or(String::new(), |v| v.to_string());
    for record in history {
        let (train, validation) = (&record.train, &record.validation);
        let metrics = &validation.metrics;
        let row = [
            record.epoch.to_string(),
            record.steps.to_string(),
            train.total.to_string(),
            train.cross_entropy.to_string(),
            train.dice.to_string(),
            train.direction.to_string(),
            validation.loss.total.to_string(),
            validation.loss.cross_entropy.to_string(),
            validation.loss.dice.to_string(),
            validation.loss.direction.to_string(),
            optional(metrics.iou),
            optional(metrics.dice),
            optional(metrics.centre_precision),
            optional(metrics.centre_recall),
            metrics.frames.to_string(),
            format!("{:.3}", record.train_seconds),
            format!("{:.3}", record.validation_seconds),
        ];
        csv.push_str(&row.join(","));
        csv.push('\n');
    }
    csv
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), TrainError> {
    let text = serde_json::to_string_pretty(value).expect("run records always serialise") + "\n";
    vapo_io::io::write_atomic(path, text.as_bytes()).map_err(|source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, TrainError> {
    let text = std::fs::read_to_string(path).map_err(|source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| TrainError::Json {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::tests::small_config;

    const SIDE: usize = 24;

    /// A run directory that does not exist yet, inside a temporary folder removed on drop.
    struct TestDir {
        _parent: tempfile::TempDir,
        run: PathBuf,
    }

    impl std::ops::Deref for TestDir {
        type Target = Path;

        fn deref(&self) -> &Path {
            &self.run
        }
    }

    impl AsRef<Path> for TestDir {
        fn as_ref(&self) -> &Path {
            &self.run
        }
    }

    fn test_dir(name: &str) -> TestDir {
        let parent = tempfile::Builder::new()
            .prefix("vapo-run-")
            .tempdir()
            .expect("create a temporary folder");
        TestDir {
            run: parent.path().join(name),
            _parent: parent,
        }
    }

    /// Frames with a bright labelled square and a mid-grey unlabelled disc (a distractor the
    /// model must learn to leave out) at random places on a noisy dark background.
    fn synthetic_frames(n: usize, episode: usize, seed: u64) -> Vec<LabelledFrame> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let square = [rng.random_range(6..18), rng.random_range(6..18)];
                let distractor = loop {
                    let d: [usize; 2] = [rng.random_range(4..20), rng.random_range(4..20)];
                    if d[0].abs_diff(square[0]) + d[1].abs_diff(square[1]) > 12 {
                        break d;
                    }
                };
                let gray = (0..SIDE * SIDE)
                    .map(|i| {
                        let (row, col) = (i / SIDE, i % SIDE);
                        let in_square =
                            row.abs_diff(square[0]) <= 3 && col.abs_diff(square[1]) <= 3;
                        let d = [
                            row as f32 - distractor[0] as f32,
                            col as f32 - distractor[1] as f32,
                        ];
                        let base = if in_square {
                            210
                        } else if d[0].hypot(d[1]) <= 3.5 {
                            130
                        } else {
                            40
                        };
                        base + rng.random_range(0..30u8)
                    })
                    .collect();
                LabelledFrame {
                    height: SIDE,
                    width: SIDE,
                    gray,
                    centres: vec![[square[0] as f32 + 0.5, square[1] as f32 + 0.5]],
                    episode,
                }
            })
            .collect()
    }

    fn test_config() -> RunConfig {
        RunConfig {
            model: small_config(),
            optimizer: TrainConfig {
                learning_rate: 5e-3,
                ..Default::default()
            },
            batch_size: 8,
            seed: 5,
            label_radius_px: 6.0,
            augmentation: Augmentation::default(),
            hough: HoughConfig {
                percentage_threshold: 0.15,
                ..HoughConfig::gripper_camera()
            },
            centre_tolerance_px: 3.0,
            training_frame_stride: 1,
            read_frame_stride: 1,
            max_validation_frames: 0,
            learning_rate_decay_epochs: 0,
        }
    }

    fn data_info(training: &[LabelledFrame], validation: &[LabelledFrame]) -> DataInfo {
        DataInfo::of("synthetic", training, validation)
    }

    fn without_timings(history: &[EpochRecord]) -> Vec<EpochRecord> {
        history
            .iter()
            .map(|r| EpochRecord {
                train_seconds: 0.0,
                validation_seconds: 0.0,
                ..r.clone()
            })
            .collect()
    }

    #[test]
    fn learns_to_find_the_labelled_squares_of_unseen_frames() {
        tch::set_num_threads(1);
        let training = synthetic_frames(48, 0, 1);
        let validation = synthetic_frames(16, 1, 2);
        let dir = test_dir("learn");
        let mut run = TrainingRun::create(
            &dir,
            test_config(),
            data_info(&training, &validation),
            Device::Cpu,
        )
        .unwrap();
        let validation_refs: Vec<&LabelledFrame> = validation.iter().collect();
        let untrained =
            evaluate(run.model(), &validation_refs, &run.evaluation_settings()).unwrap();
        for _ in 0..15 {
            run.train_epoch(&training, &validation, |_| {}).unwrap();
        }
        let history = run.history();
        let (first, last) = (&history[0], history.last().unwrap());
        assert_eq!(last.steps, 15 * 6);
        assert!(
            last.train.total < first.train.total / 5.0,
            "train loss {} -> {}",
            first.train.total,
            last.train.total
        );
        assert!(last.validation.loss.total < untrained.loss.total / 5.0);
        assert!(
            untrained.metrics.iou.unwrap() < 0.3,
            "{:?}",
            untrained.metrics
        );
        let metrics = last.validation.metrics;
        assert!(metrics.iou.unwrap() > 0.8, "{metrics:?}");
        assert!(metrics.centre_recall.unwrap() > 0.9, "{metrics:?}");
        assert!(metrics.centre_precision.unwrap() > 0.8, "{metrics:?}");
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn resuming_gives_the_numbers_of_an_uninterrupted_run() {
        let training = synthetic_frames(12, 0, 3);
        let validation = synthetic_frames(4, 1, 4);
        let info = data_info(&training, &validation);
        let straight_dir = test_dir("straight");
        let mut straight =
            TrainingRun::create(&straight_dir, test_config(), info.clone(), Device::Cpu).unwrap();
        for _ in 0..2 {
            straight
                .train_epoch(&training, &validation, |_| {})
                .unwrap();
        }

        let resumed_dir = test_dir("resumed");
        let mut first_half =
            TrainingRun::create(&resumed_dir, test_config(), info.clone(), Device::Cpu).unwrap();
        let mut reports = Vec::new();
        first_half
            .train_epoch(&training, &validation, |r| {
                reports.push((r.epoch, r.batch, r.batches))
            })
            .unwrap();
        assert_eq!(reports, [(1, 1, 2), (1, 2, 2)]);
        drop(first_half);
        let mut resumed =
            TrainingRun::resume(&resumed_dir, Camera::Gripper, &info, Device::Cpu).unwrap();
        assert_eq!(resumed.epochs_done(), 1);
        resumed.train_epoch(&training, &validation, |_| {}).unwrap();

        assert_eq!(
            without_timings(resumed.history()),
            without_timings(straight.history())
        );
        let weights = |run: &TrainingRun| -> Vec<(String, tch::Tensor)> {
            let mut v: Vec<_> = run.model().var_store().variables().into_iter().collect();
            v.sort_by(|a, b| a.0.cmp(&b.0));
            v
        };
        for ((name, a), (_, b)) in weights(&straight).iter().zip(weights(&resumed).iter()) {
            assert!(a.equal(b), "{name} differs after resuming");
        }
        // Only the latest epoch's files remain, with the table and the plot (and the lock
        // of the run, still open).
        let mut names: Vec<String> = std::fs::read_dir(&resumed_dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n != vapo_io::lock::LOCK_FILE)
            .collect();
        names.sort();
        assert_eq!(
            names,
            [
                "checkpoint.json",
                "epoch_0002.adam.safetensors",
                "epoch_0002.json",
                "epoch_0002.safetensors",
                "metrics.csv",
                "metrics.png",
                "run.json"
            ]
        );
        let csv = std::fs::read_to_string(resumed_dir.join(METRICS_CSV)).unwrap();
        let rows: Vec<&str> = csv.lines().collect();
        assert_eq!(rows.len(), 3);
        assert!(rows[0].starts_with("epoch,steps,train_loss,"));
        assert!(rows[2].starts_with("2,4,"), "{}", rows[2]);
        let (config, model) = load_trained(&resumed_dir, Device::Cpu).unwrap();
        assert_eq!(config, test_config());
        assert_eq!(model.config(), &small_config());
        std::fs::remove_dir_all(straight_dir).unwrap();
        std::fs::remove_dir_all(resumed_dir).unwrap();
    }

    #[test]
    fn resume_refuses_another_camera_other_data_and_overwriting() {
        let training = synthetic_frames(4, 0, 5);
        let validation = synthetic_frames(2, 1, 6);
        let info = data_info(&training, &validation);
        let dir = test_dir("refuse");
        let mut run = TrainingRun::create(&dir, test_config(), info.clone(), Device::Cpu).unwrap();
        run.train_epoch(&training, &validation, |_| {}).unwrap();
        let error = TrainingRun::resume(&dir, Camera::Gripper, &info, Device::Cpu)
            .err()
            .unwrap();
        assert!(
            error.to_string().contains("in use by another writer"),
            "{error}"
        );
        drop(run);

        let error = TrainingRun::create(&dir, test_config(), info.clone(), Device::Cpu)
            .err()
            .unwrap();
        assert!(error.to_string().contains("already holds a run"), "{error}");
        let error = TrainingRun::resume(&dir, Camera::Static, &info, Device::Cpu)
            .err()
            .unwrap();
        assert!(error.to_string().contains("gripper camera"), "{error}");
        let other = DataInfo {
            training_frames: 5,
            ..info.clone()
        };
        let error = TrainingRun::resume(&dir, Camera::Gripper, &other, Device::Cpu)
            .err()
            .unwrap();
        assert!(error.to_string().contains("4 training"), "{error}");

        // A checkpoint whose weights do not fit the run's network (recorded with the
        // replaced file's checksum, so that its shapes are read).
        let checkpoint: CheckpointFile = read_json(&dir.join(CHECKPOINT_FILE)).unwrap();
        let wider = ModelConfig {
            decoder_channels: [32, 16, 12],
            ..small_config()
        };
        AffordanceModel::new(wider, Device::Cpu, 0)
            .unwrap()
            .save(&dir.join("other.safetensors"))
            .unwrap();
        std::fs::copy(dir.join("other.safetensors"), dir.join(&checkpoint.model)).unwrap();
        std::fs::write(dir.join(CHECKPOINT_FILE), rerecorded(&dir)).unwrap();
        let error = TrainingRun::resume(&dir, Camera::Gripper, &info, Device::Cpu)
            .err()
            .unwrap();
        assert!(
            matches!(
                error,
                TrainError::Model(crate::model::ModelError::TensorShape { .. })
            ),
            "{error}"
        );
        std::fs::remove_dir_all(dir).unwrap();
    }

    /// A run of one epoch in `test_dir(name)`, with its data record.
    fn one_epoch_run(name: &str) -> (TestDir, DataInfo) {
        let training = synthetic_frames(4, 0, 5);
        let validation = synthetic_frames(2, 1, 6);
        let info = data_info(&training, &validation);
        let dir = test_dir(name);
        let mut run = TrainingRun::create(&dir, test_config(), info.clone(), Device::Cpu).unwrap();
        run.train_epoch(&training, &validation, |_| {}).unwrap();
        (dir, info)
    }

    /// checkpoint.json with the checksums of the files now in `dir`.
    fn rerecorded(dir: &Path) -> Vec<u8> {
        let mut checkpoint: CheckpointFile = read_json(&dir.join(CHECKPOINT_FILE)).unwrap();
        for name in checkpoint.files() {
            let digest = vapo_io::io::sha256_file(&dir.join(&name)).unwrap();
            checkpoint.sha256.insert(name, digest);
        }
        serde_json::to_vec_pretty(&checkpoint).unwrap()
    }

    /// Byte mutations of the files a trained model is loaded from (checkpoint JSON with its
    /// checksums, the weights' safetensors header, the model JSON): loading gives a model or
    /// an error naming the damaged file, never a panic. Half the cases record the damaged
    /// file's checksum (as if it were written so), so that the damage reaches the parsers.
    #[test]
    fn mutated_checkpoint_files_load_or_fail_naming_the_file() {
        let (dir, _) = one_epoch_run("fuzz");
        let checkpoint_path = dir.run.join(CHECKPOINT_FILE);
        let recorded = std::fs::read(&checkpoint_path).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        for rechecksum in [false, true] {
            for name in [CHECKPOINT_FILE, "epoch_0001.json", "epoch_0001.safetensors"] {
                let path = dir.run.join(name);
                let pristine = std::fs::read(&path).unwrap();
                // The safetensors header: its 8-byte length and the JSON after it.
                let span = if name.ends_with(".safetensors") {
                    8 + u64::from_le_bytes(pristine[..8].try_into().unwrap()) as usize
                } else {
                    pristine.len()
                };
                for case in 0..24 {
                    let mut bytes = pristine.clone();
                    for _ in 0..rng.random_range(1..4) {
                        let at = rng.random_range(0..span.min(bytes.len()).max(1));
                        match case % 3 {
                            0 => bytes[at] ^= rng.random_range(1..=255u8),
                            1 => bytes.truncate(at),
                            _ => bytes[at] = rng.random(),
                        }
                        if bytes.is_empty() {
                            break;
                        }
                    }
                    std::fs::write(&path, &bytes).unwrap();
                    if rechecksum && name != CHECKPOINT_FILE {
                        std::fs::write(&checkpoint_path, rerecorded(&dir.run)).unwrap();
                    }
                    if let Err(e) = load_trained(&dir.run, Device::Cpu) {
                        assert!(e.to_string().contains(name), "{name} case {case}: {e}");
                    }
                }
                std::fs::write(&path, &pristine).unwrap();
                std::fs::write(&checkpoint_path, &recorded).unwrap();
            }
        }
    }

    /// 64 bytes flipped inside the weights: evaluation, inference and resume all refuse them.
    #[test]
    fn a_checkpoint_file_changed_after_writing_is_refused_naming_it() {
        let (dir, info) = one_epoch_run("flipped");
        let weights = dir.run.join("epoch_0001.safetensors");
        let pristine = std::fs::read(&weights).unwrap();
        let mut bytes = pristine.clone();
        let header = 8 + u64::from_le_bytes(pristine[..8].try_into().unwrap()) as usize;
        let at = header + (bytes.len() - header) / 2;
        for b in &mut bytes[at..at + 64] {
            *b ^= 0x5a;
        }
        std::fs::write(&weights, &bytes).unwrap();
        let refused = |error: TrainError, file: &str| {
            assert!(
                matches!(&error, TrainError::Checksum { path, .. } if path.ends_with(file)),
                "{error}"
            );
            assert!(error.to_string().contains("checkpoint.json"), "{error}");
        };
        refused(
            load_trained(&dir, Device::Cpu).err().unwrap(),
            "epoch_0001.safetensors",
        );
        refused(
            TrainingRun::resume(&dir, Camera::Gripper, &info, Device::Cpu)
                .err()
                .unwrap(),
            "epoch_0001.safetensors",
        );
        let detector = AffordanceDetector::from_run(&dir, Device::Cpu)
            .err()
            .unwrap();
        assert!(
            detector.to_string().contains("epoch_0001.safetensors"),
            "{detector}"
        );
        std::fs::write(&weights, &pristine).unwrap();

        // The optimiser state matters to a resume only.
        let adam = dir.run.join("epoch_0001.adam.safetensors");
        let mut state = std::fs::read(&adam).unwrap();
        let last = state.len() - 1;
        state[last] ^= 1;
        std::fs::write(&adam, &state).unwrap();
        assert!(load_trained(&dir, Device::Cpu).is_ok());
        refused(
            TrainingRun::resume(&dir, Camera::Gripper, &info, Device::Cpu)
                .err()
                .unwrap(),
            "epoch_0001.adam.safetensors",
        );

        // A checkpoint.json whose `sha256` key was deleted is refused, naming a file it no
        // longer vouches for.
        let record = dir.run.join(CHECKPOINT_FILE);
        let mut checkpoint: CheckpointFile = read_json(&record).unwrap();
        checkpoint.sha256.clear();
        std::fs::write(&record, serde_json::to_vec_pretty(&checkpoint).unwrap()).unwrap();
        std::fs::write(&weights, &bytes).unwrap();
        for error in [
            load_trained(&dir, Device::Cpu).err().unwrap(),
            TrainingRun::resume(&dir, Camera::Gripper, &info, Device::Cpu)
                .err()
                .unwrap(),
        ] {
            let message = error.to_string();
            assert!(
                message.contains("records no SHA-256 of epoch_0001."),
                "{message}"
            );
        }
    }

    /// The shipped models record their checksums: a flipped copy is refused.
    #[test]
    fn a_flipped_copy_of_a_shipped_model_is_refused() {
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/pretrained");
        for name in ["static_model", "gripper_model"] {
            let copy = tempfile::tempdir().unwrap();
            for entry in std::fs::read_dir(shipped.join(name)).unwrap() {
                let path = entry.unwrap().path();
                std::fs::copy(&path, copy.path().join(path.file_name().unwrap())).unwrap();
            }
            assert!(load_trained(copy.path(), Device::Cpu).is_ok(), "{name}");
            let checkpoint: CheckpointFile = read_json(&copy.path().join(CHECKPOINT_FILE)).unwrap();
            let weights = copy.path().join(&checkpoint.model);
            let mut bytes = std::fs::read(&weights).unwrap();
            let middle = bytes.len() / 2;
            bytes[middle] ^= 0x5a;
            std::fs::write(&weights, bytes).unwrap();
            let error = load_trained(copy.path(), Device::Cpu).err().unwrap();
            assert!(
                matches!(error, TrainError::Checksum { .. }),
                "{name}: {error}"
            );
        }
    }

    #[test]
    fn resume_refuses_other_frames_of_the_same_counts() {
        let (dir, info) = one_epoch_run("other-data");
        let other = data_info(&synthetic_frames(4, 0, 50), &synthetic_frames(2, 1, 60));
        assert_eq!(
            (other.training_frames, other.validation_frames),
            (info.training_frames, info.validation_frames)
        );
        let error = TrainingRun::resume(&dir, Camera::Gripper, &other, Device::Cpu)
            .err()
            .unwrap();
        assert!(
            error.to_string().contains("other frames") && error.to_string().contains("run.json"),
            "{error}"
        );
        assert!(TrainingRun::resume(&dir, Camera::Gripper, &info, Device::Cpu).is_ok());
        // A run recorded without the hash resumes on frame counts alone.
        let path = dir.run.join(RUN_FILE);
        let mut run_file: RunFile = read_json(&path).unwrap();
        run_file.data.sha256 = None;
        write_json(&path, &run_file).unwrap();
        assert!(TrainingRun::resume(&dir, Camera::Gripper, &other, Device::Cpu).is_ok());
    }

    #[test]
    fn cosine_decay_falls_from_one_to_one_percent() {
        assert_eq!(cosine_decay(0, 100), 1.0);
        assert!((cosine_decay(50, 100) - 0.505).abs() < 1e-12);
        assert!((cosine_decay(100, 100) - 0.01).abs() < 1e-12);
        assert!((cosine_decay(250, 100) - 0.01).abs() < 1e-12);
        let falling = (0..100).map(|t| cosine_decay(t, 100)).collect::<Vec<_>>();
        assert!(falling.windows(2).all(|w| w[1] < w[0]));
    }

    #[test]
    fn a_frame_stride_trains_on_every_kth_frame() {
        let training = synthetic_frames(12, 0, 8);
        let validation = synthetic_frames(2, 1, 9);
        let config = RunConfig {
            training_frame_stride: 3,
            batch_size: 3,
            ..test_config()
        };
        let dir = test_dir("stride");
        let mut run =
            TrainingRun::create(&dir, config, data_info(&training, &validation), Device::Cpu)
                .unwrap();
        assert_eq!(run.batches_per_epoch(training.len()), 2);
        let mut sizes = Vec::new();
        run.train_epoch(&training, &validation, |r| sizes.push(r.batches))
            .unwrap();
        assert_eq!(sizes, [2, 2]);
        assert_eq!(run.history()[0].steps, 2);
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn validation_subsets_are_evenly_spaced() {
        let frames = synthetic_frames(10, 0, 7);
        let subset = evenly_spaced(&frames, 4);
        let picked: Vec<usize> = subset
            .iter()
            .map(|f| frames.iter().position(|g| std::ptr::eq(g, *f)).unwrap())
            .collect();
        assert_eq!(picked, [0, 2, 5, 7]);
        assert_eq!(evenly_spaced(&frames, 0).len(), 10);
        assert_eq!(evenly_spaced(&frames, 20).len(), 10);
    }
}
