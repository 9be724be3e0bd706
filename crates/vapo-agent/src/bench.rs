//! Timing of SAC's update, of one action and of one step of the policy's training loop, for
//! `vapo bench nn` (speed is measured there, never in tests).

use std::collections::BTreeMap;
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
use crate::sac::{Sac, SacConfig, UpdatePart};
use crate::targets::GroundTruthTargets;
use crate::task::Method;
use crate::AgentError;
use vapo_sim::control::Action;
use vapo_sim::env::{Cameras, Env};
use vapo_sim::render::Camera as RenderCamera;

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

/// One update and what surrounds it, in milliseconds.
#[derive(Clone, Debug, PartialEq)]
pub struct UpdateTiming {
    /// One update, batch sampling excluded.
    pub update_ms: f64,
    /// Each part of an update ([`UpdatePart`]), timed within the same updates.
    pub parts_ms: Vec<(UpdatePart, f64)>,
    /// One transition pushed into the replay.
    pub replay_push_ms: f64,
    /// One batch sampled (with the random shift) onto the device.
    pub replay_sample_ms: f64,
    /// One deterministic action (evaluation), and one sampled (training).
    pub act_ms: f64,
    pub act_sample_ms: f64,
}

/// [`UpdateTiming`] for an agent under `config` with random weights and a buffer of random
/// transitions, averaged over `reps` updates after one warm-up.
pub fn bench_update(
    config: &SacConfig,
    obs_spec: ObsSpec,
    action_spec: ActionSpec,
    reps: usize,
) -> Result<UpdateTiming, AgentError> {
    let reps = reps.max(1);
    let mut sac = Sac::new(config.clone(), obs_spec, action_spec, 0)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let transitions = 2 * config.batch_size;
    let mut buffer = ReplayBuffer::new(obs_spec, action_spec, transitions, config.shift_px, 0)?;
    let mut obs = random_observation(&obs_spec, &mut rng);
    let mut push_s = 0.0;
    for step in 0..transitions {
        let next = random_observation(&obs_spec, &mut rng);
        let action = HybridAction {
            continuous: (0..action_spec.continuous)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect(),
            gripper: action_spec.gripper.then(|| Gripper::from_index(step % 2)),
        };
        let reward = rng.random();
        let start = Instant::now();
        buffer.push(&obs, &action, reward, &next, step % 50 == 49, false)?;
        push_s += start.elapsed().as_secs_f64();
        obs = next;
    }
    let (mut update_s, mut sample_s) = (0.0, 0.0);
    let mut parts_s: BTreeMap<UpdatePart, f64> = BTreeMap::new();
    for rep in 0..=reps {
        let start = Instant::now();
        let batch = buffer.sample(config.batch_size, sac.device())?;
        let sampled = start.elapsed().as_secs_f64();
        let start = Instant::now();
        sac.update(&batch);
        let updated = start.elapsed().as_secs_f64();
        let mut last = Instant::now();
        let mut parts = Vec::with_capacity(UpdatePart::ALL.len());
        sac.update_marked(&batch, &mut |part| {
            parts.push((part, last.elapsed().as_secs_f64()));
            last = Instant::now();
        });
        if rep > 0 {
            sample_s += sampled;
            update_s += updated;
            for (part, seconds) in parts {
                *parts_s.entry(part).or_default() += seconds;
            }
        }
    }
    let ms = |seconds: f64, n: usize| 1000.0 * seconds / n as f64;
    let act_ms = |sac: &mut Sac, deterministic: bool| -> Result<f64, AgentError> {
        let act_reps = 10 * reps;
        sac.act(&obs, deterministic)?;
        let start = Instant::now();
        for _ in 0..act_reps {
            sac.act(&obs, deterministic)?;
        }
        Ok(ms(start.elapsed().as_secs_f64(), act_reps))
    };
    Ok(UpdateTiming {
        update_ms: ms(update_s, reps),
        parts_ms: parts_s
            .into_iter()
            .map(|(part, seconds)| (part, ms(seconds, reps)))
            .collect(),
        replay_push_ms: ms(push_s, transitions),
        replay_sample_ms: ms(sample_s, reps),
        act_ms: act_ms(&mut sac, true)?,
        act_sample_ms: act_ms(&mut sac, false)?,
    })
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
    /// Parts of a step timed on their own in the task's env, in a scene of the run: one
    /// control step's physics and control with no camera rendered, and one render of each
    /// camera.
    pub physics_ms: f64,
    pub render_static_ms: f64,
    pub render_gripper_ms: f64,
}

