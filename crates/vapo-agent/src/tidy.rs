//! The paper's tidy-up experiment (section V), in simulation: a table with several objects and
//! a bin, cleared object after object by the method's own loop. Each attempt: the static
//! camera's affordance centres (Hough voting) give the target, the most robust one not over the
//! bin; the scripted approach brings the open gripper above it; one deterministic episode of the
//! local policy (VAPO or local-SAC) grasps; when the gripper still holds something after the
//! env's lift, the scripted controller carries it to the bin (absolute poses) and lets go; the
//! arm then returns to its start pose for the next detection. A scene ends when the table is
//! clear, when 100 policy steps per placed object are spent, or after 3 failed detections (the
//! authors' `tidy_up` rules), and at the latest after a few attempts per placed object (a
//! policy that closes on nothing at once spends one policy step per attempt).
//!
//! What the robot decides from is what a real one has: the affordance detections, the bin's
//! place in the known layout, and its own gripper width (the closed fingers stay apart when they
//! hold something). Ground truth (which objects lie in the bin, which are left) only counts the
//! cleared objects and ends a scene whose table is clear, as evaluation.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use image::RgbImage;
use nalgebra::{Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use vapo_affordance::labels::viz::mark;
use vapo_sim::control::Action;
use vapo_sim::env::{Env, Obs, TaskKind};
use vapo_sim::math::Iso;
use vapo_sim::render::{Camera, Frame, GifWriter, Projection, RgbView};
use vapo_sim::tidy::BinConfig;
use vapo_sim::world::World;

use crate::approach::{move_through, ApproachConfig, Moved, TargetChoice};
use crate::eval::LocalPolicy;
use crate::policy_run::{build_env, task_name, Models, PolicyConfig};
use crate::run::reset_seed;
use crate::task::{LocalObs, LocalTask, Method, Start};
use crate::AgentError;

/// The default of [`TidyConfig::held_min_width`]: the labeller's closed width (fingers that met
/// hold nothing), where an episode's own test ([`crate::task`]'s 5 mm) adds a stall check.
const HELD_MIN_WIDTH: f64 = 0.004;
/// The seed stream of the tidy-up scenes.
const TIDY_STREAM: u64 = 11;
/// The video keeps every third control step (30 Hz control) and plays in real time.
const FRAME_EVERY: usize = 3;
const VIDEO_FPS: f64 = 10.0;

/// Settings of the protocol.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TidyConfig {
    /// Objects on each table (the paper's real-world table held 4).
    pub objects_per_scene: usize,
    pub bin: BinConfig,
    /// The step cap: a scene ends once this many local-policy steps per placed object are
    /// spent (the authors' 100).
    pub policy_steps_per_object: usize,
    /// A scene ends after this many failed detections: no centre off the bin, or a target the
    /// approach cannot reach (the authors' 3).
    pub max_detection_failures: usize,
    /// And at the latest after this many attempts per placed object.
    pub max_attempts_per_object: usize,
    /// The TCP carries an object to the bin at least this high above the table (metres).
    pub carry_height: f64,
    /// It lets go this far above the bin's rim.
    pub release_height: f64,
    /// Control steps the open command is held over the bin before the arm moves away.
    pub release_steps: usize,
    /// The closed gripper holds something when its fingers stay at least this far apart.
    pub held_min_width: f64,
}

impl Default for TidyConfig {
    fn default() -> Self {
        Self {
            objects_per_scene: 4,
            bin: BinConfig::default(),
            policy_steps_per_object: 100,
            max_detection_failures: 3,
            max_attempts_per_object: 5,
            carry_height: 0.35,
            release_height: 0.10,
            release_steps: 15,
            held_min_width: HELD_MIN_WIDTH,
        }
    }
}

