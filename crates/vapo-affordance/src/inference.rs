//! From one camera image to affordance regions: the mask and direction field of the model,
//! the Hough centres in pixels, and the world points under them for the policy.
//!
//! A centre is lifted to 3D along its own viewing ray, at the depth of the nearest pixel (by
//! distance from the centre, within a small square window) whose depth is a real surface:
//! finite and strictly between the camera's near and far planes (the renderer writes `far`
//! where nothing is hit). Centres of thin parts (a handle seen edge-on) may fall between
//! surface pixels, which is why the window exists; the authors search up to 5 px on the real
//! robot.

use std::path::PathBuf;
use std::time::Instant;

use nalgebra::Point3;
use tch::Device;
use vapo_sim::render::{Camera as PinholeCamera, Frame};

use crate::camera::Camera;
use crate::hough::{bench_hough, HoughConfig, HoughError, HoughInput, HoughResult, HoughVoter};
use crate::model::{
    images_to_tensor, rgb_to_gray, AffordanceModel, AffordancePrediction, ModelConfig, ModelError,
};

/// Default half-width of the depth search window, in pixels (the authors' real-robot value).
pub const DEPTH_SEARCH_RADIUS_PX: usize = 5;

#[derive(Debug, thiserror::Error)]
pub enum InferenceError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("Hough voting: {0}")]
    Hough(#[from] HoughError),
    #[error(
        "the camera is {camera_height}x{camera_width} but the {model_camera} model takes \
         {model_height}x{model_width} images"
    )]
    CameraSize {
        model_camera: Camera,
        camera_height: usize,
        camera_width: usize,
        model_height: usize,
        model_width: usize,
    },
    #[error(
        "the frame is {frame_height}x{frame_width} but its camera {camera_height}x{camera_width}"
    )]
    FrameSize {
        frame_height: usize,
        frame_width: usize,
        camera_height: usize,
        camera_width: usize,
    },
    #[error("loading the trained model of {path}: {reason}")]
    Load { path: PathBuf, reason: String },
    #[error("{what} has {actual} values, expected {expected} for a {height}x{width} image")]
    BufferSize {
        what: &'static str,
        height: usize,
        width: usize,
        expected: usize,
        actual: usize,
    },
}

/// One detected affordance region.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectedCentre {
    /// (row, col) in continuous pixel coordinates (pixel (r, c) spans [r, r+1) x [c, c+1)).
    pub pixel: [f32; 2],
    /// Hough score: the fraction of angle bins that voted for the centre.
    pub score: f32,
    /// Mean foreground probability of the region's pixels (the authors' selection score).
    pub robustness: f32,
    pub n_pixels: usize,
    /// The world point (metres) under the centre; None when no surface depth lies within
    /// the search window.
    pub world: Option<Point3<f64>>,
}

/// Everything the model and the voting saw and found in one image.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    pub prediction: AffordancePrediction,
    /// Per pixel, the index in `centres` of the region it was assigned to.
    pub assignment: Vec<Option<u16>>,
    /// Sorted by robustness, then score, descending.
    pub centres: Vec<DetectedCentre>,
}

/// A trained model with its voting parameters, ready to run on camera frames.
#[derive(Debug)]
pub struct AffordanceDetector {
    model: AffordanceModel,
    voter: HoughVoter,
    depth_search_radius_px: usize,
}

impl AffordanceDetector {
    pub fn new(model: AffordanceModel, hough: HoughConfig) -> Result<Self, InferenceError> {
        Ok(Self {
            model,
            voter: HoughVoter::new(hough)?,
            depth_search_radius_px: DEPTH_SEARCH_RADIUS_PX,
        })
    }

    pub fn with_depth_search_radius(mut self, radius_px: usize) -> Self {
        self.depth_search_radius_px = radius_px;
        self
    }

    pub fn model(&self) -> &AffordanceModel {
        &self.model
    }

