//! One episode of the local task, as the policy sees it: the static camera's affordance picks
//! a target, the scripted approach brings the gripper above it, and the local policy then
//! acts inside a neighbourhood of the target until it succeeds, leaves, or runs out of steps.
//!
//! Two tasks, read from the env's config: the lift (the 5-D pickup action; success is the
//! simulator's lift test) and the drawer (the 7-D relative action, the paper's choice there;
//! success is the simulator's drawer-open test), whose target is the handle. Opening the
//! drawer carries the handle farther than the neighbourhood's radius, so while the gripper is
//! closed on something (its measured width says so, as on a real robot) the target moves with
//! the hand.
//!
//! VAPO and local-SAC are the same loop with a [`Method`] switch: VAPO adds the gripper
//! camera's affordance mask as an image channel, the distance to the target as a state input,
//! the shaping reward, and refines the target from the gripper camera every step. The policy
//! never reads ground truth: targets come from the affordance models (the task's
//! [`TargetDetector`], which only tests and the bench replace with the simulator's ground
//! truth), success from the simulator's own test.

use nalgebra::Point3;
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use vapo_affordance::inference::{AffordanceDetector, InferenceError};
use vapo_sim::control::{tcp_yaw, Action, ActionMode};
use vapo_sim::env::{Cameras, Env, EnvError, Obs, RobotState, Step, TaskKind};
use vapo_sim::math::UnitQuaternion;

use crate::approach::{approach, choose_target, ApproachConfig, ApproachFailure, TargetChoice};
use crate::env::{EnvStep, Environment};
use crate::obs::{quantise_depth, ActionSpec, HybridAction, ObsSpec, Observation, IMAGE_SIZE};
use crate::reward::{refine_target, RewardConfig, Shaping};
use crate::targets::TargetDetector;
use crate::AgentError;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Affordance-guided: mask channel, distance input, shaping reward, target refinement.
    Vapo,
    /// The baseline: the same approach and neighbourhood, sparse reward, RGB-D only.
    LocalSac,
}

impl Method {
    /// The method's name in plots and reports.
    pub fn label(self) -> &'static str {
        match self {
            Self::Vapo => "VAPO",
            Self::LocalSac => "local-SAC",
        }
    }
}

vapo_io::named_by_serde!(Method, "agent");

/// Which of the static camera's centres a training episode approaches (evaluation always
/// takes the most robust, or the one nearest the named object).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrainingTarget {
    /// Uniformly at random, as the authors train: every afforded region gets tried.
    Random,
    /// The most robust, as evaluation chooses: for a scene whose task has one region that a
    /// binary model cannot tell from the rest (the drawer's handle beside the objects that
    /// its play also grasped), so that training episodes start where evaluation's do.
    MostRobust,
}

impl TrainingTarget {
    fn choice(self) -> TargetChoice {
        match self {
            Self::Random => TargetChoice::Random,
            Self::MostRobust => TargetChoice::MostRobust,
        }
    }
}

/// Settings of the local task around the env.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskConfig {
    pub approach: ApproachConfig,
    pub reward: RewardConfig,
    pub training_target: TrainingTarget,
    /// Radius of the sphere around the target the local policy acts in (the authors' 0.10 m).
    pub neighbourhood_radius: f64,
    /// Local-policy steps per episode (the paper's 100).
    pub max_policy_steps: usize,
    /// Relative action (the drawer): a step whose gripper command differs from the last one
    /// holds the hand still until the fingers stop (at most [`SETTLE_STEPS`] control steps),
    /// so that one policy step opens or closes the hand, as the authors' simulated gripper
    /// (fingers at 1 m/s) does within about a control step; vapo's fingers move at
    /// `physics.finger_speed` and take about 9 steps to shut on the handle.
    pub gripper_settles: bool,
}

impl Default for TaskConfig {
    fn default() -> Self {
        Self {
            approach: ApproachConfig::default(),
            reward: RewardConfig::default(),
            training_target: TrainingTarget::Random,
            neighbourhood_radius: 0.1,
            max_policy_steps: 100,
            gripper_settles: false,
        }
    }
}

impl TaskConfig {
    pub fn validate(&self) -> Result<(), String> {
        self.approach.validate()?;
        self.reward.validate()?;
        if !(self.neighbourhood_radius.is_finite() && self.neighbourhood_radius > 0.0) {
            return Err(format!(
                "neighbourhood_radius must be finite and positive, got {}",
                self.neighbourhood_radius
            ));
        }
        vapo_io::range::count("max_policy_steps", self.max_policy_steps, 1, 1_000_000)?;
        Ok(())
    }

    /// The env step limit that leaves room for the approach and the local episode.
    pub fn env_max_steps(&self) -> usize {
        let per_policy_step = if self.gripper_settles {
            1 + SETTLE_STEPS
        } else {
            1
        };
        self.approach.max_steps() + self.max_policy_steps * per_policy_step
    }
}

