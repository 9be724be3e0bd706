//! Pinhole cameras (OpenCV frame: x right, y down, z forward), their calibration files and the
//! default static and gripper-mounted cameras.

use super::RenderError;
use crate::math::{Iso, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use nalgebra::Rotation3;
use serde::{Deserialize, Serialize};

/// Largest accepted image side, to catch unit mistakes before allocating buffers.
const MAX_IMAGE_SIDE: usize = 8192;

/// Pinhole intrinsics in pixels. `(u, v) = (col, row)` are continuous image coordinates: pixel
/// (r, c) covers `[c, c+1) x [r, r+1)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// Square pixels with the principal point at the image centre and the given vertical
    /// field of view.
    pub fn from_fov(
        fov_y_deg: f64,
        width: usize,
        height: usize,
    ) -> Result<Intrinsics, RenderError> {
        if !(fov_y_deg.is_finite() && fov_y_deg > 0.0 && fov_y_deg < 180.0) {
            return Err(RenderError::config(
                "fov_y_deg",
                format!("must be in (0, 180) degrees, got {fov_y_deg}"),
            ));
        }
        let focal = height as f64 / 2.0 / (fov_y_deg.to_radians() / 2.0).tan();
        let intrinsics = Intrinsics {
            width,
            height,
            fx: focal,
            fy: focal,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
        };
        intrinsics.validate()?;
        Ok(intrinsics)
    }

    fn validate(&self) -> Result<(), RenderError> {
        for (field, side) in [("width", self.width), ("height", self.height)] {
            if side == 0 || side > MAX_IMAGE_SIDE {
                return Err(RenderError::config(
                    field,
                    format!("must be in 1..={MAX_IMAGE_SIDE} pixels, got {side}"),
                ));
            }
        }
        for (field, f) in [("fx", self.fx), ("fy", self.fy)] {
            if !(f.is_finite() && f > 0.0) {
                return Err(RenderError::config(
                    field,
                    format!("must be finite and > 0, got {f}"),
                ));
            }
        }
        for (field, c) in [("cx", self.cx), ("cy", self.cy)] {
            if !c.is_finite() {
                return Err(RenderError::config(
                    field,
                    format!("must be finite, got {c}"),
                ));
            }
        }
        Ok(())
    }

    /// The 3x3 camera matrix K, as rows.
    pub fn k_matrix(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// The pixel (row, col) containing continuous coordinates (u, v), if inside the image.
    pub fn pixel_of(&self, u: f64, v: f64) -> Option<(usize, usize)> {
        if self.contains(u, v) {
            Some((v.floor() as usize, u.floor() as usize))
        } else {
            None
        }
    }

    fn contains(&self, u: f64, v: f64) -> bool {
        (0.0..self.width as f64).contains(&u) && (0.0..self.height as f64).contains(&v)
    }
}

/// Where a world point lands in a camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Projection {
    /// Inside the image; `depth` is the camera-frame z in metres (it may be nearer than the
    /// near plane: this is geometry, not visibility).
    InImage { u: f64, v: f64, depth: f64 },
    /// In front of the camera but outside the image bounds.
    OutsideImage { u: f64, v: f64, depth: f64 },
    /// At or behind the camera plane (z <= 0); no meaningful pixel.
    BehindCamera,
}

/// A pinhole camera placed in the world. Renders see geometry with `near <= z <= far`.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub intrinsics: Intrinsics,
    pub world_T_cam: Iso,
    pub near: f64,
    pub far: f64,
}

impl Camera {
    pub const DEFAULT_NEAR: f64 = 0.01;
    pub const DEFAULT_FAR: f64 = 5.0;

    /// Checks the intrinsics and that `0 < near < far`, all finite.
    pub fn new(
        intrinsics: Intrinsics,
        world_T_cam: Iso,
        near: f64,
        far: f64,
    ) -> Result<Camera, RenderError> {
        intrinsics.validate()?;
        validate_clip_planes(near, far)?;
        let t = world_T_cam.translation.vector;
        let q = world_T_cam.rotation.quaternion().coords;
        if !(t.iter().all(|x| x.is_finite()) && q.iter().all(|x| x.is_finite())) {
            return Err(RenderError::config("world_T_cam", "pose is not finite"));
        }
        Ok(Camera {
            intrinsics,
            world_T_cam,
            near,
            far,
        })
    }

