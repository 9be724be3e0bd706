//! Training steps, evaluation of a model on labelled frames, and
//! the speed benchmarks of the affordance model.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};
use vapo_nn::optim::{Adam, AdamSettings, OptimError};

use crate::augment::{
    mirror_centres, mirror_image, shift_centres, window_image, Augmentation, AugmentationError,
};
use crate::field::{directions_from_centres, FieldError};
use crate::hough::{HoughError, HoughInput, HoughVoter};
use crate::loss::{affordance_loss, AffordanceTargets, LossTerms, LossWeights};
use crate::metrics::{CentreCounts, DetectionMetrics, MaskCounts};
use crate::model::{
    images_to_tensor, AffordanceModel, AffordancePrediction, ModelConfig, ModelError,
};
use crate::sample::LabelledFrame;

/// Everything that can go wrong while training or evaluating.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("label field: {0}")]
    Field(#[from] FieldError),
    #[error("Hough voting: {0}")]
    Hough(#[from] HoughError),
    #[error(transparent)]
    Augmentation(#[from] AugmentationError),
    #[error("invalid training setting {field}: {reason}")]
    InvalidSetting { field: &'static str, reason: String },
    #[error(
        "frame {index} (episode {episode}) is {height}x{width} with {pixels} pixels, \
         but the model takes {expected_height}x{expected_width} images"
    )]
    FrameSize {
        index: usize,
        episode: usize,
        height: usize,
        width: usize,
        pixels: usize,
        expected_height: usize,
        expected_width: usize,
    },
    #[error("no frames to {0}")]
    NoFrames(&'static str),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("{path}: {source}")]
    Torch {
        path: PathBuf,
        source: tch::TchError,
    },
    #[error(transparent)]
    Optimizer(#[from] OptimError),
    #[error("{path}: {reason}")]
    Run { path: PathBuf, reason: String },
    #[error("reading the {camera} labels of {}: {source}", path.display())]
    Labels {
        path: PathBuf,
        camera: crate::camera::Camera,
        source: Box<crate::labels::LabelError>,
    },
    #[error("{path}: {source}")]
    Checksum {
        path: PathBuf,
        source: vapo_io::io::ChecksumMismatch,
    },
    #[error("writing the metrics plot {path}: {reason}")]
    Plot { path: PathBuf, reason: String },
    #[error(transparent)]
    Lock(#[from] vapo_io::lock::LockError),
}

/// Optimiser and loss settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Adam learning rate. The paper states SGD at 1e-5 and the authors' code Adam at 1e-5,
    /// but both only tuned a decoder on a frozen pretrained encoder; every layer here trains
    /// from scratch, which at 1e-5 barely moves in the budget (see docs/affordance.md).
    pub learning_rate: f64,
    /// Adam's L2 weight decay (coupled, as torch.optim.Adam), the authors' 1e-3.
    pub weight_decay: f64,
    pub loss: LossWeights,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            learning_rate: 1e-3,
            weight_decay: 1e-3,
            loss: LossWeights::default(),
        }
    }
}

impl TrainConfig {
    pub fn validate(&self) -> Result<(), TrainError> {
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(TrainError::InvalidSetting {
                field: "learning_rate",
                reason: format!("must be finite and positive, got {}", self.learning_rate),
            });
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return Err(TrainError::InvalidSetting {
                field: "weight_decay",
                reason: format!("must be finite and >= 0, got {}", self.weight_decay),
            });
        }
        Ok(())
    }
}

/// Network inputs and targets of one batch, on the model's device.
#[derive(Debug)]
pub struct Batch {
    /// `[B, 1, H, W]` normalised grayscale.
    pub images: Tensor,
    pub targets: AffordanceTargets,
}

