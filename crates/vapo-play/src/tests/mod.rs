//! Unit tests of the format, reader, importer and collector.

mod collect;
mod format;
mod import;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vapo_sim::env::RobotState;
use vapo_sim::math::{quat_xyzw, Iso, UnitQuaternion, Vector3};

use crate::episode::{
    frame_time, Calibration, CameraFrames, Episode, FrameState, GroundTruth, TeleopEvent,
};
use crate::format::Cameras;

/// Small cameras so that tests stay fast.
pub(crate) fn small_cameras() -> Cameras {
    let calibration = |width: usize, height: usize, extrinsic: Iso| Calibration {
        width,
        height,
        fx: 20.0,
        fy: 20.0,
        cx: width as f64 / 2.0,
        cy: height as f64 / 2.0,
        extrinsic: vapo_sim::render::iso_to_rows(&extrinsic),
    };
    Cameras {
        static_camera: calibration(
            20,
            16,
            Iso::new(Vector3::new(0.5, 0.6, 0.9), Vector3::new(2.4, 0.0, 0.0)),
        ),
        gripper: calibration(8, 6, Iso::translation(-0.06, 0.0, -0.11)),
    }
}

/// A random but plausible episode of `frames` frames with ground truth for two objects.
pub(crate) fn synthetic_episode(index: usize, frames: usize, seed: u64) -> Episode {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let cameras = small_cameras();
    let images = |rng: &mut ChaCha8Rng, c: &Calibration| {
        let n = c.width * c.height * frames;
        CameraFrames {
            width: c.width,
            height: c.height,
            rgb: (0..n * 3).map(|_| rng.random()).collect(),
            depth: (0..n).map(|_| rng.random_range(0.1..2.0)).collect(),
        }
    };
    let static_cam = images(&mut rng, &cameras.static_camera);
    let gripper_cam = images(&mut rng, &cameras.gripper);
    let states = (0..frames)
        .map(|t| {
            let yaw = rng.random_range(-1.5..1.5);
            let rotation = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, yaw);
            let (roll, pitch, yaw) = rotation.euler_angles();
            let closed = rng.random_bool(0.5);
            let grip = if closed { -1.0 } else { 1.0 };
            FrameState {
                frame_index: t,
                time: frame_time(t),
                robot: RobotState {
                    tcp_pos: [0.5, rng.random_range(-0.2..0.2), 0.1],
                    tcp_quat_xyzw: quat_xyzw(&rotation),
                    tcp_euler: [roll, pitch, yaw],
                    gripper_width: rng.random_range(0.0..0.08),
                    gripper_closed: closed,
                    joints: std::array::from_fn(|_| rng.random_range(-2.0..2.0)),
                },
                action_abs: [0.5, 0.0, 0.1, roll, pitch, yaw, grip],
                action_rel: std::array::from_fn(|j| {
                    if j == 6 {
                        grip
                    } else {
                        rng.random_range(-1.0..1.0)
                    }
                }),
            }
        })
        .collect();
    let seg = |c: &Calibration, rng: &mut ChaCha8Rng| -> Vec<u32> {
        (0..c.width * c.height * frames)
            .map(|_| rng.random_range(0..5))
            .collect()
    };
    let ground_truth = GroundTruth {
        static_seg: seg(&cameras.static_camera, &mut rng),
        gripper_seg: seg(&cameras.gripper, &mut rng),
        seg_names: vec![
            (1, "table".into()),
            (3, "hammer_1".into()),
            (4, "bowl_1".into()),
        ],
        object_names: vec!["hammer_1".into(), "bowl_1".into()],
        object_poses: (0..frames * 2)
            .map(|_| [rng.random(), rng.random(), rng.random(), 0.0, 0.0, 0.0, 1.0])
            .collect(),
        object_in_grip: (0..frames * 2).map(|_| rng.random_bool(0.3)).collect(),
        drawer_opening: (0..frames).map(|_| rng.random_range(0.0..0.2)).collect(),
        events: vec![
            TeleopEvent::GraspAttempt {
                frame: 1,
                target: "hammer_1".into(),
                held: true,
            },
            TeleopEvent::FreeSpaceClose { frame: 3 },
        ],
    };
    Episode {
        index,
        static_calibration: Some(cameras.static_camera.clone()),
        gripper_calibration: Some(cameras.gripper.clone()),
        static_cam,
        gripper_cam,
        frames: states,
        ground_truth: Some(ground_truth),
    }
}

/// A fresh empty folder in the system's temp area, removed when the value is dropped; it
/// derefs to its path.
pub(crate) struct ScratchDir(tempfile::TempDir);

impl std::ops::Deref for ScratchDir {
    type Target = std::path::Path;

    fn deref(&self) -> &std::path::Path {
        self.0.path()
    }
}

impl AsRef<std::path::Path> for ScratchDir {
    fn as_ref(&self) -> &std::path::Path {
        self.0.path()
    }
}

pub(crate) fn scratch_dir(name: &str) -> ScratchDir {
    let dir = tempfile::Builder::new()
        .prefix(&format!("vapo-play-test-{name}-"))
        .tempdir()
        .expect("create scratch dir");
    ScratchDir(dir)
}
