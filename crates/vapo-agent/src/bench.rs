//! Timing of SAC's update, of one action and of one step of the policy's training loop, for
//! `vapo bench nn` (speed is measured there, never in tests).

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use tch::Device;
use vapo_affordance::camera::Camera;
use vapo_affordance::hough::HoughConfig;
use vapo_affordance::inference::AffordanceDetector;
use vapo_affordance::model::{AffordanceModel, ModelConfig};

use crate::buffer::ReplayBuffer;
use crate::env::{EnvStep, Environment};
use crate::obs::{ActionSpec, Gripper, HybridAction, ObsSpec, Observation};
use crate::policy_run::{build_task, PolicyConfig};
use crate::run::Trainer;
use crate::sac::{Sac, SacConfig};
use crate::task::{Method, TargetSource};
use crate::AgentError;

/// The paper's observation (RGB, depth, affordance mask; robot state and target distance)
/// and action (4 continuous and the gripper).
pub const PAPER_OBS: ObsSpec = ObsSpec {
    image_channels: 5,
    state_dim: 7,
};
pub const PAPER_ACTION: ActionSpec = ActionSpec {
    continuous: 4,
    gripper: true,
};

fn random_observation(spec: &ObsSpec, rng: &mut ChaCha8Rng) -> Observation {
    Observation {
        images: (0..spec.image_len()).map(|_| rng.random()).collect(),
        state: (0..spec.state_dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect(),
    }
}

/// Milliseconds of one update (batch sampling excluded) averaged over `reps` after one
/// warm-up, and of one deterministic action, for an agent under `config` with random weights
/// and a buffer of random transitions.
pub fn bench_update(
    config: &SacConfig,
    obs_spec: ObsSpec,
    action_spec: ActionSpec,
    reps: usize,
) -> Result<(f64, f64), AgentError> {
    let mut sac = Sac::new(config.clone(), obs_spec, action_spec, 0)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let transitions = 2 * config.batch_size;
    let mut buffer = ReplayBuffer::new(obs_spec, action_spec, transitions, config.shift_px, 0)?;
    let mut obs = random_observation(&obs_spec, &mut rng);
    for step in 0..transitions {
        let next = random_observation(&obs_spec, &mut rng);
        let action = HybridAction {
            continuous: (0..action_spec.continuous)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect(),
            gripper: action_spec.gripper.then(|| Gripper::from_index(step % 2)),
        };
        buffer.push(&obs, &action, rng.random(), &next, step % 50 == 49, false)?;
        obs = next;
    }
    let mut total = 0.0;
    for rep in 0..=reps {
        let batch = buffer.sample(config.batch_size, sac.device())?;
        let start = Instant::now();
        sac.update(&batch);
        if rep > 0 {
            total += start.elapsed().as_secs_f64();
        }
    }
    let update_ms = 1000.0 * total / reps as f64;
    let act_reps = 10 * reps;
    sac.act(&obs, true)?;
    let start = Instant::now();
    for _ in 0..act_reps {
        sac.act(&obs, true)?;
    }
    let act_ms = 1000.0 * start.elapsed().as_secs_f64() / act_reps as f64;
    Ok((update_ms, act_ms))
}

/// Milliseconds of the policy's training loop on the lift task, measured after the first
/// updates have run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AgentStepTiming {
    /// One local-policy step: the stochastic action, the env step with both cameras rendered,
    /// the gripper camera's model and voting (VAPO), the replay push and one update.
    pub step_ms: f64,
    /// One episode start: a reset, the static camera's detection and the model-based approach.
    pub start_ms: f64,
    pub steps: u64,
    pub episodes: u64,
}

/// Times `steps` steps of `method`'s training loop under `config` (its batch, layout and
/// gradient steps) on the default lift scenes, with untrained affordance models of the
/// default architecture: their cost is a trained model's, but their centres are noise, so
/// episodes start from the objects' true grasp regions (the ground-truth ablation; the
/// timing does not depend on where the target is).
pub fn bench_agent_step(
    config: &SacConfig,
    method: Method,
    steps: u64,
) -> Result<AgentStepTiming, AgentError> {
    let detector = |camera: Camera| -> Result<AffordanceDetector, AgentError> {
        let model = AffordanceModel::new(ModelConfig::for_camera(camera), Device::Cpu, 0)
            .map_err(AgentError::env)?;
        AffordanceDetector::new(model, HoughConfig::for_camera(camera)).map_err(AgentError::env)
    };
    let mut policy = PolicyConfig {
        method,
        ..PolicyConfig::default()
    };
    policy.task.target_source = TargetSource::GroundTruthAblation;
    let gripper = match method {
        Method::Vapo => Some(detector(Camera::Gripper)?),
        Method::LocalSac => None,
    };
    let task = build_task(&policy, detector(Camera::Static)?, gripper)?;
    let mut env = TimedResets {
        inner: task,
        resets: 0,
        reset_s: 0.0,
    };
    let sac = SacConfig {
        learning_starts: config.batch_size as u64,
        ..config.clone()
    };
    let mut trainer = Trainer::new(sac.clone(), env.obs_spec(), env.action_spec(), 0)?;
    // Random actions fill one batch, and a few updates run before the clock starts.
    let warm_up = sac.learning_starts + 5;
    while trainer.step() < warm_up {
        trainer.run_episode(&mut env, warm_up)?;
    }
    env.resets = 0;
    env.reset_s = 0.0;
    let first = trainer.step();
    let started = Instant::now();
    while trainer.step() < first + steps {
        trainer.run_episode(&mut env, first + steps)?;
    }
    let total_s = started.elapsed().as_secs_f64();
    let timed = trainer.step() - first;
    Ok(AgentStepTiming {
        step_ms: 1e3 * (total_s - env.reset_s) / timed as f64,
        start_ms: 1e3 * env.reset_s / env.resets.max(1) as f64,
        steps: timed,
        episodes: env.resets,
    })
}

/// An env whose resets are timed apart from its steps.
struct TimedResets<E> {
    inner: E,
    resets: u64,
    reset_s: f64,
}

impl<E: Environment> Environment for TimedResets<E> {
    fn obs_spec(&self) -> ObsSpec {
        self.inner.obs_spec()
    }

    fn action_spec(&self) -> ActionSpec {
        self.inner.action_spec()
    }

    fn reset(&mut self, seed: u64) -> Result<Observation, AgentError> {
        let started = Instant::now();
        let obs = self.inner.reset(seed);
        self.reset_s += started.elapsed().as_secs_f64();
        self.resets += 1;
        obs
    }

    fn step(&mut self, action: &HybridAction) -> Result<EnvStep, AgentError> {
        self.inner.step(action)
    }

    fn take_failed_starts(&mut self) -> u32 {
        self.inner.take_failed_starts()
    }
}
