//! An observation as named flat arrays: the keys, shapes and dtypes the Python binding hands
//! to numpy (a Gymnasium Dict space) and `vapo sim rollout` hashes, defined once.

use crate::env::{Obs, RenderConfig, RobotState};
use crate::math::Iso;
use crate::render::{Camera, CameraRig, Frame};
use crate::robot::kinematics;

/// The depth and RGB keys of each camera.
const GRIPPER_KEYS: (&str, &str) = ("depth_gripper", "rgb_gripper");
const STATIC_KEYS: (&str, &str) = ("depth_static", "rgb_static");
const ROBOT_STATE_KEY: &str = "robot_state";

/// The `robot_state` vector, in order: field name and length.
pub const ROBOT_STATE_FIELDS: [(&str, usize); 5] = [
    ("tcp_pos", 3),
    ("tcp_quat_xyzw", 4),
    ("gripper_width", 1),
    ("gripper_closed", 1),
    ("joints", 7),
];
pub const ROBOT_STATE_LEN: usize = 16;

/// Proprioception as one float32 vector laid out as [`ROBOT_STATE_FIELDS`]
/// (`gripper_closed` is 1.0 or 0.0).
pub fn robot_state_vector(state: &RobotState) -> [f32; ROBOT_STATE_LEN] {
    let mut v = [0f32; ROBOT_STATE_LEN];
    let gripper = [
        state.gripper_width,
        f64::from(u8::from(state.gripper_closed)),
    ];
    let values = state
        .tcp_pos
        .iter()
        .chain(&state.tcp_quat_xyzw)
        .chain(&gripper)
        .chain(&state.joints);
    for (slot, &value) in v.iter_mut().zip(values) {
        *slot = value as f32;
    }
    v
}

/// Element type of an observation array.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    U8,
    F32,
}

/// Name, shape, dtype and bounds of one observation array (a Gymnasium Box). The bounds hold
/// one value for every element, or one for all.
#[derive(Clone, Debug, PartialEq)]
pub struct ArraySpec {
    pub name: &'static str,
    pub shape: Vec<usize>,
    pub dtype: Dtype,
    pub low: Vec<f64>,
    pub high: Vec<f64>,
}

/// Farthest the TCP gets from the robot base, with margin (the Panda reaches about 1.2 m).
const TCP_RANGE_M: f64 = 1.5;
/// Widest gripper opening reported, with margin over the fingers' 0.08 m.
const GRIPPER_WIDTH_MAX_M: f64 = 0.1;

/// Bounds of [`robot_state_vector`]: the TCP within reach, a unit quaternion, the gripper
/// width, its 0/1 flag and the joint limits.
pub fn robot_state_bounds() -> ([f64; ROBOT_STATE_LEN], [f64; ROBOT_STATE_LEN]) {
    let mut low = [0.0; ROBOT_STATE_LEN];
    let mut high = [0.0; ROBOT_STATE_LEN];
    low[..3].fill(-TCP_RANGE_M);
    high[..3].fill(TCP_RANGE_M);
    low[3..7].fill(-1.0);
    high[3..7].fill(1.0);
    high[7] = GRIPPER_WIDTH_MAX_M;
    high[8] = 1.0;
    low[9..].copy_from_slice(&kinematics::Q_MIN);
    high[9..].copy_from_slice(&kinematics::Q_MAX);
    (low, high)
}

/// The arrays [`obs_arrays`] returns for an env rendering the cameras of `render` through
/// `rig`, sorted by name. Depth lies in [0, far] (the renderer writes `far` where nothing is
/// hit); the robot state within [`robot_state_bounds`].
pub fn obs_specs(render: &RenderConfig, rig: &CameraRig) -> Vec<ArraySpec> {
    let mut specs = Vec::with_capacity(5);
    let mut camera = |keys: (&'static str, &'static str), camera: &Camera| {
        let (height, width) = (camera.height(), camera.width());
        specs.push(ArraySpec {
            name: keys.0,
            shape: vec![height, width],
            dtype: Dtype::F32,
            low: vec![0.0],
            high: vec![camera.far],
        });
        specs.push(ArraySpec {
            name: keys.1,
            shape: vec![height, width, 3],
            dtype: Dtype::U8,
            low: vec![0.0],
            high: vec![255.0],
        });
    };
    if render.gripper_camera {
        camera(GRIPPER_KEYS, &rig.gripper_camera(&Iso::identity()));
    }
    if render.static_camera {
        camera(STATIC_KEYS, &rig.static_camera);
    }
    let (low, high) = robot_state_bounds();
    specs.push(ArraySpec {
        name: ROBOT_STATE_KEY,
        shape: vec![ROBOT_STATE_LEN],
        dtype: Dtype::F32,
        low: low.to_vec(),
        high: high.to_vec(),
    });
    specs.sort_by_key(|s| s.name);
    specs
}

