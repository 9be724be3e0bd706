//! Cameras and a headless software z-buffer rasterizer.
//!
//! The renderer draws the same convex primitives the physics collides with ([`Mesh`] tessellates a
//! [`crate::shape::Primitive`] with parry), so what a camera sees is what the robot touches.
//! Cameras follow the OpenCV convention (x right, y down, z forward); depth is the camera-frame z
//! in metres; pixel (row r, col c) covers `[c, c+1) x [r, r+1)` in continuous `(u, v) = (col, row)`
//! coordinates and is sampled at its centre.
//!
//! Outputs per [`Frame`]: shaded RGB (Lambert + ambient, flat per face), metric depth (background
//! = the camera's `far`) and a segmentation map of caller-chosen ids (0 = background).

// Poses are named `a_T_b` (maps points from frame b into frame a), as in `crate::math`.
#![allow(non_snake_case)]

mod camera;
mod colormap;
mod image_out;
mod mesh;
mod randomize;
mod raster;

#[cfg(test)]
mod tests;

pub use camera::{
    iso_from_rows, iso_to_rows, Camera, CameraCalibration, CameraConfig, CameraRig,
    GripperCameraConfig, GripperCameraMount, Intrinsics, Projection, StaticCameraConfig,
};
pub use colormap::{depth_to_colormap, seg_to_colors};
pub use image_out::{save_png, save_rgb_image, side_by_side, GifWriter, RgbView};
pub use mesh::Mesh;
pub use randomize::{Perturbation, Randomization};
pub use raster::{Frame, RenderItem, RenderOutputs, Renderer, RendererConfig};

use std::path::PathBuf;

/// Everything that can go wrong when building meshes, cameras, renderers or writing images.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("invalid primitive: {0}")]
    InvalidPrimitive(String),
    #[error("invalid {field}: {reason}")]
    InvalidConfig { field: String, reason: String },
    #[error("{what}: expected {expected} elements, got {actual}")]
    BufferSize {
        what: &'static str,
        expected: usize,
        actual: usize,
    },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Image {
        path: PathBuf,
        source: image::ImageError,
    },
}

impl RenderError {
    fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        RenderError::InvalidConfig {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// Checks that a buffer has exactly `expected` elements.
fn check_len(what: &'static str, expected: usize, actual: usize) -> Result<(), RenderError> {
    if expected == actual {
        Ok(())
    } else {
        Err(RenderError::BufferSize {
            what,
            expected,
            actual,
        })
    }
}
