//! The local task VAPO and local-SAC learn, as one env and as n envs in threads: each reset
//! detects a target with the static affordance model and runs the model-based approach to it;
//! each step is one local-policy step with the observation vapo's own learner sees (gripper
//! RGB, depth and, for VAPO, the gripper model's mask as 64 x 64 channels; the robot state)
//! and the configured reward. It is `vapo_agent::policy_run::build_env`'s env, so its
//! settings are those of `vapo train-policy --set`.

use crate::arrays::numpy_array;
use crate::env::{action_values, load_with_kwargs, Exclusive, SeedStream};
use crate::errors::IntoPyResult;
use crate::vector::{vector_pymethods, InfoEntries, Member, Members};
use numpy::PyReadonlyArrayDyn;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use vapo_affordance::model::DeviceChoice;
use vapo_agent::eval::LocalPolicy;
use vapo_agent::policy_run::{build_env, evaluate_in, EvalScenes, Models, PolicyConfig};
use vapo_agent::task::{env_action, LocalObs, LocalTask, Method, TrainingTask};
use vapo_agent::{
    ActionSpec, AgentError, EnvStep, Environment, Gripper, HybridAction, ObsSpec, Observation,
};
use vapo_io::io::Sha256;
use vapo_sim::control::Action;
use vapo_sim::env::TaskKind;

/// The settings and models of a local task, resolved once for every env built from them.
#[pyclass(module = "vapo._core", name = "LocalSettings", frozen)]
pub struct PyLocalSettings {
    config: PolicyConfig,
    models: Models,
}

#[pymethods]
impl PyLocalSettings {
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
        Ok(Self { config, models })
    }

    /// The resolved settings as TOML (what `vapo train-policy --config` reads).
    fn config_toml(&self) -> PyResult<String> {
        toml::to_string(&self.config).map_err(|e| PyValueError::new_err(e.to_string()))
    }
}

/// The task with its own models, its seed stream ([`SeedStream`]), whether an episode is
/// running, and its specs. Its models are libtorch modules, `Send` but not `Sync`: each
/// `Local` runs its own on whichever thread steps it.
pub struct Local {
    task: TrainingTask,
    obs_spec: ObsSpec,
    action_spec: ActionSpec,
    in_episode: bool,
    seeds: SeedStream,
    episode_seed: u64,
    /// The scenes whose approach failed before the last reset's episode started.
    failed_starts: u32,
    /// The lift's object selection and the periodic evaluation's episodes (per object for the
    /// lift), the defaults of [`PyLocalEnv::evaluate`].
    objects: String,
    eval_episodes: usize,
}

impl Local {
    fn new(settings: &PyLocalSettings) -> PyResult<Self> {
        let task = build_env(&settings.config, &settings.models).py()?;
        Ok(Self {
            obs_spec: task.obs_spec(),
            action_spec: task.action_spec(),
            task,
            in_episode: false,
            seeds: SeedStream::default(),
            episode_seed: 0,
            failed_starts: 0,
            objects: settings.config.lift_objects().to_string(),
            eval_episodes: settings.config.eval_episodes_per_object,
        })
    }

    /// An episode as vapo's training loop starts one from the episode seed (`seed`, else the
    /// stream's next).
    fn reset(&mut self, seed: Option<u64>) -> PyResult<Observation> {
        self.episode_seed = self.seeds.next(seed);
        let obs = self.task.reset(self.episode_seed).py()?;
        self.failed_starts = self.task.take_failed_starts();
        self.in_episode = true;
        Ok(obs)
    }

    fn step(&mut self, action: &HybridAction) -> PyResult<EnvStep> {
        if !self.in_episode {
            return Err(PyRuntimeError::new_err(
                "step() before reset() or after the episode ended: call reset()",
            ));
        }
        let step = self.task.step(action).py()?;
        self.in_episode = !(step.terminated || step.truncated);
        Ok(step)
    }
}

