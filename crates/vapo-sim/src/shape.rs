//! Convex primitives: the one description of geometry that both the physics (colliders) and
//! the renderer (triangle meshes) are built from, so what the camera sees is what collides.

use crate::math::Iso;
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

/// A primitive placed in a parent frame, with its colour.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Part {
    pub shape: Primitive,
    /// parent_T_part.
    pub pose: Iso,
    pub color: [u8; 3],
}
