//! The affordance model as the rest of vapo sees it: configuration, device choice, input
//! conversion, inference and checkpoints.
//!
//! A checkpoint is two files side by side: `NAME.safetensors` (the var store, written by tch)
//! and `NAME.json` (the [`ModelConfig`] that rebuilds the network), each written atomically,
//! weights first.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::{nn, Device, Kind, Tensor};

use crate::camera::Camera;
use crate::unet::{UNet, UNetOutput};
use vapo_nn::optim::{read_safetensors, write_safetensors, OptimError};

/// Everything that can go wrong building, feeding, saving or loading the model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("invalid model config: {field} {reason}")]
    InvalidConfig { field: &'static str, reason: String },
    #[error("image {index}: expected {expected} bytes ({height}x{width} grayscale), got {actual}")]
    ImageSize {
        index: usize,
        height: usize,
        width: usize,
        expected: usize,
        actual: usize,
    },
    #[error(
        "model input has shape {actual:?}, expected [batch, 1, {height}, {width}] or a crop of \
         it with sides that are multiples of 8"
    )]
    InputShape {
        actual: Vec<i64>,
        height: i64,
        width: i64,
    },
    #[error(
        "target {index}: {field} has {actual} entries, expected {expected} ({height}x{width})"
    )]
    TargetSize {
        index: usize,
        field: &'static str,
        height: usize,
        width: usize,
        expected: usize,
        actual: usize,
    },
    #[error("target {index}: direction at pixel {pixel} is not finite: {value:?}")]
    NonFiniteDirection {
        index: usize,
        pixel: usize,
        value: [f32; 2],
    },
    #[error("empty batch: at least one image is needed")]
    EmptyBatch,
    #[error("--device cuda was requested but libtorch reports no usable CUDA device")]
    CudaUnavailable,
    #[error("checkpoint weights must end in .safetensors: {0}")]
    CheckpointExtension(PathBuf),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("writing the weights: {0}")]
    Weights(#[from] OptimError),
    #[error("{path}: not a valid model config: {source}")]
    ConfigParse {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("{path}: {source}")]
    ConfigInvalid {
        path: PathBuf,
        source: Box<ModelError>,
    },
    #[error("{path}: checkpoint is for the {found} camera, expected {expected}")]
    CameraMismatch {
        path: PathBuf,
        expected: Camera,
        found: Camera,
    },
    #[error(transparent)]
    Read(OptimError),
    #[error("{path}: tensor `{name}` is missing")]
    MissingTensor { path: PathBuf, name: String },
    #[error("{path}: tensor `{name}` is not part of the model described by its config")]
    UnexpectedTensor { path: PathBuf, name: String },
    #[error("{path}: tensor `{name}` has shape {found:?} but the config needs {expected:?}")]
    TensorShape {
        path: PathBuf,
        name: String,
        expected: Vec<i64>,
        found: Vec<i64>,
    },
    #[error("{path}: tensor `{name}` has kind {found:?}, expected Float")]
    TensorKind {
        path: PathBuf,
        name: String,
        found: Kind,
    },
    #[error("{path}: tensor `{name}` holds NaN or infinite values")]
    NonFiniteTensor { path: PathBuf, name: String },
}

/// Everything needed to rebuild the network; stored next to the weights.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    pub camera: Camera,
    /// Input height in pixels; divisible by 8.
    pub height: usize,
    /// Input width in pixels; divisible by 8.
    pub width: usize,
    /// (stem, stride 2, stride 4, stride 8) encoder channels.
    pub encoder_channels: [i64; 4],
    /// (stride 4, stride 2, stride 1) decoder block channels.
    pub decoder_channels: [i64; 3],
}

/// The largest image side and channel count a model may have.
const MAX_SIDE: usize = 2048;
const MAX_CHANNELS: i64 = 1024;