    /// Runs the model and Hough voting on a rendered (or recorded) frame's RGB image and lifts
    /// the centres with its depth through `camera`, the camera that took it, whose image must
    /// have the model's input size. The frame's segmentation, if any, is not read.
    pub fn detect_frame(
        &self,
        frame: &Frame,
        camera: &PinholeCamera,
    ) -> Result<Detection, InferenceError> {
        if (frame.height, frame.width) != (camera.height(), camera.width()) {
            return Err(InferenceError::FrameSize {
                frame_height: frame.height,
                frame_width: frame.width,
                camera_height: camera.height(),
                camera_width: camera.width(),
            });
        }
        check_len("RGB image", frame.rgb.len(), frame.height, frame.width, 3)?;
        let gray: Vec<u8> = rgb_to_gray(&frame.rgb).collect();
        self.detect_gray(&gray, &frame.depth, camera)
    }

    /// [`AffordanceDetector::detect_frame`] on a row-major grayscale image (the model's
    /// input) and its depth.
    fn detect_gray(
        &self,
        gray: &[u8],
        depth: &[f32],
        camera: &PinholeCamera,
    ) -> Result<Detection, InferenceError> {
        let config = self.model.config();
        let (height, width) = (config.height, config.width);
        if camera.height() != height || camera.width() != width {
            return Err(InferenceError::CameraSize {
                model_camera: config.camera,
                camera_height: camera.height(),
                camera_width: camera.width(),
                model_height: height,
                model_width: width,
            });
        }
        check_len("depth", depth.len(), height, width, 1)?;
        check_len("grayscale image", gray.len(), height, width, 1)?;
        let input = images_to_tensor(height, width, &[gray], self.model.device())?;
        let output = tch::no_grad(|| self.model.forward_t(&input, false))?;
        let prediction = AffordancePrediction::from_output(&output)
            .pop()
            .expect("one image in, one prediction out");
        let voted = self.voter.vote(&HoughInput {
            height,
            width,
            mask: &prediction.foreground,
            directions: &prediction.directions,
            foreground_probability: Some(&prediction.foreground_probability),
        })?;
        let centres = lift_centres(&voted, depth, camera, self.depth_search_radius_px);
        Ok(Detection {
            prediction,
            assignment: voted.assignment,
            centres,
        })
    }
}

/// Checks that an image buffer holds `per_pixel` values per pixel.
fn check_len(
    what: &'static str,
    actual: usize,
    height: usize,
    width: usize,
    per_pixel: usize,
) -> Result<(), InferenceError> {
    let expected = height * width * per_pixel;
    if actual == expected {
        return Ok(());
    }
    Err(InferenceError::BufferSize {
        what,
        height,
        width,
        expected,
        actual,
    })
}

/// The Hough centres with their world points (see [`deproject_centre`]). `depth` must hold
/// one value per camera pixel.
pub fn lift_centres(
    voted: &HoughResult,
    depth: &[f32],
    camera: &PinholeCamera,
    search_radius_px: usize,
) -> Vec<DetectedCentre> {
    voted
        .centres
        .iter()
        .map(|centre| DetectedCentre {
            pixel: [centre.row, centre.col],
            score: centre.score,
            robustness: centre.robustness,
            n_pixels: centre.n_pixels,
            world: deproject_centre([centre.row, centre.col], depth, camera, search_radius_px),
        })
        .collect()
}

/// The world point on the viewing ray through `pixel` ((row, col), continuous) at the depth
/// of the nearest surface pixel within `search_radius_px` (square window; ties go to the
/// earlier pixel in row-major order). None if the centre is outside the image or no surface
/// is in reach.
pub fn deproject_centre(
    pixel: [f32; 2],
    depth: &[f32],
    camera: &PinholeCamera,
    search_radius_px: usize,
) -> Option<Point3<f64>> {
    let (height, width) = (camera.height(), camera.width());
    let (row, col) = (f64::from(pixel[0]), f64::from(pixel[1]));
    let (centre_row, centre_col) = camera.pixel_of(col, row)?;
    let is_surface = |d: f32| {
        let d = f64::from(d);
        d.is_finite() && d > camera.near && d < camera.far
    };
    let radius = search_radius_px;
    let rows = centre_row.saturating_sub(radius)..(centre_row + radius + 1).min(height);
    let cols = centre_col.saturating_sub(radius)..(centre_col + radius + 1).min(width);
    let mut best: Option<(f64, f32)> = None;
    for r in rows {
        for c in cols.clone() {
            let value = *depth.get(r * width + c)?;
            if !is_surface(value) {
                continue;
            }
            let distance = (r as f64 + 0.5 - row).hypot(c as f64 + 0.5 - col);
            if best.is_none_or(|(nearest, _)| distance < nearest) {
                best = Some((distance, value));
            }
        }
    }
    best.map(|(_, value)| camera.deproject(col, row, f64::from(value)))
}