impl TidyConfig {
    pub fn validate(&self) -> Result<(), AgentError> {
        let bad = |field: &'static str, reason: String| Err(AgentError::Config { field, reason });
        let counts = [
            ("objects_per_scene", self.objects_per_scene, 1, 30),
            (
                "policy_steps_per_object",
                self.policy_steps_per_object,
                1,
                100_000,
            ),
            (
                "max_detection_failures",
                self.max_detection_failures,
                1,
                1000,
            ),
            (
                "max_attempts_per_object",
                self.max_attempts_per_object,
                1,
                1000,
            ),
            ("release_steps", self.release_steps, 0, 1000),
        ];
        for (field, value, lo, hi) in counts {
            if !(lo..=hi).contains(&value) {
                return bad(field, format!("must be in {lo}..={hi}, got {value}"));
            }
        }
        let lengths = [
            ("carry_height", self.carry_height, 1.0),
            ("release_height", self.release_height, 0.5),
            ("held_min_width", self.held_min_width, 0.08),
        ];
        for (field, value, hi) in lengths {
            if !(value > 0.0 && value <= hi) {
                return bad(field, format!("must be in (0, {hi}] metres, got {value}"));
            }
        }
        if let Err(reason) = self.bin.validate() {
            return bad("bin", reason);
        }
        Ok(())
    }
}

/// Why a scene ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    TableClear,
    StepCap,
    DetectionFailures,
    AttemptCap,
}

/// One table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneReport {
    pub scene: usize,
    /// The seed the scene was built from.
    pub seed: u64,
    pub placed: usize,
    /// Objects in the bin at the end (ground truth).
    pub cleared: usize,
    pub cleared_objects: Vec<String>,
    pub left_on_table: Vec<String>,
    /// Objects knocked off the table.
    pub fell_off: Vec<String>,
    pub attempts: usize,
    /// Local episodes that ended in a successful lift (the env's test).
    pub lifts: usize,
    /// Objects carried to the bin (the gripper felt something after the lift).
    pub carries: usize,
    /// Local-policy steps, the step cap's count.
    pub policy_steps: usize,
    /// Control steps of the scripted approach, carry and return.
    pub scripted_steps: usize,
    pub detection_failures: usize,
    pub stop: StopReason,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub video: Option<PathBuf>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TidyTotals {
    pub scenes: usize,
    pub placed: usize,
    pub cleared: usize,
    /// Cleared over placed.
    pub clear_rate: f64,
    /// Scenes whose table ended clear.
    pub scenes_cleared: usize,
    pub attempts: usize,
    pub lifts: usize,
    pub policy_steps: usize,
    pub detection_failures: usize,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TidyReport {
    pub method: Method,
    /// The object selection the tables were drawn from.
    pub objects: String,
    pub seed: u64,
    pub scenes: Vec<SceneReport>,
    pub totals: TidyTotals,
}

/// Where the protocol stands, after each attempt.
#[derive(Clone, Debug, PartialEq)]
pub struct TidyProgress {
    pub scene: usize,
    pub scenes: usize,
    pub attempts: usize,
    pub policy_steps: usize,
}

/// The protocol with a trained policy on `scenes` tables drawn from `objects` (`seen`,
/// `unseen`, names), `config.objects_per_scene` objects each and the bin: the policy's own env,
/// task and affordance models, targets from the static camera's affordance. With
/// `video_dir`, a GIF per scene there.
pub struct TidyUp<'a> {
    pub objects: &'a str,
    pub scenes: usize,
    pub seed: u64,
    pub config: &'a TidyConfig,
    pub video_dir: Option<&'a Path>,
}

impl TidyUp<'_> {
    /// Runs the protocol with `policy`, trained under `policy_config` on `models` (a policy
    /// run's or an exported policy's).
    pub fn run(
        &self,
        policy_config: &PolicyConfig,
        models: &Models,
        policy: &mut dyn LocalPolicy,
        progress: &mut dyn FnMut(&TidyProgress),
    ) -> Result<TidyReport, AgentError> {
        self.config.validate()?;
        check_lift_run(policy_config)?;
        let mut policy_config = policy_config.clone();
        policy_config.objects = Some(self.objects.to_string());
        policy_config.env.scene.n_objects = self.config.objects_per_scene;
        policy_config.env.scene.bin = Some(self.config.bin);
        let mut task = build_env(&policy_config, models)?.task;
        tidy_up(
            &mut task,
            policy,
            self.scenes,
            self.seed,
            self.config,
            self.video_dir,
            progress,
        )
    }
}

