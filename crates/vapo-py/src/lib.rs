//! `vapo._core`: the Rust half of the `vapo` Python package (python/vapo). It holds the
//! simulator envs (stepped with the GIL released; a vector of them in threads), readers of
//! play data and labels that return numpy arrays, the affordance detector, and the local task
//! VAPO and local-SAC learn (detection, approach, affordance reward). The Gymnasium
//! classes, spaces and seeding conventions live in Python over these.

mod arrays;
mod data;
mod detector;
mod env;
mod errors;
mod local;
mod vector;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<env::PyEnv>()?;
    m.add_class::<vector::PyVecEnv>()?;
    m.add_class::<detector::PyAffordanceDetector>()?;
    m.add_class::<local::PyLocalSettings>()?;
    m.add_class::<local::PyLocalEnv>()?;
    m.add_class::<local::PyLocalVecEnv>()?;
    m.add_function(wrap_pyfunction!(env::env_config, m)?)?;
    m.add_function(wrap_pyfunction!(env::bench_rust, m)?)?;
    m.add_function(wrap_pyfunction!(local::periodic_eval_seed, m)?)?;
    m.add_function(wrap_pyfunction!(data::read_episode, m)?)?;
    m.add_function(wrap_pyfunction!(data::read_labels, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
