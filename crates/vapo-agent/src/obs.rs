//! What the policy sees and does: observations (u8 images and a state vector), the hybrid
//! action (a continuous part in [-1, 1] and an optional gripper open/close), and their
//! conversion to tensors.

use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use crate::AgentError;

/// The side of the square observation images.
pub const IMAGE_SIZE: usize = 64;

/// The shape of an observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObsSpec {
    /// Image channels of `IMAGE_SIZE` x `IMAGE_SIZE` (0: a state-only observation). The paper's
    /// gripper camera gives 5: RGB, quantised depth and the affordance mask (4 without it).
    pub image_channels: usize,
    /// Length of the low-dimensional state vector.
    pub state_dim: usize,
}

impl ObsSpec {
    pub fn image_len(&self) -> usize {
        self.image_channels * IMAGE_SIZE * IMAGE_SIZE
    }

    pub fn has_images(&self) -> bool {
        self.image_channels > 0
    }
}

/// One observation: channel-major u8 images (`ObsSpec::image_len` bytes, empty when the spec
/// has none) and the state vector.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    pub images: Vec<u8>,
    pub state: Vec<f32>,
}

impl Observation {
    /// Checks the sizes against `spec` and that the state is finite.
    pub fn check(&self, spec: &ObsSpec) -> Result<(), AgentError> {
        if self.images.len() != spec.image_len() {
            return Err(AgentError::Shape(format!(
                "observation images have {} bytes, the spec needs {} ({} channels of {IMAGE_SIZE}x{IMAGE_SIZE})",
                self.images.len(),
                spec.image_len(),
                spec.image_channels
            )));
        }
        if self.state.len() != spec.state_dim {
            return Err(AgentError::Shape(format!(
                "observation state has {} values, the spec needs {}",
                self.state.len(),
                spec.state_dim
            )));
        }
        if let Some(bad) = self.state.iter().find(|v| !v.is_finite()) {
            return Err(AgentError::Shape(format!("observation state holds {bad}")));
        }
        Ok(())
    }
}

/// Metric depth quantised to u8 over `[near, far]` metres (255 at `far` and beyond), the form
/// the replay buffer stores: 1 / 255 of the range per level, e.g. 2 mm over a 0.5 m range.
pub fn quantise_depth(depth_m: f32, near: f32, far: f32) -> u8 {
    let unit = ((depth_m - near) / (far - near)).clamp(0.0, 1.0);
    (unit * 255.0).round() as u8
}

/// A batch of observations on the network's device: images as floats in [-1, 1]
/// (x / 255, then mean 0.5 and std 0.5, as the authors' transforms), `[B, C, 64, 64]`, and
/// states `[B, S]`.
#[derive(Debug)]
pub struct ObsTensors {
    pub images: Option<Tensor>,
    pub state: Tensor,
}

impl ObsTensors {
    /// Builds a batch from `batch` observations laid out one after another: `images` holds
    /// `batch * spec.image_len()` bytes and `state` `batch * spec.state_dim` values.
    pub fn from_flat(
        spec: &ObsSpec,
        batch: usize,
        images: &[u8],
        state: &[f32],
        device: Device,
    ) -> Self {
        let side = IMAGE_SIZE as i64;
        // In place on the one float copy: the same values as `x / 127.5 - 1.0` without two
        // more batch-sized allocations.
        let images = spec.has_images().then(|| {
            let mut images = Tensor::from_slice(images)
                .to_device(device)
                .view([batch as i64, spec.image_channels as i64, side, side])
                .to_kind(Kind::Float);
            let _ = images.divide_scalar_(127.5).subtract_scalar_(1.0);
            images
        });
        let state = Tensor::from_slice(state)
            .to_device(device)
            .view([batch as i64, spec.state_dim as i64]);
        Self { images, state }
    }

    /// A batch of one observation.
    pub fn single(spec: &ObsSpec, observation: &Observation, device: Device) -> Self {
        Self::from_flat(spec, 1, &observation.images, &observation.state, device)
    }
}

/// The gripper command of a hybrid action.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Gripper {
    Open,
    Close,
}

impl Gripper {
    /// The class index of the policy's two-way head: 0 open, 1 close.
    pub fn index(self) -> usize {
        match self {
            Gripper::Open => 0,
            Gripper::Close => 1,
        }
    }

