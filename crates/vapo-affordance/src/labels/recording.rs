//! What the labeller may see of an episode: the robot's own measurements and camera images,
//! never the simulator's ground truth.

use super::error::LabelError;
use crate::camera::Camera;
use nalgebra::Quaternion;
use vapo_play::episode::{Calibration, CameraFrames, Episode, FrameState};
use vapo_sim::math::{Iso, Point3, Translation3, UnitQuaternion};
use vapo_sim::render::{iso_from_rows, Camera as PinholeCamera, Intrinsics};

/// A validated, ground-truth-free view of one recorded episode.
#[derive(Clone, Copy, Debug)]
pub struct Recording<'a> {
    pub episode: usize,
    pub frames: &'a [FrameState],
    pub static_images: &'a CameraFrames,
    pub gripper_images: &'a CameraFrames,
    static_camera: CameraModel,
    gripper_camera: CameraModel,
}

/// Intrinsics plus the stored extrinsic (world_T_cam or tcp_T_cam).
#[derive(Clone, Copy, Debug)]
struct CameraModel {
    intrinsics: Intrinsics,
    extrinsic: Iso,
}

impl<'a> Recording<'a> {
    /// Checks calibrations, image buffer sizes and robot states of `episode`.
    pub fn new(episode: &'a Episode) -> Result<Recording<'a>, LabelError> {
        let index = episode.index;
        let bad = |field: String, reason: String| LabelError::Episode {
            episode: index,
            field,
            reason,
        };
        let frames = episode.frames.as_slice();
        let mut models = Vec::with_capacity(2);
        for (kind, calibration, images) in [
            (
                Camera::Static,
                &episode.static_calibration,
                &episode.static_cam,
            ),
            (
                Camera::Gripper,
                &episode.gripper_calibration,
                &episode.gripper_cam,
            ),
        ] {
            let calibration = calibration.as_ref().ok_or_else(|| {
                bad(
                    format!("{kind}_calibration"),
                    "missing; labels need the camera calibration".into(),
                )
            })?;
            let model = CameraModel::from_calibration(calibration)
                .map_err(|reason| bad(format!("{kind}_calibration"), reason))?;
            check_images(kind, images, &model.intrinsics, frames.len())
                .map_err(|(field, reason)| bad(field, reason))?;
            models.push(model);
        }
        for (t, frame) in frames.iter().enumerate() {
            let finite = frame
                .robot
                .tcp_pos
                .iter()
                .chain(&frame.robot.tcp_quat_xyzw)
                .all(|x| x.is_finite())
                && frame.robot.gripper_width.is_finite();
            if !finite {
                return Err(bad(
                    format!("frames[{t}]"),
                    "TCP pose or gripper width is not finite".into(),
                ));
            }
            let norm = frame
                .robot
                .tcp_quat_xyzw
                .iter()
                .map(|x| x * x)
                .sum::<f64>()
                .sqrt();
            if (norm - 1.0).abs() > 1e-3 {
                return Err(bad(
                    format!("frames[{t}].tcp_quat_xyzw"),
                    format!("not a unit quaternion (norm {norm})"),
                ));
            }
        }
        Ok(Recording {
            episode: index,
            frames,
            static_images: &episode.static_cam,
            gripper_images: &episode.gripper_cam,
            static_camera: models[0],
            gripper_camera: models[1],
        })
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    pub fn images(&self, kind: Camera) -> &'a CameraFrames {
        match kind {
            Camera::Static => self.static_images,
            Camera::Gripper => self.gripper_images,
        }
    }

    /// TCP position at frame `t`.
    pub fn tcp_position(&self, t: usize) -> Point3<f64> {
        Point3::from(self.frames[t].robot.tcp_pos)
    }

    fn world_t_tcp(&self, t: usize) -> Iso {
        let [x, y, z, w] = self.frames[t].robot.tcp_quat_xyzw;
        Iso::from_parts(
            Translation3::from(self.frames[t].robot.tcp_pos),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        )
    }

    /// The camera as it was at frame `t` (the gripper camera rides on the TCP).
    pub fn camera(&self, kind: Camera, t: usize) -> PinholeCamera {
        let (model, world_t_cam) = match kind {
            Camera::Static => (&self.static_camera, self.static_camera.extrinsic),
            Camera::Gripper => (
                &self.gripper_camera,
                self.world_t_tcp(t) * self.gripper_camera.extrinsic,
            ),
        };
        PinholeCamera {
            intrinsics: model.intrinsics,
            world_T_cam: world_t_cam,
            near: PinholeCamera::DEFAULT_NEAR,
            far: PinholeCamera::DEFAULT_FAR,
        }
    }
}

impl CameraModel {
    fn from_calibration(calibration: &Calibration) -> Result<CameraModel, String> {
        let intrinsics = Intrinsics {
            width: calibration.width,
            height: calibration.height,
            fx: calibration.fx,
            fy: calibration.fy,
            cx: calibration.cx,
            cy: calibration.cy,
        };
        let extrinsic = iso_from_rows(&calibration.extrinsic)?;
        // PinholeCamera::new is the public check of intrinsics and pose.
        PinholeCamera::new(
            intrinsics,
            extrinsic,
            PinholeCamera::DEFAULT_NEAR,
            PinholeCamera::DEFAULT_FAR,
        )
        .map_err(|e| e.to_string())?;
        Ok(CameraModel {
            intrinsics,
            extrinsic,
        })
    }
}

fn check_images(
    kind: Camera,
    images: &CameraFrames,
    intrinsics: &Intrinsics,
    frames: usize,
) -> Result<(), (String, String)> {
    if (images.width, images.height) != (intrinsics.width, intrinsics.height) {
        return Err((
            format!("{kind}_cam"),
            format!(
                "images are {}x{} but the calibration is {}x{}",
                images.width, images.height, intrinsics.width, intrinsics.height
            ),
        ));
    }
    let expected = frames * images.width * images.height * 3;
    if images.rgb.len() != expected {
        return Err((
            format!("{kind}_cam.rgb"),
            format!(
                "expected {frames} x {} x {} x 3 = {expected} bytes, got {}",
                images.height,
                images.width,
                images.rgb.len()
            ),
        ));
    }
    let expected = frames * images.width * images.height;
    if images.depth.len() != expected {
        return Err((
            format!("{kind}_cam.depth"),
            format!(
                "expected {frames} x {} x {} = {expected} values, got {}",
                images.height,
                images.width,
                images.depth.len()
            ),
        ));
    }
    Ok(())
}
