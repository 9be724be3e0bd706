//! Writes a reference case that `python bench/pytorch_reference.py check FILE` replays in
//! PyTorch, to show that the PyTorch benchmark network and loss are the ones vapo trains.
//!
//! The file holds the initial variables of a default-width model (under their var-store
//! names) and, under `case.*`, a random batch, the loss terms of three Adam steps and the
//! eval-mode outputs afterwards.
//!
//! Usage: `cargo run --release -p vapo-affordance --example pytorch_parity -- OUT.safetensors`

use std::error::Error;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Device, Tensor};
use vapo_affordance::camera::Camera;
use vapo_affordance::model::{AffordanceModel, ModelConfig};
use vapo_affordance::train::{Batch, TrainConfig, Trainer};

const STEPS: usize = 3;

fn main() -> Result<(), Box<dyn Error>> {
    let out = std::env::args()
        .nth(1)
        .ok_or("usage: pytorch_parity OUT.safetensors")?;
    let config = ModelConfig {
        height: 32,
        width: 48,
        ..ModelConfig::for_camera(Camera::Gripper)
    };
    let model = AffordanceModel::new(config.clone(), Device::Cpu, 0)?;
    let mut named: Vec<(String, Tensor)> = model
        .var_store()
        .variables()
        .into_iter()
        .map(|(name, value)| (name, value.copy()))
        .collect();

    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let pixels = config.height * config.width;
    let images: Vec<Vec<u8>> = (0..4)
        .map(|_| (0..pixels).map(|_| rng.random()).collect())
        .collect();
    let fields: Vec<(Vec<bool>, Vec<[f32; 2]>)> = (0..4)
        .map(|_| {
            let mask = (0..pixels).map(|_| rng.random_bool(0.2)).collect();
            let directions = (0..pixels)
                .map(|_| {
                    let angle = rng.random_range(0.0..std::f32::consts::TAU);
                    [angle.cos(), angle.sin()]
                })
                .collect();
            (mask, directions)
        })
        .collect();
    let image_refs: Vec<&[u8]> = images.iter().map(Vec::as_slice).collect();
    let batch = Batch::new(&config, &image_refs, &fields, Device::Cpu)?;

    let train_config = TrainConfig::default();
    let mut trainer = Trainer::new(&model, train_config)?;
    let mut losses = Vec::new();
    for _ in 0..STEPS {
        let values = trainer.step(&model, &batch)?;
        losses.extend([
            values.total,
            values.cross_entropy,
            values.dice,
            values.direction,
        ]);
    }
    let output = tch::no_grad(|| model.forward_t(&batch.images, false))?;

    named.extend([
        ("case.images".to_owned(), batch.images.copy()),
        ("case.labels".to_owned(), batch.targets.labels.copy()),
        (
            "case.directions".to_owned(),
            batch.targets.directions.copy(),
        ),
        (
            "case.losses".to_owned(),
            Tensor::from_slice(&losses).view([STEPS as i64, 4]),
        ),
        (
            "case.hyper".to_owned(),
            Tensor::from_slice(&[
                train_config.learning_rate,
                train_config.weight_decay,
                train_config.loss.cross_entropy,
                train_config.loss.dice,
                train_config.loss.direction,
                train_config.loss.background_direction,
            ]),
        ),
        ("case.eval_mask_logits".to_owned(), output.mask_logits),
        ("case.eval_directions".to_owned(), output.directions),
    ]);
    Tensor::write_safetensors(&named, &out)?;
    println!("wrote {out}");
    Ok(())
}