    /// A camera at `eye` looking at `target`, image up as close to `up` as possible, with the
    /// default near/far planes.
    pub fn look_at(
        eye: Point3<f64>,
        target: Point3<f64>,
        up: Vector3<f64>,
        fov_y_deg: f64,
        width: usize,
        height: usize,
    ) -> Result<Camera, RenderError> {
        Camera::new(
            Intrinsics::from_fov(fov_y_deg, width, height)?,
            look_at_pose(&eye, &target, &up)?,
            Self::DEFAULT_NEAR,
            Self::DEFAULT_FAR,
        )
    }

    /// The same camera moved by `cam_T_moved`, expressed in its own frame (pose jitter).
    pub fn moved(&self, cam_T_moved: &Iso) -> Camera {
        Camera {
            world_T_cam: self.world_T_cam * cam_T_moved,
            ..self.clone()
        }
    }

    /// Optical centre in the world.
    pub fn position(&self) -> Point3<f64> {
        Point3::from(self.world_T_cam.translation.vector)
    }

    pub fn width(&self) -> usize {
        self.intrinsics.width
    }

    pub fn height(&self) -> usize {
        self.intrinsics.height
    }

    pub fn project(&self, p_world: &Point3<f64>) -> Projection {
        let p = self.world_T_cam.inverse_transform_point(p_world);
        if p.z <= 0.0 {
            return Projection::BehindCamera;
        }
        let k = &self.intrinsics;
        let (u, v, depth) = (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy, p.z);
        if k.contains(u, v) {
            Projection::InImage { u, v, depth }
        } else {
            Projection::OutsideImage { u, v, depth }
        }
    }

    /// The world point at continuous image coordinates (u, v) and camera-frame depth z.
    pub fn deproject(&self, u: f64, v: f64, depth: f64) -> Point3<f64> {
        let k = &self.intrinsics;
        let p_cam = Point3::new((u - k.cx) / k.fx * depth, (v - k.cy) / k.fy * depth, depth);
        self.world_T_cam * p_cam
    }

    /// Unit world direction of the ray through continuous image coordinates (u, v).
    pub fn ray_direction(&self, u: f64, v: f64) -> Vector3<f64> {
        let k = &self.intrinsics;
        let d_cam = Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
        self.world_T_cam.rotation * d_cam.normalize()
    }

    /// The pixel (row, col) containing (u, v), if inside the image.
    pub fn pixel_of(&self, u: f64, v: f64) -> Option<(usize, usize)> {
        self.intrinsics.pixel_of(u, v)
    }

    pub fn calibration(&self) -> CameraCalibration {
        CameraCalibration {
            width: self.intrinsics.width,
            height: self.intrinsics.height,
            k: self.intrinsics.k_matrix(),
            world_T_cam: iso_to_rows(&self.world_T_cam),
            near: self.near,
            far: self.far,
        }
    }

    /// Rebuilds a camera from its calibration, rejecting skew, a non-rigid extrinsic or a bad K.
    pub fn from_calibration(calibration: &CameraCalibration) -> Result<Camera, RenderError> {
        let k = &calibration.k;
        if k[0][1] != 0.0 || k[1][0] != 0.0 || k[2] != [0.0, 0.0, 1.0] {
            return Err(RenderError::config(
                "K",
                format!("expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {k:?}"),
            ));
        }
        let intrinsics = Intrinsics {
            width: calibration.width,
            height: calibration.height,
            fx: k[0][0],
            fy: k[1][1],
            cx: k[0][2],
            cy: k[1][2],
        };
        let world_T_cam = iso_from_rows(&calibration.world_T_cam)
            .map_err(|reason| RenderError::config("world_T_cam", reason))?;
        Camera::new(intrinsics, world_T_cam, calibration.near, calibration.far)
    }
}

/// What cameras.json stores per camera: K and world_T_cam as row-major matrices.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraCalibration {
    pub width: usize,
    pub height: usize,
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
    pub world_T_cam: [[f64; 4]; 4],
    pub near: f64,
    pub far: f64,
}

