//! One env: its configuration from `vapo.make`'s arguments, the seed stream behind
//! Gymnasium's `reset(seed=)`, and the Python class over it.

use crate::arrays::{numpy_array, obs_dict};
use crate::errors::{to_py_err, IntoPyResult};
use numpy::{PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;
use vapo_affordance::camera::Camera;
use vapo_sim::control::{Action, ActionSpace};
use vapo_sim::env::{Env, EnvConfig, EnvError, Obs, Step, TaskKind};
use vapo_sim::observation::{obs_specs, Dtype};
use vapo_sim::render::Frame;
use vapo_sim::scene::SceneKind;

/// The env config `vapo.make` builds: the task (its scene: the drawer for `drawer`, else the
/// tabletop), the object selection and the rendered cameras, then a TOML file, then the
/// keyword overrides (dotted keys or nested dicts, the keys of `--set`).
pub fn build_config(
    task: &str,
    objects: &str,
    cameras: &[String],
    config_file: Option<PathBuf>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<EnvConfig> {
    let task: TaskKind = task.parse().py()?;
    let mut base = EnvConfig {
        task,
        ..Default::default()
    };
    base.scene.kind = match task {
        TaskKind::Drawer => SceneKind::Drawer,
        TaskKind::Lift | TaskKind::Play => SceneKind::Tabletop,
    };
    base.scene.objects = objects.to_string();
    for camera in cameras {
        match camera.parse::<Camera>().py()? {
            Camera::Gripper => base.render.gripper_camera = true,
            Camera::Static => base.render.static_camera = true,
        }
    }
    load_with_kwargs(base, config_file.as_deref(), overrides)
}

/// `base`, then the TOML file, then the keyword overrides (dotted keys or nested dicts, the
/// keys of `--set`): the layering of every config a Python constructor takes.
pub fn load_with_kwargs<T: serde::de::DeserializeOwned + serde::Serialize>(
    base: T,
    config_file: Option<&std::path::Path>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<T> {
    let mut pairs = Vec::new();
    if let Some(dict) = overrides {
        for (key, value) in dict.iter() {
            let key: String = key.extract()?;
            let value = to_toml(&value)
                .map_err(|reason| PyValueError::new_err(format!("config key '{key}': {reason}")))?;
            pairs.push((key, value));
        }
    }
    vapo_io::config::load_onto(base, config_file, &pairs, "keyword arguments").py()
}

/// A Python value as TOML: bool, int, float, str, a list or tuple of them, a dict of them.
fn to_toml(value: &Bound<'_, PyAny>) -> Result<toml::Value, String> {
    if value.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(value.extract().expect("a bool")));
    }
    if value.is_instance_of::<PyInt>() {
        return value
            .extract::<i64>()
            .map(toml::Value::Integer)
            .map_err(|e| e.to_string());
    }
    if value.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(value.extract().expect("a float")));
    }
    if value.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(value.extract().expect("a str")));
    }
    if let Ok(dict) = value.cast::<PyDict>() {
        let mut table = toml::Table::new();
        for (k, v) in dict.iter() {
            let k: String = k.extract().map_err(|e: PyErr| e.to_string())?;
            table.insert(k, to_toml(&v)?);
        }
        return Ok(toml::Value::Table(table));
    }
    if value.is_instance_of::<PyList>() || value.is_instance_of::<PyTuple>() {
        let items: Vec<Bound<'_, PyAny>> = value.extract().map_err(|e: PyErr| e.to_string())?;
        return items
            .iter()
            .map(to_toml)
            .collect::<Result<_, _>>()
            .map(toml::Value::Array);
    }
    // numpy scalars and other numbers
    if let Ok(v) = value.extract::<f64>() {
        return Ok(toml::Value::Float(v));
    }
    Err(format!(
        "{} is not a bool, number, string, list or dict",
        value.get_type().name().map_err(|e| e.to_string())?
    ))
}

