//! Detections on fresh simulator scenes (`vapo predict-affordance`): the camera's frame of a
//! scene, the detector's centres on it, and whether each centre lies on a graspable part.
//! Ground-truth segmentation only scores the centres; it never reaches the model.

use vapo_sim::control::{Action, ActionMode};
use vapo_sim::env::{Env, EnvConfig, EnvError, TaskKind};
use vapo_sim::math::{Iso, Translation3, UnitQuaternion};
use vapo_sim::render::{Camera as PinholeCamera, Frame};

use crate::camera::Camera;
use crate::inference::{AffordanceDetector, Detection, InferenceError};
use crate::labels::evaluation::is_graspable;

/// Where the gripper camera looks from: 25 cm above the middle of the object region,
/// top-down (no ground truth is used to aim it).
pub const GRIPPER_VIEW_TCP: [f64; 3] = [0.5, 0.0, 0.25];
/// Control steps allowed for the arm to reach that view.
pub const GRIPPER_VIEW_STEPS: usize = 90;

#[derive(Debug, thiserror::Error)]
pub enum SceneDetectionError {
    #[error("env: {0}")]
    Env(#[from] EnvError),
    #[error(transparent)]
    Inference(#[from] InferenceError),
    #[error("the env rendered no {0} frame")]
    NoFrame(Camera),
}

/// One scene's frame and what the detector found in it.
#[derive(Clone, Debug)]
pub struct SceneDetection {
    pub seed: u64,
    pub frame: Frame,
    pub detection: Detection,
    /// Per centre of `detection`, whether its pixel shows an object or the drawer handle
    /// (ground truth).
    pub on_object: Vec<bool>,
    /// Wall-clock seconds of the detection alone (model and voting).
    pub detect_seconds: f64,
}

/// The env config for detections with `camera`'s model: `base` in the play task (absolute
/// actions, no time limit), rendering only that camera, with segmentation for the scoring.
pub fn scene_env_config(base: &EnvConfig, camera: Camera) -> EnvConfig {
    let mut cfg = base.clone();
    cfg.task = TaskKind::Play;
    cfg.action_mode = Some(ActionMode::Absolute);
    cfg.max_steps = usize::MAX;
    cfg.render.static_camera = camera == Camera::Static;
    cfg.render.gripper_camera = camera == Camera::Gripper;
    cfg.render.renderer.outputs.seg = true;
    cfg
}

/// Resets `env` (built from [`scene_env_config`]) from `seed`, takes the camera's frame (the
/// gripper camera after moving to [`GRIPPER_VIEW_TCP`]) and runs the detector on it.
pub fn detect_in_scene(
    env: &mut Env,
    detector: &AffordanceDetector,
    seed: u64,
) -> Result<SceneDetection, SceneDetectionError> {
    let camera = detector.model().config().camera;
    let obs = env.reset(seed)?;
    let (frame, pinhole) = match camera {
        Camera::Static => (
            obs.images
                .static_cam
                .ok_or(SceneDetectionError::NoFrame(camera))?,
            env.camera_rig().static_camera.clone(),
        ),
        Camera::Gripper => gripper_view(env)?,
    };
    let started = std::time::Instant::now();
    let detection = detector.detect_frame(&frame, &pinhole)?;
    let detect_seconds = started.elapsed().as_secs_f64();
    let on_object = centres_on_objects(&detection, &frame);
    Ok(SceneDetection {
        seed,
        frame,
        detection,
        on_object,
        detect_seconds,
    })
}

/// Per centre, whether the ground-truth segmentation of `frame` under it is graspable.
pub fn centres_on_objects(detection: &Detection, frame: &Frame) -> Vec<bool> {
    detection
        .centres
        .iter()
        .map(|centre| {
            let (row, col) = (centre.pixel[0] as usize, centre.pixel[1] as usize);
            frame
                .seg_at(row.min(frame.height - 1), col.min(frame.width - 1))
                .is_some_and(is_graspable)
        })
        .collect()
}

/// Moves the TCP to [`GRIPPER_VIEW_TCP`] and returns the gripper camera's frame there.
fn gripper_view(env: &mut Env) -> Result<(Frame, PinholeCamera), SceneDetectionError> {
    let [x, y, z] = GRIPPER_VIEW_TCP;
    let action = Action::Absolute {
        tcp: Iso::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
        ),
        close_gripper: false,
    };
    let mut step = env.step(&action)?;
    for _ in 1..GRIPPER_VIEW_STEPS {
        step = env.step(&action)?;
    }
    let camera = env.camera_rig().gripper_camera(&step.obs.robot.tcp_pose());
    let frame = step
        .obs
        .images
        .gripper_cam
        .ok_or(SceneDetectionError::NoFrame(Camera::Gripper))?;
    Ok((frame, camera))
}