/// The protocol picks objects up: its policy must be one trained on the lift.
fn check_lift_run(config: &PolicyConfig) -> Result<(), AgentError> {
    if config.env.task == TaskKind::Lift {
        return Ok(());
    }
    Err(AgentError::Config {
        field: "run",
        reason: format!(
            "is a {} run: the tidy-up protocol grasps and lifts objects, give a run of the lift \
             task",
            task_name(config.env.task)
        ),
    })
}

/// The protocol on `scenes` tables of `task`'s env, which must have a bin; `policy` acts in
/// the local episodes. `config.objects_per_scene` and `config.bin` are the env's business
/// here (see [`TidyUp::run`]).
pub fn tidy_up(
    task: &mut LocalTask,
    policy: &mut dyn LocalPolicy,
    scenes: usize,
    seed: u64,
    config: &TidyConfig,
    video_dir: Option<&Path>,
    progress: &mut dyn FnMut(&TidyProgress),
) -> Result<TidyReport, AgentError> {
    config.validate()?;
    if scenes == 0 {
        return Err(AgentError::Config {
            field: "scenes",
            reason: "must be at least 1".into(),
        });
    }
    let bin = task
        .env()
        .config()
        .scene
        .bin
        .ok_or_else(|| AgentError::Config {
            field: "env.scene.bin",
            reason: "the tidy-up protocol needs a scene with a bin".into(),
        })?;
    if let Some(dir) = video_dir {
        std::fs::create_dir_all(dir).map_err(|e| AgentError::Checkpoint {
            path: dir.to_path_buf(),
            reason: e.to_string(),
        })?;
    }
    let mut reports = Vec::with_capacity(scenes);
    for scene in 0..scenes {
        let scene_seed = reset_seed(seed, TIDY_STREAM, scene as u64);
        let video = video_dir.map(|dir| dir.join(format!("scene_{scene:02}.gif")));
        let mut recorder = video
            .as_deref()
            .map(|path| Recorder::install(task.env_mut(), path))
            .transpose()?;
        let outcome = tidy_scene(
            task,
            policy,
            config,
            &bin,
            scene_seed,
            recorder.as_mut(),
            &mut |attempts, policy_steps| {
                progress(&TidyProgress {
                    scene,
                    scenes,
                    attempts,
                    policy_steps,
                })
            },
        );
        task.env_mut().set_observer(None);
        let mut report = outcome?;
        report.scene = scene;
        if let Some(recorder) = recorder {
            report.video = Some(recorder.finish()?);
        }
        reports.push(report);
    }
    let sum = |f: fn(&SceneReport) -> usize| reports.iter().map(f).sum::<usize>();
    let (placed, cleared) = (sum(|r| r.placed), sum(|r| r.cleared));
    let totals = TidyTotals {
        scenes,
        placed,
        cleared,
        clear_rate: if placed == 0 {
            0.0
        } else {
            cleared as f64 / placed as f64
        },
        scenes_cleared: reports
            .iter()
            .filter(|r| r.stop == StopReason::TableClear)
            .count(),
        attempts: sum(|r| r.attempts),
        lifts: sum(|r| r.lifts),
        policy_steps: sum(|r| r.policy_steps),
        detection_failures: sum(|r| r.detection_failures),
    };
    Ok(TidyReport {
        method: task.method(),
        objects: task.env().config().scene.objects.clone(),
        seed,
        scenes: reports,
        totals,
    })
}

