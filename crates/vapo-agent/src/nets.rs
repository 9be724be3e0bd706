//! The paper's networks: a convolutional encoder with a spatial softmax, the D2RL dense trunk,
//! the hybrid actor (tanh-squashed Gaussian and a two-way gripper head) and the critic.

use std::collections::BTreeMap;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use crate::obs::{ObsTensors, IMAGE_SIZE};

/// The authors' clamp of the actor's log standard deviation.
pub const LOG_STD_MIN: f64 = -20.0;
pub const LOG_STD_MAX: f64 = 2.0;

/// Conv 8x8/4 (16), 4x4/2 (32), 3x3/1 (64), each followed by ReLU, no padding (64 -> 15 -> 6
/// -> 4), then a spatial softmax (the expected column and row of each channel's softmax over
/// the 4 x 4 map, in [-1, 1]: 128 keypoint coordinates) and a linear layer to `latent_dim`.
#[derive(Debug)]
pub struct Encoder {
    conv1: nn::Conv2D,
    conv2: nn::Conv2D,
    conv3: nn::Conv2D,
    fc: nn::Linear,
    /// `[H * W, 2]`: the column (x) and row (y) coordinate of each cell of the last map.
    coordinates: Tensor,
}

/// The side of the last convolution's map for 64 px inputs.
const LAST_MAP: i64 = 4;
const LAST_CHANNELS: i64 = 64;

impl Encoder {
    pub fn new(path: &nn::Path, channels: usize, latent_dim: usize) -> Self {
        let conv = |stride| nn::ConvConfig {
            stride,
            ..Default::default()
        };
        debug_assert_eq!(((IMAGE_SIZE as i64 - 8) / 4 + 1 - 4) / 2 + 1 - 2, LAST_MAP);
        let line = Tensor::linspace(-1.0, 1.0, LAST_MAP, (Kind::Float, path.device()));
        let rows = line.view([LAST_MAP, 1]).expand([LAST_MAP, LAST_MAP], false);
        let columns = line.view([1, LAST_MAP]).expand([LAST_MAP, LAST_MAP], false);
        let coordinates = Tensor::stack(&[columns.flatten(0, -1), rows.flatten(0, -1)], 1);
        Self {
            conv1: nn::conv2d(path / "conv1", channels as i64, 16, 8, conv(4)),
            conv2: nn::conv2d(path / "conv2", 16, 32, 4, conv(2)),
            conv3: nn::conv2d(path / "conv3", 32, LAST_CHANNELS, 3, conv(1)),
            fc: nn::linear(
                path / "fc",
                2 * LAST_CHANNELS,
                latent_dim as i64,
                Default::default(),
            ),
            coordinates,
        }
    }

    /// `[B, C, 64, 64]` images in [-1, 1] -> `[B, latent_dim]`.
    pub fn forward(&self, images: &Tensor) -> Tensor {
        let maps = images
            .apply(&self.conv1)
            .relu()
            .apply(&self.conv2)
            .relu()
            .apply(&self.conv3)
            .relu();
        let batch = maps.size()[0];
        let attention = maps
            .view([batch, LAST_CHANNELS, LAST_MAP * LAST_MAP])
            .softmax(-1, Kind::Float);
        // [B, 64, 16] x [16, 2] -> [B, 64, 2]: (x, y) of each channel.
        let keypoints = attention
            .matmul(&self.coordinates)
            .view([batch, 2 * LAST_CHANNELS]);
        keypoints.apply(&self.fc)
    }
}

/// The encoded images (if any) followed by the state: the trunk's input.
pub fn features(encoder: Option<&Encoder>, obs: &ObsTensors) -> Tensor {
    match (encoder, &obs.images) {
        (Some(encoder), Some(images)) => {
            Tensor::cat(&[encoder.forward(images), obs.state.shallow_clone()], 1)
        }
        _ => obs.state.shallow_clone(),
    }
}

/// D2RL: `layers` linear layers of `hidden` units with SiLU, each fed the concatenation of
/// all earlier outputs and the input (widths in + k * hidden); the output is that
/// concatenation after the last layer.
#[derive(Debug)]
pub struct DenseTrunk {
    layers: Vec<nn::Linear>,
    out_dim: i64,
}

impl DenseTrunk {
    pub fn new(path: &nn::Path, in_dim: usize, hidden: usize, layers: usize) -> Self {
        let (in_dim, hidden) = (in_dim as i64, hidden as i64);
        let layers: Vec<nn::Linear> = (0..layers as i64)
            .map(|k| nn::linear(path / k, in_dim + k * hidden, hidden, Default::default()))
            .collect();
        let out_dim = in_dim + layers.len() as i64 * hidden;
        Self { layers, out_dim }
    }