impl ModelConfig {
    /// The default model of a camera: the authors' input sizes (static 200x200, gripper
    /// 64x64) and layout, narrowed to encoder 8-16-32-64 and decoder (16, 16, 8) so that it
    /// trains from scratch on one CPU core (see [`crate::unet`] and docs/affordance.md).
    pub fn for_camera(camera: Camera) -> Self {
        let side = match camera {
            Camera::Static => 200,
            Camera::Gripper => 64,
        };
        Self {
            camera,
            height: side,
            width: side,
            encoder_channels: [8, 16, 32, 64],
            decoder_channels: [16, 16, 8],
        }
    }

    /// Checks that the network can be built and accepts the input size.
    pub fn validate(&self) -> Result<(), ModelError> {
        for (field, side) in [("height", self.height), ("width", self.width)] {
            if side == 0 || side % 8 != 0 || side > MAX_SIDE {
                return Err(ModelError::InvalidConfig {
                    field,
                    reason: format!(
                        "must be a positive multiple of 8 (three x2 downsamplings) up to \
                         {MAX_SIDE}, got {side}"
                    ),
                });
            }
        }
        // The upper bound keeps the network and its activations within a machine's memory.
        let channels_positive = |field, channels: &[i64]| {
            if channels.iter().all(|&c| (1..=MAX_CHANNELS).contains(&c)) {
                Ok(())
            } else {
                Err(ModelError::InvalidConfig {
                    field,
                    reason: format!("must all be in 1..={MAX_CHANNELS}, got {channels:?}"),
                })
            }
        };
        channels_positive("encoder_channels", &self.encoder_channels)?;
        channels_positive("decoder_channels", &self.decoder_channels)
    }
}

/// The `--device cpu|cuda|auto` choice.
///
/// ```
/// use vapo_affordance::model::DeviceChoice;
///
/// let choice: DeviceChoice = "cpu".parse().unwrap();
/// assert_eq!(choice.resolve().unwrap(), tch::Device::Cpu);
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviceChoice {
    Cpu,
    Cuda,
    /// CUDA device 0 when libtorch sees one, else the CPU.
    #[default]
    Auto,
}

impl DeviceChoice {
    /// The tch device; asking for CUDA without one is an error rather than a silent fallback.
    pub fn resolve(self) -> Result<Device, ModelError> {
        match self {
            DeviceChoice::Cpu => Ok(Device::Cpu),
            DeviceChoice::Cuda if tch::Cuda::is_available() => Ok(Device::Cuda(0)),
            DeviceChoice::Cuda => Err(ModelError::CudaUnavailable),
            DeviceChoice::Auto => Ok(Device::cuda_if_available()),
        }
    }
}

vapo_io::named_by_serde!(DeviceChoice, "device");

/// The model's input from an RGB image: ITU-R 601 luma, as torchvision's Grayscale that the
/// authors use.
pub fn rgb_to_gray(rgb: &[u8]) -> impl Iterator<Item = u8> + '_ {
    rgb.chunks_exact(3).map(|p| {
        let luma = 299 * p[0] as u32 + 587 * p[1] as u32 + 114 * p[2] as u32;
        ((luma + 500) / 1000) as u8
    })
}

/// Stacks row-major grayscale images into a `[B, 1, H, W]` float tensor normalised to
/// [-1, 1] (x / 255 then mean 0.5, std 0.5, as the authors' transforms).
pub fn images_to_tensor(
    height: usize,
    width: usize,
    images: &[&[u8]],
    device: Device,
) -> Result<Tensor, ModelError> {
    if images.is_empty() {
        return Err(ModelError::EmptyBatch);
    }
    let pixels = height * width;
    let mut values = Vec::with_capacity(images.len() * pixels);
    for (index, image) in images.iter().enumerate() {
        if image.len() != pixels {
            return Err(ModelError::ImageSize {
                index,
                height,
                width,
                expected: pixels,
                actual: image.len(),
            });
        }
        values.extend(image.iter().map(|&v| f32::from(v) / 127.5 - 1.0));
    }
    Ok(Tensor::from_slice(&values)
        .view([images.len() as i64, 1, height as i64, width as i64])
        .to_device(device))
}

