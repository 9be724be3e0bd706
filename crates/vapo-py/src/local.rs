//! The local task VAPO and local-SAC learn, as one env: each reset detects a target with the
//! static affordance model and runs the model-based approach to it; each step is one
//! local-policy step with the observation vapo's own learner sees (gripper RGB, depth and, for
//! VAPO, the gripper model's mask as 64 x 64 channels; the robot state) and the configured
//! reward. It is `vapo_agent::policy_run::build_env`'s env, so its settings are those of
//! `vapo train-policy --set`.

use crate::arrays::numpy_array;
use crate::env::{action_values, load_with_kwargs, Exclusive};
use crate::errors::IntoPyResult;
use numpy::PyReadonlyArrayDyn;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use vapo_affordance::model::DeviceChoice;
use vapo_agent::policy_run::{build_env, Models, PolicyConfig};
use vapo_agent::task::{Method, TrainingTask};
use vapo_agent::{ActionSpec, Environment, Gripper, HybridAction, ObsSpec, Observation};
use vapo_io::io::Sha256;
use vapo_sim::env::TaskKind;

/// The task, whether an episode is running, and its specs.
pub struct Local {
    task: TrainingTask,
    obs_spec: ObsSpec,
    action_spec: ActionSpec,
    in_episode: bool,
    config: PolicyConfig,
}

impl Local {
    fn reset(&mut self, seed: u64) -> PyResult<Observation> {
        let obs = self.task.reset(seed).py()?;
        self.in_episode = true;
        Ok(obs)
    }

    /// `values`: the continuous components in [-1, 1], then the gripper (> 0 open).
    fn step(&mut self, values: &[f64]) -> PyResult<(Observation, f64, bool, bool, bool)> {
        if !self.in_episode {
            return Err(PyRuntimeError::new_err(
                "step() before reset() or after the episode ended: call reset()",
            ));
        }
        let n = self.action_spec.continuous + 1;
        if values.len() != n {
            return Err(PyValueError::new_err(format!(
                "bad action: expected {n} components ({} continuous, then the gripper), got {}",
                self.action_spec.continuous,
                values.len()
            )));
        }
        let (continuous, gripper) = values.split_at(n - 1);
        let action = HybridAction {
            continuous: continuous.iter().map(|&v| v as f32).collect(),
            gripper: Some(if gripper[0] > 0.0 {
                Gripper::Open
            } else {
                Gripper::Close
            }),
        };
        action
            .check(&self.action_spec)
            .map_err(|e| PyValueError::new_err(format!("bad action: {e}")))?;
        let step = self.task.step(&action).py()?;
        self.in_episode = !(step.terminated || step.truncated);
        Ok((
            step.obs,
            f64::from(step.reward),
            step.terminated,
            step.truncated,
            step.success,
        ))
    }
}

fn obs_dict<'py>(
    py: Python<'py>,
    spec: &ObsSpec,
    obs: &Observation,
) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    let side = vapo_agent::obs::IMAGE_SIZE;
    out.set_item(
        "image",
        numpy_array(py, &obs.images, &[spec.image_channels, side, side])?,
    )?;
    out.set_item("state", numpy_array(py, &obs.state, &[spec.state_dim])?)?;
    Ok(out)
}

/// One local task; the GIL is held throughout (its models run libtorch on this thread).
#[pyclass(module = "vapo._core", name = "LocalEnv", unsendable)]
pub struct PyLocalEnv {
    inner: Exclusive<Local>,
}

type LocalStep<'py> = (Bound<'py, PyDict>, f64, bool, bool, Bound<'py, PyDict>);