impl Batch {
    /// Builds a batch from grayscale images and their (mask, direction) label fields.
    pub fn new(
        config: &ModelConfig,
        images: &[&[u8]],
        fields: &[(Vec<bool>, Vec<[f32; 2]>)],
        device: Device,
    ) -> Result<Self, ModelError> {
        Ok(Self {
            images: images_to_tensor(config.height, config.width, images, device)?,
            targets: AffordanceTargets::from_fields(config.height, config.width, fields, device)?,
        })
    }

    /// Labelled frames as they are, with targets rebuilt from their centres at `radius_px`.
    pub fn from_frames(
        config: &ModelConfig,
        frames: &[&LabelledFrame],
        radius_px: f32,
        device: Device,
    ) -> Result<Self, TrainError> {
        let fields = label_fields(config, frames, radius_px)?;
        let images: Vec<&[u8]> = frames.iter().map(|f| f.gray.as_slice()).collect();
        Ok(Self::new(config, &images, &fields, device)?)
    }

    /// Like [`from_frames`](Self::from_frames), with each image (and, when mirrored, shifted
    /// or cropped, its centres) perturbed by `augmentation` in frame order from `rng`.
    pub fn augmented(
        config: &ModelConfig,
        frames: &[&LabelledFrame],
        radius_px: f32,
        augmentation: &Augmentation,
        rng: &mut ChaCha8Rng,
        device: Device,
    ) -> Result<Self, TrainError> {
        if frames.is_empty() {
            return Err(ModelError::EmptyBatch.into());
        }
        let (height, width) = augmentation.crop_size(config.height, config.width);
        let mut values = Vec::with_capacity(frames.len() * height * width);
        let mut fields = Vec::with_capacity(frames.len());
        for (index, frame) in frames.iter().enumerate() {
            check_frame_size(config, index, frame)?;
            let mirror = augmentation.draw_mirror(rng);
            let shift = augmentation.draw_shift(rng);
            let origin = augmentation.draw_crop_origin(frame.height, frame.width, rng);
            let mut image = augmentation.apply(&frame.gray, rng);
            let mut centres = match mirror {
                true => {
                    mirror_image(&mut image, frame.width);
                    mirror_centres(&frame.centres, frame.width)
                }
                false => frame.centres.clone(),
            };
            // The shift and the crop in one window: a crop at `origin` of the shifted image.
            let origin = (origin.0 - shift.0, origin.1 - shift.1);
            if origin != (0, 0) || (height, width) != (frame.height, frame.width) {
                image = window_image(&image, frame.height, frame.width, origin, (height, width));
                centres = shift_centres(&centres, (-origin.0, -origin.1));
            }
            values.extend(image);
            fields.push(directions_from_centres(height, width, &centres, radius_px)?);
        }
        Ok(Self {
            images: Tensor::from_slice(&values)
                .view([frames.len() as i64, 1, height as i64, width as i64])
                .to_device(device),
            targets: AffordanceTargets::from_fields(height, width, &fields, device)?,
        })
    }
}

/// A label's foreground mask and unit directions, row-major.
type LabelField = (Vec<bool>, Vec<[f32; 2]>);

/// The (mask, direction) fields of frames checked against the model's input size.
fn label_fields(
    config: &ModelConfig,
    frames: &[&LabelledFrame],
    radius_px: f32,
) -> Result<Vec<LabelField>, TrainError> {
    if frames.is_empty() {
        return Err(ModelError::EmptyBatch.into());
    }
    frames
        .iter()
        .enumerate()
        .map(|(index, frame)| {
            check_frame_size(config, index, frame)?;
            Ok(directions_from_centres(
                frame.height,
                frame.width,
                &frame.centres,
                radius_px,
            )?)
        })
        .collect()
}

fn check_frame_size(
    config: &ModelConfig,
    index: usize,
    frame: &LabelledFrame,
) -> Result<(), TrainError> {
    let fits = frame.height == config.height
        && frame.width == config.width
        && frame.gray.len() == config.height * config.width;
    if fits {
        return Ok(());
    }
    Err(TrainError::FrameSize {
        index,
        episode: frame.episode,
        height: frame.height,
        width: frame.width,
        pixels: frame.gray.len(),
        expected_height: config.height,
        expected_width: config.width,
    })
}