#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error("affordance detection: {0}")]
    Inference(#[from] InferenceError),
    #[error("the env renders no {0} camera, which the local task needs")]
    MissingCamera(&'static str),
    #[error(
        "the env's task is {0:?}: the local task is the lift (pickup actions) or the drawer \
         (relative actions)"
    )]
    UnsupportedTask(TaskKind),
    #[error("invalid task setting: {0}")]
    Config(String),
    #[error(
        "step() called outside an episode: call reset() and check that the approach succeeded"
    )]
    NotInEpisode,
}

/// What the local policy observes (all of it available on a real robot).
#[derive(Clone, Debug, PartialEq)]
pub struct LocalObs {
    /// Gripper-camera RGB, row-major H x W x 3.
    pub rgb: Vec<u8>,
    /// Gripper-camera depth, metres, row-major H x W.
    pub depth: Vec<f32>,
    /// VAPO only: the gripper affordance model's foreground mask (0 or 1), H x W.
    pub mask: Option<Vec<u8>>,
    pub height: usize,
    pub width: usize,
    /// Lift: TCP x, y, z, yaw, gripper width, last gripper action (+1 open, -1 close).
    /// Drawer: TCP x, y, z, the TCP's rotation from its hand-over orientation as a rotation
    /// vector (3; the relative action turns the hand about every axis, and Euler angles of a
    /// top-down hand wrap at +-pi), gripper width, last gripper action. For VAPO then the
    /// distance to the target.
    pub state: Vec<f32>,
}

/// One local-policy step.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskStep {
    pub obs: LocalObs,
    pub reward: f64,
    /// Success, or the TCP left the neighbourhood.
    pub terminated: bool,
    /// Out of local-policy steps.
    pub truncated: bool,
    pub success: bool,
    pub left_neighbourhood: bool,
    /// The gripper is closed on something (proprioception: commanded closed, fingers stopped
    /// apart).
    pub holding: bool,
    /// The TCP's distance to the target after the step, metres.
    pub distance: f64,
}

/// How an episode started.
#[derive(Clone, Debug, PartialEq)]
pub enum Start {
    /// The local policy takes over with this observation.
    Ready {
        obs: LocalObs,
        approach_steps: usize,
    },
    /// The approach failed; the episode is over and counts as a failure.
    Failed(ApproachFailure),
}

/// The local task around an env. The env must render both cameras; its step limit is raised
/// to leave room for the approach.
pub struct LocalTask {
    env: Env,
    /// The env's task: lift or drawer.
    kind: TaskKind,
    method: Method,
    config: TaskConfig,
    /// The learner's discount (a potential-based R_aff uses it).
    discount: f64,
    /// The static camera's target candidates.
    targets: Box<dyn TargetDetector>,
    /// VAPO only.
    gripper_detector: Option<AffordanceDetector>,
    episode: Option<Episode>,
}

struct Episode {
    target: Point3<f64>,
    steps: usize,
    last_gripper: f32,
    /// The TCP position and the gripper width after the last step (proprioception).
    tcp: Point3<f64>,
    gripper_width: f64,
    /// The TCP orientation at the hand-over.
    handover_rotation: UnitQuaternion<f64>,
}

/// A closed gripper whose fingers have stopped at least this far apart holds something
/// (metres)...
const HELD_WIDTH: f64 = 0.005;
/// ...stopped meaning their width changed less than this in the last control step (free
/// fingers close or open about 6.7 mm a step).
const STALLED_CLOSING: f64 = 0.001;

/// Runs `f` with `env` rendering only those of `cameras` that it is configured to render,
/// then restores the configured cameras, so that a caller's own resets and steps of the
/// task's env render them all.
fn with_cameras<T>(
    env: &mut Env,
    cameras: Cameras,
    f: impl FnOnce(&mut Env) -> Result<T, TaskError>,
) -> Result<T, TaskError> {
    let configured = Cameras::configured(&env.config().render);
    env.set_rendered(cameras.and(configured))?;
    let result = f(env);
    env.set_rendered(configured)?;
    result
}

/// Control steps a settling gripper change may hold the hand still for (fully open to shut
/// takes 12 at the default finger speed).
pub const SETTLE_STEPS: usize = 15;

/// Whether the gripper is closed on something, from proprioception alone: commanded closed,
/// its fingers stopped apart.
fn holds_something(robot: &RobotState, previous_width: f64) -> bool {
    robot.gripper_closed
        && robot.gripper_width >= HELD_WIDTH
        && previous_width - robot.gripper_width < STALLED_CLOSING
}

