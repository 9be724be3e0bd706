//! The affordance detector of a training run, for users who bring their own policy.

use crate::arrays::numpy_array;
use crate::env::Exclusive;
use crate::errors::IntoPyResult;
use nalgebra::Quaternion;
use numpy::{PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use vapo_affordance::camera::Camera;
use vapo_affordance::inference::AffordanceDetector;
use vapo_affordance::model::DeviceChoice;
use vapo_sim::math::{Iso, Translation3, UnitQuaternion};
use vapo_sim::render::{Camera as PinholeCamera, CameraCalibration, CameraConfig, Frame};

#[pyclass(module = "vapo._core", name = "AffordanceDetector")]
pub struct PyAffordanceDetector {
    detector: Exclusive<AffordanceDetector>,
}

#[pymethods]
impl PyAffordanceDetector {
    /// The latest model of the run in `run_dir` on `device` ("cpu", "cuda" or "auto").
    #[new]
    #[pyo3(signature = (run_dir, device="cpu"))]
    fn new(py: Python<'_>, run_dir: PathBuf, device: &str) -> PyResult<Self> {
        let device = device.parse::<DeviceChoice>().py()?.resolve().py()?;
        let detector = py
            .detach(|| AffordanceDetector::from_run(&run_dir, device))
            .py()?;
        Ok(Self {
            detector: Exclusive::new(detector),
        })
    }

    /// "static" or "gripper": the camera the model was trained for.
    #[getter]
    fn camera(&mut self) -> String {
        self.detector.get().model().config().camera.to_string()
    }

    /// (height, width) of the images the model takes.
    #[getter]
    fn image_shape(&mut self) -> (usize, usize) {
        let config = self.detector.get().model().config();
        (config.height, config.width)
    }

    /// Runs the model and Hough voting on `rgb` (H, W, 3) uint8 and lifts the centres to 3-D
    /// with `depth` (H, W) float32 metres through the camera: `calibration_json` (a
    /// `cameras.json` entry: width, height, K, world_T_cam, near, far), else the simulator's
    /// default camera (for a gripper model at `tcp_pose`: x, y, z, qx, qy, qz, qw).
    #[pyo3(signature = (rgb, depth, calibration_json=None, tcp_pose=None))]
    fn detect<'py>(
        &mut self,
        py: Python<'py>,
        rgb: PyReadonlyArray3<'py, u8>,
        depth: PyReadonlyArray2<'py, f32>,
        calibration_json: Option<&str>,
        tcp_pose: Option<Vec<f64>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let camera = self.camera_for(calibration_json, tcp_pose)?;
        if rgb.shape()[2] != 3 || rgb.shape()[..2] != depth.shape()[..] {
            return Err(PyValueError::new_err(format!(
                "rgb must be (H, W, 3) and depth (H, W), got {:?} and {:?}",
                rgb.shape(),
                depth.shape()
            )));
        }
        let frame = Frame {
            height: depth.shape()[0],
            width: depth.shape()[1],
            rgb: rgb.as_array().iter().copied().collect(),
            depth: depth.as_array().iter().copied().collect(),
            seg: Vec::new(),
        };
        let detector = self.detector.get();
        // `move`: the closure takes the `&mut` (Send), not a shared borrow (the model is not Sync).
        let detection = py
            .detach(move || detector.detect_frame(&frame, &camera))
            .py()?;
        let p = &detection.prediction;
        let (h, w) = (p.height, p.width);
        let out = PyDict::new(py);
        out.set_item("mask", numpy_array(py, &p.foreground, &[h, w])?)?;
        out.set_item(
            "probability",
            numpy_array(py, &p.foreground_probability, &[h, w])?,
        )?;
        let directions: Vec<f32> = p.directions.iter().flatten().copied().collect();
        out.set_item("directions", numpy_array(py, &directions, &[h, w, 2])?)?;
        let k = detection.centres.len();
        let pixels: Vec<f32> = detection.centres.iter().flat_map(|c| c.pixel).collect();
        let scores: Vec<f32> = detection.centres.iter().map(|c| c.score).collect();
        let robustness: Vec<f32> = detection.centres.iter().map(|c| c.robustness).collect();
        let n_pixels: Vec<i64> = detection
            .centres
            .iter()
            .map(|c| c.n_pixels as i64)
            .collect();
        let points: Vec<f64> = detection
            .centres
            .iter()
            .flat_map(|c| c.world.map_or([f64::NAN; 3], |p| [p.x, p.y, p.z]))
            .collect();
        out.set_item("centres", numpy_array(py, &pixels, &[k, 2])?)?;
        out.set_item("points", numpy_array(py, &points, &[k, 3])?)?;
        out.set_item("scores", numpy_array(py, &scores, &[k])?)?;
        out.set_item("robustness", numpy_array(py, &robustness, &[k])?)?;
        out.set_item("n_pixels", numpy_array(py, &n_pixels, &[k])?)?;
        Ok(out)
    }
}

impl PyAffordanceDetector {
    fn camera_for(
        &mut self,
        calibration_json: Option<&str>,
        tcp_pose: Option<Vec<f64>>,
    ) -> PyResult<PinholeCamera> {
        if let Some(text) = calibration_json {
            let calibration: CameraCalibration = serde_json::from_str(text)
                .map_err(|e| PyValueError::new_err(format!("camera calibration: {e}")))?;
            return PinholeCamera::from_calibration(&calibration).py();
        }
        let rig = CameraConfig::default().rig().py()?;
        match self.detector.get().model().config().camera {
            Camera::Static => Ok(rig.static_camera),
            Camera::Gripper => {
                let pose = tcp_pose.ok_or_else(|| {
                    PyValueError::new_err(
                        "a gripper model needs the camera: pass tcp_pose (robot_state[:7]) or a calibration",
                    )
                })?;
                let &[x, y, z, qx, qy, qz, qw] = pose.as_slice() else {
                    return Err(PyValueError::new_err(format!(
                        "tcp_pose needs 7 values (x, y, z, qx, qy, qz, qw), got {}",
                        pose.len()
                    )));
                };
                if pose.iter().any(|v| !v.is_finite()) {
                    return Err(PyValueError::new_err("tcp_pose must be finite"));
                }
                let rotation = UnitQuaternion::new_normalize(Quaternion::new(qw, qx, qy, qz));
                Ok(rig.gripper_camera(&Iso::from_parts(Translation3::new(x, y, z), rotation)))
            }
        }
    }
}
