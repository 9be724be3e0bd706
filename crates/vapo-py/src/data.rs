//! Play data and labels as dicts of numpy arrays, read and checked by the same readers as the
//! `vapo` command (every error names the file and the field).

use crate::arrays::numpy_array;
use crate::errors::IntoPyResult;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use vapo_affordance::camera::Camera;
use vapo_affordance::labels::store;
use vapo_play::reader::Dataset;

/// Episode `episode` of the play-data folder `dataset`: the documented keys of its npz (depth
/// converted to float32 metres as `depth_static` / `depth_gripper`), the calibrations as JSON
/// (`static_calibration_json`, `gripper_calibration_json`), and with `ground_truth` the
/// evaluation-only part (`seg_static`, `seg_gripper`, `object_poses`, `object_in_grip`,
/// `drawer_opening`, `object_names`).
#[pyfunction]
#[pyo3(signature = (dataset, episode, ground_truth=false))]
pub fn read_episode<'py>(
    py: Python<'py>,
    dataset: PathBuf,
    episode: usize,
    ground_truth: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let (data, truth) = py
        .detach(|| -> Result<_, vapo_play::format::FormatError> {
            let set = Dataset::open(&dataset)?;
            let data = set.episode(episode)?;
            let truth = if ground_truth {
                Some(set.ground_truth(episode)?)
            } else {
                None
            };
            Ok((data, truth))
        })
        .py()?;
    let t = data.frames.len();
    let out = PyDict::new(py);
    let column = |f: &dyn Fn(&vapo_play::episode::FrameState) -> Vec<f64>, width: usize| {
        let values: Vec<f64> = data.frames.iter().flat_map(f).collect();
        let shape: Vec<usize> = if width == 1 { vec![t] } else { vec![t, width] };
        numpy_array(py, &values, &shape)
    };
    let index: Vec<i64> = data.frames.iter().map(|f| f.frame_index as i64).collect();
    out.set_item("frame_index", numpy_array(py, &index, &[t])?)?;
    out.set_item("time", column(&|f| vec![f.time], 1)?)?;
    out.set_item("tcp_pos", column(&|f| f.robot.tcp_pos.to_vec(), 3)?)?;
    out.set_item(
        "tcp_quat_xyzw",
        column(&|f| f.robot.tcp_quat_xyzw.to_vec(), 4)?,
    )?;
    out.set_item("tcp_euler", column(&|f| f.robot.tcp_euler.to_vec(), 3)?)?;
    out.set_item(
        "gripper_width",
        column(&|f| vec![f.robot.gripper_width], 1)?,
    )?;
    let closed: Vec<bool> = data.frames.iter().map(|f| f.robot.gripper_closed).collect();
    out.set_item("gripper_closed", numpy_array(py, &closed, &[t])?)?;
    out.set_item("joints", column(&|f| f.robot.joints.to_vec(), 7)?)?;
    out.set_item("actions", column(&|f| f.action_abs.to_vec(), 7)?)?;
    out.set_item("rel_actions", column(&|f| f.action_rel.to_vec(), 7)?)?;
    for (name, cam) in [("static", &data.static_cam), ("gripper", &data.gripper_cam)] {
        let (h, w) = (cam.height, cam.width);
        out.set_item(
            format!("rgb_{name}"),
            numpy_array(py, &cam.rgb, &[t, h, w, 3])?,
        )?;
        out.set_item(
            format!("depth_{name}"),
            numpy_array(py, &cam.depth, &[t, h, w])?,
        )?;
    }
    out.set_item(
        "static_calibration_json",
        serde_json::to_string(&data.static_calibration).py()?,
    )?;
    out.set_item(
        "gripper_calibration_json",
        serde_json::to_string(&data.gripper_calibration).py()?,
    )?;
    if let Some(truth) = truth {
        let shape = |cam: &vapo_play::episode::CameraFrames| [t, cam.height, cam.width];
        out.set_item(
            "seg_static",
            numpy_array(py, &truth.static_seg, &shape(&data.static_cam))?,
        )?;
        out.set_item(
            "seg_gripper",
            numpy_array(py, &truth.gripper_seg, &shape(&data.gripper_cam))?,
        )?;
        let objects = truth.object_names.len();
        let poses: Vec<f64> = truth.object_poses.iter().flatten().copied().collect();
        out.set_item("object_poses", numpy_array(py, &poses, &[t, objects, 7])?)?;
        out.set_item(
            "object_in_grip",
            numpy_array(py, &truth.object_in_grip, &[t, objects])?,
        )?;
        out.set_item(
            "drawer_opening",
            numpy_array(py, &truth.drawer_opening, &[truth.drawer_opening.len()])?,
        )?;
        out.set_item("object_names", truth.object_names)?;
    }
    Ok(out)
}

/// One camera's labels of one episode of the label folder `labels`: `gray` (N, H, W) uint8,
/// `frame_index` (N,) int64 (the play frame each comes from), `centre_offsets` (N + 1,) int64
/// and `centres` (K, 2) float32 (row, col; frame i's are `centres[offsets[i]:offsets[i+1]]`),
/// `split` ("training" or "validation") and `radius_px`.
#[pyfunction]
pub fn read_labels<'py>(
    py: Python<'py>,
    labels: PathBuf,
    camera: &str,
    episode: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let kind: Camera = camera.parse().py()?;
    let (manifest, file) = py
        .detach(|| -> Result<_, vapo_affordance::labels::LabelError> {
            let manifest = store::read_manifest(&labels)?;
            let file = store::read_episode(&labels, &manifest, kind, episode)?;
            Ok((manifest, file))
        })
        .py()?;
    let info = manifest.camera(kind);
    let n = file.frames.len();
    let gray: Vec<u8> = file
        .frames
        .iter()
        .flat_map(|f| f.gray.iter().copied())
        .collect();
    let mut offsets = Vec::with_capacity(n + 1);
    offsets.push(0i64);
    for frame in &file.frames {
        offsets.push(offsets[offsets.len() - 1] + frame.centres.len() as i64);
    }
    let centres: Vec<f32> = file
        .frames
        .iter()
        .flat_map(|f| f.centres.iter().flatten().copied())
        .collect();
    let index: Vec<i64> = file.frame_index.iter().map(|&i| i as i64).collect();
    let out = PyDict::new(py);
    out.set_item(
        "gray",
        numpy_array(py, &gray, &[n, info.height, info.width])?,
    )?;
    out.set_item("frame_index", numpy_array(py, &index, &[n])?)?;
    out.set_item("centre_offsets", numpy_array(py, &offsets, &[n + 1])?)?;
    out.set_item(
        "centres",
        numpy_array(py, &centres, &[centres.len() / 2, 2])?,
    )?;
    let split = if manifest.validation.contains(&episode) {
        "validation"
    } else {
        "training"
    };
    out.set_item("split", split)?;
    out.set_item("radius_px", info.radius_px)?;
    Ok(out)
}