impl LocalTask {
    /// `targets` gives the approach's candidates (the static camera's affordance detector for
    /// the method); `gripper_detector` is required for VAPO and ignored by local-SAC;
    /// `discount` is the learner's (SAC's gamma).
    pub fn new(
        env: Env,
        method: Method,
        config: TaskConfig,
        discount: f64,
        targets: Box<dyn TargetDetector>,
        gripper_detector: Option<AffordanceDetector>,
    ) -> Result<Self, TaskError> {
        config.validate().map_err(TaskError::Config)?;
        if !(0.0..=1.0).contains(&discount) {
            return Err(TaskError::Config(format!(
                "the discount must be in [0, 1], got {discount}"
            )));
        }
        let kind = env.config().task;
        let mode = match kind {
            TaskKind::Lift => ActionMode::Pickup,
            TaskKind::Drawer => ActionMode::Relative,
            TaskKind::Play => return Err(TaskError::UnsupportedTask(kind)),
        };
        if env.config().action_mode() != mode {
            return Err(TaskError::Config(format!(
                "the {kind:?} task's policy takes {mode} actions, the env takes {} \
                 (action_mode in the env config)",
                env.config().action_mode()
            )));
        }
        let render = &env.config().render;
        if !render.static_camera {
            return Err(TaskError::MissingCamera("static"));
        }
        if !render.gripper_camera {
            return Err(TaskError::MissingCamera("gripper"));
        }
        if env.config().max_steps < config.env_max_steps() {
            return Err(TaskError::Config(format!(
                "the env's max_steps ({}) leaves no room for the approach ({} steps) and {} \
                 policy steps: set max_steps to at least {}",
                env.config().max_steps,
                config.approach.max_steps(),
                config.max_policy_steps,
                config.env_max_steps()
            )));
        }
        let gripper_detector = match method {
            Method::Vapo => Some(gripper_detector.ok_or_else(|| {
                TaskError::Config("VAPO needs a gripper-camera affordance model".into())
            })?),
            Method::LocalSac => None,
        };
        Ok(Self {
            env,
            kind,
            method,
            config,
            discount,
            targets,
            gripper_detector,
            episode: None,
        })
    }

    pub fn env(&self) -> &Env {
        &self.env
    }

    /// For evaluation: restricting success to one object, videos.
    pub fn env_mut(&mut self) -> &mut Env {
        &mut self.env
    }

    pub fn method(&self) -> Method {
        self.method
    }

    pub fn config(&self) -> &TaskConfig {
        &self.config
    }

    /// The env's task: lift or drawer.
    pub fn kind(&self) -> TaskKind {
        self.kind
    }

    /// The env's action mode, which the local policy acts in.
    pub fn action_mode(&self) -> ActionMode {
        self.env.config().action_mode()
    }

    /// The target the local policy is measured against, during an episode.
    pub fn target(&self) -> Option<Point3<f64>> {
        self.episode.as_ref().map(|e| e.target)
    }

    /// Length of the state vector the policy sees: the TCP position, its orientation, the
    /// gripper width and last gripper action, and for VAPO the distance to the target.
    pub fn state_dim(&self) -> usize {
        self.gripper_width_index() + 2 + usize::from(self.method == Method::Vapo)
    }

    /// Where the gripper width stands in the state vector: after the TCP position and its
    /// orientation (the yaw for the lift, the rotation since the hand-over for the drawer).
    pub fn gripper_width_index(&self) -> usize {
        let orientation = match self.kind {
            TaskKind::Drawer => 3,
            _ => 1,
        };
        3 + orientation
    }

    /// Image channels the policy sees: RGB and depth, plus the mask for VAPO.
    pub fn image_channels(&self) -> usize {
        match self.method {
            Method::Vapo => 5,
            Method::LocalSac => 4,
        }
    }

    /// A fresh scene from `seed`, the static camera's detection, the choice of a target and
    /// the approach to it.
    pub fn reset(
        &mut self,
        seed: u64,
        choice: TargetChoice,
        rng: &mut impl Rng,
    ) -> Result<Start, TaskError> {
        self.episode = None;
        let obs = with_cameras(&mut self.env, Cameras::STATIC, |env| Ok(env.reset(seed)?))?;
        self.start(obs, choice, rng)
    }

    /// Like [`reset`](Self::reset) from an observation of an env the caller has just reset
    /// (evaluation resets with chosen objects).
    pub fn start(
        &mut self,
        obs: Obs,
        choice: TargetChoice,
        rng: &mut impl Rng,
    ) -> Result<Start, TaskError> {
        self.episode = None;
        let frame = obs
            .images
            .static_cam
            .as_ref()
            .ok_or(TaskError::MissingCamera("static"))?;
        let centres = self.targets.centres(&self.env, frame)?;
        let Some(target) = choose_target(&centres, choice, rng) else {
            return Ok(Start::Failed(ApproachFailure::NoCentre));
        };
        let orientation = obs.robot.tcp_pose().rotation;
        // The approach reads proprioception only; the policy's first view is rendered after it.
        let approach_config = &self.config.approach;
        let approached = match with_cameras(&mut self.env, Cameras::NONE, |env| {
            Ok(approach(env, obs, &target, orientation, approach_config)?)
        })? {
            Ok(approached) => approached,
            Err(failure) => return Ok(Start::Failed(failure)),
        };
        let handover = with_cameras(
            &mut self.env,
            Cameras::GRIPPER,
            |env| Ok(env.observation()?),
        )?;
        let mut episode = Episode {
            target,
            steps: 0,
            last_gripper: 1.0,
            tcp: tcp_position(&handover),
            gripper_width: handover.robot.gripper_width,
            handover_rotation: handover.robot.tcp_pose().rotation,
        };
        let obs = self.observe(&handover, &mut episode)?;
        self.episode = Some(episode);
        Ok(Start::Ready {
            obs,
            approach_steps: approached.steps,
        })
    }