/// Per-pixel model output for one image, ready for Hough voting.
#[derive(Clone, Debug, PartialEq)]
pub struct AffordancePrediction {
    pub height: usize,
    pub width: usize,
    /// Argmax of the class logits is the affordance class, row-major.
    pub foreground: Vec<bool>,
    /// Softmax probability of the affordance class, row-major.
    pub foreground_probability: Vec<f32>,
    /// Unit (row, col) direction towards the predicted centre (zero where the network output
    /// is exactly zero), row-major.
    pub directions: Vec<[f32; 2]>,
}

impl AffordancePrediction {
    /// One prediction per image of a network output (on any device): softmax and argmax of
    /// the class logits, directions normalised per pixel. The argmax and the norm are taken
    /// per pixel on the host: libtorch's reductions over the channel dimension of an image
    /// cost 0.5 ms (64 px) to 5 ms (200 px) each, more than the network's forward pass, and
    /// the per-pixel arithmetic below gives their exact values (`norm`'s sum of squares in
    /// f32, its square root correctly rounded).
    pub fn from_output(output: &UNetOutput) -> Vec<Self> {
        let size = output.mask_logits.size();
        let (images, height, width) = (size[0] as usize, size[2] as usize, size[3] as usize);
        let to_cpu_vec = |tensor: &Tensor| -> Vec<f32> {
            let flat = tensor.to_device(Device::Cpu).contiguous().view(-1);
            Vec::<f32>::try_from(&flat).expect("model outputs are float tensors")
        };
        let probability = to_cpu_vec(&output.mask_logits.softmax(1, Kind::Float).select(1, 1));
        let logits = to_cpu_vec(&output.mask_logits);
        let raw_directions = to_cpu_vec(&output.directions);
        let pixels = height * width;
        (0..images)
            .map(|index| {
                let range = index * pixels..(index + 1) * pixels;
                AffordancePrediction {
                    height,
                    width,
                    // argmax of two picks the first on a tie.
                    foreground: channel_pairs(&logits, index, pixels)
                        .map(|(back, fore)| fore > back)
                        .collect(),
                    foreground_probability: probability[range].to_vec(),
                    directions: channel_pairs(&raw_directions, index, pixels)
                        .map(|(row, col)| {
                            let norm = f64::from(row * row + col * col).sqrt() as f32;
                            let norm = norm.max(1e-12);
                            [row / norm, col / norm]
                        })
                        .collect(),
                }
            })
            .collect()
    }
}

/// Channel 0 and channel 1 of image `index` of a flattened `[N, 2, H, W]` output, pixel by
/// pixel (`pixels` = H x W).
fn channel_pairs(
    values: &[f32],
    index: usize,
    pixels: usize,
) -> impl Iterator<Item = (f32, f32)> + '_ {
    let (first, second) = values[2 * index * pixels..2 * (index + 1) * pixels].split_at(pixels);
    first.iter().copied().zip(second.iter().copied())
}

/// A U-Net with its variables and the config that built it.
#[derive(Debug)]
pub struct AffordanceModel {
    config: ModelConfig,
    var_store: nn::VarStore,
    net: UNet,
}

impl AffordanceModel {
    /// A freshly initialised model. Convolution weights are drawn Kaiming-uniform (fan-in,
    /// ReLU gain, PyTorch's `kaiming_uniform_(nonlinearity="relu")`) from a ChaCha8 stream of
    /// `seed`, so initialisation is reproducible and independent of libtorch's global
    /// generator and of other threads; biases start at 0 and batch-norm scales at 1.
    pub fn new(config: ModelConfig, device: Device, seed: u64) -> Result<Self, ModelError> {
        let model = Self::build(config, device)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        tch::no_grad(|| {
            for (_, mut weight) in model.sorted_variables() {
                let shape = weight.size();
                if shape.len() != 4 {
                    continue;
                }
                let fan_in = (shape[1] * shape[2] * shape[3]) as f32;
                let bound = (6.0 / fan_in).sqrt();
                let values: Vec<f32> = (0..weight.numel())
                    .map(|_| rng.random_range(-bound..bound))
                    .collect();
                weight.copy_(&Tensor::from_slice(&values).view(shape.as_slice()));
            }
        });
        Ok(model)
    }

