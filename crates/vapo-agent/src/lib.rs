//! `vapo-agent`: the policy half of VAPO. Here: Soft Actor-Critic for image observations with
//! the paper's networks and hybrid action ([`sac`], [`nets`]), the replay buffer
//! ([`buffer`]), observations and actions ([`obs`]), a generic training loop with exact
//! checkpoints ([`run`]) over any [`env::Environment`], and two learning tasks: Gymnasium's
//! Pendulum-v1 ([`pendulum`]) and a 64 x 64 image reaching task ([`reach`]).
//!
//! On the simulator: [`approach`] (static-camera centres to a target point and the scripted
//! motion above it), [`targets`] (where the approach's candidates come from: the static
//! camera's affordance detector, or ground truth for tests and the bench), [`reward`] (the
//! local policy's reward and the gripper camera's target refinement), [`task`] (one episode of the local task: approach, hand-over, neighbourhood,
//! for VAPO and local-SAC alike), [`eval`] (every object of a set as the target in turn),
//! [`tidy`] (the paper's tidy-up protocol: a table cleared into a bin), [`experiment`] (the
//! paper's claims end to end, with the report), [`policy_run`] (a training run's directory)
//! and [`exported`] (a trained policy's networks on their own, to ship).

pub mod approach;
pub mod bench;
pub mod buffer;
pub mod compare;
pub mod curve_stats;
pub mod env;
pub mod eval;
pub mod experiment;
pub mod exported;
pub mod nets;
pub mod obs;
pub mod pendulum;
pub mod policy_run;
pub mod reach;
pub mod reward;
mod rng;
pub mod run;
pub mod sac;
pub mod targets;
pub mod task;
pub mod tidy;
pub mod trained;

use std::path::PathBuf;

pub use buffer::{Batch, ReplayBuffer};
pub use env::{EnvStep, Environment};
pub use obs::{ActionSpec, Gripper, HybridAction, ObsSpec, ObsTensors, Observation};
pub use run::{mean_return, EpisodeRecord, Trainer};
pub use sac::{EncoderLayout, Losses, Sac, SacConfig};

#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error("invalid setting `{field}`: {reason}")]
    Config { field: &'static str, reason: String },
    #[error("{0}")]
    Shape(String),
    #[error(transparent)]
    Device(#[from] vapo_affordance::model::ModelError),
    #[error("torch: {0}")]
    Torch(#[from] tch::TchError),
    #[error(transparent)]
    Optim(#[from] vapo_nn::optim::OptimError),
    /// A file or directory of a run (run.json, a checkpoint, evals.json, ...) and its problem.
    #[error("{path}: {reason}")]
    Checkpoint { path: PathBuf, reason: String },
    #[error("environment: {0}")]
    Env(Box<dyn std::error::Error + Send + Sync>),
    /// A loss, an action or a weight became NaN or infinite: nothing of it is saved.
    #[error("training diverged at step {step}: {what} (lower the learning rates)")]
    Diverged { step: u64, what: &'static str },
}

impl AgentError {
    /// An error of the env, the task or the object library.
    pub(crate) fn env(error: impl std::error::Error + Send + Sync + 'static) -> Self {
        Self::Env(Box::new(error))
    }
}
