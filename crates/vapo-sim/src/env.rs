//! The Gymnasium-style environment: `reset(seed) -> Obs`, `step(action) -> Step`.
//!
//! Tasks report sparse success only (reward 1 on success, else 0); shaping belongs to the
//! agent. The lift task is the paper's success test: when the gripper closes, the env closes
//! it fully, lifts, and waits 2 s in the air; success if an object is still held.

use crate::control::{
    self, Action, ActionError, ActionMode, ActionSpace, ControlConfig, MotionReport,
};
use crate::math::{quat_xyzw, Iso, Translation3};
use crate::objects::{self, ObjectSpec};
use crate::render::{
    CameraConfig, CameraRig, Frame, Randomization, RenderError, Renderer, RendererConfig,
};
use crate::scene::{self, SceneConfig, SceneError, SceneKind};
use crate::world::{seg, PhysicsConfig, World};
use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskKind {
    /// Free play: no success, no termination (play-data collection).
    Play,
    /// Close the gripper on an object; success if it is still held after the scripted lift.
    Lift,
    /// Open the drawer at least `drawer_success_opening`.
    Drawer,
}

vapo_io::named_by_serde!(TaskKind, "task");

impl TaskKind {
    /// The action mode a task takes unless its config names another: the paper's 5-D pickup
    /// action for the lift, its 7-D relative action for the drawer, and absolute poses for
    /// play (the teleoperator's commands).
    pub fn default_action_mode(self) -> ActionMode {
        match self {
            TaskKind::Play => ActionMode::Absolute,
            TaskKind::Lift => ActionMode::Pickup,
            TaskKind::Drawer => ActionMode::Relative,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LiftConfig {
    /// Control steps the gripper is given to close before lifting.
    pub close_steps: usize,
    /// How high the scripted lift raises the TCP, metres.
    pub lift_height: f64,
    /// Time held in the air, seconds.
    pub hold_seconds: f64,
    /// An object counts as lifted when its lowest point is this far above the table.
    pub min_clearance: f64,
}

impl Default for LiftConfig {
    fn default() -> Self {
        Self {
            close_steps: 12,
            lift_height: 0.2,
            hold_seconds: 2.0,
            min_clearance: 0.05,
        }
    }
}

/// A choice of the two cameras.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cameras {
    pub static_camera: bool,
    pub gripper_camera: bool,
}

impl Cameras {
    pub const NONE: Cameras = Cameras {
        static_camera: false,
        gripper_camera: false,
    };
    pub const STATIC: Cameras = Cameras {
        static_camera: true,
        gripper_camera: false,
    };
    pub const GRIPPER: Cameras = Cameras {
        static_camera: false,
        gripper_camera: true,
    };

    /// The cameras a render config renders.
    pub fn configured(render: &RenderConfig) -> Self {
        Self {
            static_camera: render.static_camera,
            gripper_camera: render.gripper_camera,
        }
    }

    /// The cameras both choices hold.
    pub fn and(self, other: Cameras) -> Self {
        Self {
            static_camera: self.static_camera && other.static_camera,
            gripper_camera: self.gripper_camera && other.gripper_camera,
        }
    }
}

/// Which cameras are rendered into each observation (RL renders only the gripper camera;
/// play-data collection both).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderConfig {
    pub static_camera: bool,
    pub gripper_camera: bool,
    /// The renderer. Segmentation is ground truth, so observations carry none by default
    /// (`renderer.outputs.seg = false`); labelling and evaluation turn it on.
    pub renderer: RendererConfig,
    /// Seeded domain randomisation, drawn anew at every reset from the episode's seed
    /// (all zero, i.e. off, by default).
    pub randomization: Randomization,
}

impl Default for RenderConfig {
    fn default() -> Self {
        let mut renderer = RendererConfig::default();
        renderer.outputs.seg = false;
        Self {
            static_camera: false,
            gripper_camera: false,
            renderer,
            randomization: Randomization::default(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    pub scene: SceneConfig,
    pub physics: PhysicsConfig,
    pub control: ControlConfig,
    pub task: TaskKind,
    /// The actions `step` takes; unset: the task's own ([`TaskKind::default_action_mode`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub action_mode: Option<ActionMode>,
    pub lift: LiftConfig,
    pub cameras: CameraConfig,
    pub render: RenderConfig,
    pub drawer_success_opening: f64,
    /// Steps before truncation.
    pub max_steps: usize,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            scene: SceneConfig::default(),
            physics: PhysicsConfig::default(),
            control: ControlConfig::default(),
            task: TaskKind::Lift,
            action_mode: None,
            lift: LiftConfig::default(),
            cameras: CameraConfig::default(),
            render: RenderConfig::default(),
            drawer_success_opening: 0.15,
            max_steps: 100,
        }
    }
}

impl LiftConfig {
    /// Checks every setting's range (`lift.` prefixed field names).
    pub fn validate(&self) -> Result<(), String> {
        use vapo_io::range::{above, closed, count};
        count("lift.close_steps", self.close_steps, 1, 1000)?;
        above("lift.lift_height", self.lift_height, 0.0, 1.0)?;
        closed("lift.hold_seconds", self.hold_seconds, 0.0, 60.0)?;
        closed("lift.min_clearance", self.min_clearance, 0.0, 1.0)
    }
}

impl EnvConfig {
    /// Checks the range of every numeric setting, naming the field; [`Env::new`] calls it.
    pub fn validate(&self) -> Result<(), EnvError> {
        use vapo_io::range::{above, count};
        let config = EnvError::Config;
        self.physics.validate().map_err(config)?;
        self.scene.validate().map_err(config)?;
        self.control.validate().map_err(config)?;
        self.lift.validate().map_err(config)?;
        above(
            "drawer_success_opening",
            self.drawer_success_opening,
            0.0,
            1.0,
        )
        .map_err(config)?;
        count("max_steps", self.max_steps, 1, usize::MAX).map_err(config)?;
        self.render.randomization.validate()?;
        Ok(())
    }