/// The loss terms of a batch as numbers (weighted total, unweighted terms).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LossValues {
    pub total: f64,
    pub cross_entropy: f64,
    pub dice: f64,
    pub direction: f64,
}

impl From<&LossTerms> for LossValues {
    fn from(terms: &LossTerms) -> Self {
        let value = |t: &Tensor| t.double_value(&[]);
        Self {
            total: value(&terms.total),
            cross_entropy: value(&terms.cross_entropy),
            dice: value(&terms.dice),
            direction: value(&terms.direction),
        }
    }
}

/// A running mean of batch losses, each weighted by its number of images.
#[derive(Clone, Copy, Debug, Default)]
pub struct LossMean {
    sum: LossValues,
    images: usize,
}

impl LossMean {
    pub fn add(&mut self, loss: &LossValues, images: usize) {
        let weight = images as f64;
        self.sum.total += loss.total * weight;
        self.sum.cross_entropy += loss.cross_entropy * weight;
        self.sum.dice += loss.dice * weight;
        self.sum.direction += loss.direction * weight;
        self.images += images;
    }

    /// The mean so far (zeros before the first batch).
    pub fn mean(&self) -> LossValues {
        let n = self.images.max(1) as f64;
        LossValues {
            total: self.sum.total / n,
            cross_entropy: self.sum.cross_entropy / n,
            dice: self.sum.dice / n,
            direction: self.sum.direction / n,
        }
    }
}

/// Trains an affordance model: its loss, then one [`Adam`] step over all of its variables.
#[derive(Debug)]
pub struct Trainer {
    config: TrainConfig,
    adam: Adam,
}

impl Trainer {
    pub fn new(model: &AffordanceModel, config: TrainConfig) -> Result<Self, TrainError> {
        config.validate()?;
        let adam = Adam::for_var_store(
            model.var_store(),
            AdamSettings {
                learning_rate: config.learning_rate,
                weight_decay: config.weight_decay,
            },
        );
        Ok(Self { config, adam })
    }

    /// Scales the learning rate of the following steps (a schedule recomputes it from
    /// [`steps`](Self::steps) before each step, so it needs no checkpoint).
    pub fn set_learning_rate_scale(&mut self, scale: f64) {
        self.adam.set_learning_rate_scale(scale);
    }

    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// Optimisation steps taken so far (restored by [`load_state`](Self::load_state)).
    pub fn steps(&self) -> u64 {
        self.adam.steps()
    }

    /// Forward in training mode, backward, one Adam step; returns the loss before the step.
    pub fn step(
        &mut self,
        model: &AffordanceModel,
        batch: &Batch,
    ) -> Result<LossValues, ModelError> {
        let output = model.forward_t(&batch.images, true)?;
        let terms = affordance_loss(&output, &batch.targets, &self.config.loss);
        self.adam.backward_step(&terms.total);
        Ok(LossValues::from(&terms))
    }

    /// Writes the optimiser state as safetensors (`step`, `first_moment.NAME`,
    /// `second_moment.NAME`), atomically.
    pub fn save_state(&self, path: &Path) -> Result<(), TrainError> {
        Ok(self.adam.save(path)?)
    }

    /// Restores a state written by [`save_state`](Self::save_state) for the same network.
    pub fn load_state(&mut self, path: &Path) -> Result<(), TrainError> {
        Ok(self.adam.load(path)?)
    }
}

/// What evaluation needs besides the model.
#[derive(Clone, Debug)]
pub struct EvaluationSettings<'a> {
    /// Label disc radius the targets are rebuilt with.
    pub radius_px: f32,
    /// A predicted centre this close to a label centre (inclusive) counts as a detection.
    pub centre_tolerance_px: f32,
    pub voter: &'a HoughVoter,
    pub loss: LossWeights,
    /// Frames per forward pass.
    pub batch_size: usize,
}

