//! From commands to joint motion: the three control modes, the workspace box, inverse
//! kinematics and the contact sweep that keeps the kinematic arm out of the table and objects.

use crate::math::{Iso, Translation3, UnitQuaternion, Vector3};
use crate::robot::kinematics::{self, IkConfig};
use crate::world::World;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// An action, in one of the three control modes.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// The pickup action, all in [-1, 1]: dx, dy, dz, dyaw, gripper (> 0 open, <= 0 close).
    /// The translation is expressed in the gripper's yaw frame (x along the TCP's x axis
    /// projected on the table, z up), so it reads the same whatever the gripper's yaw, as
    /// in the authors' setup; the gripper stays top-down.
    Pickup([f64; 5]),
    /// The 7-D relative action in [-1, 1]: dx, dy, dz (world frame), droll, dpitch, dyaw
    /// (extrinsic, applied to the current orientation), gripper.
    Relative([f64; 7]),
    /// An absolute TCP pose target, approached at the absolute-mode speed limit.
    Absolute { tcp: Iso, close_gripper: bool },
}

/// The three control modes, as an env config names the one its task takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActionMode {
    /// [`Action::Pickup`]: 5-D, all in [-1, 1].
    Pickup,
    /// [`Action::Relative`]: 7-D, all in [-1, 1].
    Relative,
    /// [`Action::Absolute`], as a vector the 7-D absolute action of the play data:
    /// x, y, z (world metres), roll, pitch, yaw (extrinsic xyz, radians), gripper
    /// (> 0 open, <= 0 close).
    Absolute,
}

impl ActionMode {
    /// Length of the mode's action vector.
    pub fn dim(self) -> usize {
        match self {
            ActionMode::Pickup => 5,
            ActionMode::Relative | ActionMode::Absolute => 7,
        }
    }

    /// Index of the gripper component in the action vector.
    pub fn gripper_index(self) -> usize {
        self.dim() - 1
    }
}

vapo_io::named_by_serde!(ActionMode, "action mode");

/// An env's action space: the mode and per-component bounds of its action vectors.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ActionSpace {
    pub mode: ActionMode,
    pub low: Vec<f64>,
    pub high: Vec<f64>,
}

impl ActionSpace {
    /// The bounds of `mode`: [-1, 1] for the pickup and relative modes; for the absolute mode
    /// the workspace box, [-pi, pi] for the angles and [-1, 1] for the gripper.
    pub fn new(mode: ActionMode, workspace: &WorkspaceBox) -> Self {
        let (low, high) = match mode {
            ActionMode::Pickup | ActionMode::Relative => {
                (vec![-1.0; mode.dim()], vec![1.0; mode.dim()])
            }
            ActionMode::Absolute => {
                let mut low = workspace.min.to_vec();
                let mut high = workspace.max.to_vec();
                low.extend([-PI, -PI, -PI, -1.0]);
                high.extend([PI, PI, PI, 1.0]);
                (low, high)
            }
        };
        Self { mode, low, high }
    }

