//! The environment interface the training loop drives: Pendulum, the image task and the
//! simulator's tasks alike.

use crate::obs::{ActionSpec, HybridAction, ObsSpec, Observation};
use crate::AgentError;

/// The outcome of one step.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvStep {
    pub obs: Observation,
    pub reward: f32,
    /// A terminal state: the value of what follows is 0.
    pub terminated: bool,
    /// Cut by a time limit (or anything else that is not the task's end): SAC bootstraps.
    pub truncated: bool,
    /// The task's own success test passed in this step.
    pub success: bool,
}

/// An episodic task with the hybrid action.
pub trait Environment {
    fn obs_spec(&self) -> ObsSpec;
    fn action_spec(&self) -> ActionSpec;
    /// Starts an episode whose random draws all follow `seed`.
    fn reset(&mut self, seed: u64) -> Result<Observation, AgentError>;
    fn step(&mut self, action: &HybridAction) -> Result<EnvStep, AgentError>;
    /// Attempts that ended before the policy could act (VAPO's approach found no target or
    /// could not reach it) since the last call; each is a failed episode of its own.
    fn take_failed_starts(&mut self) -> u32 {
        0
    }
}
