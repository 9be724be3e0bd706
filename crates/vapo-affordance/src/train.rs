//! One optimisation step, evaluation metrics and the speed benchmarks of the affordance model.

use std::time::Instant;

use serde::{Deserialize, Serialize};
use tch::{nn, nn::OptimizerConfig, Device, Kind, Tensor};

use crate::loss::{affordance_loss, AffordanceTargets, LossTerms, LossWeights};
use crate::model::{images_to_tensor, AffordanceModel, Camera, ModelConfig, ModelError};

/// Optimiser and loss settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Adam learning rate. The authors' 1e-5 only tuned a decoder on a frozen pretrained
    /// encoder; training every layer from scratch needs a larger step.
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
}

/// The loss terms of a batch as numbers (weighted total, unweighted terms).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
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

/// Adam over all of a model's trainable variables.
pub struct Trainer {
    optimizer: nn::Optimizer,
    config: TrainConfig,
}

impl Trainer {
    pub fn new(model: &AffordanceModel, config: TrainConfig) -> Result<Self, tch::TchError> {
        let adam = nn::Adam {
            wd: config.weight_decay,
            ..Default::default()
        };
        Ok(Self {
            optimizer: adam.build(model.var_store(), config.learning_rate)?,
            config,
        })
    }

    /// Forward in training mode, backward, one Adam step; returns the loss before the step.
    pub fn step(
        &mut self,
        model: &AffordanceModel,
        batch: &Batch,
    ) -> Result<LossValues, ModelError> {
        let output = model.forward_t(&batch.images, true)?;
        let terms = affordance_loss(&output, &batch.targets, &self.config.loss);
        self.optimizer.backward_step(&terms.total);
        Ok(LossValues::from(&terms))
    }
}

/// Loss and foreground IoU of a batch in eval mode.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    pub loss: LossValues,
    /// |predicted ∩ labelled| / |predicted ∪ labelled| over the affordance pixels of the
    /// whole batch (the authors' "mIoU"); 1 when both sets are empty.
    pub foreground_iou: f64,
}

pub fn evaluate(
    model: &AffordanceModel,
    batch: &Batch,
    weights: &LossWeights,
) -> Result<Evaluation, ModelError> {
    tch::no_grad(|| {
        let output = model.forward_t(&batch.images, false)?;
        let terms = affordance_loss(&output, &batch.targets, weights);
        let predicted = output.mask_logits.argmax(1, false).eq(1);
        let labelled = batch.targets.labels.eq(1);
        let intersection = predicted
            .logical_and(&labelled)
            .sum(Kind::Float)
            .double_value(&[]);
        let union = predicted
            .logical_or(&labelled)
            .sum(Kind::Float)
            .double_value(&[]);
        Ok(Evaluation {
            loss: LossValues::from(&terms),
            foreground_iou: if union == 0.0 {
                1.0
            } else {
                intersection / union
            },
        })
    })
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

/// The default static-camera model with its input size replaced (sides divisible by 8).
fn bench_model(height: usize, width: usize) -> AffordanceModel {
    let config = ModelConfig {
        height,
        width,
        ..ModelConfig::for_camera(Camera::Static)
    };
    AffordanceModel::new(config, Device::Cpu, 0).expect("benchmark sizes are multiples of 8")
}

/// Milliseconds per training step (forward, loss, backward, Adam step) of the default
/// network on random `batch x 1 x height x width` CPU inputs, averaged over `reps` steps
/// after one warm-up step. libtorch's current thread count applies (`tch::set_num_threads`).
/// Panics if a side is not a multiple of 8.
pub fn bench_unet_step(batch: usize, height: usize, width: usize, reps: usize) -> f64 {
    tch::manual_seed(0);
    let model = bench_model(height, width);
    let mut trainer = Trainer::new(&model, TrainConfig::default()).expect("Adam builds on CPU");
    let inputs = random_batch(batch as i64, height as i64, width as i64);
    trainer
        .step(&model, &inputs)
        .expect("benchmark batch matches the model");
    let start = Instant::now();
    for _ in 0..reps {
        trainer
            .step(&model, &inputs)
            .expect("benchmark batch matches the model");
    }
    start.elapsed().as_secs_f64() * 1e3 / reps as f64
}

/// Milliseconds per forward pass (eval mode, no gradients) of the default network on one
/// random `1 x height x width` CPU image, averaged over `reps` passes after one warm-up.
/// Panics if a side is not a multiple of 8.
pub fn bench_unet_inference(height: usize, width: usize, reps: usize) -> f64 {
    tch::manual_seed(0);
    let model = bench_model(height, width);
    let image = Tensor::randn(
        [1, 1, height as i64, width as i64],
        (Kind::Float, Device::Cpu),
    );
    tch::no_grad(|| {
        let run = || {
            let output = model
                .forward_t(&image, false)
                .expect("benchmark image matches the model");
            // Touch both outputs so nothing is left lazily unevaluated.
            output.mask_logits.sum(Kind::Float).double_value(&[])
                + output.directions.sum(Kind::Float).double_value(&[])
        };
        run();
        let start = Instant::now();
        for _ in 0..reps {
            run();
        }
        start.elapsed().as_secs_f64() * 1e3 / reps as f64
    })
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::loss::tests::disc_field;

    const SIDE: usize = 32;
    const RADIUS: f32 = 5.0;

    fn small_config() -> ModelConfig {
        ModelConfig {
            camera: Camera::Gripper,
            height: SIDE,
            width: SIDE,
            encoder_channels: [8, 16, 32, 32],
            decoder_channels: [32, 16, 16],
        }
    }

    /// Four noisy dark images with bright discs, and their disc labels.
    fn disc_batch() -> Batch {
        let centres: [&[[f32; 2]]; 4] = [
            &[[8.0, 9.5]],
            &[[20.0, 22.0], [7.5, 24.0]],
            &[[24.5, 8.0]],
            &[[15.0, 15.0]],
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let fields: Vec<_> = centres
            .iter()
            .map(|c| disc_field(SIDE, SIDE, c, RADIUS))
            .collect();
        let images: Vec<Vec<u8>> = fields
            .iter()
            .map(|(mask, _)| {
                mask.iter()
                    .map(|&disc| if disc { 200 } else { 60 } + rng.random_range(0..40u8))
                    .collect()
            })
            .collect();
        let images: Vec<&[u8]> = images.iter().map(Vec::as_slice).collect();
        Batch::new(&small_config(), &images, &fields, Device::Cpu).unwrap()
    }

    fn train(seed: u64, steps: usize) -> (AffordanceModel, Vec<LossValues>) {
        let model = AffordanceModel::new(small_config(), Device::Cpu, seed).unwrap();
        let config = TrainConfig {
            learning_rate: 1e-2,
            ..Default::default()
        };
        let mut trainer = Trainer::new(&model, config).unwrap();
        let batch = disc_batch();
        let losses = (0..steps)
            .map(|_| trainer.step(&model, &batch).unwrap())
            .collect();
        (model, losses)
    }

    #[test]
    fn overfits_four_disc_images() {
        let (model, losses) = train(0, 100);
        let evaluation = evaluate(&model, &disc_batch(), &LossWeights::default()).unwrap();
        let first = losses[0].total;
        assert!(
            evaluation.loss.total < first / 10.0,
            "loss {first} -> {:?}",
            evaluation.loss
        );
        assert!(evaluation.foreground_iou > 0.8, "{evaluation:?}");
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
    fn benchmarks_return_positive_times() {
        assert!(bench_unet_step(1, 16, 16, 1) > 0.0);
        assert!(bench_unet_inference(16, 16, 1) > 0.0);
    }
}