    fn build(config: ModelConfig, device: Device) -> Result<Self, ModelError> {
        config.validate()?;
        let var_store = nn::VarStore::new(device);
        let net = UNet::new(
            &var_store.root(),
            config.encoder_channels,
            config.decoder_channels,
        );
        Ok(Self {
            config,
            var_store,
            net,
        })
    }

    fn sorted_variables(&self) -> BTreeMap<String, Tensor> {
        self.var_store.variables().into_iter().collect()
    }

    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    pub fn device(&self) -> Device {
        self.var_store.device()
    }

    /// The variables, for building an optimiser.
    pub fn var_store(&self) -> &nn::VarStore {
        &self.var_store
    }

    /// Runs the network on `[B, 1, H, W]` images of the configured size, or crops of it with
    /// sides that are multiples of 8 (training on crops). `train` selects
    /// batch statistics (and updates the running ones) instead of the running statistics.
    pub fn forward_t(&self, images: &Tensor, train: bool) -> Result<UNetOutput, ModelError> {
        let size = images.size();
        let (height, width) = (self.config.height as i64, self.config.width as i64);
        // Training may feed crops (`Augmentation::crop_px`); the three stride-2 stages need
        // sides divisible by 8, which the configured size already is.
        let side_fits =
            |side: i64, full: i64| side == full || (side % 8 == 0 && (8..full).contains(&side));
        if size.len() != 4
            || size[1] != 1
            || !side_fits(size[2], height)
            || !side_fits(size[3], width)
        {
            return Err(ModelError::InputShape {
                actual: size,
                height,
                width,
            });
        }
        Ok(self.net.forward_t(images, train))
    }

    /// Inference on grayscale images of the configured size (eval mode, no gradients).
    pub fn predict(&self, images: &[&[u8]]) -> Result<Vec<AffordancePrediction>, ModelError> {
        let (height, width) = (self.config.height, self.config.width);
        let input = images_to_tensor(height, width, images, self.device())?;
        let output = tch::no_grad(|| self.forward_t(&input, false))?;
        Ok(AffordancePrediction::from_output(&output))
    }

    /// Writes `weights_path` (must end in `.safetensors`), then the config next to it
    /// (`.json`), each atomically ([`vapo_io::io::write_atomic`]).
    pub fn save(&self, weights_path: &Path) -> Result<(), ModelError> {
        let config_path = config_path_of(weights_path)?;
        let config_json =
            serde_json::to_string_pretty(&self.config).expect("a model config always serialises");
        let named: Vec<(String, Tensor)> = self.var_store.variables().into_iter().collect();
        write_safetensors(&named, weights_path)?;
        vapo_io::io::write_atomic(&config_path, (config_json + "\n").as_bytes()).map_err(|source| {
            ModelError::Io {
                path: config_path.clone(),
                source,
            }
        })
    }

    /// Loads a checkpoint written by [`save`](Self::save), checking that it was trained for
    /// `camera` and that every tensor matches the shape its config implies.
    pub fn load(weights_path: &Path, camera: Camera, device: Device) -> Result<Self, ModelError> {
        let config_path = config_path_of(weights_path)?;
        let text = fs::read_to_string(&config_path).map_err(|source| ModelError::Io {
            path: config_path.clone(),
            source,
        })?;
        let config: ModelConfig =
            serde_json::from_str(&text).map_err(|source| ModelError::ConfigParse {
                path: config_path.clone(),
                source,
            })?;
        if config.camera != camera {
            return Err(ModelError::CameraMismatch {
                path: config_path,
                expected: camera,
                found: config.camera,
            });
        }
        let model = Self::build(config, device).map_err(|source| ModelError::ConfigInvalid {
            path: config_path.clone(),
            source: Box::new(source),
        })?;
        let path = weights_path.to_path_buf();
        let mut stored = read_safetensors(weights_path).map_err(ModelError::Read)?;
        let variables = model.sorted_variables();
        if let Some(name) = stored.keys().find(|name| !variables.contains_key(*name)) {
            return Err(ModelError::UnexpectedTensor {
                path,
                name: name.clone(),
            });
        }
        for (name, mut variable) in variables {
            let value = stored
                .remove(&name)
                .ok_or_else(|| ModelError::MissingTensor {
                    path: path.clone(),
                    name: name.clone(),
                })?;
            if value.size() != variable.size() {
                return Err(ModelError::TensorShape {
                    path,
                    name,
                    expected: variable.size(),
                    found: value.size(),
                });
            }
            if value.kind() != Kind::Float {
                return Err(ModelError::TensorKind {
                    path,
                    name,
                    found: value.kind(),
                });
            }
            if !bool::try_from(value.isfinite().all()).expect("all() yields a boolean scalar") {
                return Err(ModelError::NonFiniteTensor { path, name });
            }
            tch::no_grad(|| variable.copy_(&value));
        }
        Ok(model)
    }
}

