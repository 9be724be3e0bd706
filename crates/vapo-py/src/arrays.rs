//! Observations as dicts of numpy arrays, one env's or a batch's.

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use vapo_sim::env::Obs;
use vapo_sim::observation::{obs_arrays, robot_state_vector, ArrayData};

/// A new numpy array of `shape` holding `data` (copied).
pub fn numpy_array<'py, T: numpy::Element + Copy>(
    py: Python<'py>,
    data: &[T],
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_slice(py, data).reshape(shape)?.into_any())
}

/// One observation: `{name: array}` (see `vapo_sim::observation::obs_arrays`).
pub fn obs_dict<'py>(py: Python<'py>, obs: &Obs) -> PyResult<Bound<'py, PyDict>> {
    batch_dict(py, &[obs], false)
}

/// The observations of a vector of envs stacked along a first axis of length `obs.len()`
/// (`stacked`), or the single observation of `obs[0]` as is.
pub fn batch_dict<'py>(
    py: Python<'py>,
    obs: &[&Obs],
    stacked: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let states: Vec<_> = obs.iter().map(|o| robot_state_vector(&o.robot)).collect();
    let per_env: Vec<_> = obs
        .iter()
        .zip(&states)
        .map(|(o, s)| obs_arrays(o, s))
        .collect();
    let dict = PyDict::new(py);
    let Some(first) = per_env.first() else {
        return Ok(dict);
    };
    for (key, template) in first.iter().enumerate() {
        let mut shape = template.shape.clone();
        if stacked {
            shape.insert(0, obs.len());
        }
        let array = match template.data {
            ArrayData::U8(_) => {
                let data: Vec<u8> = per_env
                    .iter()
                    .flat_map(|arrays| match arrays[key].data {
                        ArrayData::U8(values) => values,
                        ArrayData::F32(_) => unreachable!("same layout in every env"),
                    })
                    .copied()
                    .collect();
                numpy_array(py, &data, &shape)?
            }
            ArrayData::F32(_) => {
                let data: Vec<f32> = per_env
                    .iter()
                    .flat_map(|arrays| match arrays[key].data {
                        ArrayData::F32(values) => values,
                        ArrayData::U8(_) => unreachable!("same layout in every env"),
                    })
                    .copied()
                    .collect();
                numpy_array(py, &data, &shape)?
            }
        };
        dict.set_item(template.name, array)?;
    }
    Ok(dict)
}