/// Milliseconds per image of the two stages of a detection on the CPU.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectionTiming {
    /// The default (untrained) model of the camera: input conversion, forward pass, softmax,
    /// argmax and normalised directions back in host memory.
    pub model_ms: f64,
    /// Hough voting on a realistic field (see [`bench_hough`]: static 5 regions of 14 px at
    /// 200x200, gripper 2 of 10 px at 64x64, directions off by up to 0.2 rad), with the
    /// camera's default voting parameters.
    pub hough_ms: f64,
}

impl DetectionTiming {
    pub fn total_ms(&self) -> f64 {
        self.model_ms + self.hough_ms
    }
}

/// Times both stages for `camera`, each as the mean over `reps` runs after a warm-up. An
/// untrained model's mask is noise, so voting is timed on a realistic field instead.
/// libtorch's current thread count applies.
pub fn bench_detection(camera: Camera, reps: usize) -> Result<DetectionTiming, InferenceError> {
    let reps = reps.max(1);
    let config = ModelConfig::for_camera(camera);
    let model = AffordanceModel::new(config.clone(), Device::Cpu, 0)?;
    let image: Vec<u8> = (0..config.height * config.width)
        .map(|i| (i * 37 % 251) as u8)
        .collect();
    model.predict(&[&image])?;
    let started = Instant::now();
    for _ in 0..reps {
        std::hint::black_box(model.predict(&[&image])?);
    }
    let model_ms = started.elapsed().as_secs_f64() * 1e3 / reps as f64;
    let (regions, radius) = match camera {
        Camera::Static => (5, 14.0),
        Camera::Gripper => (2, 10.0),
    };
    let hough = HoughConfig::for_camera(camera);
    let hough_ms = bench_hough(&hough, config.height, config.width, regions, radius, reps)?;
    Ok(DetectionTiming { model_ms, hough_ms })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::directions_from_centres;
    use nalgebra::{Translation3, UnitQuaternion};
    use vapo_sim::math::Iso;
    use vapo_sim::render::{CameraConfig, Mesh, Projection, RenderItem, Renderer, RendererConfig};
    use vapo_sim::shape::Primitive;

    /// The default static camera's view of a table with one box; returns the frame's depth
    /// and the camera, and the world centre of the box's top face.
    fn rendered_box() -> (Vec<f32>, PinholeCamera, Point3<f64>) {
        let camera = CameraConfig::default().rig().unwrap().static_camera;
        let table = Mesh::from_primitive(&Primitive::Cuboid {
            half_extents: [0.6, 0.7, 0.02],
        })
        .unwrap();
        let block = Mesh::from_primitive(&Primitive::Cuboid {
            half_extents: [0.03, 0.04, 0.05],
        })
        .unwrap();
        let pose = |x: f64, y: f64, z: f64, yaw: f64| {
            Iso::from_parts(
                Translation3::new(x, y, z),
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            )
        };
        let items = [
            RenderItem {
                mesh: &table,
                world_T_mesh: pose(0.5, 0.0, -0.02, 0.0),
                color: [150, 110, 70],
                seg_id: 1,
            },
            RenderItem {
                mesh: &block,
                world_T_mesh: pose(0.5, -0.05, 0.05, 0.3),
                color: [200, 40, 40],
                seg_id: 2,
            },
        ];
        let frame = Renderer::new(RendererConfig::default())
            .unwrap()
            .render(&camera, &items);
        (frame.depth, camera, Point3::new(0.5, -0.05, 0.1))
    }

    fn pixel_of(camera: &PinholeCamera, point: &Point3<f64>) -> [f32; 2] {
        match camera.project(point) {
            Projection::InImage { u, v, .. } => [v as f32, u as f32],
            other => panic!("{point} is not in the image: {other:?}"),
        }
    }

    #[test]
    fn a_region_on_a_rendered_box_lifts_to_its_top_face() {
        let (depth, camera, top) = rendered_box();
        let truth = pixel_of(&camera, &top);
        // An ideal prediction around the projected point, voted as the model's would be.
        let (mask, directions) = directions_from_centres(200, 200, &[truth], 14.0).unwrap();
        let voter = HoughVoter::new(HoughConfig::static_camera()).unwrap();
        let voted = voter
            .vote(&HoughInput {
                height: 200,
                width: 200,
                mask: &mask,
                directions: &directions,
                foreground_probability: None,
            })
            .unwrap();
        let centres = lift_centres(&voted, &depth, &camera, DEPTH_SEARCH_RADIUS_PX);
        assert_eq!(centres.len(), 1, "{centres:?}");
        let world = centres[0].world.expect("the box top has depth");
        let error = (world - top).norm();
        assert!(error < 0.003, "world point {world} is {error} m from {top}");
    }

    #[test]
    fn depth_is_searched_near_the_centre_and_background_is_skipped() {
        let (depth, camera, top) = rendered_box();
        let [row, col] = pixel_of(&camera, &top);
        let (r, c) = (row as usize, col as usize);
        // Knock out the depth around the centre: the nearest valid pixel, 2 px away, lends
        // its depth to the centre's own ray. The top face is tilted to the view, so that
        // depth is off by a few millimetres, no more.
        let mut holed = depth.clone();
        for dr in 0..3 {
            for dc in 0..3 {
                holed[(r + dr - 1) * 200 + (c + dc - 1)] = f32::NAN;
            }
        }
        let world = deproject_centre([row, col], &holed, &camera, 2).unwrap();
        assert!((world - top).norm() < 0.01, "{world}");
        assert_eq!(deproject_centre([row, col], &holed, &camera, 1), None);
        // Sky (depth = far) is not a surface; outside the image there is nothing.
        let sky = vec![camera.far as f32; 200 * 200];
        assert_eq!(deproject_centre([row, col], &sky, &camera, 5), None);
        assert_eq!(deproject_centre([-3.0, 50.0], &depth, &camera, 5), None);
    }

    #[test]
    fn detection_checks_sizes_and_reports_consistent_fields() {
        let (depth, camera, _) = rendered_box();
        let config = ModelConfig {
            encoder_channels: [4, 8, 8, 8],
            decoder_channels: [8, 8, 4],
            ..ModelConfig::for_camera(Camera::Static)
        };
        let model = AffordanceModel::new(config, Device::Cpu, 0).unwrap();
        let detector = AffordanceDetector::new(model, HoughConfig::static_camera()).unwrap();
        let frame = Frame {
            width: 200,
            height: 200,
            rgb: vec![90u8; 200 * 200 * 3],
            depth: depth.clone(),
            seg: Vec::new(),
        };
        let detection = detector.detect_frame(&frame, &camera).unwrap();
        assert_eq!(detection.prediction.foreground.len(), 200 * 200);
        assert_eq!(detection.assignment.len(), 200 * 200);
        for (pixel, assigned) in detection.assignment.iter().enumerate() {
            if let Some(index) = assigned {
                assert!(detection.prediction.foreground[pixel]);
                assert!((*index as usize) < detection.centres.len());
            }
        }
        let short_depth = Frame {
            depth: depth[1..].to_vec(),
            ..frame.clone()
        };
        let error = detector.detect_frame(&short_depth, &camera).unwrap_err();
        assert!(
            matches!(error, InferenceError::BufferSize { what: "depth", .. }),
            "{error}"
        );
        let gripper = CameraConfig::default()
            .rig()
            .unwrap()
            .gripper_camera(&Iso::identity());
        let error = detector.detect_frame(&frame, &gripper).unwrap_err();
        assert!(matches!(error, InferenceError::FrameSize { .. }), "{error}");
        // A frame of the gripper camera's size, for a static model.
        let gripper_frame = Frame {
            width: 64,
            height: 64,
            rgb: vec![90u8; 64 * 64 * 3],
            depth: vec![0.3; 64 * 64],
            seg: Vec::new(),
        };
        let error = detector.detect_frame(&gripper_frame, &gripper).unwrap_err();
        assert!(
            matches!(error, InferenceError::CameraSize { .. }),
            "{error}"
        );
        let no_rgb = Frame {
            rgb: Vec::new(),
            ..frame
        };
        let error = detector.detect_frame(&no_rgb, &camera).unwrap_err();
        assert!(
            matches!(
                error,
                InferenceError::BufferSize {
                    what: "RGB image",
                    ..
                }
            ),
            "{error}"
        );
    }
}
