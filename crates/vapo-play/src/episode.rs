//! One recorded play episode in memory: what a real robot records, and nothing more.
//!
//! Ground truth (segmentation, object poses) is kept apart in [`GroundTruth`], read only by
//! evaluation. The on-disk layout of these fields is documented in docs/data-format.md.

use serde::{Deserialize, Serialize};

/// A pinhole camera's calibration as stored with the data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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

/// Per-frame images of one camera, row-major.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CameraFrames {
    pub width: usize,
    pub height: usize,
    /// T x H x W x 3.
    pub rgb: Vec<u8>,
    /// T x H x W metres along the optical axis (0 = no return).
    pub depth: Vec<f32>,
}

/// Robot state and commands at one 30 Hz frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameState {
    pub frame_index: usize,
    pub time: f64,
    pub tcp_pos: [f64; 3],
    pub tcp_quat_xyzw: [f64; 4],
    pub tcp_euler: [f64; 3],
    /// Measured distance between the finger pads, metres.
    pub gripper_width: f64,
    /// The gripper command in force at this frame: true = closed.
    pub gripper_closed: bool,
    pub joints: [f64; 7],
    /// The absolute action: the TCP target (position, Euler) and gripper (+1 open, -1 closed).
    pub action_abs: [f64; 7],
    /// The relative action in [-1, 1] (2 cm, 0.05 rad scaling) and gripper.
    pub action_rel: [f64; 7],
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
