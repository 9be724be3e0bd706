//! One episode of the local task, as the policy sees it: the static camera's affordance picks
//! a target, the scripted approach brings the gripper above it, and the local policy then
//! acts inside a neighbourhood of the target until it succeeds, leaves, or runs out of steps.
//!
//! VAPO and local-SAC are the same loop with a [`Method`] switch: VAPO adds the gripper
//! camera's affordance mask as an image channel, the distance to the target as a state input,
//! the shaping reward, and refines the target from the gripper camera every step. The policy
//! never reads ground truth: targets come from the affordance models, success from the
//! simulator's own test.

use nalgebra::Point3;
use rand::Rng;
use serde::{Deserialize, Serialize};
use vapo_affordance::inference::{AffordanceDetector, Detection, InferenceError};
use vapo_affordance::labels::labeller::rgb_to_gray;
use vapo_sim::control::{tcp_yaw, Action};
use vapo_sim::env::{Env, EnvError, Obs};
use vapo_sim::render::Frame;

use crate::approach::{approach, choose_target, ApproachConfig, ApproachFailure, TargetChoice};
use crate::reward::{refine_target, RewardConfig};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Affordance-guided: mask channel, distance input, shaping reward, target refinement.
    Vapo,
    /// The baseline: the same approach and neighbourhood, sparse reward, RGB-D only.
    LocalSac,
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "vapo" => Ok(Self::Vapo),
            "local-sac" => Ok(Self::LocalSac),
            other => Err(format!(
                "unknown agent '{other}' (expected vapo or local-sac)"
            )),
        }
    }
}

/// Settings of the local task around the env.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskConfig {
    pub approach: ApproachConfig,
    pub reward: RewardConfig,
    /// Radius of the sphere around the target the local policy acts in (the authors' 0.10 m).
    pub neighbourhood_radius: f64,
    /// Local-policy steps per episode (the paper's 100).
    pub max_policy_steps: usize,
}