/// The elements of one array.
#[derive(Clone, Debug, PartialEq)]
pub enum ArrayData<'a> {
    U8(&'a [u8]),
    F32(&'a [f32]),
}

/// One key of an observation: C-order `data` of `shape`.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedArray<'a> {
    pub name: &'static str,
    pub shape: Vec<usize>,
    pub data: ArrayData<'a>,
}

impl NamedArray<'_> {
    /// The elements as little-endian bytes (numpy's `tobytes()` on this machine's dtypes).
    pub fn le_bytes(&self) -> Vec<u8> {
        match self.data {
            ArrayData::U8(values) => values.to_vec(),
            ArrayData::F32(values) => values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }
}

/// The arrays of `obs`, sorted by name: `depth_<camera>` (H, W) float32 metres and
/// `rgb_<camera>` (H, W, 3) uint8 for each rendered camera (`gripper`, `static`), and
/// `robot_state` (16,) float32 (`robot_state` is the caller's [`robot_state_vector`] of
/// `obs.robot`, passed in so the arrays can borrow it).
pub fn obs_arrays<'a>(
    obs: &'a Obs,
    robot_state: &'a [f32; ROBOT_STATE_LEN],
) -> Vec<NamedArray<'a>> {
    let mut arrays = Vec::with_capacity(5);
    let mut camera = |name: (&'static str, &'static str), frame: &'a Option<Frame>| {
        if let Some(f) = frame {
            arrays.push(NamedArray {
                name: name.0,
                shape: vec![f.height, f.width],
                data: ArrayData::F32(&f.depth),
            });
            arrays.push(NamedArray {
                name: name.1,
                shape: vec![f.height, f.width, 3],
                data: ArrayData::U8(&f.rgb),
            });
        }
    };
    camera(GRIPPER_KEYS, &obs.images.gripper_cam);
    camera(STATIC_KEYS, &obs.images.static_cam);
    arrays.push(NamedArray {
        name: ROBOT_STATE_KEY,
        shape: vec![ROBOT_STATE_LEN],
        data: ArrayData::F32(robot_state),
    });
    arrays.sort_by_key(|a| a.name);
    arrays
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Env, EnvConfig};

    #[test]
    fn observation_arrays_match_their_specs_and_the_robot_state_layout() {
        let mut cfg = EnvConfig::default();
        cfg.render.gripper_camera = true;
        cfg.render.static_camera = true;
        cfg.scene.n_objects = 2;
        let mut env = Env::new(cfg.clone()).unwrap();
        let obs = env.reset(3).unwrap();
        let state = robot_state_vector(&obs.robot);
        let arrays = obs_arrays(&obs, &state);
        let specs = obs_specs(&cfg.render, env.camera_rig());
        let names: Vec<_> = arrays.iter().map(|a| a.name).collect();
        assert_eq!(
            names,
            [
                "depth_gripper",
                "depth_static",
                "rgb_gripper",
                "rgb_static",
                "robot_state"
            ]
        );
        for (array, spec) in arrays.iter().zip(&specs) {
            assert_eq!((array.name, &array.shape), (spec.name, &spec.shape));
            let (values, dtype): (Vec<f64>, Dtype) = match array.data {
                ArrayData::U8(v) => (v.iter().map(|&x| f64::from(x)).collect(), Dtype::U8),
                ArrayData::F32(v) => (v.iter().map(|&x| f64::from(x)).collect(), Dtype::F32),
            };
            assert_eq!(dtype, spec.dtype, "{}", spec.name);
            assert_eq!(values.len(), spec.shape.iter().product::<usize>());
            for (i, v) in values.iter().enumerate() {
                let bound = |b: &[f64]| b[if b.len() == 1 { 0 } else { i }];
                assert!(
                    (bound(&spec.low)..=bound(&spec.high)).contains(v),
                    "{} {i}",
                    spec.name
                );
            }
            assert_eq!(
                array.le_bytes().len(),
                values.len() * if dtype == Dtype::U8 { 1 } else { 4 }
            );
        }
        let robot = &obs.robot;
        assert_eq!(state[0], robot.tcp_pos[0] as f32);
        assert_eq!(state[3..7], robot.tcp_quat_xyzw.map(|q| q as f32));
        assert_eq!(state[7], robot.gripper_width as f32);
        assert_eq!(state[8], if robot.gripper_closed { 1.0 } else { 0.0 });
        assert_eq!(state[9..], robot.joints.map(|q| q as f32));
        assert_eq!(
            ROBOT_STATE_FIELDS.iter().map(|f| f.1).sum::<usize>(),
            ROBOT_STATE_LEN
        );
    }
}