    /// One local-policy step with an action of the task's mode ([`action_mode`]): the
    /// pickup action (dx, dy, dz, dyaw, gripper) for the lift, the relative action (dx, dy,
    /// dz, droll, dpitch, dyaw, gripper) for the drawer; all in [-1, 1], gripper > 0 open.
    ///
    /// [`action_mode`]: Self::action_mode
    pub fn step(&mut self, action: &Action) -> Result<TaskStep, TaskError> {
        let mut episode = self.episode.take().ok_or(TaskError::NotInEpisode)?;
        let before = (episode.tcp - episode.target).norm();
        let changes_gripper = action.close_gripper() != (episode.last_gripper < 0.0);
        let step = match action {
            Action::Relative(values) if self.config.gripper_settles && changes_gripper => {
                let mut still = [0.0; 7];
                still[6] = values[6];
                self.settled_step(action, &Action::Relative(still))?
            }
            _ => with_cameras(&mut self.env, Cameras::GRIPPER, |env| Ok(env.step(action)?))?,
        };
        episode.steps += 1;
        episode.last_gripper = if action.close_gripper() { -1.0 } else { 1.0 };
        let tcp = tcp_position(&step.obs);
        let holding = holds_something(&step.obs.robot, episode.gripper_width);
        // What the hand holds moves with it: the pulled handle carries the target along.
        if self.kind == TaskKind::Drawer && holding {
            episode.target += tcp - episode.tcp;
        }
        episode.tcp = tcp;
        episode.gripper_width = step.obs.robot.gripper_width;
        let obs = self.observe(&step.obs, &mut episode)?;
        let distance = (tcp - episode.target).norm();
        let radius = self.config.neighbourhood_radius;
        let success = step.info.success;
        // The lift ends the episode on its own, raising the TCP far out: not a departure.
        let left = !step.terminated && distance > radius;
        let terminated = step.terminated || left;
        let shaping = (self.method == Method::Vapo).then_some(Shaping {
            before,
            after: distance,
            radius,
            terminal: terminated,
            gamma: self.discount,
        });
        let reward = self.config.reward.step(success, left, shaping);
        let truncated =
            !terminated && (step.truncated || episode.steps >= self.config.max_policy_steps);
        if !(terminated || truncated) {
            self.episode = Some(episode);
        }
        Ok(TaskStep {
            obs,
            reward,
            terminated,
            truncated,
            success,
            left_neighbourhood: left,
            holding,
            distance,
        })
    }

    /// `action`, then `still` (no motion, the same gripper command) until the fingers stop or
    /// the episode ends, at most [`SETTLE_STEPS`] times; the gripper camera renders the last.
    fn settled_step(&mut self, action: &Action, still: &Action) -> Result<Step, TaskError> {
        with_cameras(&mut self.env, Cameras::NONE, |env| {
            let mut step = env.step(action)?;
            for _ in 0..SETTLE_STEPS {
                if step.terminated || step.truncated {
                    break;
                }
                let width = step.obs.robot.gripper_width;
                step = env.step(still)?;
                if (step.obs.robot.gripper_width - width).abs() < STALLED_CLOSING {
                    break;
                }
            }
            Ok(step)
        })
        .and_then(|mut step| {
            step.obs = with_cameras(
                &mut self.env,
                Cameras::GRIPPER,
                |env| Ok(env.observation()?),
            )?;
            Ok(step)
        })
    }