/// Losses and detection metrics of a model on some labelled frames.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Mean over batches, weighted by batch size, in eval mode.
    pub loss: LossValues,
    pub metrics: DetectionMetrics,
}

/// The figures of an [`Evaluation`] under the names the commands and docs report them by.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct EvaluationFigures {
    pub val_iou: Option<f64>,
    pub val_dice: Option<f64>,
    pub centre_precision: Option<f64>,
    pub centre_recall: Option<f64>,
    pub val_loss: f64,
    pub val_frames: u64,
    pub label_centres: u64,
    pub predicted_centres: u64,
}

impl From<&Evaluation> for EvaluationFigures {
    fn from(evaluation: &Evaluation) -> Self {
        let metrics = &evaluation.metrics;
        Self {
            val_iou: metrics.iou,
            val_dice: metrics.dice,
            centre_precision: metrics.centre_precision,
            centre_recall: metrics.centre_recall,
            val_loss: evaluation.loss.total,
            val_frames: metrics.frames,
            label_centres: metrics.centres.labelled,
            predicted_centres: metrics.centres.predicted,
        }
    }
}

/// Runs the model (eval mode) and Hough voting over `frames` and scores them against their
/// labels (see [`crate::metrics`] for the definitions).
pub fn evaluate(
    model: &AffordanceModel,
    frames: &[&LabelledFrame],
    settings: &EvaluationSettings,
) -> Result<Evaluation, TrainError> {
    if frames.is_empty() {
        return Err(TrainError::NoFrames("evaluate"));
    }
    let mut loss = LossMean::default();
    let mut mask = MaskCounts::default();
    let mut centres = CentreCounts::default();
    for chunk in frames.chunks(settings.batch_size.max(1)) {
        let batch = Batch::from_frames(model.config(), chunk, settings.radius_px, model.device())?;
        let output = tch::no_grad(|| model.forward_t(&batch.images, false))?;
        loss.add(
            &LossValues::from(&affordance_loss(&output, &batch.targets, &settings.loss)),
            chunk.len(),
        );
        let labels = Vec::<i64>::try_from(batch.targets.labels.to_device(Device::Cpu).view(-1))
            .expect("labels are int64");
        let predictions = AffordancePrediction::from_output(&output);
        let pixels = model.config().height * model.config().width;
        for ((frame, prediction), labelled) in chunk
            .iter()
            .zip(&predictions)
            .zip(labels.chunks_exact(pixels))
        {
            let labelled: Vec<bool> = labelled.iter().map(|&l| l == 1).collect();
            mask.add(&MaskCounts::of(&prediction.foreground, &labelled));
            let predicted = predicted_centres(settings.voter, prediction)?;
            centres.add(&CentreCounts::of(
                &predicted,
                &frame.centres,
                settings.centre_tolerance_px,
            ));
        }
    }
    Ok(Evaluation {
        loss: loss.mean(),
        metrics: DetectionMetrics::from_counts(frames.len() as u64, mask, centres),
    })
}

/// The (row, col) Hough centres of a prediction.
pub fn predicted_centres(
    voter: &HoughVoter,
    prediction: &AffordancePrediction,
) -> Result<Vec<[f32; 2]>, HoughError> {
    let result = voter.vote(&HoughInput {
        height: prediction.height,
        width: prediction.width,
        mask: &prediction.foreground,
        directions: &prediction.directions,
        foreground_probability: Some(&prediction.foreground_probability),
    })?;
    Ok(result.centres.iter().map(|c| [c.row, c.col]).collect())
}