    pub fn out_dim(&self) -> i64 {
        self.out_dim
    }

    pub fn forward(&self, input: &Tensor) -> Tensor {
        self.layers
            .iter()
            .fold(input.shallow_clone(), |dense, layer| {
                Tensor::cat(&[layer.forward(&dense).silu(), dense], 1)
            })
    }
}

/// The policy's distribution parameters for a batch.
#[derive(Debug)]
pub struct PolicyHeads {
    pub mean: Tensor,
    pub log_std: Tensor,
    /// `[B, 2]` log probabilities of open and close, if the task has a gripper.
    pub gripper_log_probs: Option<Tensor>,
}

/// The actor: its own encoder in the paper's layout (none when it reads the critic's features
/// or there are no images), the trunk, and the mean, log-std and gripper heads.
#[derive(Debug)]
pub struct Actor {
    pub encoder: Option<Encoder>,
    trunk: DenseTrunk,
    mean: nn::Linear,
    log_std: nn::Linear,
    gripper: Option<nn::Linear>,
}

impl Actor {
    pub fn new(
        path: &nn::Path,
        encoder: Option<Encoder>,
        feature_dim: usize,
        shape: &TrunkShape,
        continuous: usize,
        gripper: bool,
    ) -> Self {
        let trunk = DenseTrunk::new(&(path / "trunk"), feature_dim, shape.hidden, shape.layers);
        let out = trunk.out_dim();
        let head =
            |name: &str, n: usize| nn::linear(path / name, out, n as i64, Default::default());
        Self {
            encoder,
            mean: head("mean", continuous),
            log_std: head("log_std", continuous),
            gripper: gripper.then(|| head("gripper", 2)),
            trunk,
        }
    }

    pub fn heads(&self, features: &Tensor) -> PolicyHeads {
        let hidden = self.trunk.forward(features);
        PolicyHeads {
            mean: hidden.apply(&self.mean),
            log_std: hidden.apply(&self.log_std).clamp(LOG_STD_MIN, LOG_STD_MAX),
            gripper_log_probs: self
                .gripper
                .as_ref()
                .map(|head| hidden.apply(head).log_softmax(-1, Kind::Float)),
        }
    }
}

/// Width and depth of a D2RL trunk.
#[derive(Clone, Copy, Debug)]
pub struct TrunkShape {
    pub hidden: usize,
    pub layers: usize,
}

/// One Q network: trunk over features and action, then a linear output.
#[derive(Debug)]
pub struct QNet {
    trunk: DenseTrunk,
    out: nn::Linear,
}

impl QNet {
    pub fn new(path: &nn::Path, in_dim: usize, shape: &TrunkShape) -> Self {
        let trunk = DenseTrunk::new(&(path / "trunk"), in_dim, shape.hidden, shape.layers);
        let out = nn::linear(path / "out", trunk.out_dim(), 1, Default::default());
        Self { trunk, out }
    }

    pub fn forward(&self, features: &Tensor, action: &Tensor) -> Tensor {
        self.trunk
            .forward(&Tensor::cat(&[features, action], 1))
            .apply(&self.out)
    }
}

/// The twin critic: two Q networks and their encoders (one each in the paper's layout, one
/// shared, or none: a target critic of the shared layout reads the online encoder's features,
/// as DrQ-v2).
#[derive(Debug)]
pub struct TwinCritic {
    encoders: Vec<Encoder>,
    q: [QNet; 2],
}

impl TwinCritic {
    pub fn new(path: &nn::Path, encoders: Vec<Encoder>, in_dim: usize, shape: &TrunkShape) -> Self {
        Self {
            encoders,
            q: [
                QNet::new(&(path / "q1"), in_dim, shape),
                QNet::new(&(path / "q2"), in_dim, shape),
            ],
        }
    }

    pub fn has_encoders(&self) -> bool {
        !self.encoders.is_empty()
    }

    /// Each Q network's features of `obs` (the same tensor twice when they share an encoder).
    pub fn features(&self, obs: &ObsTensors) -> [Tensor; 2] {
        match self.encoders.as_slice() {
            [first, second] => [features(Some(first), obs), features(Some(second), obs)],
            [shared] => {
                let f = features(Some(shared), obs);
                [f.shallow_clone(), f]
            }
            _ => [obs.state.shallow_clone(), obs.state.shallow_clone()],
        }
    }