    pub fn dim(&self) -> usize {
        self.mode.dim()
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ActionError {
    #[error("action component {index} is {value}: actions must be finite")]
    NotFinite { index: usize, value: f64 },
    #[error("action component {index} is {value}: relative actions must lie in [-1, 1]")]
    OutOfRange { index: usize, value: f64 },
    #[error("a {mode} action has {expected} components, got {actual}")]
    Length {
        mode: ActionMode,
        expected: usize,
        actual: usize,
    },
}

impl Action {
    /// The action of `mode` from its vector form (see [`ActionMode`]); the values are checked
    /// as [`Action::validate`] does.
    pub fn from_values(mode: ActionMode, values: &[f64]) -> Result<Action, ActionError> {
        if values.len() != mode.dim() {
            return Err(ActionError::Length {
                mode,
                expected: mode.dim(),
                actual: values.len(),
            });
        }
        let action = match mode {
            ActionMode::Pickup => Action::Pickup(std::array::from_fn(|i| values[i])),
            ActionMode::Relative => Action::Relative(std::array::from_fn(|i| values[i])),
            ActionMode::Absolute => {
                if let Some(index) = values.iter().position(|v| !v.is_finite()) {
                    return Err(ActionError::NotFinite {
                        index,
                        value: values[index],
                    });
                }
                Action::Absolute {
                    tcp: Iso::from_parts(
                        Translation3::new(values[0], values[1], values[2]),
                        UnitQuaternion::from_euler_angles(values[3], values[4], values[5]),
                    ),
                    close_gripper: values[6] <= 0.0,
                }
            }
        };
        action.validate()?;
        Ok(action)
    }

    pub fn mode(&self) -> ActionMode {
        match self {
            Action::Pickup(_) => ActionMode::Pickup,
            Action::Relative(_) => ActionMode::Relative,
            Action::Absolute { .. } => ActionMode::Absolute,
        }
    }

    /// Rejects NaN, infinite and out-of-range actions.
    pub fn validate(&self) -> Result<(), ActionError> {
        let check = |values: &[f64], bounded: bool| {
            for (index, &value) in values.iter().enumerate() {
                if !value.is_finite() {
                    return Err(ActionError::NotFinite { index, value });
                }
                if bounded && value.abs() > 1.0 + 1e-9 {
                    return Err(ActionError::OutOfRange { index, value });
                }
            }
            Ok(())
        };
        match self {
            Action::Pickup(a) => check(a, true),
            Action::Relative(a) => check(a, true),
            Action::Absolute { tcp, .. } => {
                let t = tcp.translation.vector;
                let q = tcp.rotation.quaternion();
                check(&[t.x, t.y, t.z, q.i, q.j, q.k, q.w], false)
            }
        }
    }

    pub fn close_gripper(&self) -> bool {
        match self {
            Action::Pickup(a) => a[4] <= 0.0,
            Action::Relative(a) => a[6] <= 0.0,
            Action::Absolute { close_gripper, .. } => *close_gripper,
        }
    }
}

/// Box the TCP target is clipped to, in world coordinates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkspaceBox {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Default for WorkspaceBox {
    fn default() -> Self {
        Self {
            min: [0.20, -0.40, 0.005],
            max: [0.85, 0.50, 0.60],
        }
    }
}

impl WorkspaceBox {
    /// Clips a position; reports whether it moved.
    pub fn clip(&self, p: Vector3<f64>) -> (Vector3<f64>, bool) {
        let c = Vector3::from_fn(|i, _| p[i].clamp(self.min[i], self.max[i]));
        (c, c != p)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    pub workspace: WorkspaceBox,
    /// Largest translation and rotation of one relative action (the authors' 2 cm, 0.05 rad).
    pub max_rel_pos: f64,
    pub max_rel_rot: f64,
    /// Speed limits of absolute-pose commands, per control step.
    pub max_abs_pos: f64,
    pub max_abs_rot: f64,
    /// A motion the sweep stops short slides: what is left of it is retried along each world
    /// axis in turn and then as the turn alone, each as far as the sweep lets it, so that a
    /// surface the hand presses against stops only the part of the motion into it, as it does
    /// under a real arm's compliant control. Off, a blocked motion stops whole at the first
    /// contact. The drawer's pull needs it: a pull with the slightest downward or turning
    /// component stops dead against the drawer front otherwise.
    pub slide: bool,
    #[serde(skip)]
    pub ik: IkConfig,
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            workspace: WorkspaceBox::default(),
            max_rel_pos: 0.02,
            max_rel_rot: 0.05,
            max_abs_pos: 0.03,
            max_abs_rot: 0.1,
            slide: false,
            ik: IkConfig::default(),
        }
    }
}

impl ControlConfig {
    /// Checks every setting's range (`control.` prefixed field names).
    pub fn validate(&self) -> Result<(), String> {
        use vapo_io::range::{above, interval};
        let w = &self.workspace;
        interval("control.workspace (min, max)", &w.min, &w.max, 5.0)?;
        above("control.max_rel_pos", self.max_rel_pos, 0.0, 1.0)?;
        above("control.max_rel_rot", self.max_rel_rot, 0.0, PI)?;
        above("control.max_abs_pos", self.max_abs_pos, 0.0, 1.0)?;
        above("control.max_abs_rot", self.max_abs_rot, 0.0, PI)
    }
}

/// What happened to a command on its way to the joints.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MotionReport {
    /// The target was outside the workspace box and was clipped.
    pub clipped: bool,
    /// Inverse kinematics found no solution; the arm did not move.
    pub unreachable: bool,
    /// The hand or fingers would have hit something; the motion stopped short.
    pub blocked: bool,
}