/// The resolved env config of `vapo.make`'s arguments, as TOML (what `--config` reads).
#[pyfunction]
#[pyo3(signature = (task, objects, cameras, config_file=None, overrides=None))]
pub fn env_config(
    task: &str,
    objects: &str,
    cameras: Vec<String>,
    config_file: Option<PathBuf>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<String> {
    let cfg = build_config(task, objects, &cameras, config_file, overrides)?;
    toml::to_string(&cfg).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// Gymnasium's seeding of episodes: `next(Some(s))` is `s` (the scene `vapo` commands build
/// with `--seed s`) and restarts the stream of later episode seeds from `s`; `next(None)` takes
/// the stream's next seed, of 63 bits (numpy's and Gymnasium's int64 infos hold it). The
/// stream of a never-seeded env comes from the operating system.
pub struct SeedStream(ChaCha8Rng);

impl Default for SeedStream {
    fn default() -> Self {
        Self(ChaCha8Rng::from_os_rng())
    }
}

impl SeedStream {
    pub fn next(&mut self, seed: Option<u64>) -> u64 {
        match seed {
            Some(s) => {
                self.0 = ChaCha8Rng::seed_from_u64(s);
                s
            }
            None => self.0.next_u64() >> 1,
        }
    }
}

/// An env with Gymnasium's seeding ([`SeedStream`]).
pub struct SeededEnv {
    pub env: Env,
    seeds: SeedStream,
    /// The episode ended; the vector env resets it at its next step.
    pub done: bool,
    pub episode_seed: u64,
}

impl SeededEnv {
    pub fn new(cfg: EnvConfig) -> Result<Self, EnvError> {
        Ok(Self {
            env: Env::new(cfg)?,
            seeds: SeedStream::default(),
            done: true,
            episode_seed: 0,
        })
    }

    pub fn reset(&mut self, seed: Option<u64>) -> Result<Obs, EnvError> {
        self.episode_seed = self.seeds.next(seed);
        let obs = self.env.reset(self.episode_seed)?;
        self.done = false;
        Ok(obs)
    }

    pub fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let step = self.env.step(action)?;
        self.done = step.terminated || step.truncated;
        Ok(step)
    }

    /// `values` as an action of this env's mode, checked (length, finite, bounds).
    pub fn action(&self, values: &[f64]) -> PyResult<Action> {
        Action::from_values(self.env.config().action_mode(), values)
            .map_err(|e| PyValueError::new_err(format!("bad action: {e}")))
    }
}

/// Env errors as Python exceptions: a step out of turn is a RuntimeError.
pub fn env_err(err: EnvError) -> PyErr {
    match err {
        EnvError::NotReset | EnvError::EpisodeOver => PyRuntimeError::new_err(err.to_string()),
        other => to_py_err(&other),
    }
}

/// A 1-D float64 numpy action as a vector.
pub fn action_values(action: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<f64>> {
    if action.ndim() != 1 {
        return Err(PyValueError::new_err(format!(
            "bad action: expected a 1-D array, got shape {:?}",
            action.shape()
        )));
    }
    Ok(action.as_array().iter().copied().collect())
}

/// The step's info: `success` (and SB3's `is_success`), what happened to the motion, and the
/// object the lift raised (ground truth, for evaluation).
pub fn info_dict<'py>(py: Python<'py>, step: &Step) -> PyResult<Bound<'py, PyDict>> {
    let info = PyDict::new(py);
    info.set_item("success", step.info.success)?;
    info.set_item("is_success", step.info.success)?;
    info.set_item("clipped", step.info.motion.clipped)?;
    info.set_item("unreachable", step.info.motion.unreachable)?;
    info.set_item("blocked", step.info.motion.blocked)?;
    info.set_item("lifted_object", step.info.lifted_object.clone())?;
    Ok(info)
}

/// What the Python side needs to build its spaces: the action space and the observation
/// arrays.
pub fn spaces<'py>(py: Python<'py>, env: &Env) -> PyResult<Bound<'py, PyDict>> {
    let ActionSpace { mode, low, high } = env.action_space();
    let out = PyDict::new(py);
    out.set_item("action_mode", mode.to_string())?;
    out.set_item("action_low", low)?;
    out.set_item("action_high", high)?;
    let specs = PyList::empty(py);
    for spec in obs_specs(&env.config().render, env.camera_rig()) {
        let dtype = match spec.dtype {
            Dtype::U8 => "uint8",
            Dtype::F32 => "float32",
        };
        specs.append((spec.name, spec.shape, dtype, spec.low, spec.high))?;
    }
    out.set_item("observation", specs)?;
    Ok(out)
}