    /// The action mode `step` takes: the configured one, else the task's.
    pub fn action_mode(&self) -> ActionMode {
        self.action_mode
            .unwrap_or_else(|| self.task.default_action_mode())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("bad action: {0}")]
    Action(#[from] ActionError),
    #[error(
        "this env takes {expected} actions ({} components; action_mode in the env config), \
         got a {got} action",
        expected.dim()
    )]
    ActionMode {
        expected: ActionMode,
        got: ActionMode,
    },
    #[error("step() called before reset()")]
    NotReset,
    #[error("step() called after the episode ended: call reset()")]
    EpisodeOver,
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error(transparent)]
    Objects(#[from] objects::ObjectError),
    #[error("invalid env config: {0}")]
    Config(String),
    #[error(transparent)]
    Render(#[from] RenderError),
}

/// Proprioception: what a real robot reports about itself.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotState {
    pub tcp_pos: [f64; 3],
    pub tcp_quat_xyzw: [f64; 4],
    /// Extrinsic xyz Euler angles of the TCP (roll, pitch, yaw), radians.
    pub tcp_euler: [f64; 3],
    /// Measured distance between the finger pads, metres.
    pub gripper_width: f64,
    /// Arm joint angles, radians.
    pub joints: [f64; 7],
    /// The gripper command in force: true = closed.
    pub gripper_closed: bool,
}

impl RobotState {
    pub fn of(world: &World) -> Self {
        let tcp = world.tcp_pose();
        let (r, p, y) = tcp.rotation.euler_angles();
        let t = tcp.translation.vector;
        Self {
            tcp_pos: [t.x, t.y, t.z],
            tcp_quat_xyzw: quat_xyzw(&tcp.rotation),
            tcp_euler: [r, p, y],
            gripper_width: world.gripper_width(),
            joints: world.joints(),
            gripper_closed: world.gripper_closed(),
        }
    }

    pub fn tcp_pose(&self) -> Iso {
        let q = nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(
            self.tcp_quat_xyzw[3],
            self.tcp_quat_xyzw[0],
            self.tcp_quat_xyzw[1],
            self.tcp_quat_xyzw[2],
        ));
        Iso::from_parts(
            Translation3::new(self.tcp_pos[0], self.tcp_pos[1], self.tcp_pos[2]),
            q,
        )
    }
}