#[pymethods]
impl PyLocalEnv {
    /// `method` vapo or local-sac; `task` lift or drawer; the models are `vapo
    /// train-affordance` runs (the gripper model for VAPO only); `objects` the lift's object
    /// selection; then a TOML file and the overrides (keys of `vapo train-policy --set`).
    #[new]
    #[pyo3(signature = (method, task, static_model, gripper_model=None, objects=None, config_file=None, overrides=None))]
    fn new(
        method: &str,
        task: &str,
        static_model: PathBuf,
        gripper_model: Option<PathBuf>,
        objects: Option<String>,
        config_file: Option<PathBuf>,
        overrides: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let method: Method = method.parse().py()?;
        let kind: TaskKind = task.parse().py()?;
        if kind == TaskKind::Play {
            return Err(PyValueError::new_err(
                "the local task is the lift or the drawer, not play",
            ));
        }
        let mut config = load_with_kwargs(
            PolicyConfig::default().on_task(kind),
            config_file.as_deref(),
            overrides,
        )?;
        config.method = method;
        config.sac.device = DeviceChoice::Cpu;
        if let Some(objects) = objects {
            if kind == TaskKind::Drawer {
                return Err(PyValueError::new_err(
                    "objects: the drawer task's target is the handle, so no object selection \
                     applies",
                ));
            }
            config.objects = Some(objects);
        }
        config.validate().py()?;
        let models = Models {
            static_model,
            gripper_model: match method {
                Method::Vapo => Some(gripper_model.ok_or_else(|| {
                    PyValueError::new_err("VAPO needs gripper_model (a gripper-camera run)")
                })?),
                Method::LocalSac => None,
            },
        };
        let task = build_env(&config, &models).py()?;
        Ok(Self {
            inner: Exclusive::new(Local {
                obs_spec: task.obs_spec(),
                action_spec: task.action_spec(),
                task,
                in_episode: false,
                config,
            }),
        })
    }

    /// Image channels, state and action sizes.
    fn spaces<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let local = self.inner.get();
        let out = PyDict::new(py);
        out.set_item("image_channels", local.obs_spec.image_channels)?;
        out.set_item("image_size", vapo_agent::obs::IMAGE_SIZE)?;
        out.set_item("state_dim", local.obs_spec.state_dim)?;
        out.set_item("action_dim", local.action_spec.continuous + 1)?;
        Ok(out)
    }

    /// The resolved settings as TOML (what `vapo train-policy --config` reads).
    fn config_toml(&mut self) -> PyResult<String> {
        toml::to_string(&self.inner.get().config).map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// An episode from `seed` as vapo's training loop starts one: scenes drawn from it until
    /// an approach succeeds; `info["failed_starts"]` counts the failed ones.
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: u64,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        let local = self.inner.get();
        let obs = local.reset(seed)?;
        let info = PyDict::new(py);
        info.set_item("failed_starts", local.task.take_failed_starts())?;
        Ok((obs_dict(py, &local.obs_spec, &obs)?, info))
    }

    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<LocalStep<'py>> {
        let values = action_values(&action)?;
        let local = self.inner.get();
        let (obs, reward, terminated, truncated, success) = local.step(&values)?;
        let info = PyDict::new(py);
        info.set_item("success", success)?;
        info.set_item("is_success", success)?;
        Ok((
            obs_dict(py, &local.obs_spec, &obs)?,
            reward,
            terminated,
            truncated,
            info,
        ))
    }

    /// The Rust loop alone: reset from `seed`, the rows of `actions` until the episode ends,
    /// and SHA-256 over every observation's image bytes and state (little-endian) and every
    /// reward; what the Python env's `local_rollout_digest` must match.
    fn rollout_digest(
        &mut self,
        seed: u64,
        actions: PyReadonlyArrayDyn<'_, f64>,
    ) -> PyResult<(String, usize)> {
        let rows = actions.as_array();
        if rows.ndim() != 2 {
            return Err(PyValueError::new_err("actions must be (steps, action_dim)"));
        }
        let local = self.inner.get();
        let mut hasher = Sha256::default();
        let hash_obs = |hasher: &mut Sha256, obs: &Observation| {
            hasher.update(&obs.images);
            obs.state
                .iter()
                .for_each(|v| hasher.update(&v.to_le_bytes()));
        };
        hash_obs(&mut hasher, &local.reset(seed)?);
        let mut steps = 0;
        for row in rows.outer_iter() {
            let values: Vec<f64> = row.iter().copied().collect();
            let (obs, reward, terminated, truncated, _) = local.step(&values)?;
            hash_obs(&mut hasher, &obs);
            hasher.update(&reward.to_le_bytes());
            steps += 1;
            if terminated || truncated {
                break;
            }
        }
        Ok((hasher.finish(), steps))
    }
}