fn config_path_of(weights_path: &Path) -> Result<PathBuf, ModelError> {
    match weights_path.extension() {
        Some(extension) if extension == "safetensors" => Ok(weights_path.with_extension("json")),
        _ => Err(ModelError::CheckpointExtension(weights_path.to_path_buf())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny_config(camera: Camera) -> ModelConfig {
        ModelConfig {
            camera,
            height: 16,
            width: 24,
            encoder_channels: [4, 8, 8, 16],
            decoder_channels: [16, 8, 8],
        }
    }

    fn test_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("vapo-model-{name}-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn gradient_image(height: usize, width: usize) -> Vec<u8> {
        (0..height * width).map(|i| (i * 7 % 256) as u8).collect()
    }

    fn outputs(model: &AffordanceModel, image: &[u8]) -> (Tensor, Tensor) {
        let config = model.config();
        let input = images_to_tensor(config.height, config.width, &[image], Device::Cpu).unwrap();
        let output = tch::no_grad(|| model.forward_t(&input, false)).unwrap();
        (output.mask_logits, output.directions)
    }

    #[test]
    fn config_rejects_sides_not_divisible_by_eight_and_empty_channels() {
        let mut config = tiny_config(Camera::Static);
        config.height = 20;
        let error = AffordanceModel::new(config, Device::Cpu, 0).unwrap_err();
        assert!(
            matches!(
                error,
                ModelError::InvalidConfig {
                    field: "height",
                    ..
                }
            ),
            "{error}"
        );
        let mut config = tiny_config(Camera::Static);
        config.decoder_channels[1] = 0;
        assert!(matches!(
            config.validate(),
            Err(ModelError::InvalidConfig {
                field: "decoder_channels",
                ..
            })
        ));
        ModelConfig::for_camera(Camera::Static).validate().unwrap();
        ModelConfig::for_camera(Camera::Gripper).validate().unwrap();
    }

    #[test]
    fn images_are_normalised_and_checked() {
        let tensor = images_to_tensor(1, 3, &[&[0, 255, 51]], Device::Cpu).unwrap();
        assert_eq!(tensor.size(), [1, 1, 1, 3]);
        let values = Vec::<f32>::try_from(&tensor.view(-1)).unwrap();
        for (value, expected) in values.iter().zip([-1.0, 1.0, -0.6]) {
            assert!((value - expected).abs() < 1e-6, "{values:?}");
        }
        let error = images_to_tensor(2, 2, &[&[0; 4], &[0; 3]], Device::Cpu).unwrap_err();
        assert!(matches!(
            error,
            ModelError::ImageSize {
                index: 1,
                expected: 4,
                actual: 3,
                ..
            }
        ));
        assert!(matches!(
            images_to_tensor(2, 2, &[], Device::Cpu),
            Err(ModelError::EmptyBatch)
        ));
    }

    #[test]
    fn forward_rejects_inputs_of_another_size() {
        let model = AffordanceModel::new(tiny_config(Camera::Static), Device::Cpu, 0).unwrap();
        let transposed = Tensor::zeros([1, 1, 24, 16], (Kind::Float, Device::Cpu));
        let error = model.forward_t(&transposed, false).unwrap_err();
        assert!(matches!(error, ModelError::InputShape { .. }), "{error}");
        let odd_crop = Tensor::zeros([1, 1, 12, 16], (Kind::Float, Device::Cpu));
        assert!(model.forward_t(&odd_crop, false).is_err());
        let crop = Tensor::zeros([2, 1, 8, 16], (Kind::Float, Device::Cpu));
        let output = model.forward_t(&crop, false).unwrap();
        assert_eq!(output.mask_logits.size(), [2, 2, 8, 16]);
    }

    #[test]
    fn initialisation_is_reproducible_from_the_seed() {
        let image = gradient_image(16, 24);
        let weights = |seed| {
            outputs(
                &AffordanceModel::new(tiny_config(Camera::Static), Device::Cpu, seed).unwrap(),
                &image,
            )
        };
        let (first, _) = weights(3);
        let (again, _) = weights(3);
        let (other, _) = weights(4);
        assert!(first.equal(&again));
        assert!(!first.equal(&other));
    }

    #[test]
    fn predictions_are_consistent_per_pixel() {
        let model = AffordanceModel::new(tiny_config(Camera::Gripper), Device::Cpu, 1).unwrap();
        let image = gradient_image(16, 24);
        let predictions = model.predict(&[&image, &image]).unwrap();
        assert_eq!(predictions.len(), 2);
        assert_eq!(predictions[0], predictions[1]);
        let prediction = &predictions[0];
        assert_eq!(prediction.foreground.len(), 16 * 24);
        for ((&foreground, &probability), direction) in prediction
            .foreground
            .iter()
            .zip(&prediction.foreground_probability)
            .zip(&prediction.directions)
        {
            assert_eq!(foreground, probability > 0.5);
            assert!(
                (direction[0].hypot(direction[1]) - 1.0).abs() < 1e-4,
                "{direction:?}"
            );
        }
    }

    #[test]
    fn predictions_equal_libtorchs_argmax_and_norm_bit_for_bit() {
        tch::manual_seed(3);
        let (images, height, width) = (3, 40, 56);
        let mask_logits = Tensor::randn([images, 2, height, width], (Kind::Float, Device::Cpu));
        // A tie (argmax picks the background) and a zero direction (the clamp) among them.
        let _ = mask_logits.get(1).get(1).get(0).get(0).fill_(0.0);
        let _ = mask_logits.get(1).get(0).get(0).get(0).fill_(0.0);
        let directions = Tensor::randn([images, 2, height, width], (Kind::Float, Device::Cpu))
            * Tensor::rand([images, 1, height, width], (Kind::Float, Device::Cpu))
            * 5.0;
        let _ = directions.get(2).get(0).get(3).get(4).fill_(0.0);
        let _ = directions.get(2).get(1).get(3).get(4).fill_(0.0);
        let output = UNetOutput {
            mask_logits: mask_logits.shallow_clone(),
            directions: directions.shallow_clone(),
        };
        let predictions = AffordancePrediction::from_output(&output);

        let classes = Vec::<i64>::try_from(&mask_logits.argmax(1, false).view(-1)).unwrap();
        let norm = directions.norm_scalaropt_dim(2, [1], true).clamp_min(1e-12);
        let unit = (&directions / norm).permute([0, 2, 3, 1]).contiguous();
        let unit = Vec::<f32>::try_from(&unit.view(-1)).unwrap();
        let pixels = (height * width) as usize;
        for (index, prediction) in predictions.iter().enumerate() {
            let range = index * pixels..(index + 1) * pixels;
            let expected: Vec<bool> = classes[range.clone()].iter().map(|&c| c == 1).collect();
            assert_eq!(prediction.foreground, expected, "image {index}");
            let directions: Vec<f32> = prediction.directions.iter().flatten().copied().collect();
            let expected = &unit[2 * range.start..2 * range.end];
            let differing = directions
                .iter()
                .zip(expected)
                .filter(|(a, b)| a.to_bits() != b.to_bits())
                .count();
            assert_eq!(
                differing, 0,
                "image {index}: directions differ from libtorch's"
            );
        }
        assert!(!predictions[1].foreground[0], "a tie is the background");
        assert_eq!(
            predictions[2].directions[3 * width as usize + 4],
            [0.0, 0.0]
        );
    }

    #[test]
    fn checkpoint_round_trip_reproduces_outputs() {
        let dir = test_dir("round-trip");
        let path = dir.join("gripper.safetensors");
        let model = AffordanceModel::new(tiny_config(Camera::Gripper), Device::Cpu, 5).unwrap();
        // Non-trivial running statistics, so that the buffers' round trip matters too.
        let batch = Tensor::randn([4, 1, 16, 24], (Kind::Float, Device::Cpu)) * 3.0 + 1.0;
        model.forward_t(&batch, true).unwrap();
        model.save(&path).unwrap();
        let names: Vec<_> = fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 2, "only the two final files remain: {names:?}");

        let loaded = AffordanceModel::load(&path, Camera::Gripper, Device::Cpu).unwrap();
        assert_eq!(loaded.config(), model.config());
        let image = gradient_image(16, 24);
        let (logits, directions) = outputs(&model, &image);
        let (loaded_logits, loaded_directions) = outputs(&loaded, &image);
        assert!(logits.equal(&loaded_logits));
        assert!(directions.equal(&loaded_directions));
        fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn loading_reports_the_file_and_the_mismatch() {
        let dir = test_dir("mismatch");
        let path = dir.join("model.safetensors");
        AffordanceModel::new(tiny_config(Camera::Static), Device::Cpu, 0)
            .unwrap()
            .save(&path)
            .unwrap();

        let error = AffordanceModel::load(&path, Camera::Gripper, Device::Cpu).unwrap_err();
        assert!(matches!(
            error,
            ModelError::CameraMismatch {
                expected: Camera::Gripper,
                found: Camera::Static,
                ..
            }
        ));
        assert!(error.to_string().contains("model.json"), "{error}");

        // Weights of a wider network under this config.
        let wider_path = dir.join("wider.safetensors");
        let mut wider = tiny_config(Camera::Static);
        wider.encoder_channels[0] = 6;
        AffordanceModel::new(wider, Device::Cpu, 0)
            .unwrap()
            .save(&wider_path)
            .unwrap();
        fs::copy(&wider_path, &path).unwrap();
        let error = AffordanceModel::load(&path, Camera::Static, Device::Cpu).unwrap_err();
        match &error {
            ModelError::TensorShape {
                path: reported,
                name,
                expected,
                found,
            } => {
                assert_eq!(reported, &path);
                assert!(
                    name.starts_with("stem.") || name.starts_with("down1.first."),
                    "{name}"
                );
                assert_ne!(expected, found);
            }
            other => panic!("expected a shape error, got {other}"),
        }
        assert!(error.to_string().contains("model.safetensors"), "{error}");

        fs::write(
            dir.join("model.json"),
            r#"{"camera": "static", "colour": true}"#,
        )
        .unwrap();
        let error = AffordanceModel::load(&path, Camera::Static, Device::Cpu).unwrap_err();
        assert!(matches!(error, ModelError::ConfigParse { .. }), "{error}");
        assert!(error.to_string().contains("colour"), "{error}");

        let error =
            AffordanceModel::load(&dir.join("model.pt"), Camera::Static, Device::Cpu).unwrap_err();
        assert!(
            matches!(error, ModelError::CheckpointExtension(_)),
            "{error}"
        );
        fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn device_choice_parses_and_resolves() {
        assert_eq!(
            "cpu".parse::<DeviceChoice>().unwrap().resolve().unwrap(),
            Device::Cpu
        );
        assert_eq!(
            "gpu".parse::<DeviceChoice>().unwrap_err().to_string(),
            "unknown device 'gpu' (expected cpu, cuda or auto)"
        );
        let cuda = tch::Cuda::is_available();
        assert_eq!(DeviceChoice::Cuda.resolve().is_ok(), cuda);
        assert_eq!(DeviceChoice::Auto.resolve().unwrap().is_cuda(), cuda);
        for choice in [DeviceChoice::Cpu, DeviceChoice::Cuda, DeviceChoice::Auto] {
            assert_eq!(choice.to_string().parse::<DeviceChoice>().unwrap(), choice);
        }
    }
}
