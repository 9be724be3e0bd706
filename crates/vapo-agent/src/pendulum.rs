//! Gymnasium's Pendulum-v1, its dynamics and reward exactly (in f64 as numpy), with its
//! 200-step time limit: the state-only learning check.
//!
//! The policy's action in [-1, 1] is scaled to the torque range [-2, 2] (as Stable-Baselines3
//! rescales a Box action space).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::env::{EnvStep, Environment};
use crate::obs::{ActionSpec, HybridAction, ObsSpec, Observation};
use crate::AgentError;

pub const MAX_SPEED: f64 = 8.0;
pub const MAX_TORQUE: f64 = 2.0;
pub const DT: f64 = 0.05;
pub const GRAVITY: f64 = 10.0;
pub const MASS: f64 = 1.0;
pub const LENGTH: f64 = 1.0;
/// Gymnasium's TimeLimit for Pendulum-v1.
pub const MAX_EPISODE_STEPS: u32 = 200;

#[derive(Clone, Debug, Default)]
pub struct Pendulum {
    theta: f64,
    theta_dot: f64,
    steps: u32,
}

/// Wraps an angle to [-pi, pi) as Gymnasium's `angle_normalize` (Python's `%` is non-negative).
pub fn angle_normalize(x: f64) -> f64 {
    use std::f64::consts::PI;
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Pendulum {
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets the state (angle from upright, angular velocity).
    pub fn set_state(&mut self, theta: f64, theta_dot: f64) {
        self.theta = theta;
        self.theta_dot = theta_dot;
    }

    pub fn state(&self) -> (f64, f64) {
        (self.theta, self.theta_dot)
    }

    fn observation(&self) -> Observation {
        Observation {
            images: vec![],
            state: vec![
                self.theta.cos() as f32,
                self.theta.sin() as f32,
                self.theta_dot as f32,
            ],
        }
    }

    /// One step with a torque in newton metres: Gymnasium's `step`, returning the reward.
    pub fn step_torque(&mut self, torque: f64) -> f64 {
        let u = torque.clamp(-MAX_TORQUE, MAX_TORQUE);
        let cost =
            angle_normalize(self.theta).powi(2) + 0.1 * self.theta_dot.powi(2) + 0.001 * u.powi(2);
        let new_theta_dot = (self.theta_dot
            + (3.0 * GRAVITY / (2.0 * LENGTH) * self.theta.sin()
                + 3.0 / (MASS * LENGTH * LENGTH) * u)
                * DT)
            .clamp(-MAX_SPEED, MAX_SPEED);
        self.theta += new_theta_dot * DT;
        self.theta_dot = new_theta_dot;
        -cost
    }
}

impl Environment for Pendulum {
    fn obs_spec(&self) -> ObsSpec {
        ObsSpec {
            image_channels: 0,
            state_dim: 3,
        }
    }

    fn action_spec(&self) -> ActionSpec {
        ActionSpec {
            continuous: 1,
            gripper: false,
        }
    }

    /// Gymnasium's reset: angle uniform in [-pi, pi], velocity uniform in [-1, 1].
    fn reset(&mut self, seed: u64) -> Result<Observation, AgentError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.theta = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        self.theta_dot = rng.random_range(-1.0..1.0);
        self.steps = 0;
        Ok(self.observation())
    }

    fn step(&mut self, action: &HybridAction) -> Result<EnvStep, AgentError> {
        action.check(&self.action_spec())?;
        let reward = self.step_torque(f64::from(action.continuous[0]) * MAX_TORQUE);
        self.steps += 1;
        Ok(EnvStep {
            obs: self.observation(),
            reward: reward as f32,
            terminated: false,
            truncated: self.steps >= MAX_EPISODE_STEPS,
            success: false,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_matches_gymnasium() {
        // Gymnasium's formulas at state (1.0, -0.5) and torque 1.5:
        // reward -(1 + 0.025 + 0.00225), new velocity -0.5 + (15 sin 1 + 4.5) 0.05.
        let mut pendulum = Pendulum::new();
        pendulum.set_state(1.0, -0.5);
        let reward = pendulum.step_torque(1.5);
        assert!((reward + 1.02725).abs() < 1e-12, "{reward}");
        let velocity = -0.5 + (15.0 * 1.0f64.sin() + 4.5) * 0.05;
        let (theta, theta_dot) = pendulum.state();
        assert!((theta_dot - velocity).abs() < 1e-12);
        assert!((theta - (1.0 + velocity * 0.05)).abs() < 1e-12);
    }

    #[test]
    fn torque_and_speed_are_clipped_and_the_angle_cost_wraps() {
        let mut pendulum = Pendulum::new();
        pendulum.set_state(3.0 * std::f64::consts::PI, 7.9);
        let reward = pendulum.step_torque(10.0);
        // The angle 3 pi costs as pi; the torque counts as 2.
        let expected = -(std::f64::consts::PI.powi(2) + 0.1 * 7.9f64.powi(2) + 0.001 * 4.0);
        assert!((reward - expected).abs() < 1e-9, "{reward} vs {expected}");
        assert_eq!(pendulum.state().1, MAX_SPEED);
        assert!((angle_normalize(-std::f64::consts::PI) + std::f64::consts::PI).abs() < 1e-12);
    }

    #[test]
    fn episodes_end_by_time_limit_only() {
        let mut pendulum = Pendulum::new();
        pendulum.reset(3).unwrap();
        let action = HybridAction {
            continuous: vec![0.3],
            gripper: None,
        };
        for step in 1..=MAX_EPISODE_STEPS {
            let out = pendulum.step(&action).unwrap();
            assert!(!out.terminated);
            assert_eq!(out.truncated, step == MAX_EPISODE_STEPS);
        }
    }
}