/// A pose as a row-major homogeneous 4x4 matrix.
pub fn iso_to_rows(pose: &Iso) -> [[f64; 4]; 4] {
    let m = pose.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// The inverse of [`iso_to_rows`]; the reason is returned when the matrix is not a rigid
/// transform (rotation orthonormal to 1e-6 with determinant +1, last row 0 0 0 1).
pub fn iso_from_rows(rows: &[[f64; 4]; 4]) -> Result<Iso, String> {
    if rows.iter().flatten().any(|x| !x.is_finite()) {
        return Err("matrix has non-finite entries".into());
    }
    if rows[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err(format!("last row must be [0, 0, 0, 1], got {:?}", rows[3]));
    }
    let rotation = Matrix3::from_fn(|r, c| rows[r][c]);
    let orthonormality_error = (rotation.transpose() * rotation - Matrix3::identity())
        .abs()
        .max();
    if orthonormality_error > 1e-6 || rotation.determinant() < 0.0 {
        return Err(format!(
            "upper-left 3x3 is not a rotation (|R^T R - I| = {orthonormality_error:.2e}, det = {:.6})",
            rotation.determinant()
        ));
    }
    Ok(Iso::from_parts(
        Translation3::new(rows[0][3], rows[1][3], rows[2][3]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&rotation)),
    ))
}

fn validate_clip_planes(near: f64, far: f64) -> Result<(), RenderError> {
    if near.is_finite() && far.is_finite() && near > 0.0 && far > near {
        Ok(())
    } else {
        Err(RenderError::config(
            "near/far",
            format!("need 0 < near < far, both finite; got near {near}, far {far}"),
        ))
    }
}

/// The OpenCV camera pose at `eye` looking at `target` with image up closest to `up`.
fn look_at_pose(
    eye: &Point3<f64>,
    target: &Point3<f64>,
    up: &Vector3<f64>,
) -> Result<Iso, RenderError> {
    let finite = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
    if !(finite(&eye.coords) && finite(&target.coords) && finite(up)) {
        return Err(RenderError::config(
            "look_at",
            "eye, target and up must be finite",
        ));
    }
    let forward = target - eye;
    if forward.norm() < 1e-9 {
        return Err(RenderError::config("look_at", "eye and target coincide"));
    }
    let z = forward.normalize();
    let right = z.cross(up);
    if up.norm() < 1e-12 || right.norm() < 1e-6 * up.norm() {
        return Err(RenderError::config(
            "look_at",
            "up is zero or parallel to the viewing direction",
        ));
    }
    let x = right.normalize();
    let y = z.cross(&x);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Ok(Iso::from_parts(
        Translation3::from(eye.coords),
        UnitQuaternion::from_rotation_matrix(&rotation),
    ))
}

/// The static camera: a fixed look-at view of the table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StaticCameraConfig {
    pub width: usize,
    pub height: usize,
    pub fov_y_deg: f64,
    pub eye: [f64; 3],
    pub target: [f64; 3],
    pub up: [f64; 3],
    pub near: f64,
    pub far: f64,
}

impl Default for StaticCameraConfig {
    /// The authors' side-and-above view in vapo's world frame, aimed at y = -0.15 rather than
    /// +0.15 (which put 10 cm tall objects at the far edge of the region in the top 3 rows): the
    /// object region x [0.35, 0.65], y [-0.25, 0.25], z [0, 0.1] spans rows ~56-159 and cols
    /// ~69-147.
    fn default() -> Self {
        StaticCameraConfig {
            width: 200,
            height: 200,
            fov_y_deg: 45.0,
            eye: [0.53, 0.63, 0.97],
            target: [0.53, -0.15, -0.14],
            up: [0.0, 0.0, 1.0],
            near: Camera::DEFAULT_NEAR,
            far: Camera::DEFAULT_FAR,
        }
    }
}