    pub fn from_index(index: usize) -> Self {
        if index == 0 {
            Gripper::Open
        } else {
            Gripper::Close
        }
    }

    /// The value the critic sees and vapo-sim's pickup action takes: +1 open, -1 close.
    pub fn signed(self) -> f32 {
        match self {
            Gripper::Open => 1.0,
            Gripper::Close => -1.0,
        }
    }
}

/// What the policy outputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionSpec {
    /// Dimensions of the continuous part, each in [-1, 1].
    pub continuous: usize,
    /// Whether a two-way gripper open/close command comes with it.
    pub gripper: bool,
}

impl ActionSpec {
    /// |A|, the dimension SAC's target entropy counts (the gripper is one).
    pub fn dim(&self) -> usize {
        self.continuous + usize::from(self.gripper)
    }
}

/// A hybrid action: the continuous part in [-1, 1] and the gripper command if the task has one.
#[derive(Clone, Debug, PartialEq)]
pub struct HybridAction {
    pub continuous: Vec<f32>,
    pub gripper: Option<Gripper>,
}

impl HybridAction {
    /// Checks the action against `spec`: sizes, finiteness and the [-1, 1] range.
    pub fn check(&self, spec: &ActionSpec) -> Result<(), AgentError> {
        if self.continuous.len() != spec.continuous || self.gripper.is_some() != spec.gripper {
            return Err(AgentError::Shape(format!(
                "action has {} continuous values and {} gripper command, the spec needs {} and {}",
                self.continuous.len(),
                if self.gripper.is_some() { "a" } else { "no" },
                spec.continuous,
                if spec.gripper { "one" } else { "none" }
            )));
        }
        if let Some(bad) = self
            .continuous
            .iter()
            .find(|v| !(v.is_finite() && v.abs() <= 1.0))
        {
            return Err(AgentError::Shape(format!(
                "action value {bad} is not in [-1, 1]"
            )));
        }
        Ok(())
    }

    /// The continuous part followed by the signed gripper value: the critic's action input.
    pub fn critic_input(&self) -> Vec<f32> {
        let mut values = self.continuous.clone();
        values.extend(self.gripper.map(Gripper::signed));
        values
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn images_are_scaled_to_minus_one_one_in_channel_major_order() {
        let spec = ObsSpec {
            image_channels: 2,
            state_dim: 1,
        };
        let mut images = vec![0u8; spec.image_len()];
        images[IMAGE_SIZE * IMAGE_SIZE + 3] = 255;
        let obs = Observation {
            images,
            state: vec![0.5],
        };
        obs.check(&spec).unwrap();
        let tensors = ObsTensors::single(&spec, &obs, Device::Cpu);
        let images = tensors.images.unwrap();
        assert_eq!(images.size(), [1, 2, 64, 64]);
        assert_eq!(images.double_value(&[0, 1, 0, 3]), 1.0);
        assert_eq!(images.double_value(&[0, 0, 0, 3]), -1.0);
        assert_eq!(tensors.state.size(), [1, 1]);
    }

    #[test]
    fn wrong_sizes_and_bad_values_are_named() {
        let spec = ObsSpec {
            image_channels: 0,
            state_dim: 3,
        };
        let obs = Observation {
            images: vec![],
            state: vec![0.0, 1.0],
        };
        assert!(obs
            .check(&spec)
            .unwrap_err()
            .to_string()
            .contains("2 values"));
        let action_spec = ActionSpec {
            continuous: 2,
            gripper: true,
        };
        let action = HybridAction {
            continuous: vec![0.0, f32::NAN],
            gripper: Some(Gripper::Close),
        };
        assert!(action
            .check(&action_spec)
            .unwrap_err()
            .to_string()
            .contains("NaN"));
        let action = HybridAction {
            continuous: vec![0.0, 0.5],
            gripper: None,
        };
        assert!(action.check(&action_spec).is_err());
    }

    #[test]
    fn depth_is_quantised_over_its_range() {
        assert_eq!(quantise_depth(0.1, 0.1, 0.6), 0);
        assert_eq!(quantise_depth(0.35, 0.1, 0.6), 128);
        assert_eq!(quantise_depth(2.0, 0.1, 0.6), 255);
    }
}