/// Times `steps` steps of `method`'s training loop under `config` (its batch, layout and
/// gradient steps) on the default lift scenes, VAPO's with an untrained gripper-camera
/// affordance model of the default architecture (its cost is a trained model's). Episodes
/// start from the objects' true grasp regions ([`GroundTruthTargets`]): an untrained static
/// model's centres are noise, and a step's timing does not depend on where the target is.
pub fn bench_agent_step(
    config: &SacConfig,
    method: Method,
    steps: u64,
) -> Result<AgentStepTiming, AgentError> {
    let policy = PolicyConfig {
        method,
        ..PolicyConfig::default()
    };
    let gripper = match method {
        Method::Vapo => {
            let camera = Camera::Gripper;
            let model = AffordanceModel::new(ModelConfig::for_camera(camera), Device::Cpu, 0)
                .map_err(AgentError::env)?;
            Some(
                AffordanceDetector::new(model, HoughConfig::for_camera(camera))
                    .map_err(AgentError::env)?,
            )
        }
        Method::LocalSac => None,
    };
    let task = build_task(&policy, Box::new(GroundTruthTargets), gripper)?;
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
    let parts = bench_env_parts(env.inner.task.env_mut(), steps.max(1) as usize)?;
    Ok(AgentStepTiming {
        step_ms: 1e3 * (total_s - env.reset_s) / timed as f64,
        start_ms: 1e3 * env.reset_s / env.resets.max(1) as f64,
        steps: timed,
        episodes: env.resets,
        physics_ms: parts[0],
        render_static_ms: parts[1],
        render_gripper_ms: parts[2],
    })
}

/// Milliseconds of one control step without rendering (random pickup motions with the
/// gripper open, so that no lift ends the episode), and of one render of the static and of
/// the gripper camera, in a fresh scene of `env` after those steps.
fn bench_env_parts(env: &mut Env, reps: usize) -> Result<[f64; 3], AgentError> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    env.set_rendered(Cameras::NONE).map_err(AgentError::env)?;
    env.reset(0).map_err(AgentError::env)?;
    let mut physics_s = 0.0;
    for _ in 0..reps {
        let mut values: [f64; 5] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
        values[4] = 1.0;
        let start = Instant::now();
        let step = env.step(&Action::Pickup(values)).map_err(AgentError::env)?;
        physics_s += start.elapsed().as_secs_f64();
        if step.terminated || step.truncated {
            env.reset(rng.random()).map_err(AgentError::env)?;
        }
    }
    let configured = Cameras::configured(&env.config().render);
    env.set_rendered(configured).map_err(AgentError::env)?;
    let world = env.world().expect("reset");
    let items = world.render_items();
    let rig = env.camera_rig();
    let gripper_camera = rig.gripper_camera(&world.tcp_pose());
    let render_ms = |camera: &RenderCamera| {
        let start = Instant::now();
        for _ in 0..reps {
            std::hint::black_box(env.renderer().render(camera, &items));
        }
        1e3 * start.elapsed().as_secs_f64() / reps as f64
    };
    let render_static_ms = render_ms(&rig.static_camera);
    let render_gripper_ms = render_ms(&gripper_camera);
    Ok([
        1e3 * physics_s / reps as f64,
        render_static_ms,
        render_gripper_ms,
    ])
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