/// Random inputs and targets for timing: normal images, ~10 % foreground, unit directions.
fn random_batch(batch: i64, height: i64, width: i64) -> Batch {
    let labels = Tensor::rand([batch, height, width], (Kind::Float, Device::Cpu))
        .lt(0.1)
        .to_kind(Kind::Int64);
    let angles =
        Tensor::rand([batch, 1, height, width], (Kind::Float, Device::Cpu)) * std::f64::consts::TAU;
    Batch {
        images: Tensor::randn([batch, 1, height, width], (Kind::Float, Device::Cpu)),
        targets: AffordanceTargets {
            labels,
            directions: Tensor::cat(&[angles.cos(), angles.sin()], 1),
        },
    }
}

/// Milliseconds per training step (forward, loss, backward, Adam step) of the network of
/// `config` on random `batch x 1 x H x W` CPU inputs, averaged over `reps` steps after one
/// warm-up step. libtorch's current thread count applies (`tch::set_num_threads`).
pub fn bench_unet_step(config: &ModelConfig, batch: usize, reps: usize) -> Result<f64, TrainError> {
    tch::manual_seed(0);
    let model = AffordanceModel::new(config.clone(), Device::Cpu, 0)?;
    let mut trainer = Trainer::new(&model, TrainConfig::default())?;
    let inputs = random_batch(batch as i64, config.height as i64, config.width as i64);
    trainer.step(&model, &inputs)?;
    let start = Instant::now();
    for _ in 0..reps.max(1) {
        trainer.step(&model, &inputs)?;
    }
    Ok(start.elapsed().as_secs_f64() * 1e3 / reps.max(1) as f64)
}