/// One table, cleared as far as the rules allow; `progress` gets (attempts, policy steps).
fn tidy_scene(
    task: &mut LocalTask,
    policy: &mut dyn LocalPolicy,
    config: &TidyConfig,
    bin: &BinConfig,
    scene_seed: u64,
    mut recorder: Option<&mut Recorder>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<SceneReport, AgentError> {
    // The target choice draws nothing at random, but the task's interface takes an rng.
    let mut rng = ChaCha8Rng::seed_from_u64(scene_seed);
    let approach_config = task.config().approach.clone();
    let mut obs = task.env_mut().reset(scene_seed).map_err(AgentError::env)?;
    if let Some(recorder) = recorder.as_deref_mut() {
        recorder.push_still(&obs)?;
    }
    let home = obs.robot.tcp_pose();
    let placed = world(task.env()).objects().len();
    let step_cap = config.policy_steps_per_object * placed;
    let attempt_cap = config.max_attempts_per_object * placed;
    let mut report = SceneReport {
        scene: 0,
        seed: scene_seed,
        placed,
        cleared: 0,
        cleared_objects: Vec::new(),
        left_on_table: Vec::new(),
        fell_off: Vec::new(),
        attempts: 0,
        lifts: 0,
        carries: 0,
        policy_steps: 0,
        scripted_steps: 0,
        detection_failures: 0,
        stop: StopReason::TableClear,
        video: None,
    };
    let stop = loop {
        if world(task.env()).objects_on_table().is_empty() {
            break StopReason::TableClear;
        }
        if report.detection_failures >= config.max_detection_failures {
            break StopReason::DetectionFailures;
        }
        if report.policy_steps >= step_cap {
            break StopReason::StepCap;
        }
        if report.attempts >= attempt_cap {
            break StopReason::AttemptCap;
        }
        report.attempts += 1;
        let choice = TargetChoice::MostRobustOutside(*bin);
        match task.start(obs, choice, &mut rng).map_err(AgentError::env)? {
            Start::Failed(_) => {
                report.detection_failures += 1;
                flush(&mut recorder, None)?;
            }
            Start::Ready {
                obs: local,
                approach_steps,
            } => {
                report.scripted_steps += approach_steps;
                flush(&mut recorder, task.target())?;
                let budget = step_cap - report.policy_steps;
                let episode = run_policy(task, policy, local, budget, config, &mut recorder)?;
                report.policy_steps += episode.steps;
                report.lifts += usize::from(episode.success);
                if episode.held {
                    let obs = task.env_mut().continue_scene().map_err(AgentError::env)?;
                    let carried = carry_to_bin(task.env_mut(), obs, bin, config, &approach_config)?;
                    report.scripted_steps += carried.steps;
                    report.carries += 1;
                    flush(&mut recorder, None)?;
                }
            }
        }
        let here = task.env_mut().continue_scene().map_err(AgentError::env)?;
        let back = return_home(task.env_mut(), here, &home, &approach_config)?;
        report.scripted_steps += back.steps;
        flush(&mut recorder, None)?;
        obs = task.env_mut().continue_scene().map_err(AgentError::env)?;
        progress(report.attempts, report.policy_steps);
    };
    report.stop = stop;
    let world = world(task.env());
    let on_table = world.objects_on_table();
    for (i, object) in world.objects().iter().enumerate() {
        let name = object.spec.name.clone();
        if world.object_in_bin(i) {
            report.cleared_objects.push(name);
        } else if on_table.contains(&i) {
            report.left_on_table.push(name);
        } else {
            report.fell_off.push(name);
        }
    }
    report.cleared = report.cleared_objects.len();
    Ok(report)
}

/// How a local episode ended.
struct Episode {
    steps: usize,
    /// The env's lift test (ground truth, counted only).
    success: bool,
    /// The env's lift ran and the closed fingers stayed apart: something is held.
    held: bool,
}

/// One deterministic episode of `policy`, cut short after `budget` steps.
fn run_policy(
    task: &mut LocalTask,
    policy: &mut dyn LocalPolicy,
    obs: LocalObs,
    budget: usize,
    config: &TidyConfig,
    recorder: &mut Option<&mut Recorder>,
) -> Result<Episode, AgentError> {
    policy.begin_episode();
    let mut obs = obs;
    let mut steps = 0;
    loop {
        let action = policy.act(task, &obs)?;
        let target = task.target();
        let step = task.step(&action).map_err(AgentError::env)?;
        steps += 1;
        flush(recorder, target)?;
        let lifted = step.terminated && !step.left_neighbourhood;
        if step.terminated || step.truncated || steps >= budget {
            let width = f64::from(step.obs.state[task.gripper_width_index()]);
            return Ok(Episode {
                steps,
                success: step.success,
                held: lifted && width >= config.held_min_width,
            });
        }
        obs = step.obs;
    }
}

/// Up to the carry height, across to the bin (clipped to the workspace), down to the release
/// height, then the open command held: the object drops into the bin.
fn carry_to_bin(
    env: &mut Env,
    obs: Obs,
    bin: &BinConfig,
    config: &TidyConfig,
    approach: &ApproachConfig,
) -> Result<Moved, AgentError> {
    let tcp = obs.robot.tcp_pose();
    let p = tcp.translation.vector;
    let carry_z = config.carry_height.max(p.z);
    let release = Vector3::new(
        bin.pose[0],
        bin.pose[1],
        bin.rim_height() + config.release_height,
    );
    let (release, _) = env.config().control.workspace.clip(release);
    let legs = [
        Point3::new(p.x, p.y, carry_z),
        Point3::new(release.x, release.y, carry_z),
        Point3::from(release),
    ];
    let mut moved =
        move_through(env, obs, &legs, tcp.rotation, true, approach).map_err(AgentError::env)?;
    if moved.episode_ended {
        return Ok(moved);
    }
    let hold = Action::Absolute {
        tcp: moved.obs.robot.tcp_pose(),
        close_gripper: false,
    };
    for _ in 0..config.release_steps {
        let step = env.step_scripted(&hold).map_err(AgentError::env)?;
        moved.steps += 1;
        moved.obs = step.obs;
        if step.terminated || step.truncated {
            moved.episode_ended = true;
            break;
        }
    }
    Ok(moved)
}

/// Up to the travel height, across, and down to `home`, the gripper open.
fn return_home(
    env: &mut Env,
    obs: Obs,
    home: &Iso,
    approach: &ApproachConfig,
) -> Result<Moved, AgentError> {
    let p = obs.robot.tcp_pose().translation.vector;
    let h = Point3::from(home.translation.vector);
    let travel_z = approach.travel_height.max(p.z).max(h.z);
    let legs = [
        Point3::new(p.x, p.y, travel_z),
        Point3::new(h.x, h.y, travel_z),
        h,
    ];
    move_through(env, obs, &legs, home.rotation, false, approach).map_err(AgentError::env)
}

fn world(env: &Env) -> &World {
    env.world().expect("the scene was reset")
}

fn flush(
    recorder: &mut Option<&mut Recorder>,
    target: Option<Point3<f64>>,
) -> Result<(), AgentError> {
    match recorder {
        Some(recorder) => recorder.flush(target),
        None => Ok(()),
    }
}

/// A scene's GIF: the static camera, the gripper camera beside it, every [`FRAME_EVERY`]
/// control steps, rendered by the env's observer and held until the loop knows the target to
/// mark on the static view.
struct Recorder {
    frames: Arc<Mutex<Vec<Panels>>>,
    camera: Camera,
    gif: GifWriter,
}

impl Recorder {
    fn install(env: &mut Env, path: &Path) -> Result<Self, AgentError> {
        let gif = GifWriter::new(path, VIDEO_FPS).map_err(AgentError::env)?;
        let rig = env.camera_rig().clone();
        let camera = rig.static_camera.clone();
        let frames = Arc::new(Mutex::new(Vec::new()));
        let (sink, renderer) = (frames.clone(), env.renderer().clone());
        let mut steps = 0usize;
        env.set_observer(Some(Box::new(move |world: &World| {
            steps += 1;
            if steps.is_multiple_of(FRAME_EVERY) {
                let items = world.render_items();
                let still = renderer.render(&rig.static_camera, &items);
                let gripper = renderer.render(&rig.gripper_camera(&world.tcp_pose()), &items);
                sink.lock()
                    .expect("the observer runs on this thread")
                    .push(panels(still, gripper));
            }
        })));
        Ok(Self {
            frames,
            camera,
            gif,
        })
    }

    /// The scene as the episode starts (a scene may end before the arm moves).
    fn push_still(&mut self, obs: &Obs) -> Result<(), AgentError> {
        if let (Some(still), Some(gripper)) = (&obs.images.static_cam, &obs.images.gripper_cam) {
            self.frames
                .lock()
                .expect("the observer runs on this thread")
                .push(panels(still.clone(), gripper.clone()));
        }
        self.flush(None)
    }

    /// Appends the frames held so far, `target` marked on the static view when it is in view.
    fn flush(&mut self, target: Option<Point3<f64>>) -> Result<(), AgentError> {
        let frames = std::mem::take(
            &mut *self
                .frames
                .lock()
                .expect("the observer runs on this thread"),
        );
        let (w, h) = (self.camera.width(), self.camera.height());
        let pixel = target.and_then(|p| match self.camera.project(&p) {
            Projection::InImage { u, v, .. } => Some((u as f32, v as f32)),
            _ => None,
        });
        for (still, gripper, gw, gh) in frames {
            let mut image = RgbImage::from_raw(w as u32, h as u32, still)
                .expect("frames have the static camera's size");
            if let Some((u, v)) = pixel {
                mark(&mut image, u, v, 0..w as u32);
            }
            let panels = [
                RgbView::new(image.as_raw(), w, h).map_err(AgentError::env)?,
                RgbView::new(&gripper, gw, gh).map_err(AgentError::env)?,
            ];
            self.gif
                .push_side_by_side(&panels, h)
                .map_err(AgentError::env)?;
        }
        Ok(())
    }

    fn finish(self) -> Result<PathBuf, AgentError> {
        self.gif.finish().map_err(AgentError::env)
    }
}

/// What a video frame keeps of the two views: the static view's RGB, the gripper view's RGB,
/// the gripper view's width and height.
type Panels = (Vec<u8>, Vec<u8>, usize, usize);

fn panels(still: Frame, gripper: Frame) -> Panels {
    (still.rgb, gripper.rgb, gripper.width, gripper.height)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::ScriptedGrasp;
    use crate::targets::{GroundTruthTargets, TargetDetector};
    use crate::task::tests::{detector, untrained_targets, DISCOUNT};
    use crate::task::TaskConfig;
    use vapo_affordance::camera::Camera as ModelCamera;
    use vapo_sim::env::EnvConfig;

    #[test]
    fn a_drawer_run_is_refused() {
        assert!(check_lift_run(&PolicyConfig::default()).is_ok());
        let mut drawer = PolicyConfig::default();
        drawer.env.task = TaskKind::Drawer;
        let error = check_lift_run(&drawer).unwrap_err().to_string();
        assert!(error.contains("is a drawer run"), "{error}");
    }

    /// A local task on a bin scene of two objects, `targets` for the approach, an untrained
    /// gripper detector and `task_config`'s steps per episode.
    fn tidy_task(
        method: Method,
        task_config: TaskConfig,
        targets: Box<dyn TargetDetector>,
    ) -> LocalTask {
        let mut env_config = EnvConfig {
            max_steps: task_config.env_max_steps(),
            ..EnvConfig::default()
        };
        env_config.scene.n_objects = 2;
        env_config.scene.bin = Some(BinConfig::default());
        env_config.render.static_camera = true;
        env_config.render.gripper_camera = true;
        LocalTask::new(
            vapo_sim::env::Env::new(env_config).unwrap(),
            method,
            task_config,
            DISCOUNT,
            targets,
            Some(detector(ModelCamera::Gripper, 2)),
        )
        .unwrap()
    }

    /// Holds the gripper open where it is: never grasps.
    struct Hover;

    impl LocalPolicy for Hover {
        fn act(&mut self, _task: &LocalTask, _obs: &LocalObs) -> Result<Action, AgentError> {
            Ok(Action::Pickup([0.0, 0.0, 0.0, 0.0, 1.0]))
        }
    }

    #[test]
    fn a_policy_that_never_grasps_stops_at_the_step_cap_exactly() {
        // Targets from ground truth: the untrained detector's centres may all be out of
        // reach, and the cap does not care where targets come from.
        let mut task = tidy_task(
            Method::LocalSac,
            TaskConfig {
                max_policy_steps: 3,
                ..TaskConfig::default()
            },
            Box::new(GroundTruthTargets),
        );
        let config = TidyConfig {
            policy_steps_per_object: 4,
            max_detection_failures: 50,
            max_attempts_per_object: 50,
            ..TidyConfig::default()
        };
        let report = tidy_up(&mut task, &mut Hover, 1, 7, &config, None, &mut |_| {}).unwrap();
        let scene = &report.scenes[0];
        assert_eq!(scene.placed, 2);
        assert_eq!(scene.stop, StopReason::StepCap, "{scene:?}");
        // Episodes of 3 steps against a cap of 8: the third is cut after 2.
        assert_eq!(scene.policy_steps, 8);
        assert_eq!(scene.attempts - scene.detection_failures, 3);
        assert_eq!((scene.cleared, scene.lifts, scene.carries), (0, 0, 0));
        assert_eq!(scene.left_on_table.len() + scene.fell_off.len(), 2);
        assert_eq!(report.totals.policy_steps, 8);
    }

    #[test]
    fn three_failed_detections_end_a_scene_and_the_run_repeats_exactly() {
        // An approach given one step per leg never reaches its hover point.
        let approach = ApproachConfig {
            max_steps_per_leg: 1,
            ..ApproachConfig::default()
        };
        let mut task = tidy_task(
            Method::Vapo,
            TaskConfig {
                approach,
                max_policy_steps: 3,
                ..TaskConfig::default()
            },
            untrained_targets(),
        );
        let dir = tempfile::tempdir().unwrap();
        let still = task.env().camera_rig().static_camera.clone();
        let mut run = |video: Option<&Path>| {
            let mut calls = 0;
            let report = tidy_up(
                &mut task,
                &mut ScriptedGrasp::default(),
                2,
                3,
                &TidyConfig::default(),
                video,
                &mut |_| calls += 1,
            )
            .unwrap();
            (report, calls)
        };
        let (report, calls) = run(Some(dir.path()));
        assert_eq!(report.scenes.len(), 2);
        assert_ne!(report.scenes[0].seed, report.scenes[1].seed);
        for scene in &report.scenes {
            assert_eq!(scene.stop, StopReason::DetectionFailures, "{scene:?}");
            assert_eq!((scene.attempts, scene.detection_failures), (3, 3));
            assert_eq!(scene.policy_steps, 0);
            let video = scene.video.as_ref().expect("a video per scene");
            // The static view and the square gripper view scaled to its height, side by side.
            let (h, w) = (still.height() as u32, still.width() as u32);
            assert_eq!(image::image_dimensions(video).unwrap(), (w + h, h));
        }
        assert_eq!(calls, 6);
        assert_eq!(report.totals.detection_failures, 6);
        let (again, _) = run(None);
        let strip = |mut r: TidyReport| {
            r.scenes.iter_mut().for_each(|s| s.video = None);
            r
        };
        assert_eq!(strip(report), again);
    }

    #[test]
    fn a_scene_without_a_bin_and_bad_settings_are_refused_by_name() {
        let mut task = crate::task::tests::local_task(Method::Vapo, 3);
        let error = tidy_up(
            &mut task,
            &mut Hover,
            1,
            0,
            &TidyConfig::default(),
            None,
            &mut |_| {},
        )
        .unwrap_err();
        assert!(error.to_string().contains("scene.bin"), "{error}");
        let config = TidyConfig {
            carry_height: f64::NAN,
            ..TidyConfig::default()
        };
        let error = config.validate().unwrap_err();
        assert!(error.to_string().contains("carry_height"), "{error}");
    }
}