/// The top-down TCP orientation at yaw `psi`: Rz(psi) * Rx(pi).
pub fn top_down(psi: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(0.0, 0.0, psi)
        * UnitQuaternion::from_euler_angles(PI, 0.0, 0.0)
}

/// Yaw of a (roughly) top-down TCP orientation: the angle of its x axis in the table plane.
pub fn tcp_yaw(rotation: &UnitQuaternion<f64>) -> f64 {
    let x = rotation * Vector3::x();
    x.y.atan2(x.x)
}

/// The TCP pose an action asks for, before clipping.
pub fn target_pose(current: &Iso, action: &Action, cfg: &ControlConfig) -> Iso {
    match action {
        Action::Pickup(a) => {
            let yaw = tcp_yaw(&current.rotation);
            let frame = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
            let delta = frame * Vector3::new(a[0], a[1], a[2]) * cfg.max_rel_pos;
            Iso::from_parts(
                Translation3::from(current.translation.vector + delta),
                top_down(yaw + a[3] * cfg.max_rel_rot),
            )
        }
        Action::Relative(a) => {
            let delta = Vector3::new(a[0], a[1], a[2]) * cfg.max_rel_pos;
            let rot = UnitQuaternion::from_euler_angles(
                a[3] * cfg.max_rel_rot,
                a[4] * cfg.max_rel_rot,
                a[5] * cfg.max_rel_rot,
            );
            Iso::from_parts(
                Translation3::from(current.translation.vector + delta),
                rot * current.rotation,
            )
        }
        Action::Absolute { tcp, .. } => {
            let delta = tcp.translation.vector - current.translation.vector;
            let step = if delta.norm() > cfg.max_abs_pos {
                delta * (cfg.max_abs_pos / delta.norm())
            } else {
                delta
            };
            let angle = current.rotation.angle_to(&tcp.rotation);
            let t = if angle > cfg.max_abs_rot {
                cfg.max_abs_rot / angle
            } else {
                1.0
            };
            Iso::from_parts(
                Translation3::from(current.translation.vector + step),
                current.rotation.slerp(&tcp.rotation, t),
            )
        }
    }
}

/// Executes one control step of `action` on the world.
pub fn apply(world: &mut World, action: &Action, cfg: &ControlConfig) -> MotionReport {
    let current = world.tcp_pose();
    let mut target = target_pose(&current, action, cfg);
    let (clipped_pos, clipped) = cfg.workspace.clip(target.translation.vector);
    target.translation = Translation3::from(clipped_pos);
    let q_now = world.joints();
    let mut report = MotionReport {
        clipped,
        ..Default::default()
    };
    let q_target = match kinematics::inverse(&target, &q_now, &cfg.ik) {
        Ok(solution) => {
            let fraction = world.limit_motion(&q_now, &solution.q, cfg.slide);
            report.blocked = fraction < 1.0;
            let reached = interpolate(&q_now, &solution.q, fraction);
            if report.blocked && cfg.slide {
                slide(world, reached, &target, cfg)
            } else {
                reached
            }
        }
        Err(_) => {
            report.unreachable = true;
            q_now
        }
    };
    world.step_control(&q_target, action.close_gripper());
    report
}

fn interpolate(from: &[f64; 7], to: &[f64; 7], fraction: f64) -> [f64; 7] {
    std::array::from_fn(|i| from[i] + fraction * (to[i] - from[i]))
}

/// The rest of a motion to `target` from the joints `q` the sweep stopped it at: x, y and z,
/// then the turn, each from where the last left the hand and as far as the sweep allows
/// ([`ControlConfig::slide`]). A part the IK cannot reach is skipped.
fn slide(world: &World, mut q: [f64; 7], target: &Iso, cfg: &ControlConfig) -> [f64; 7] {
    for part in 0..4 {
        let mut pose = kinematics::forward(&q).tcp;
        if part < 3 {
            let mut position = pose.translation.vector;
            position[part] = target.translation.vector[part];
            pose.translation = Translation3::from(position);
        } else {
            pose.rotation = target.rotation;
        }
        if let Ok(solution) = kinematics::inverse(&pose, &q, &cfg.ik) {
            let fraction = world.limit_motion(&q, &solution.q, true);
            q = interpolate(&q, &solution.q, fraction);
        }
    }
    q
}
