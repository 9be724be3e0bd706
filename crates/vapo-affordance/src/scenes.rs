//! Detections on fresh simulator scenes (`vapo predict-affordance`): the camera's frame of a
//! scene, the detector's centres on it, and whether each centre lies on a graspable part.
//! Ground-truth segmentation only scores the centres; it never reaches the model.

use std::path::{Path, PathBuf};

use serde::Serialize;
use vapo_sim::control::{Action, ActionMode};
use vapo_sim::env::{Env, EnvConfig, EnvError, TaskKind};
use vapo_sim::math::{Iso, Translation3, UnitQuaternion};
use vapo_sim::render::{save_rgb_image, Camera as PinholeCamera, Frame, RenderError};

use crate::camera::Camera;
use crate::inference::{AffordanceDetector, Detection, InferenceError};
use crate::labels::evaluation::is_graspable;
use crate::overlay::detection_figure;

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
    #[error(transparent)]
    Render(#[from] RenderError),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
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

/// What [`draw_detections`] found and wrote.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Detections {
    pub camera: Camera,
    pub scenes: u64,
    /// Centres found over all scenes, and those on an object or the drawer handle.
    pub centres: usize,
    pub centres_on_objects: usize,
    /// Mean wall time of one scene's detection (model and voting).
    pub detect_ms: f64,
    /// A figure per scene, then `detections.json`.
    pub files: Vec<PathBuf>,
}

/// `detections.json`: every scene's centres.
#[derive(Serialize)]
struct DetectionsFile {
    camera: Camera,
    scenes: Vec<SceneCentres>,
}

#[derive(Serialize)]
struct SceneCentres {
    seed: u64,
    figure: PathBuf,
    centres: Vec<CentreRecord>,
}

#[derive(Serialize)]
struct CentreRecord {
    pixel_row_col: [f32; 2],
    world: Option<[f64; 3]>,
    robustness: f32,
    score: f32,
    pixels: usize,
    on_object: bool,
}

/// The detector's centres drawn on `scenes` fresh scenes of `base` (scene `i` seeded
/// `seed + i`, [`detect_in_scene`]), into `out`: a figure per scene
/// (`CAMERA_seed_NNNN.png`) and `detections.json`. `progress` is called after every scene
/// with (done, total).
pub fn draw_detections(
    detector: &AffordanceDetector,
    base: &EnvConfig,
    seed: u64,
    scenes: u64,
    out: &Path,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<Detections, SceneDetectionError> {
    let camera = detector.model().config().camera;
    let mut env = Env::new(scene_env_config(base, camera))?;
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| SceneDetectionError::Io { path, source }
    };
    std::fs::create_dir_all(out).map_err(io(out))?;
    let (mut files, mut records) = (Vec::new(), Vec::new());
    let (mut centres, mut on_objects, mut detect_seconds) = (0, 0, 0.0);
    for i in 0..scenes {
        let seed = seed + i;
        let scene = detect_in_scene(&mut env, detector, seed)?;
        detect_seconds += scene.detect_seconds;
        let figure = out.join(format!("{camera}_seed_{seed:04}.png"));
        save_rgb_image(
            &figure,
            &detection_figure(&scene.frame.rgb, &scene.detection)?,
        )?;
        files.push(figure.clone());
        let found: Vec<CentreRecord> = scene
            .detection
            .centres
            .iter()
            .zip(&scene.on_object)
            .map(|(centre, &on_object)| CentreRecord {
                pixel_row_col: centre.pixel,
                world: centre.world.map(|p| [p.x, p.y, p.z]),
                robustness: centre.robustness,
                score: centre.score,
                pixels: centre.n_pixels,
                on_object,
            })
            .collect();
        on_objects += found.iter().filter(|c| c.on_object).count();
        centres += found.len();
        records.push(SceneCentres {
            seed,
            figure,
            centres: found,
        });
        progress(i + 1, scenes);
    }
    let path = out.join("detections.json");
    let text = serde_json::to_string_pretty(&DetectionsFile {
        camera,
        scenes: records,
    })
    .expect("detections serialise");
    vapo_io::io::write_atomic(&path, text.as_bytes()).map_err(io(&path))?;
    files.push(path);
    Ok(Detections {
        camera,
        scenes,
        centres,
        centres_on_objects: on_objects,
        detect_ms: detect_seconds * 1e3 / scenes.max(1) as f64,
        files,
    })
}
