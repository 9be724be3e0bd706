//! One recorded play episode in memory: what a real robot records, and nothing more.
//!
//! Ground truth (segmentation, object poses, the teleoperator's own log) is kept apart in
//! [`GroundTruth`], read only by evaluation. The on-disk layout of these fields is documented in
//! docs/data-format.md.

use serde::{Deserialize, Serialize};
use vapo_sim::env::RobotState;
use vapo_sim::math::Iso;
use vapo_sim::render::{iso_from_rows, iso_to_rows, Camera, GripperCameraMount, Intrinsics};

/// Frames per second of every recording (the authors' teleoperation and recording rate).
pub const FPS: f64 = 30.0;

/// Seconds since the episode start of frame `frame_index`.
pub fn frame_time(frame_index: usize) -> f64 {
    frame_index as f64 / FPS
}

/// Relative actions scale position steps by 2 cm and orientation steps by 0.05 rad before
/// clipping to [-1, 1], as the authors' `to_relative_action`.
pub const REL_POSITION_SCALE: f64 = 0.02;
pub const REL_ORIENTATION_SCALE: f64 = 0.05;

/// The gripper entry of an action: +1 open, -1 closed (the authors' convention).
pub fn gripper_action(closed: bool) -> f64 {
    if closed {
        -1.0
    } else {
        1.0
    }
}

/// An absolute action: target position, target Euler angles (extrinsic xyz) and gripper.
pub fn absolute_action(target: &Iso, close_gripper: bool) -> [f64; 7] {
    let p = target.translation.vector;
    let (roll, pitch, yaw) = target.rotation.euler_angles();
    [
        p.x,
        p.y,
        p.z,
        roll,
        pitch,
        yaw,
        gripper_action(close_gripper),
    ]
}

/// The relative form of `action_abs` from the state (`tcp_pos`, `tcp_euler`): position and
/// Euler differences (angles wrapped to (-pi, pi]) divided by [`REL_POSITION_SCALE`] and
/// [`REL_ORIENTATION_SCALE`] and clipped to [-1, 1]; the gripper entry is kept.
pub fn relative_action(
    tcp_pos: &[f64; 3],
    tcp_euler: &[f64; 3],
    action_abs: &[f64; 7],
) -> [f64; 7] {
    let wrap = |a: f64| {
        let w = a.rem_euclid(std::f64::consts::TAU);
        if w > std::f64::consts::PI {
            w - std::f64::consts::TAU
        } else {
            w
        }
    };
    std::array::from_fn(|i| match i {
        0..=2 => ((action_abs[i] - tcp_pos[i]) / REL_POSITION_SCALE).clamp(-1.0, 1.0),
        3..=5 => (wrap(action_abs[i] - tcp_euler[i - 3]) / REL_ORIENTATION_SCALE).clamp(-1.0, 1.0),
        _ => action_abs[6],
    })
}

/// A pinhole camera's calibration as stored with the data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Row-major 4x4 extrinsic: world_T_cam for the static camera, tcp_T_cam for the
    /// gripper camera (compose with the frame's TCP pose).
    pub extrinsic: [[f64; 4]; 4],
}

impl Calibration {
    /// The static camera's calibration (extrinsic = world_T_cam).
    pub fn of_static_camera(camera: &Camera) -> Calibration {
        Calibration::new(&camera.intrinsics, &camera.world_T_cam)
    }

    /// The gripper camera's calibration (extrinsic = tcp_T_cam).
    pub fn of_gripper_mount(mount: &GripperCameraMount) -> Calibration {
        Calibration::new(&mount.intrinsics, &mount.tcp_T_cam)
    }

    fn new(intrinsics: &Intrinsics, extrinsic: &Iso) -> Calibration {
        Calibration {
            width: intrinsics.width,
            height: intrinsics.height,
            fx: intrinsics.fx,
            fy: intrinsics.fy,
            cx: intrinsics.cx,
            cy: intrinsics.cy,
            extrinsic: iso_to_rows(extrinsic),
        }
    }

    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
        }
    }

    /// The extrinsic as a rigid transform; the reason is returned when it is not one.
    pub fn extrinsic_iso(&self) -> Result<Iso, String> {
        iso_from_rows(&self.extrinsic)
    }

    /// The camera placed at `world_T_parent * extrinsic`: pass the identity for the static
    /// camera and the frame's world_T_tcp for the gripper camera.
    #[allow(non_snake_case)]
    pub fn camera(&self, world_T_parent: &Iso) -> Result<Camera, String> {
        let extrinsic = self.extrinsic_iso()?;
        Camera::new(
            self.intrinsics(),
            world_T_parent * extrinsic,
            Camera::DEFAULT_NEAR,
            Camera::DEFAULT_FAR,
        )
        .map_err(|e| e.to_string())
    }
}

