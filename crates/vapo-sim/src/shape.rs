//! Convex primitives: the one description of geometry that both the physics (colliders) and
//! the renderer (triangle meshes) are built from, so what the camera sees is what collides.

use crate::math::{Iso, UnitQuaternion, Vector3};
use rapier3d::geometry::SharedShape;
use rapier3d::math::Vector;
use serde::{Deserialize, Serialize};

/// A convex primitive in its own frame. Cylinders and capsules run along the local Z axis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Primitive {
    Cuboid { half_extents: [f64; 3] },
    Cylinder { half_height: f64, radius: f64 },
    Capsule { half_height: f64, radius: f64 },
    Ball { radius: f64 },
    ConvexHull { points: Vec<[f64; 3]> },
}

/// A primitive with an invalid size or a degenerate hull.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid primitive: {0}")]
pub struct ShapeError(pub String);

/// A primitive placed in a parent frame, with its colour.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Part {
    pub shape: Primitive,
    /// parent_T_part.
    pub pose: Iso,
    pub color: [u8; 3],
}

impl Primitive {
    /// The parry shape of a primitive and the pose of parry's shape frame in the primitive frame
    /// (parry's cylinders run along Y; ours along Z).
    pub fn collision_shape(&self) -> Result<(SharedShape, Iso), ShapeError> {
        fn positive(name: &str, value: f64) -> Result<f32, ShapeError> {
            if value.is_finite() && value > 0.0 {
                Ok(value as f32)
            } else {
                Err(ShapeError(format!(
                    "{name} must be finite and > 0, got {value}"
                )))
            }
        }
        let identity = Iso::identity();
        Ok(match self {
            Primitive::Cuboid { half_extents } => {
                let [x, y, z] = *half_extents;
                let shape = SharedShape::cuboid(
                    positive("cuboid half_extents[0]", x)?,
                    positive("cuboid half_extents[1]", y)?,
                    positive("cuboid half_extents[2]", z)?,
                );
                (shape, identity)
            }
            Primitive::Cylinder {
                half_height,
                radius,
            } => {
                let shape = SharedShape::cylinder(
                    positive("cylinder half_height", *half_height)?,
                    positive("cylinder radius", *radius)?,
                );
                let y_to_z = UnitQuaternion::from_axis_angle(
                    &Vector3::x_axis(),
                    std::f64::consts::FRAC_PI_2,
                );
                (shape, Iso::from_parts(Default::default(), y_to_z))
            }
            Primitive::Capsule {
                half_height,
                radius,
            } => {
                let shape = SharedShape::capsule_z(
                    positive("capsule half_height", *half_height)?,
                    positive("capsule radius", *radius)?,
                );
                (shape, identity)
            }
            Primitive::Ball { radius } => (
                SharedShape::ball(positive("ball radius", *radius)?),
                identity,
            ),
            Primitive::ConvexHull { points } => {
                if let Some(bad) = points.iter().flatten().find(|v| !v.is_finite()) {
                    return Err(ShapeError(format!(
                        "convex hull point coordinate {bad} is not finite"
                    )));
                }
                let points: Vec<Vector> = points
                    .iter()
                    .map(|p| Vector::new(p[0] as f32, p[1] as f32, p[2] as f32))
                    .collect();
                let shape = SharedShape::convex_hull(&points).ok_or_else(|| {
                    ShapeError(format!(
                        "the convex hull of {} points is degenerate (needs 4 points not in one plane)",
                        points.len()
                    ))
                })?;
                let volume = shape.mass_properties(1.0).mass();
                if volume.is_nan() || volume <= 1e-12 {
                    return Err(ShapeError(format!(
                        "the convex hull of {} points is degenerate (volume {volume:.1e} m^3)",
                        points.len()
                    )));
                }
                (shape, identity)
            }
        })
    }

    /// Volume in cubic metres (hulls via parry's mass properties).
    pub fn volume(&self) -> f64 {
        use std::f64::consts::PI;
        match self {
            Primitive::Cuboid { half_extents: h } => 8.0 * h[0] * h[1] * h[2],
            Primitive::Cylinder {
                half_height,
                radius,
            } => PI * radius * radius * 2.0 * half_height,
            Primitive::Capsule {
                half_height,
                radius,
            } => PI * radius * radius * (2.0 * half_height + 4.0 / 3.0 * radius),
            Primitive::Ball { radius } => 4.0 / 3.0 * PI * radius.powi(3),
            Primitive::ConvexHull { .. } => self
                .collision_shape()
                .map(|(s, _)| s.mass_properties(1.0).mass() as f64)
                .unwrap_or(0.0),
        }
    }
}