    /// `[Q1, Q2]`, each `[B, 1]`.
    pub fn q_values(&self, features: &[Tensor; 2], action: &Tensor) -> [Tensor; 2] {
        [
            self.q[0].forward(&features[0], action),
            self.q[1].forward(&features[1], action),
        ]
    }
}

/// Draws every variable of `var_store` as PyTorch's default for linear and convolution
/// layers does, uniform in +-1/sqrt(fan_in) for weights and their biases, from `rng` in name
/// order: reproducible and independent of libtorch's global generator and of other threads.
pub fn initialise(var_store: &nn::VarStore, rng: &mut ChaCha8Rng) {
    let variables: BTreeMap<String, Tensor> = var_store.variables().into_iter().collect();
    tch::no_grad(|| {
        for (name, mut value) in variables.iter().map(|(n, v)| (n, v.shallow_clone())) {
            let weight_name = match name.strip_suffix(".bias") {
                Some(layer) => format!("{layer}.weight"),
                None => name.clone(),
            };
            let Some(weight) = variables.get(&weight_name) else {
                continue;
            };
            let shape = weight.size();
            if shape.len() < 2 {
                continue;
            }
            let fan_in = shape[1..].iter().product::<i64>() as f32;
            let bound = 1.0 / fan_in.sqrt();
            let values: Vec<f32> = (0..value.numel())
                .map(|_| rng.random_range(-bound..bound))
                .collect();
            value.copy_(&Tensor::from_slice(&values).view(value.size().as_slice()));
        }
    });
}

/// Sorted `(name, shape)` of a var store's variables.
pub fn variable_shapes(var_store: &nn::VarStore) -> BTreeMap<String, Vec<i64>> {
    var_store
        .variables()
        .into_iter()
        .map(|(name, value)| (name, value.size()))
        .collect()
}

/// Moves every variable of `target` towards the variable of the same name in `online` by
/// `tau` (Polyak averaging).
pub fn polyak(target: &nn::VarStore, online: &nn::VarStore, tau: f64) {
    let online = online.variables();
    tch::no_grad(|| {
        for (name, mut value) in target.variables() {
            let _ = value.lerp_(&online[&name], tau);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use tch::Device;

    #[test]
    fn spatial_softmax_finds_the_column_and_the_row_of_a_peak() {
        let vs = nn::VarStore::new(Device::Cpu);
        let encoder = Encoder::new(&vs.root(), 1, 16);
        // A map that is large at row 0, column 3 only.
        let mut map = vec![0f32; 16];
        map[3] = 50.0;
        let maps = Tensor::from_slice(&map)
            .view([1, 1, 16])
            .expand([1, LAST_CHANNELS, 16], false);
        let attention = maps.softmax(-1, Kind::Float);
        let keypoints = attention.matmul(&encoder.coordinates);
        let (x, y) = (
            keypoints.double_value(&[0, 0, 0]),
            keypoints.double_value(&[0, 0, 1]),
        );
        assert!((x - 1.0).abs() < 1e-6, "x {x}");
        assert!((y + 1.0).abs() < 1e-6, "y {y}");
    }

    #[test]
    fn the_dense_trunk_has_the_d2rl_widths() {
        let vs = nn::VarStore::new(Device::Cpu);
        let trunk = DenseTrunk::new(&vs.root(), 23, 256, 4);
        assert_eq!(trunk.out_dim(), 1047);
        let shapes = variable_shapes(&vs);
        assert_eq!(shapes["0.weight"], [256, 23]);
        assert_eq!(shapes["3.weight"], [256, 791]);
        let out = trunk.forward(&Tensor::zeros([2, 23], (Kind::Float, Device::Cpu)));
        assert_eq!(out.size(), [2, 1047]);
    }

    #[test]
    fn initialisation_follows_the_seed_and_the_fan_in() {
        let build = |seed| {
            let vs = nn::VarStore::new(Device::Cpu);
            let _ = Encoder::new(&vs.root(), 5, 16);
            initialise(&vs, &mut ChaCha8Rng::seed_from_u64(seed));
            vs
        };
        let (a, b, c) = (build(1), build(1), build(2));
        let weight = |vs: &nn::VarStore| vs.variables()["conv1.weight"].shallow_clone();
        assert!(weight(&a).equal(&weight(&b)));
        assert!(!weight(&a).equal(&weight(&c)));
        let bound = 1.0 / (5.0f64 * 64.0).sqrt();
        let max = weight(&a).abs().max().double_value(&[]);
        assert!(
            max <= bound && max > 0.9 * bound,
            "max {max}, bound {bound}"
        );
    }
}