/// Milliseconds per forward pass (eval mode, no gradients) of the network of `config` on one
/// random CPU image, averaged over `reps` passes after one warm-up.
pub fn bench_unet_inference(config: &ModelConfig, reps: usize) -> Result<f64, ModelError> {
    tch::manual_seed(0);
    let model = AffordanceModel::new(config.clone(), Device::Cpu, 0)?;
    let image = Tensor::randn(
        [1, 1, config.height as i64, config.width as i64],
        (Kind::Float, Device::Cpu),
    );
    tch::no_grad(|| {
        let run = || -> Result<f64, ModelError> {
            let output = model.forward_t(&image, false)?;
            // Touch both outputs so nothing is left lazily unevaluated.
            Ok(output.mask_logits.sum(Kind::Float).double_value(&[])
                + output.directions.sum(Kind::Float).double_value(&[]))
        };
        run()?;
        let start = Instant::now();
        for _ in 0..reps.max(1) {
            run()?;
        }
        Ok(start.elapsed().as_secs_f64() * 1e3 / reps.max(1) as f64)
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use std::collections::BTreeMap;

    use rand::{Rng, SeedableRng};

    use super::*;
    use crate::camera::Camera;
    use crate::hough::HoughConfig;

    const SIDE: usize = 24;
    const RADIUS: f32 = 7.0;

    pub(crate) fn small_config() -> ModelConfig {
        ModelConfig {
            camera: Camera::Gripper,
            height: SIDE,
            width: SIDE,
            encoder_channels: [8, 16, 32, 32],
            decoder_channels: [32, 16, 16],
        }
    }

    /// A noisy dark `side x side` image with bright discs of `radius` around `centres`.
    pub(crate) fn disc_frame(
        side: usize,
        centres: &[[f32; 2]],
        radius: f32,
        episode: usize,
        rng: &mut ChaCha8Rng,
    ) -> LabelledFrame {
        let (mask, _) = directions_from_centres(side, side, centres, radius).unwrap();
        LabelledFrame {
            height: side,
            width: side,
            gray: mask
                .iter()
                .map(|&disc| if disc { 200 } else { 60 } + rng.random_range(0..40u8))
                .collect(),
            centres: centres.to_vec(),
            episode,
        }
    }

    fn disc_frames() -> Vec<LabelledFrame> {
        let centres: [&[[f32; 2]]; 4] = [
            &[[6.0, 7.5]],
            &[[6.0, 6.0], [17.0, 18.0]],
            &[[18.5, 6.0]],
            &[[12.0, 12.0]],
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        centres
            .iter()
            .map(|c| disc_frame(SIDE, c, RADIUS, 0, &mut rng))
            .collect()
    }

    fn disc_batch() -> Batch {
        let frames = disc_frames();
        let refs: Vec<&LabelledFrame> = frames.iter().collect();
        Batch::from_frames(&small_config(), &refs, RADIUS, Device::Cpu).unwrap()
    }

    fn fast_config() -> TrainConfig {
        TrainConfig {
            learning_rate: 1e-2,
            ..Default::default()
        }
    }

    fn train(seed: u64, steps: usize) -> (AffordanceModel, Vec<LossValues>) {
        let model = AffordanceModel::new(small_config(), Device::Cpu, seed).unwrap();
        let mut trainer = Trainer::new(&model, fast_config()).unwrap();
        let batch = disc_batch();
        let losses = (0..steps)
            .map(|_| trainer.step(&model, &batch).unwrap())
            .collect();
        (model, losses)
    }

    fn weights(model: &AffordanceModel) -> BTreeMap<String, Tensor> {
        model.var_store().variables().into_iter().collect()
    }

    #[test]
    fn overfits_four_disc_images() {
        let (model, losses) = train(0, 100);
        let frames = disc_frames();
        let refs: Vec<&LabelledFrame> = frames.iter().collect();
        // Discs this small reach fewer angle bins than the authors' 10-14 px ones.
        let voter = HoughVoter::new(HoughConfig {
            percentage_threshold: 0.15,
            ..HoughConfig::gripper_camera()
        })
        .unwrap();
        let settings = EvaluationSettings {
            radius_px: RADIUS,
            centre_tolerance_px: 3.0,
            voter: &voter,
            loss: LossWeights::default(),
            batch_size: 3,
        };
        let evaluation = evaluate(&model, &refs, &settings).unwrap();
        let first = losses[0].total;
        assert!(
            evaluation.loss.total < first / 10.0,
            "loss {first} -> {:?}",
            evaluation.loss
        );
        let metrics = evaluation.metrics;
        assert_eq!(metrics.frames, 4);
        assert!(metrics.iou.unwrap() > 0.8, "{metrics:?}");
        assert!(metrics.dice.unwrap() > 0.85, "{metrics:?}");
        assert_eq!(metrics.centres.labelled, 5);
        assert_eq!(metrics.centre_recall, Some(1.0), "{metrics:?}");
        assert_eq!(metrics.centre_precision, Some(1.0), "{metrics:?}");
    }

    #[test]
    fn training_is_deterministic_for_a_seed() {
        let (_, first) = train(7, 4);
        let (_, again) = train(7, 4);
        let (_, other) = train(8, 4);
        assert_eq!(first, again);
        assert_ne!(first, other);
    }

    #[test]
    fn saved_optimizer_state_continues_exactly() {
        let dir = std::env::temp_dir().join(format!("vapo-adam-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (weights_path, state_path) = (dir.join("m.safetensors"), dir.join("adam.safetensors"));
        let batch = disc_batch();

        let model = AffordanceModel::new(small_config(), Device::Cpu, 3).unwrap();
        let mut trainer = Trainer::new(&model, fast_config()).unwrap();
        for _ in 0..3 {
            trainer.step(&model, &batch).unwrap();
        }
        model.save(&weights_path).unwrap();
        trainer.save_state(&state_path).unwrap();
        let straight: Vec<_> = (0..2)
            .map(|_| trainer.step(&model, &batch).unwrap())
            .collect();

        let resumed = AffordanceModel::load(&weights_path, Camera::Gripper, Device::Cpu).unwrap();
        let mut resumed_trainer = Trainer::new(&resumed, fast_config()).unwrap();
        resumed_trainer.load_state(&state_path).unwrap();
        assert_eq!(resumed_trainer.steps(), 3);
        let continued: Vec<_> = (0..2)
            .map(|_| resumed_trainer.step(&resumed, &batch).unwrap())
            .collect();
        assert_eq!(straight, continued);
        let (a, b) = (weights(&model), weights(&resumed));
        assert!(a.iter().all(|(name, value)| value.equal(&b[name])));

        // Without the moments the same weights take a different first step, which shows in
        // the loss of the step after it.
        let reloaded = AffordanceModel::load(&weights_path, Camera::Gripper, Device::Cpu).unwrap();
        let mut fresh = Trainer::new(&reloaded, fast_config()).unwrap();
        let restarted: Vec<_> = (0..2)
            .map(|_| fresh.step(&reloaded, &batch).unwrap())
            .collect();
        assert_eq!(restarted[0], straight[0]);
        assert_ne!(restarted[1], straight[1]);
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn optimizer_state_of_another_network_is_rejected() {
        let dir = std::env::temp_dir().join(format!("vapo-adam-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("adam.safetensors");
        let wider = ModelConfig {
            decoder_channels: [32, 16, 12],
            ..small_config()
        };
        let model = AffordanceModel::new(wider, Device::Cpu, 0).unwrap();
        Trainer::new(&model, fast_config())
            .unwrap()
            .save_state(&path)
            .unwrap();
        let model = AffordanceModel::new(small_config(), Device::Cpu, 0).unwrap();
        let error = Trainer::new(&model, fast_config())
            .unwrap()
            .load_state(&path)
            .unwrap_err();
        assert!(
            matches!(error, TrainError::Optimizer(OptimError::State { .. })),
            "{error}"
        );
        assert!(error.to_string().contains("adam.safetensors"), "{error}");
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn augmented_crops_mirrors_and_shifts_keep_labels_on_their_discs() {
        // Bright pixels are exactly the label discs, so after any geometric augmentation the
        // target mask must still be the bright pixels (images are normalised: 60..99 dark,
        // 200..239 bright, so 0 on the [-1, 1] scale separates them).
        // Discs at least 3 px (the largest shift) from the border, so that the edge pixels a
        // shift repeats are dark.
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let frames: Vec<LabelledFrame> = [[10.5, 12.0], [13.0, 11.0], [12.0, 13.5], [10.0, 14.0]]
            .iter()
            .map(|&centre| disc_frame(SIDE, &[centre], RADIUS, 0, &mut rng))
            .collect();
        let refs: Vec<&LabelledFrame> = frames.iter().collect();
        let augmentation = Augmentation {
            mirror: true,
            max_shift_px: 3,
            crop_px: 16,
            ..Augmentation::NONE
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..8 {
            let batch = Batch::augmented(
                &small_config(),
                &refs,
                RADIUS,
                &augmentation,
                &mut rng,
                Device::Cpu,
            )
            .unwrap();
            assert_eq!(batch.images.size(), [4, 1, 16, 16]);
            let bright = batch.images.squeeze_dim(1).gt(0.0);
            let mask = batch.targets.labels.eq(1);
            assert!(bright.equal(&mask));
            assert!(mask.any().int64_value(&[]) == 1);
        }
    }

    #[test]
    fn frames_of_another_size_are_rejected() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let frame = disc_frame(16, &[[5.0, 5.0]], RADIUS, 4, &mut rng);
        let error =
            Batch::from_frames(&small_config(), &[&frame], RADIUS, Device::Cpu).unwrap_err();
        assert!(
            matches!(
                error,
                TrainError::FrameSize {
                    episode: 4,
                    height: 16,
                    expected_height: SIDE,
                    ..
                }
            ),
            "{error}"
        );
    }

    #[test]
    fn benchmarks_return_positive_times() {
        let config = ModelConfig {
            height: 16,
            width: 16,
            ..small_config()
        };
        assert!(bench_unet_step(&config, 1, 1).unwrap() > 0.0);
        assert!(bench_unet_inference(&config, 1).unwrap() > 0.0);
    }
}