impl StaticCameraConfig {
    pub fn camera(&self) -> Result<Camera, RenderError> {
        let in_field = |e| prefix_field("static_camera", e);
        let intrinsics =
            Intrinsics::from_fov(self.fov_y_deg, self.width, self.height).map_err(in_field)?;
        let pose = look_at_pose(&self.eye.into(), &self.target.into(), &self.up.into())
            .map_err(in_field)?;
        Camera::new(intrinsics, pose, self.near, self.far).map_err(in_field)
    }
}

/// The gripper camera, rigidly mounted on the hand. Its pose is given in the TCP frame
/// (z along the fingers, towards the fingertips; fingers open along y) as a look-at.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GripperCameraConfig {
    pub width: usize,
    pub height: usize,
    pub fov_y_deg: f64,
    /// Optical centre in the TCP frame.
    pub position_in_tcp: [f64; 3],
    /// Point the optical axis goes through, in the TCP frame.
    pub look_at_in_tcp: [f64; 3],
    /// Image-up hint in the TCP frame.
    pub up_in_tcp: [f64; 3],
    pub near: f64,
    pub far: f64,
}

impl Default for GripperCameraConfig {
    /// 6 cm behind the fingertips (level with the hand's underside) and 7 cm to the side of
    /// the finger plane (towards the robot in a yaw-0 top-down grasp), aimed 3 cm below the
    /// fingertips. Image up points back along the fingers (away from the table), so both
    /// fingers stand at the top corners and the space between and below them fills the image;
    /// mounted higher (11 cm back) the hand body covered the upper 45% of the view.
    fn default() -> Self {
        GripperCameraConfig {
            width: 64,
            height: 64,
            fov_y_deg: 75.0,
            position_in_tcp: [-0.07, 0.0, -0.06],
            look_at_in_tcp: [0.0, 0.0, 0.03],
            up_in_tcp: [0.0, 0.0, -1.0],
            near: Camera::DEFAULT_NEAR,
            far: Camera::DEFAULT_FAR,
        }
    }
}

impl GripperCameraConfig {
    pub fn mount(&self) -> Result<GripperCameraMount, RenderError> {
        let in_field = |e| prefix_field("gripper_camera", e);
        let intrinsics =
            Intrinsics::from_fov(self.fov_y_deg, self.width, self.height).map_err(in_field)?;
        let tcp_T_cam = look_at_pose(
            &self.position_in_tcp.into(),
            &self.look_at_in_tcp.into(),
            &self.up_in_tcp.into(),
        )
        .map_err(in_field)?;
        validate_clip_planes(self.near, self.far).map_err(in_field)?;
        Ok(GripperCameraMount {
            intrinsics,
            tcp_T_cam,
            near: self.near,
            far: self.far,
        })
    }
}

/// A camera fixed to the TCP: `camera(world_T_tcp)` gives its view at a TCP pose.
#[derive(Clone, Debug, PartialEq)]
pub struct GripperCameraMount {
    pub intrinsics: Intrinsics,
    pub tcp_T_cam: Iso,
    pub near: f64,
    pub far: f64,
}

impl GripperCameraMount {
    pub fn camera(&self, world_T_tcp: &Iso) -> Camera {
        Camera {
            intrinsics: self.intrinsics,
            world_T_cam: world_T_tcp * self.tcp_T_cam,
            near: self.near,
            far: self.far,
        }
    }
}

/// Resolutions, fields of view and poses of both cameras (the `cameras` config section).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    pub static_camera: StaticCameraConfig,
    pub gripper_camera: GripperCameraConfig,
}

impl CameraConfig {
    pub fn rig(&self) -> Result<CameraRig, RenderError> {
        Ok(CameraRig {
            static_camera: self.static_camera.camera()?,
            gripper: self.gripper_camera.mount()?,
        })
    }
}

/// The two cameras of an env: the static one and the one riding on the gripper.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraRig {
    pub static_camera: Camera,
    pub gripper: GripperCameraMount,
}

impl CameraRig {
    pub fn gripper_camera(&self, world_T_tcp: &Iso) -> Camera {
        self.gripper.camera(world_T_tcp)
    }
}

fn prefix_field(section: &str, error: RenderError) -> RenderError {
    match error {
        RenderError::InvalidConfig { field, reason } => RenderError::InvalidConfig {
            field: format!("{section}.{field}"),
            reason,
        },
        other => other,
    }
}