/// Exclusive access through `&mut self` without locking: Python objects must be `Sync`, an
/// `Env` is only `Send`, and pyo3 already hands out one `&mut` at a time.
pub struct Exclusive<T>(std::sync::Mutex<T>);

impl<T> Exclusive<T> {
    pub fn new(value: T) -> Self {
        Self(std::sync::Mutex::new(value))
    }

    pub fn get(&mut self) -> &mut T {
        self.0
            .get_mut()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// Gymnasium's `(obs, reward, terminated, truncated, info)`.
type StepTuple<'py> = (Bound<'py, PyDict>, f64, bool, bool, Bound<'py, PyDict>);

/// One env, stepped with the GIL released.
#[pyclass(module = "vapo._core", name = "Env")]
pub struct PyEnv {
    inner: Exclusive<SeededEnv>,
}

#[pymethods]
impl PyEnv {
    #[new]
    #[pyo3(signature = (task, objects, cameras, config_file=None, overrides=None))]
    fn new(
        task: &str,
        objects: &str,
        cameras: Vec<String>,
        config_file: Option<PathBuf>,
        overrides: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let cfg = build_config(task, objects, &cameras, config_file, overrides)?;
        Ok(Self {
            inner: Exclusive::new(SeededEnv::new(cfg).map_err(env_err)?),
        })
    }

    /// The resolved env config as TOML.
    fn config_toml(&mut self) -> PyResult<String> {
        toml::to_string(self.inner.get().env.config())
            .map_err(|e| PyValueError::new_err(e.to_string()))
    }

    fn spaces<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        spaces(py, &self.inner.get().env)
    }

    /// `(obs, {"episode_seed": seed})`.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        let inner = self.inner.get();
        let obs = py.detach(|| inner.reset(seed)).map_err(env_err)?;
        let info = PyDict::new(py);
        info.set_item("episode_seed", inner.episode_seed)?;
        Ok((obs_dict(py, &obs)?, info))
    }

    /// `(obs, reward, terminated, truncated, info)` of a float64 action of the env's mode.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<StepTuple<'py>> {
        let inner = self.inner.get();
        let action = inner.action(&action_values(&action)?)?;
        let step = py.detach(|| inner.step(&action)).map_err(env_err)?;
        Ok((
            obs_dict(py, &step.obs)?,
            step.reward,
            step.terminated,
            step.truncated,
            info_dict(py, &step)?,
        ))
    }

    /// The static camera's RGB image of the current scene, (H, W, 3) uint8.
    fn render_static<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let frame = render_static(&self.inner.get().env)?;
        numpy_array(py, &frame.rgb, &[frame.height, frame.width, 3])
    }

    /// The calibration of `camera` ("static", or "gripper" at the current TCP pose) as JSON:
    /// width, height, K, world_T_cam (row-major), near, far.
    fn calibration_json(&mut self, camera: &str) -> PyResult<String> {
        let env = &self.inner.get().env;
        let rig = env.camera_rig();
        let cam = match camera.parse::<Camera>().py()? {
            Camera::Static => rig.static_camera.clone(),
            Camera::Gripper => {
                let world = env.world().ok_or_else(|| {
                    PyRuntimeError::new_err("the gripper camera moves: call reset() first")
                })?;
                rig.gripper_camera(&world.tcp_pose())
            }
        };
        serde_json::to_string(&cam.calibration()).py()
    }
}

/// The static camera's view of the current scene.
pub fn render_static(env: &Env) -> PyResult<Frame> {
    let world = env
        .world()
        .ok_or_else(|| PyRuntimeError::new_err("render() called before reset()"))?;
    Ok(env
        .renderer()
        .render(&env.camera_rig().static_camera, &world.render_items()))
}

/// Env steps per second of a pure-Rust loop over the env `vapo.make` builds from these
/// arguments (`vapo_sim::bench::env_steps_per_s`), for `python -m vapo.bench`.
#[pyfunction]
#[pyo3(signature = (task, objects, cameras, steps, seed=0, overrides=None))]
pub fn bench_rust(
    py: Python<'_>,
    task: &str,
    objects: &str,
    cameras: Vec<String>,
    steps: usize,
    seed: u64,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<f64> {
    let cfg = build_config(task, objects, &cameras, None, overrides)?;
    py.detach(|| vapo_sim::bench::env_steps_per_s(cfg, steps, seed))
        .map_err(env_err)
}