/// Camera images of one observation; a camera not selected in [`RenderConfig`] is None.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Images {
    pub static_cam: Option<Frame>,
    pub gripper_cam: Option<Frame>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Obs {
    pub robot: RobotState,
    pub images: Images,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepInfo {
    pub success: bool,
    pub motion: MotionReport,
    /// Ground truth, for evaluation: the object the lift raised, if any.
    pub lifted_object: Option<String>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    pub obs: Obs,
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    pub info: StepInfo,
}

/// Called with the world after every control step, scripted ones (the lift) included.
pub type StepObserver = Box<dyn FnMut(&World) + Send>;

/// Scene layouts tried per reset: a seed whose objects find no room on the table is replaced
/// by seeds derived from it, so the episode still depends on its seed alone.
pub const SCENE_ATTEMPTS: u64 = 8;
/// ChaCha streams of a reset seed that give its replacement seeds (stream 16 + attempt).
const LAYOUT_RETRY_STREAM: u64 = 16;

/// The seed of layout attempt `attempt` of a reset from `seed` (attempt 0 is `seed` itself).
pub fn layout_seed(seed: u64, attempt: u64) -> u64 {
    if attempt == 0 {
        return seed;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(LAYOUT_RETRY_STREAM + attempt);
    rng.next_u64()
}

/// The environment. `reset(seed)` builds a fresh scene from the seed alone; `step(action)`
/// takes actions of the config's [`ActionMode`] only (see [`Env::action_space`]).
/// Observations hold proprioception and the selected cameras' images, without segmentation
/// unless the config asks for it. Simulator state, including ground truth, is reachable
/// through [`Env::world`] for oracles, the scripted teleoperator and evaluation only.
/// An `Env` is `Send`, so evaluation envs can run in threads.
pub struct Env {
    observer: Option<StepObserver>,
    cfg: EnvConfig,
    rig: CameraRig,
    renderer: Renderer,
    /// The configured cameras that observations render now ([`Env::set_rendered`]).
    rendered: Cameras,
    pool: Vec<ObjectSpec>,
    world: Option<World>,
    /// The seed the current scene was built from (see [`layout_seed`]).
    scene_seed: Option<u64>,
    steps: usize,
    done: bool,
    /// Name of the object the lift task must raise (None: any object).
    lift_target: Option<String>,
}

impl Env {
    pub fn new(cfg: EnvConfig) -> Result<Self, EnvError> {
        cfg.validate()?;
        let pool = objects::select(&cfg.scene.objects)?;
        let rig = cfg.cameras.rig()?;
        let renderer = Renderer::new(cfg.render.renderer.clone())?;
        Ok(Self {
            observer: None,
            rendered: Cameras::configured(&cfg.render),
            cfg,
            rig,
            renderer,
            pool,
            world: None,
            scene_seed: None,
            steps: 0,
            done: false,
            lift_target: None,
        })
    }

    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The mode and bounds of the actions `step` takes.
    pub fn action_space(&self) -> ActionSpace {
        ActionSpace::new(self.cfg.action_mode(), &self.cfg.control.workspace)
    }

    /// Length of an action vector of this env's mode.
    pub fn action_dim(&self) -> usize {
        self.cfg.action_mode().dim()
    }

    /// The objects this env draws its scenes from.
    pub fn object_pool(&self) -> &[ObjectSpec] {
        &self.pool
    }

    /// A fresh, independent episode: the scene is rebuilt from `seed` alone. A layout with no
    /// room for its objects is replaced by the next of up to [`SCENE_ATTEMPTS`] seeds derived
    /// from `seed` ([`layout_seed`]; [`Env::scene_seed`] says which one was used).
    pub fn reset(&mut self, seed: u64) -> Result<Obs, EnvError> {
        self.reset_with_objects(seed, None)
    }

    /// Like [`Env::reset`], but with the given objects (all of them, in this order) instead of
    /// a draw from the pool. Oracles use it to visit every object.
    pub fn reset_with_objects(
        &mut self,
        seed: u64,
        objects: Option<&[ObjectSpec]>,
    ) -> Result<Obs, EnvError> {
        let mut attempt = 0;
        loop {
            match self.build_scene(layout_seed(seed, attempt), objects) {
                Err(EnvError::Scene(SceneError::NoRoom(..))) if attempt + 1 < SCENE_ATTEMPTS => {
                    attempt += 1
                }
                result => return result,
            }
        }
    }

    /// A new episode in the current scene, which is not rebuilt: the step count and the
    /// episode's end start afresh (the lift target is cleared), the world stays as it is. The
    /// tidy-up protocol picks object after object from one table this way.
    pub fn continue_scene(&mut self) -> Result<Obs, EnvError> {
        if self.world.is_none() {
            return Err(EnvError::NotReset);
        }
        self.steps = 0;
        self.done = false;
        self.lift_target = None;
        Ok(self.observe())
    }

    /// The seed the current scene was built from: the reset's seed, or the derived seed that
    /// replaced a layout with no room. None before the first reset.
    pub fn scene_seed(&self) -> Option<u64> {
        self.scene_seed
    }

    fn build_scene(&mut self, seed: u64, objects: Option<&[ObjectSpec]>) -> Result<Obs, EnvError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let drawn;
        let objects = match objects {
            Some(list) => list,
            None => {
                drawn = scene::draw_objects(&self.cfg.scene, &self.pool, &mut rng);
                &drawn
            }
        };
        let mut world = scene::build(&self.cfg.scene, &self.cfg.physics, objects, &mut rng)?;
        if self.cfg.render.randomization != Randomization::default() {
            let perturbation = self.cfg.render.randomization.sample(seed)?;
            self.renderer = Renderer::new(perturbation.renderer_config(&self.cfg.render.renderer))?;
            self.rig = perturbation.camera_rig(&self.cfg.cameras.rig()?);
            world.recolor(|color, seg_id| match seg_id {
                seg::TABLE => perturbation.table_color(color),
                id if id >= seg::OBJECT_SEG_BASE => perturbation.object_color(color, id),
                _ => color,
            });
        }
        self.world = Some(world);
        self.scene_seed = Some(seed);
        self.steps = 0;
        self.done = false;
        self.lift_target = None;
        Ok(self.observe())
    }

    /// Installs (or removes) a callback run after every control step, for videos and tools.
    pub fn set_observer(&mut self, observer: Option<StepObserver>) {
        self.observer = observer;
    }

    /// The renderer the env uses for its observations.
    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }

    /// Restricts lift success to one object (evaluation of a targeted pick).
    pub fn set_lift_target(&mut self, name: Option<String>) {
        self.lift_target = name;
    }

    pub fn world(&self) -> Option<&World> {
        self.world.as_ref()
    }

    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The calibrated cameras (intrinsics, world_T_cam, tcp_T_cam).
    pub fn camera_rig(&self) -> &CameraRig {
        &self.rig
    }

    /// Restricts the cameras that observations render to `cameras`, a subset of the
    /// configured ones (an error otherwise): a task that reads the static camera only at a
    /// reset skips its rendering at the steps in between. [`Cameras::configured`] restores
    /// them all.
    pub fn set_rendered(&mut self, cameras: Cameras) -> Result<(), EnvError> {
        let configured = Cameras::configured(&self.cfg.render);
        if cameras.and(configured) != cameras {
            return Err(EnvError::Config(format!(
                "cannot render {cameras:?}: the config renders {configured:?} (render.static_camera, render.gripper_camera)"
            )));
        }
        self.rendered = cameras;
        Ok(())
    }

    /// The current observation, rendered anew with the cameras of [`Env::rendered`].
    pub fn observation(&self) -> Result<Obs, EnvError> {
        if self.world.is_none() {
            return Err(EnvError::NotReset);
        }
        Ok(self.observe())
    }

    fn observe(&self) -> Obs {
        let world = self.world.as_ref().expect("reset");
        let robot = RobotState::of(world);
        let render = &self.rendered;
        let items = if render.static_camera || render.gripper_camera {
            world.render_items()
        } else {
            Vec::new()
        };
        let images = Images {
            static_cam: render
                .static_camera
                .then(|| self.renderer.render(&self.rig.static_camera, &items)),
            gripper_cam: render.gripper_camera.then(|| {
                self.renderer
                    .render(&self.rig.gripper_camera(&world.tcp_pose()), &items)
            }),
        };
        Obs { robot, images }
    }

    /// One control step of `action`, which must be of the env's [`ActionMode`].
    pub fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let expected = self.cfg.action_mode();
        if action.mode() != expected {
            return Err(EnvError::ActionMode {
                expected,
                got: action.mode(),
            });
        }
        self.step_scripted(action)
    }

    /// One control step of an action of any mode, for a scripted controller that hands the
    /// episode over to a policy acting in the env's mode (VAPO's model-based approach drives
    /// absolute poses before its local policy takes pickup actions). Steps count alike.
    pub fn step_scripted(&mut self, action: &Action) -> Result<Step, EnvError> {
        action.validate()?;
        if self.done {
            return Err(EnvError::EpisodeOver);
        }
        let world = self.world.as_mut().ok_or(EnvError::NotReset)?;
        let was_closed = world.gripper_closed();
        let motion = control_step(world, action, &self.cfg, &mut self.observer);
        self.steps += 1;
        let mut info = StepInfo {
            motion,
            ..Default::default()
        };
        let mut terminated = false;
        match self.cfg.task {
            TaskKind::Play => {}
            TaskKind::Lift => {
                if action.close_gripper() && !was_closed {
                    info.lifted_object = scripted_lift(world, &self.cfg, &mut self.observer);
                    info.success = match (&info.lifted_object, &self.lift_target) {
                        (Some(lifted), Some(target)) => lifted == target,
                        (lifted, None) => lifted.is_some(),
                        (None, Some(_)) => false,
                    };
                    terminated = true;
                }
            }
            TaskKind::Drawer => {
                info.success = world.drawer_opening() >= self.cfg.drawer_success_opening;
                terminated = info.success;
            }
        }
        let truncated = !terminated && self.steps >= self.cfg.max_steps;
        self.done = terminated || truncated;
        Ok(Step {
            obs: self.observe(),
            reward: if info.success { 1.0 } else { 0.0 },
            terminated,
            truncated,
            info,
        })
    }

    pub fn scene_kind(&self) -> SceneKind {
        self.cfg.scene.kind
    }
}