/// Per-frame images of one camera, row-major.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CameraFrames {
    pub width: usize,
    pub height: usize,
    /// T x H x W x 3.
    pub rgb: Vec<u8>,
    /// T x H x W metres along the optical axis (0 = no return). Stored on disk as whole
    /// millimetres, so a read-back episode is quantised to 1 mm.
    pub depth: Vec<f32>,
}

impl CameraFrames {
    pub fn new(width: usize, height: usize) -> CameraFrames {
        CameraFrames {
            width,
            height,
            ..CameraFrames::default()
        }
    }

    pub fn pixels(&self) -> usize {
        self.width * self.height
    }

    /// Frame `t`'s RGB image (H x W x 3).
    pub fn rgb_frame(&self, t: usize) -> &[u8] {
        let n = self.pixels() * 3;
        &self.rgb[t * n..(t + 1) * n]
    }

    /// Frame `t`'s depth map (H x W metres).
    pub fn depth_frame(&self, t: usize) -> &[f32] {
        let n = self.pixels();
        &self.depth[t * n..(t + 1) * n]
    }
}

/// Robot state and commands at one 30 Hz frame. The state is what the robot reported when the
/// frame's images were taken (its `gripper_closed` is the command in force then, i.e. the one
/// sent with the previous frame's action, open at frame 0: the authors' `robot_obs[14]`; its
/// joints are NaN where an imported recording has none); the actions are what the teleoperator
/// then sent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameState {
    pub frame_index: usize,
    /// Seconds since the episode start (`frame_index / FPS`).
    pub time: f64,
    #[serde(flatten)]
    pub robot: RobotState,
    /// The absolute action sent at this frame: the TCP target (position, Euler) and the
    /// gripper command (+1 open, -1 closed).
    pub action_abs: [f64; 7],
    /// The relative action in [-1, 1] (2 cm, 0.05 rad scaling) and gripper.
    pub action_rel: [f64; 7],
}

/// What the scripted teleoperator did at a frame, judged with the simulator's ground truth.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TeleopEvent {
    /// The gripper closed near an object's grasp region or the drawer handle (`target` is the
    /// object name or "drawer"); `held` says whether the target was in the grip after lifting
    /// (objects) or moved with the pull (drawer).
    GraspAttempt {
        frame: usize,
        target: String,
        held: bool,
    },
    /// A carried object fell: it slipped out of the fingers (`slipped`), or the teleoperator
    /// let go of it in mid-air.
    Drop {
        frame: usize,
        target: String,
        slipped: bool,
    },
    /// The gripper closed and reopened in free space, touching nothing.
    FreeSpaceClose { frame: usize },
}

/// Evaluation-only ground truth of an episode.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GroundTruth {
    /// T x H x W segmentation ids of the static camera.
    pub static_seg: Vec<u32>,
    /// T x H x W segmentation ids of the gripper camera.
    pub gripper_seg: Vec<u32>,
    /// Segmentation id -> name ("table", "robot", an object name, "drawer_handle", ...).
    pub seg_names: Vec<(u32, String)>,
    /// The movable objects, in the order of `object_poses` and `object_in_grip`.
    pub object_names: Vec<String>,
    /// T x N world_T_object poses as [x, y, z, qx, qy, qz, qw].
    pub object_poses: Vec<[f64; 7]>,
    /// T x N: whether the object is held between the fingers.
    pub object_in_grip: Vec<bool>,
    /// T drawer openings in metres (empty when the scene has no drawer).
    pub drawer_opening: Vec<f64>,
    /// The teleoperator's log, in frame order.
    pub events: Vec<TeleopEvent>,
}

/// A recorded episode.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Episode {
    pub index: usize,
    pub static_calibration: Option<Calibration>,
    pub gripper_calibration: Option<Calibration>,
    pub static_cam: CameraFrames,
    pub gripper_cam: CameraFrames,
    pub frames: Vec<FrameState>,
    pub ground_truth: Option<GroundTruth>,
}

impl Episode {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
}