    /// The policy's view of `obs`; for VAPO also the gripper camera's refinement of the
    /// target.
    fn observe(&self, obs: &Obs, episode: &mut Episode) -> Result<LocalObs, TaskError> {
        let frame = obs
            .images
            .gripper_cam
            .as_ref()
            .ok_or(TaskError::MissingCamera("gripper"))?;
        let robot = &obs.robot;
        let rotation = robot.tcp_pose().rotation;
        let mut state: Vec<f32> = robot.tcp_pos.iter().map(|&p| p as f32).collect();
        match self.kind {
            TaskKind::Drawer => {
                let turned = (episode.handover_rotation.inverse() * rotation).scaled_axis();
                state.extend(turned.iter().map(|&r| r as f32));
            }
            _ => state.push(tcp_yaw(&rotation) as f32),
        }
        state.extend([robot.gripper_width as f32, episode.last_gripper]);
        let mask = match &self.gripper_detector {
            Some(detector) => {
                let camera = self.env.camera_rig().gripper_camera(&robot.tcp_pose());
                let detection = detector.detect_frame(frame, &camera)?;
                episode.target = refine_target(
                    episode.target,
                    &detection.centres,
                    self.config.neighbourhood_radius / 2.0,
                );
                state.push((tcp_position(obs) - episode.target).norm() as f32);
                Some(
                    detection
                        .prediction
                        .foreground
                        .iter()
                        .map(|&f| u8::from(f))
                        .collect(),
                )
            }
            None => None,
        };
        Ok(LocalObs {
            rgb: frame.rgb.clone(),
            depth: frame.depth.clone(),
            mask,
            height: frame.height,
            width: frame.width,
            state,
        })
    }
}

/// Depth beyond this (metres) is stored as the top level of the quantised depth channel: the
/// local policy works within a few centimetres of the objects.
pub const DEPTH_RANGE_M: f32 = 0.5;

impl LocalObs {
    /// The SAC observation: channel-major RGB, depth quantised over [0, DEPTH_RANGE_M] and,
    /// for VAPO, the mask (0 or 255); the state as it is. The camera must be
    /// [`IMAGE_SIZE`] square.
    pub fn to_observation(&self) -> Result<Observation, AgentError> {
        if self.height != IMAGE_SIZE || self.width != IMAGE_SIZE {
            return Err(AgentError::Shape(format!(
                "the gripper camera renders {}x{} images; the policy takes {IMAGE_SIZE}x{IMAGE_SIZE}",
                self.height, self.width
            )));
        }
        let pixels = self.height * self.width;
        let mut images = Vec::with_capacity(pixels * (4 + usize::from(self.mask.is_some())));
        for channel in 0..3 {
            images.extend(self.rgb.iter().skip(channel).step_by(3));
        }
        images.extend(
            self.depth
                .iter()
                .map(|&d| quantise_depth(d, 0.0, DEPTH_RANGE_M)),
        );
        if let Some(mask) = &self.mask {
            images.extend(mask.iter().map(|&m| if m > 0 { 255 } else { 0 }));
        }
        Ok(Observation {
            images,
            state: self.state.clone(),
        })
    }
}

/// The env action of `mode` made of a hybrid action: its continuous part, then the gripper
/// (the pickup action's dx, dy, dz, dyaw; the relative action's dx, dy, dz, droll, dpitch,
/// dyaw).
pub fn env_action(action: &HybridAction, mode: ActionMode) -> Result<Action, AgentError> {
    let continuous = mode.dim() - 1;
    if action.continuous.len() != continuous {
        return Err(AgentError::Shape(format!(
            "the {mode} action has {continuous} continuous values, got {}",
            action.continuous.len()
        )));
    }
    let gripper = action
        .gripper
        .ok_or_else(|| AgentError::Shape(format!("the {mode} action needs a gripper command")))?;
    let values: Vec<f64> = action
        .continuous
        .iter()
        .map(|&v| f64::from(v))
        .chain([f64::from(gripper.signed())])
        .collect();
    Action::from_values(mode, &values).map_err(|e| AgentError::Shape(e.to_string()))
}

/// The local task as the training loop's [`Environment`]: a reset draws scenes until an
/// approach succeeds (each failed one counted), targets picked among the static camera's
/// centres as `task.training_target` says.
pub struct TrainingTask {
    pub task: LocalTask,
    failed_starts: u32,
}

impl TrainingTask {
    /// Scenes a reset tries before giving up.
    const MAX_ATTEMPTS: u64 = 20;

    pub fn new(task: LocalTask) -> Self {
        Self {
            task,
            failed_starts: 0,
        }
    }
}

impl Environment for TrainingTask {
    fn obs_spec(&self) -> ObsSpec {
        ObsSpec {
            image_channels: self.task.image_channels(),
            state_dim: self.task.state_dim(),
        }
    }

    fn action_spec(&self) -> ActionSpec {
        ActionSpec {
            continuous: self.task.action_mode().dim() - 1,
            gripper: true,
        }
    }

    fn reset(&mut self, seed: u64) -> Result<Observation, AgentError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let choice = self.task.config.training_target.choice();
        for _ in 0..Self::MAX_ATTEMPTS {
            let scene_seed = rng.next_u64();
            match self
                .task
                .reset(scene_seed, choice, &mut rng)
                .map_err(AgentError::env)?
            {
                Start::Ready { obs, .. } => return obs.to_observation(),
                Start::Failed(_) => self.failed_starts += 1,
            }
        }
        Err(AgentError::env(TaskError::Config(format!(
            "no approach succeeded in {} scenes: check the static affordance model",
            Self::MAX_ATTEMPTS
        ))))
    }

    fn step(&mut self, action: &HybridAction) -> Result<EnvStep, AgentError> {
        let action = env_action(action, self.task.action_mode())?;
        let step = self.task.step(&action).map_err(AgentError::env)?;
        Ok(EnvStep {
            obs: step.obs.to_observation()?,
            reward: step.reward as f32,
            terminated: step.terminated,
            truncated: step.truncated,
            success: step.success,
        })
    }

    fn take_failed_starts(&mut self) -> u32 {
        std::mem::take(&mut self.failed_starts)
    }
}