impl Default for TaskConfig {
    fn default() -> Self {
        Self {
            approach: ApproachConfig::default(),
            reward: RewardConfig::default(),
            neighbourhood_radius: 0.1,
            max_policy_steps: 100,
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
        if self.max_policy_steps == 0 {
            return Err("max_policy_steps must be at least 1".into());
        }
        Ok(())
    }

    /// The env step limit that leaves room for the approach and the local episode.
    pub fn env_max_steps(&self) -> usize {
        self.approach.max_steps() + self.max_policy_steps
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
    /// TCP x, y, z, yaw, gripper width, last gripper action (+1 open, -1 close), and for
    /// VAPO the distance to the target.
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
    method: Method,
    config: TaskConfig,
    static_detector: AffordanceDetector,
    /// VAPO only.
    gripper_detector: Option<AffordanceDetector>,
    episode: Option<Episode>,
}

struct Episode {
    target: Point3<f64>,
    steps: usize,
    last_gripper: f32,
}

impl LocalTask {
    /// `gripper_detector` is required for VAPO and ignored by local-SAC.
    pub fn new(
        env: Env,
        method: Method,
        config: TaskConfig,
        static_detector: AffordanceDetector,
        gripper_detector: Option<AffordanceDetector>,
    ) -> Result<Self, TaskError> {
        config.validate().map_err(TaskError::Config)?;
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
            method,
            config,
            static_detector,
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

    /// The target the local policy is measured against, during an episode.
    pub fn target(&self) -> Option<Point3<f64>> {
        self.episode.as_ref().map(|e| e.target)
    }

    /// Length of the state vector the policy sees.
    pub fn state_dim(&self) -> usize {
        match self.method {
            Method::Vapo => 7,
            Method::LocalSac => 6,
        }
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
        let obs = self.env.reset(seed)?;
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
        let camera = self.env.camera_rig().static_camera.clone();
        let detection = detect(&self.static_detector, frame, &camera)?;
        let Some(target) = choose_target(&detection.centres, choice, rng) else {
            return Ok(Start::Failed(ApproachFailure::NoCentre));
        };
        let orientation = obs.robot.tcp_pose().rotation;
        let approached = match approach(
            &mut self.env,
            obs,
            &target,
            orientation,
            &self.config.approach,
        )? {
            Ok(approached) => approached,
            Err(failure) => return Ok(Start::Failed(failure)),
        };
        let mut episode = Episode {
            target,
            steps: 0,
            last_gripper: 1.0,
        };
        let obs = self.observe(&approached.obs, &mut episode)?;
        self.episode = Some(episode);
        Ok(Start::Ready {
            obs,
            approach_steps: approached.steps,
        })
    }

    /// One local-policy step with the pickup action (dx, dy, dz, dyaw, gripper; all in
    /// [-1, 1]; gripper > 0 open).
    pub fn step(&mut self, action: [f64; 5]) -> Result<TaskStep, TaskError> {
        let mut episode = self.episode.take().ok_or(TaskError::NotInEpisode)?;
        let step = self.env.step(&Action::Pickup(action))?;
        episode.steps += 1;
        episode.last_gripper = if action[4] > 0.0 { 1.0 } else { -1.0 };
        let obs = self.observe(&step.obs, &mut episode)?;
        let tcp = tcp_position(&step.obs);
        let distance = (tcp - episode.target).norm();
        let radius = self.config.neighbourhood_radius;
        let success = step.info.success;
        let left = !success && distance > radius;
        let shaping = (self.method == Method::Vapo).then_some((distance, radius));
        let reward = self.config.reward.step(success, left, shaping);
        let terminated = step.terminated || left;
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
        let yaw = tcp_yaw(&robot.tcp_pose().rotation);
        let mut state = vec![
            robot.tcp_pos[0] as f32,
            robot.tcp_pos[1] as f32,
            robot.tcp_pos[2] as f32,
            yaw as f32,
            robot.gripper_width as f32,
            episode.last_gripper,
        ];
        let mask = match &self.gripper_detector {
            Some(detector) => {
                let camera = self.env.camera_rig().gripper_camera(&robot.tcp_pose());
                let detection = detect(detector, frame, &camera)?;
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

fn detect(
    detector: &AffordanceDetector,
    frame: &Frame,
    camera: &vapo_sim::render::Camera,
) -> Result<Detection, InferenceError> {
    let gray: Vec<u8> = rgb_to_gray(&frame.rgb).collect();
    detector.detect(&gray, &frame.depth, camera)
}

fn tcp_position(obs: &Obs) -> Point3<f64> {
    let p = obs.robot.tcp_pos;
    Point3::new(p[0], p[1], p[2])
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use tch::Device;
    use vapo_affordance::hough::HoughConfig;
    use vapo_affordance::model::{AffordanceModel, Camera, ModelConfig};
    use vapo_sim::env::EnvConfig;

    /// An untrained detector: its centres are arbitrary, which is all the loop's invariants
    /// need.
    fn detector(camera: Camera, seed: u64) -> AffordanceDetector {
        let model =
            AffordanceModel::new(ModelConfig::for_camera(camera), Device::Cpu, seed).unwrap();
        AffordanceDetector::new(model, HoughConfig::default()).unwrap()
    }

    fn env(config: &TaskConfig) -> Env {
        let mut env_config = EnvConfig {
            max_steps: config.env_max_steps(),
            ..EnvConfig::default()
        };
        env_config.render.static_camera = true;
        env_config.render.gripper_camera = true;
        Env::new(env_config).unwrap()
    }

    /// Short local episodes for tests.
    pub(crate) const FAST: usize = 5;

    pub(crate) fn local_task(method: Method, max_policy_steps: usize) -> LocalTask {
        let config = TaskConfig {
            max_policy_steps,
            ..TaskConfig::default()
        };
        LocalTask::new(
            env(&config),
            method,
            config,
            detector(Camera::Static, 1),
            Some(detector(Camera::Gripper, 2)),
        )
        .unwrap()
    }

    #[test]
    fn vapo_sees_the_mask_and_the_distance_and_local_sac_does_not() {
        for method in [Method::Vapo, Method::LocalSac] {
            let mut task = local_task(method, FAST);
            let mut rng = ChaCha8Rng::seed_from_u64(0);
            let mut ready = 0;
            for seed in 0..4 {
                let obs = match task.reset(seed, TargetChoice::Random, &mut rng).unwrap() {
                    Start::Ready { obs, .. } => obs,
                    Start::Failed(_) => {
                        assert!(matches!(task.step([0.0; 5]), Err(TaskError::NotInEpisode)));
                        continue;
                    }
                };
                ready += 1;
                assert_eq!(obs.state.len(), task.state_dim());
                assert_eq!(obs.mask.is_some(), method == Method::Vapo);
                assert_eq!(obs.rgb.len(), obs.height * obs.width * 3);
                let mut steps = 0;
                loop {
                    let step = task.step([0.3, -0.2, 0.0, 0.1, 1.0]).unwrap();
                    steps += 1;
                    assert_eq!(step.obs.state.len(), task.state_dim());
                    match method {
                        Method::Vapo => assert!((-1.0..=201.0).contains(&step.reward)),
                        Method::LocalSac => assert!(step.reward == 0.0 || step.reward == 200.0),
                    }
                    if step.terminated || step.truncated {
                        assert!(step.truncated || step.left_neighbourhood || step.success);
                        break;
                    }
                }
                assert!(steps <= 5);
                assert!(matches!(task.step([0.0; 5]), Err(TaskError::NotInEpisode)));
            }
            assert!(ready > 0, "{method:?}: no episode got past the approach");
        }
    }

    #[test]
    fn vapo_without_a_gripper_model_and_an_env_without_room_are_refused() {
        let config = TaskConfig::default();
        let error = LocalTask::new(
            env(&config),
            Method::Vapo,
            config.clone(),
            detector(Camera::Static, 1),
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
            detector(Camera::Static, 1),
            None,
        )
        .err()
        .unwrap();
        assert!(error.to_string().contains("max_steps"), "{error}");
    }
}
