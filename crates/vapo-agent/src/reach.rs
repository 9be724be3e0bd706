//! A small image task for the image path's learning check: a point moves in the unit square
//! towards a red disc that only the 3 x 64 x 64 image shows, and closes the gripper on it.
//!
//! State: the point's (x, y). Action: a velocity in [-1, 1]^2 (0.1 per step at most) and the
//! gripper. Reward per step: minus the distance to the target; closing within
//! [`GRASP_RADIUS`] ends the episode with [`SUCCESS_REWARD`], closing elsewhere costs
//! [`MISS_PENALTY`]. Episodes are cut after [`MAX_EPISODE_STEPS`].

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::env::{EnvStep, Environment};
use crate::obs::{ActionSpec, Gripper, HybridAction, ObsSpec, Observation, IMAGE_SIZE};
use crate::AgentError;

pub const MAX_EPISODE_STEPS: u32 = 25;
pub const SPEED: f32 = 0.1;
pub const GRASP_RADIUS: f32 = 0.15;
pub const SUCCESS_REWARD: f32 = 5.0;
pub const MISS_PENALTY: f32 = 0.2;
/// The disc's radius in pixels.
const DISC_PX: f32 = 5.0;

#[derive(Clone, Debug, Default)]
pub struct ReachTarget {
    position: [f32; 2],
    target: [f32; 2],
    steps: u32,
    /// Whether the last episode ended by a successful close.
    succeeded: bool,
}

impl ReachTarget {
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether the episode so far ended with the gripper closed on the target.
    pub fn succeeded(&self) -> bool {
        self.succeeded
    }

    fn distance(&self) -> f32 {
        (self.position[0] - self.target[0]).hypot(self.position[1] - self.target[1])
    }

    /// The target drawn as a red disc on a grey background; x runs along columns, y along rows,
    /// [-1, 1] over the image.
    fn image(&self) -> Vec<u8> {
        let plane = IMAGE_SIZE * IMAGE_SIZE;
        let mut image = vec![60u8; 3 * plane];
        let to_pixel = |v: f32| (v + 1.0) * 0.5 * (IMAGE_SIZE as f32 - 1.0);
        let (cx, cy) = (to_pixel(self.target[0]), to_pixel(self.target[1]));
        for row in 0..IMAGE_SIZE {
            for column in 0..IMAGE_SIZE {
                if (column as f32 - cx).hypot(row as f32 - cy) <= DISC_PX {
                    let i = row * IMAGE_SIZE + column;
                    image[i] = 230;
                    image[plane + i] = 30;
                    image[2 * plane + i] = 30;
                }
            }
        }
        image
    }

    fn observation(&self) -> Observation {
        Observation {
            images: self.image(),
            state: self.position.to_vec(),
        }
    }
}

impl Environment for ReachTarget {
    fn obs_spec(&self) -> ObsSpec {
        ObsSpec {
            image_channels: 3,
            state_dim: 2,
        }
    }

    fn action_spec(&self) -> ActionSpec {
        ActionSpec {
            continuous: 2,
            gripper: true,
        }
    }

    /// Point and target uniform in [-0.8, 0.8]^2, at least 0.4 apart.
    fn reset(&mut self, seed: u64) -> Result<Observation, AgentError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut draw = || [rng.random_range(-0.8..0.8), rng.random_range(-0.8..0.8)];
        self.position = draw();
        self.target = draw();
        while self.distance() < 0.4 {
            self.target = draw();
        }
        self.steps = 0;
        self.succeeded = false;
        Ok(self.observation())
    }

    fn step(&mut self, action: &HybridAction) -> Result<EnvStep, AgentError> {
        action.check(&self.action_spec())?;
        for (p, v) in self.position.iter_mut().zip(&action.continuous) {
            *p = (*p + SPEED * v).clamp(-1.0, 1.0);
        }
        self.steps += 1;
        let distance = self.distance();
        let closed = action.gripper == Some(Gripper::Close);
        self.succeeded = closed && distance < GRASP_RADIUS;
        let reward = -distance
            + if self.succeeded {
                SUCCESS_REWARD
            } else if closed {
                -MISS_PENALTY
            } else {
                0.0
            };
        Ok(EnvStep {
            obs: self.observation(),
            reward,
            terminated: self.succeeded,
            truncated: !self.succeeded && self.steps >= MAX_EPISODE_STEPS,
            success: self.succeeded,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_image_shows_the_target_where_it_is() {
        let mut task = ReachTarget::new();
        let obs = task.reset(5).unwrap();
        let plane = IMAGE_SIZE * IMAGE_SIZE;
        let red: Vec<usize> = (0..plane).filter(|&i| obs.images[i] == 230).collect();
        assert!(!red.is_empty());
        let mean_column =
            red.iter().map(|i| (i % IMAGE_SIZE) as f32).sum::<f32>() / red.len() as f32;
        let expected = (task.target[0] + 1.0) * 0.5 * 63.0;
        assert!(
            (mean_column - expected).abs() < 1.0,
            "{mean_column} vs {expected}"
        );
    }

    #[test]
    fn closing_on_the_target_succeeds_and_ends_the_episode() {
        let mut task = ReachTarget::new();
        task.reset(1).unwrap();
        let mut last = None;
        for _ in 0..MAX_EPISODE_STEPS {
            let (dx, dy) = (
                task.target[0] - task.position[0],
                task.target[1] - task.position[1],
            );
            let scale = (dx.abs().max(dy.abs()) / SPEED).max(1.0);
            let near = task.distance() < 0.05;
            let step = task
                .step(&HybridAction {
                    continuous: vec![dx / scale / SPEED, dy / scale / SPEED],
                    gripper: Some(if near { Gripper::Close } else { Gripper::Open }),
                })
                .unwrap();
            let done = step.terminated || step.truncated;
            last = Some(step);
            if done {
                break;
            }
        }
        let last = last.unwrap();
        assert!(last.terminated && task.succeeded());
        assert!(last.reward > SUCCESS_REWARD - 0.1);
    }
}