/// The hybrid action of `values`: the continuous components in [-1, 1], then the gripper
/// (> 0 open).
fn checked_action(action_spec: &ActionSpec, values: &[f64]) -> PyResult<HybridAction> {
    let n = action_spec.continuous + 1;
    if values.len() != n {
        return Err(PyValueError::new_err(format!(
            "bad action: expected {n} components ({} continuous, then the gripper), got {}",
            action_spec.continuous,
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
        .check(action_spec)
        .map_err(|e| PyValueError::new_err(format!("bad action: {e}")))?;
    Ok(action)
}

impl Member for Local {
    type Action = HybridAction;
    type Obs = Observation;
    type Step = EnvStep;
    const STEP_FLAGS: InfoEntries<EnvStep, bool> =
        &[("success", |s| s.success), ("is_success", |s| s.success)];
    const RESET_INFO: InfoEntries<Self, i64> = &[
        ("episode_seed", |e| e.episode_seed as i64),
        ("failed_starts", |e| i64::from(e.failed_starts)),
    ];

    /// One libtorch thread per env thread, so n envs keep to n cores. The count is
    /// libtorch's process-wide default: threads that first run torch later start with it,
    /// threads that already ran torch keep theirs.
    fn thread_start() {
        tch::set_num_threads(1);
    }

    fn action(&self, values: &[f64]) -> PyResult<HybridAction> {
        checked_action(&self.action_spec, values)
    }

    fn reset(&mut self, seed: Option<u64>) -> PyResult<Observation> {
        Local::reset(self, seed)
    }

    fn step(&mut self, action: &HybridAction) -> PyResult<EnvStep> {
        Local::step(self, action)
    }

    fn done(&self) -> bool {
        !self.in_episode
    }

    fn summary(step: &EnvStep) -> (&Observation, f64, bool, bool) {
        (
            &step.obs,
            f64::from(step.reward),
            step.terminated,
            step.truncated,
        )
    }

    fn batch_obs<'py>(
        &self,
        py: Python<'py>,
        obs: &[&Observation],
    ) -> PyResult<Bound<'py, PyDict>> {
        obs_dict(py, &self.obs_spec, obs, true)
    }
}

/// The scene seed of periodic evaluation `index` (0, 1, ...) of a vapo run seeded `run_seed`:
/// another learner evaluated with it sees that run's evaluation scenes.
#[pyfunction]
pub fn periodic_eval_seed(run_seed: u64, index: u64) -> u64 {
    vapo_agent::policy_run::periodic_eval_seed(run_seed, index)
}

/// A Python callable as the policy of vapo's evaluation: the observation dict in, the action
/// array (continuous components, then the gripper) out. The first error it raises stops the
/// evaluation and is re-raised as it was.
struct CallablePolicy<'a, 'py> {
    py: Python<'py>,
    predict: &'a Bound<'py, PyAny>,
    obs_spec: ObsSpec,
    action_spec: ActionSpec,
    raised: Option<PyErr>,
}

impl CallablePolicy<'_, '_> {
    fn action(&self, obs: &LocalObs) -> PyResult<HybridAction> {
        let observation = obs.to_observation().py()?;
        let dict = obs_dict(self.py, &self.obs_spec, &[&observation], false)?;
        let out = self.predict.call1((dict,))?;
        let values: PyReadonlyArrayDyn<'_, f64> = out.extract().map_err(|_| {
            PyValueError::new_err("the policy must return a float64 array (the action)")
        })?;
        checked_action(&self.action_spec, &action_values(&values)?)
    }
}

impl LocalPolicy for CallablePolicy<'_, '_> {
    fn act(&mut self, task: &LocalTask, obs: &LocalObs) -> Result<Action, AgentError> {
        match self.action(obs) {
            Ok(action) => env_action(&action, task.action_mode()),
            Err(error) => {
                self.raised = Some(error);
                Err(AgentError::Shape("the Python policy raised".into()))
            }
        }
    }
}

/// `{"image": (C, 64, 64) uint8, "state": (D,) float32}` of `obs[0]`, or of every one of
/// `obs` stacked along a first axis (`stacked`).
fn obs_dict<'py>(
    py: Python<'py>,
    spec: &ObsSpec,
    obs: &[&Observation],
    stacked: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    let side = vapo_agent::obs::IMAGE_SIZE;
    let batch: &[usize] = if stacked { &[obs.len()] } else { &[] };
    let images: Vec<u8> = obs.iter().flat_map(|o| o.images.iter().copied()).collect();
    let state: Vec<f32> = obs.iter().flat_map(|o| o.state.iter().copied()).collect();
    out.set_item(
        "image",
        numpy_array(
            py,
            &images,
            &[batch, &[spec.image_channels, side, side]].concat(),
        )?,
    )?;
    out.set_item(
        "state",
        numpy_array(py, &state, &[batch, &[spec.state_dim]].concat())?,
    )?;
    Ok(out)
}

/// Image channels, state and action sizes of `local`.
fn local_spaces<'py>(py: Python<'py>, local: &Local) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("image_channels", local.obs_spec.image_channels)?;
    out.set_item("image_size", vapo_agent::obs::IMAGE_SIZE)?;
    out.set_item("state_dim", local.obs_spec.state_dim)?;
    out.set_item("action_dim", local.action_spec.continuous + 1)?;
    Ok(out)
}

/// One local task; its resets and steps release the GIL.
#[pyclass(module = "vapo._core", name = "LocalEnv")]
pub struct PyLocalEnv {
    inner: Exclusive<Local>,
}