/// One control step, then the observer.
fn control_step(
    world: &mut World,
    action: &Action,
    cfg: &EnvConfig,
    observer: &mut Option<StepObserver>,
) -> MotionReport {
    let report = control::apply(world, action, &cfg.control);
    if let Some(observe) = observer {
        observe(world);
    }
    report
}

/// Closes the gripper, lifts straight up and holds; returns the object still held.
fn scripted_lift(
    world: &mut World,
    cfg: &EnvConfig,
    observer: &mut Option<StepObserver>,
) -> Option<String> {
    let hold = |world: &mut World, observer: &mut Option<StepObserver>| {
        let action = Action::Absolute {
            tcp: world.tcp_pose(),
            close_gripper: true,
        };
        control_step(world, &action, cfg, observer);
    };
    for _ in 0..cfg.lift.close_steps {
        hold(world, observer);
    }
    let mut goal = world.tcp_pose();
    goal.translation.vector.z += cfg.lift.lift_height;
    let lift_steps = (cfg.lift.lift_height / cfg.control.max_abs_pos).ceil() as usize + 2;
    for _ in 0..lift_steps {
        control_step(
            world,
            &Action::Absolute {
                tcp: goal,
                close_gripper: true,
            },
            cfg,
            observer,
        );
    }
    let hold_steps = (cfg.lift.hold_seconds * cfg.physics.control_hz).round() as usize;
    for _ in 0..hold_steps {
        hold(world, observer);
    }
    (0..world.objects().len())
        .find(|&i| world.object_in_grip(i) && world.object_min_z(i) > cfg.lift.min_clearance)
        .map(|i| world.objects()[i].spec.name.clone())
}
