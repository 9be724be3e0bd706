//! Pose types. Kinematics, cameras and scenes use nalgebra in f64; the physics engine (rapier
//! 0.36, glam based) uses f32. Conversions live here and nowhere else.

pub use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};

/// A rigid transform in f64. `a_T_b` maps points from frame b into frame a.
pub type Iso = Isometry3<f64>;

/// Builds a pose from a translation and roll-pitch-yaw (extrinsic xyz, as scipy "xyz").
pub fn iso_from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Iso {
    Iso::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// A pose from a position and yaw about Z.
pub fn pose_xy_yaw(x: f64, y: f64, z: f64, yaw: f64) -> Iso {
    Iso::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    )
}

/// Quaternion as [x, y, z, w].
pub fn quat_xyzw(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.i, q.j, q.k, q.w]
}

/// Converts to rapier's f32 pose.
pub fn to_pose(iso: &Iso) -> rapier3d::math::Pose {
    let t = iso.translation.vector;
    let q = iso.rotation;
    rapier3d::math::Pose::from_parts(
        rapier3d::math::Vector::new(t.x as f32, t.y as f32, t.z as f32),
        rapier3d::math::Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
    )
}

/// Converts from rapier's f32 pose.
pub fn from_pose(pose: &rapier3d::math::Pose) -> Iso {
    let t = pose.translation;
    let r = pose.rotation;
    Iso::from_parts(
        Translation3::new(t.x as f64, t.y as f64, t.z as f64),
        UnitQuaternion::new_normalize(nalgebra::Quaternion::new(
            r.w as f64, r.x as f64, r.y as f64, r.z as f64,
        )),
    )
}