type LocalStep<'py> = (Bound<'py, PyDict>, f64, bool, bool, Bound<'py, PyDict>);

#[pymethods]
impl PyLocalEnv {
    /// One env of `settings`, with its own models.
    #[new]
    fn new(py: Python<'_>, settings: &Bound<'_, PyLocalSettings>) -> PyResult<Self> {
        let settings = settings.get();
        let local = py.detach(|| Local::new(settings))?;
        Ok(Self {
            inner: Exclusive::new(local),
        })
    }

    /// Image channels, state and action sizes.
    fn spaces<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        local_spaces(py, self.inner.get())
    }

    /// An episode from `seed` (else the seed stream's next) as vapo's training loop starts
    /// one: scenes drawn from it until an approach succeeds; `info["failed_starts"]` counts
    /// the failed ones, `info["episode_seed"]` is the seed.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        let local = self.inner.get();
        let obs = py.detach(|| local.reset(seed))?;
        let info = PyDict::new(py);
        info.set_item("episode_seed", local.episode_seed)?;
        info.set_item("failed_starts", local.failed_starts)?;
        Ok((obs_dict(py, &local.obs_spec, &[&obs], false)?, info))
    }

    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<LocalStep<'py>> {
        let local = self.inner.get();
        let action = checked_action(&local.action_spec, &action_values(&action)?)?;
        let step = py.detach(|| local.step(&action))?;
        let info = PyDict::new(py);
        info.set_item("success", step.success)?;
        info.set_item("is_success", step.success)?;
        Ok((
            obs_dict(py, &local.obs_spec, &[&step.obs], false)?,
            f64::from(step.reward),
            step.terminated,
            step.truncated,
            info,
        ))
    }

    /// vapo's deterministic evaluation protocol on this env's task with `predict` (the
    /// observation dict in, a float64 action array out) as the policy: the lift of every object
    /// of `objects` (default: the env's selection) `episodes` times each, or `episodes` drawer
    /// scenes (default: the periodic evaluation's count), from `seed`. Returns the report and
    /// one record per episode as JSON text (the fields of `vapo eval --json` and
    /// `--episodes-csv`). Ends the running episode, if any.
    #[pyo3(signature = (predict, seed, objects=None, episodes=None))]
    fn evaluate(
        &mut self,
        py: Python<'_>,
        predict: &Bound<'_, PyAny>,
        seed: u64,
        objects: Option<String>,
        episodes: Option<usize>,
    ) -> PyResult<(String, String)> {
        let local = self.inner.get();
        local.in_episode = false;
        let objects = objects.unwrap_or_else(|| local.objects.clone());
        let episodes = episodes.unwrap_or(local.eval_episodes);
        let scenes = EvalScenes::of_task(local.task.task.kind(), &objects, episodes, episodes);
        let mut policy = CallablePolicy {
            py,
            predict,
            obs_spec: local.obs_spec,
            action_spec: local.action_spec,
            raised: None,
        };
        let mut records = Vec::new();
        let report = evaluate_in(&mut local.task, scenes, seed, &mut policy, &mut |e| {
            records.push(e.clone())
        });
        if let Some(error) = policy.raised {
            return Err(error);
        }
        Ok((
            serde_json::to_string(&report.py()?).py()?,
            serde_json::to_string(&records).py()?,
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
        hash_obs(&mut hasher, &local.reset(Some(seed))?);
        let mut steps = 0;
        for row in rows.outer_iter() {
            let values: Vec<f64> = row.iter().copied().collect();
            let step = local.step(&checked_action(&local.action_spec, &values)?)?;
            hash_obs(&mut hasher, &step.obs);
            hasher.update(&f64::from(step.reward).to_le_bytes());
            steps += 1;
            if step.terminated || step.truncated {
                break;
            }
        }
        Ok((hasher.finish(), steps))
    }
}

/// n local tasks, each with its own models, stepped in parallel threads with the GIL released
/// (`vector::Members`).
#[pyclass(module = "vapo._core", name = "LocalVecEnv")]
pub struct PyLocalVecEnv {
    members: Members<Local>,
}

vector_pymethods! {
impl PyLocalVecEnv {
    /// `n` envs of `settings`, each with its own models; `threads`: worker threads (default:
    /// one per env, at most the machine's cores), each running libtorch on one thread.
    #[new]
    #[pyo3(signature = (n, settings, threads=None))]
    fn new(
        py: Python<'_>,
        n: usize,
        settings: &Bound<'_, PyLocalSettings>,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        let settings = settings.get();
        let members = Members::new(py, n, threads, || Local::new(settings))?;
        Ok(Self { members })
    }

    /// Image channels, state and action sizes of one env.
    fn spaces<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        local_spaces(py, &self.members.envs()[0])
    }
}
}