fn tcp_position(obs: &Obs) -> Point3<f64> {
    let p = obs.robot.tcp_pos;
    Point3::new(p[0], p[1], p[2])
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::eval::{LocalPolicy, ScriptedPull};
    use crate::targets::GroundTruthTargets;
    use tch::Device;
    use vapo_affordance::camera::Camera;
    use vapo_affordance::hough::HoughConfig;
    use vapo_affordance::model::{AffordanceModel, ModelConfig};
    use vapo_sim::env::EnvConfig;
    use vapo_sim::scene::SceneKind;

    /// An untrained detector: its centres are arbitrary, which is all the loop's invariants
    /// need.
    pub(crate) fn detector(camera: Camera, seed: u64) -> AffordanceDetector {
        let model =
            AffordanceModel::new(ModelConfig::for_camera(camera), Device::Cpu, seed).unwrap();
        AffordanceDetector::new(model, HoughConfig::default()).unwrap()
    }

    fn env_config(config: &TaskConfig, kind: TaskKind) -> EnvConfig {
        let mut env_config = EnvConfig {
            task: kind,
            max_steps: config.env_max_steps(),
            ..EnvConfig::default()
        };
        if kind == TaskKind::Drawer {
            env_config.scene.kind = SceneKind::Drawer;
        }
        env_config.render.static_camera = true;
        env_config.render.gripper_camera = true;
        env_config
    }

    fn env(config: &TaskConfig) -> Env {
        Env::new(env_config(config, TaskKind::Lift)).unwrap()
    }

    /// Short local episodes for tests.
    pub(crate) const FAST: usize = 5;

    /// The learner's discount the test tasks are built with.
    pub(crate) const DISCOUNT: f64 = 0.99;

    /// The untrained static detector's targets.
    pub(crate) fn untrained_targets() -> Box<dyn TargetDetector> {
        Box::new(detector(Camera::Static, 1))
    }

    pub(crate) fn local_task(method: Method, max_policy_steps: usize) -> LocalTask {
        task_of(
            TaskKind::Lift,
            method,
            max_policy_steps,
            untrained_targets(),
        )
    }

    pub(crate) fn task_of(
        kind: TaskKind,
        method: Method,
        max_policy_steps: usize,
        targets: Box<dyn TargetDetector>,
    ) -> LocalTask {
        let config = TaskConfig {
            max_policy_steps,
            ..TaskConfig::default()
        };
        task_targeting(kind, method, config, targets)
    }

    fn task_with(kind: TaskKind, method: Method, config: TaskConfig) -> LocalTask {
        task_targeting(kind, method, config, untrained_targets())
    }

    fn task_targeting(
        kind: TaskKind,
        method: Method,
        config: TaskConfig,
        targets: Box<dyn TargetDetector>,
    ) -> LocalTask {
        LocalTask::new(
            Env::new(env_config(&config, kind)).unwrap(),
            method,
            config,
            DISCOUNT,
            targets,
            Some(detector(Camera::Gripper, 2)),
        )
        .unwrap()
    }

    /// A still action of the task's mode, gripper open.
    fn still(task: &LocalTask) -> Action {
        let mut values = vec![0.0; task.action_mode().dim()];
        *values.last_mut().unwrap() = 1.0;
        Action::from_values(task.action_mode(), &values).unwrap()
    }

    #[test]
    fn vapo_sees_the_mask_and_the_distance_and_local_sac_does_not() {
        let cases = [TaskKind::Lift, TaskKind::Drawer]
            .into_iter()
            .flat_map(|kind| [(kind, Method::Vapo), (kind, Method::LocalSac)]);
        for (kind, method) in cases {
            let mut task = task_of(kind, method, FAST, untrained_targets());
            let moving = match kind {
                TaskKind::Drawer => Action::Relative([0.3, -0.2, 0.0, 0.1, -0.1, 0.1, 1.0]),
                _ => Action::Pickup([0.3, -0.2, 0.0, 0.1, 1.0]),
            };
            let mut rng = ChaCha8Rng::seed_from_u64(0);
            let mut ready = 0;
            for seed in 0..4 {
                let obs = match task.reset(seed, TargetChoice::Random, &mut rng).unwrap() {
                    Start::Ready { obs, .. } => obs,
                    Start::Failed(_) => {
                        assert!(matches!(
                            task.step(&still(&task)),
                            Err(TaskError::NotInEpisode)
                        ));
                        continue;
                    }
                };
                ready += 1;
                assert_eq!(obs.state.len(), task.state_dim());
                assert_eq!(obs.mask.is_some(), method == Method::Vapo);
                assert_eq!(obs.rgb.len(), obs.height * obs.width * 3);
                let mut steps = 0;
                loop {
                    let step = task.step(&moving).unwrap();
                    steps += 1;
                    assert_eq!(step.obs.state.len(), task.state_dim());
                    match method {
                        Method::Vapo => assert!((-1.0..=201.0).contains(&step.reward)),
                        // R_succ and R_out only: leaving costs 1, as for VAPO.
                        Method::LocalSac => {
                            let expected = if step.success {
                                200.0
                            } else if step.left_neighbourhood {
                                -1.0
                            } else {
                                0.0
                            };
                            assert_eq!(step.reward, expected);
                        }
                    }
                    if step.terminated || step.truncated {
                        assert!(step.truncated || step.left_neighbourhood || step.success);
                        break;
                    }
                }
                assert!(steps <= 5);
                assert!(matches!(
                    task.step(&still(&task)),
                    Err(TaskError::NotInEpisode)
                ));
            }
            assert!(
                ready > 0,
                "{kind:?} {method:?}: no episode got past the approach"
            );
        }
    }

    #[test]
    fn a_potential_based_reward_is_the_change_of_the_observed_distances_potential() {
        let config = TaskConfig {
            max_policy_steps: 20,
            reward: RewardConfig {
                potential: true,
                ..RewardConfig::default()
            },
            ..TaskConfig::default()
        };
        let mut task = task_with(TaskKind::Lift, Method::Vapo, config);
        let phi = |d: f32| 1.0 - (f64::from(d) / 0.1).clamp(0.0, 1.0);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut checked = 0;
        for seed in 0..4 {
            let Start::Ready { obs, .. } =
                task.reset(seed, TargetChoice::Random, &mut rng).unwrap()
            else {
                continue;
            };
            let mut before = *obs.state.last().unwrap();
            loop {
                // Sideways and open: the episode ends by leaving the neighbourhood.
                let step = task
                    .step(&Action::Pickup([0.5, 0.0, 0.0, 0.0, 1.0]))
                    .unwrap();
                let after = *step.obs.state.last().unwrap();
                let next = if step.terminated {
                    0.0
                } else {
                    DISCOUNT * phi(after)
                };
                let outside = if step.left_neighbourhood { -1.0 } else { 0.0 };
                assert!(
                    (step.reward - (next - phi(before) + outside)).abs() < 1e-5,
                    "reward {} at {before} -> {after}",
                    step.reward
                );
                checked += 1;
                if step.terminated || step.truncated {
                    break;
                }
                before = after;
            }
        }
        assert!(checked > 0, "no episode got past the approach");
    }

    #[test]
    fn a_training_reset_approaches_the_most_robust_centre_when_the_config_says_so() {
        let targets = |training_target, choice| {
            let config = TaskConfig {
                max_policy_steps: FAST,
                training_target,
                ..TaskConfig::default()
            };
            let mut training =
                TrainingTask::new(task_with(TaskKind::Lift, Method::LocalSac, config.clone()));
            let mut replay = task_with(TaskKind::Lift, Method::LocalSac, config);
            (0..4)
                .map(|seed| {
                    training.reset(seed).unwrap();
                    // The same scenes and generator, with the choice spelt out.
                    let mut rng = ChaCha8Rng::seed_from_u64(seed);
                    let replayed = loop {
                        let scene = rng.next_u64();
                        let start = replay.reset(scene, choice, &mut rng).unwrap();
                        if let Start::Ready { .. } = start {
                            break replay.target().unwrap();
                        }
                    };
                    assert_eq!(training.task.target(), Some(replayed));
                    replayed
                })
                .collect::<Vec<_>>()
        };
        let (random, most_robust) = (
            targets(TrainingTarget::Random, TargetChoice::Random),
            targets(TrainingTarget::MostRobust, TargetChoice::MostRobust),
        );
        assert_ne!(random, most_robust, "the setting changed no target");
    }

    #[test]
    fn the_approach_reaches_the_handle_and_a_pull_within_the_neighbourhood_opens_the_drawer() {
        // Ground truth's target is the handle's centre: this checks the approach and the
        // hand-over, not the affordance model.
        let mut task = task_of(
            TaskKind::Drawer,
            Method::LocalSac,
            100,
            Box::new(GroundTruthTargets),
        );
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let Start::Ready { obs, .. } = task.reset(3, TargetChoice::MostRobust, &mut rng).unwrap()
        else {
            panic!("the approach to the handle failed");
        };
        let world = task.env().world().unwrap();
        let handle = world.drawer_pose().unwrap() * world.drawer().unwrap().handle_centre;
        assert_eq!(task.target(), Some(handle));
        let config = TaskConfig::default();
        let tcp = Point3::new(obs.state[0], obs.state[1], obs.state[2]).cast::<f64>();
        let hover = handle + nalgebra::Vector3::z() * config.approach.hover_height;
        assert!((tcp - hover).norm() <= config.approach.max_final_error);
        assert_eq!(obs.state.len(), 8);
        assert!(obs.state[3..6].iter().all(|r| r.abs() < 0.05), "{obs:?}");

        // Down to the handle, close on it, pull towards the robot: the drawer opens before
        // the local episode's step limit, and the target follows the handle, so the hand
        // never leaves the neighbourhood.
        let mut pull = ScriptedPull::default();
        pull.begin_episode();
        let (mut obs, mut steps) = (obs, 0);
        loop {
            let step = task.step(&pull.act(&task, &obs).unwrap()).unwrap();
            steps += 1;
            assert!(!step.left_neighbourhood, "left after {steps} steps");
            if step.terminated || step.truncated {
                assert!(step.success, "no success in {steps} steps");
                assert_eq!(step.reward, 200.0);
                break;
            }
            obs = step.obs;
        }
        assert!(steps < 40, "{steps}");
        let opening = task.env().world().unwrap().drawer_opening();
        assert!(opening >= task.env().config().drawer_success_opening);
        // The target moved out with the handle.
        let moved = task.env().world().unwrap();
        let handle_now = moved.drawer_pose().unwrap() * moved.drawer().unwrap().handle_centre;
        assert!((handle_now - handle).norm() > 0.1);
    }

    #[test]
    fn a_settling_gripper_shuts_on_the_handle_in_one_policy_step_and_the_pull_then_opens() {
        // Ground truth's handle as the target, so the descent ends at the handle.
        let run = |gripper_settles: bool| {
            let config = TaskConfig {
                gripper_settles,
                ..TaskConfig::default()
            };
            let mut task = task_targeting(
                TaskKind::Drawer,
                Method::LocalSac,
                config,
                Box::new(GroundTruthTargets),
            );
            let mut rng = ChaCha8Rng::seed_from_u64(0);
            let Start::Ready { obs, .. } =
                task.reset(3, TargetChoice::MostRobust, &mut rng).unwrap()
            else {
                panic!("the approach to the handle failed");
            };
            // One closing step after the descent, then the pull with the gripper closed.
            let width_at = task.gripper_width_index();
            let mut pull = ScriptedPull::new(0.015, 1);
            pull.begin_episode();
            let (mut obs, mut widths, mut end) = (obs, Vec::new(), None);
            for _ in 0..60 {
                let action = pull.act(&task, &obs).unwrap();
                let step = task.step(&action).unwrap();
                if action.close_gripper() {
                    widths.push(step.obs.state[width_at]);
                }
                if step.terminated || step.truncated {
                    end = Some(step.success);
                    break;
                }
                obs = step.obs;
            }
            (widths[0], end, task.env().world().unwrap().drawer_opening())
        };
        let (settled_width, settled_end, settled_opening) = run(true);
        // Shut on the 2 cm bar after one step, and the pull opens the drawer.
        assert!((0.01..0.03).contains(&settled_width), "{settled_width}");
        assert_eq!(settled_end, Some(true), "opened {settled_opening}");
        // Without it one step moves each finger a few millimetres.
        let (width, _, _) = run(false);
        assert!(width > 0.06, "{width}");
    }

    #[test]
    fn a_drawer_env_with_pickup_actions_and_the_play_task_are_refused() {
        let config = TaskConfig::default();
        let make = |env_config: EnvConfig| {
            LocalTask::new(
                Env::new(env_config).unwrap(),
                Method::LocalSac,
                config.clone(),
                DISCOUNT,
                untrained_targets(),
                None,
            )
            .err()
            .unwrap()
            .to_string()
        };
        let mut pickup = env_config(&config, TaskKind::Drawer);
        pickup.action_mode = Some(ActionMode::Pickup);
        let error = make(pickup);
        assert!(error.contains("action_mode"), "{error}");
        let error = make(env_config(&config, TaskKind::Play));
        assert!(error.contains("Play"), "{error}");
    }

    #[test]
    fn vapo_without_a_gripper_model_and_an_env_without_room_are_refused() {
        let config = TaskConfig::default();
        let error = LocalTask::new(
            env(&config),
            Method::Vapo,
            config.clone(),
            DISCOUNT,
            untrained_targets(),
            None,
        )
        .err()
        .unwrap();
        assert!(
            error
                .to_string()
                .contains("gripper-camera affordance model"),
            "{error}"
        );
        let mut short_config = env(&config).config().clone();
        short_config.max_steps = 100;
        let short = Env::new(short_config).unwrap();
        let error = LocalTask::new(
            short,
            Method::LocalSac,
            config,
            DISCOUNT,
            untrained_targets(),
            None,
        )
        .err()
        .unwrap();
        assert!(error.to_string().contains("max_steps"), "{error}");
    }
}
