//! n envs stepped in parallel threads with the GIL released, autoresetting the Gymnasium way
//! (`AutoresetMode.NEXT_STEP`: the step after an episode ends resets that env and ignores its
//! action): [`Members`] over any [`Member`], the simulator's env here and the local task in
//! `local`.

use crate::arrays::{batch_dict, numpy_array};
use crate::env::{build_config, env_err, render_static, spaces, Exclusive, SeededEnv};
use numpy::{PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use std::path::PathBuf;
use vapo_sim::control::Action;
use vapo_sim::env::{Obs, Step};

/// Info entries, each a key and how to read its value from a `T`.
pub type InfoEntries<T, V> = &'static [(&'static str, fn(&T) -> V)];

/// An env a vector env steps in its threads.
pub trait Member: Send + Sized + 'static {
    /// An action checked against the env.
    type Action: Sync;
    type Obs: Send;
    type Step: Send + 'static;
    /// The boolean info entries of a step.
    const STEP_FLAGS: InfoEntries<Self::Step, bool>;
    /// The integer info entries of a reset, read from the env after it.
    const RESET_INFO: InfoEntries<Self, i64>;

    /// Run once on each worker thread before it steps an env.
    fn thread_start() {}
    /// A row of the actions, checked.
    fn action(&self, values: &[f64]) -> PyResult<Self::Action>;
    /// A reset as `Env.reset(seed)` makes it.
    fn reset(&mut self, seed: Option<u64>) -> PyResult<Self::Obs>;
    fn step(&mut self, action: &Self::Action) -> PyResult<Self::Step>;
    /// No episode runs: the next vector step resets the env.
    fn done(&self) -> bool;
    /// `(obs, reward, terminated, truncated)` of a step.
    fn summary(step: &Self::Step) -> (&Self::Obs, f64, bool, bool);
    /// The observations of every env, stacked along a first axis (`self` describes them).
    fn batch_obs<'py>(&self, py: Python<'py>, obs: &[&Self::Obs]) -> PyResult<Bound<'py, PyDict>>;
}

enum Outcome<M: Member> {
    Reset(M::Obs),
    Step(M::Step),
}

impl<M: Member> Outcome<M> {
    fn obs(&self) -> &M::Obs {
        match self {
            Outcome::Reset(obs) => obs,
            Outcome::Step(step) => M::summary(step).0,
        }
    }

    fn step(&self) -> Option<&M::Step> {
        match self {
            Outcome::Reset(_) => None,
            Outcome::Step(step) => Some(step),
        }
    }
}

/// `(obs, rewards, terminated, truncated, info)`, each batched.
pub type VecStepTuple<'py> = (
    Bound<'py, PyDict>,
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
    Bound<'py, PyDict>,
);

/// `(obs, info)`, batched.
pub type VecResetTuple<'py> = (Bound<'py, PyDict>, Bound<'py, PyDict>);

/// The envs of a vector env and the thread pool that steps them.
pub struct Members<M> {
    envs: Exclusive<Vec<M>>,
    pool: rayon::ThreadPool,
}

impl<M: Member> Members<M> {
    /// `n` envs made by `build` in a pool of `threads` worker threads (default: one per env, at
    /// most the machine's cores), the GIL released.
    pub fn new<F>(py: Python<'_>, n: usize, threads: Option<usize>, build: F) -> PyResult<Self>
    where
        F: Fn() -> PyResult<M> + Send + Sync,
    {
        if n == 0 {
            return Err(PyValueError::new_err("a vector env needs at least one env"));
        }
        let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
        let threads = threads.unwrap_or(n.min(cores));
        if threads == 0 {
            return Err(PyValueError::new_err("threads must be at least 1"));
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("vapo-env-{i}"))
            .start_handler(|_| M::thread_start())
            .build()
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let envs = py.detach(|| {
            pool.install(|| {
                (0..n)
                    .into_par_iter()
                    .map(|_| build())
                    .collect::<PyResult<Vec<M>>>()
            })
        })?;
        Ok(Self {
            envs: Exclusive::new(envs),
            pool,
        })
    }

    pub fn envs(&mut self) -> &mut Vec<M> {
        self.envs.get()
    }

    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    fn run<F>(&mut self, py: Python<'_>, f: F) -> PyResult<Vec<Outcome<M>>>
    where
        F: Fn(usize, &mut M) -> PyResult<Outcome<M>> + Sync,
    {
        let (envs, pool) = (self.envs.get(), &self.pool);
        py.detach(|| {
            pool.install(|| {
                envs.par_iter_mut()
                    .enumerate()
                    .map(|(i, env)| f(i, env))
                    .collect()
            })
        })
    }

    /// `RESET_INFO` of every env into `info`, masked by `reset`.
    fn reset_info(
        &mut self,
        py: Python<'_>,
        info: &Bound<'_, PyDict>,
        reset: &[bool],
    ) -> PyResult<()> {
        let envs = self.envs.get();
        let n = envs.len();
        for (key, f) in M::RESET_INFO {
            let values: Vec<i64> = envs.iter().map(f).collect();
            info.set_item(*key, numpy_array(py, &values, &[n])?)?;
            info.set_item(format!("_{key}"), numpy_array(py, reset, &[n])?)?;
        }
        Ok(())
    }

    /// Resets every env (`seeds[i]` as in `Env.reset`): the batched observations and
    /// `RESET_INFO`.
    pub fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seeds: Vec<Option<u64>>,
    ) -> PyResult<VecResetTuple<'py>> {
        let n = self.envs.get().len();
        if seeds.len() != n {
            return Err(PyValueError::new_err(format!(
                "{} seeds for {n} envs",
                seeds.len()
            )));
        }
        let outcomes = self.run(py, |i, env| env.reset(seeds[i]).map(Outcome::Reset))?;
        let obs: Vec<&M::Obs> = outcomes.iter().map(Outcome::obs).collect();
        let info = PyDict::new(py);
        self.reset_info(py, &info, &vec![true; n])?;
        Ok((self.envs.get()[0].batch_obs(py, &obs)?, info))
    }

    /// `(obs, rewards, terminated, truncated, info)` of float64 actions (n, action_dim). Every
    /// action is checked before any env moves. Info holds `STEP_FLAGS` of the envs that
    /// stepped and `RESET_INFO` of those that reset, each with its `_key` mask.
    pub fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<VecStepTuple<'py>> {
        let n = self.envs.get().len();
        if actions.shape()[0] != n {
            return Err(PyValueError::new_err(format!(
                "bad action: expected {n} rows (one per env), got shape {:?}",
                actions.shape()
            )));
        }
        let rows = actions.as_array();
        let parsed: Vec<M::Action> = self
            .envs
            .get()
            .iter()
            .zip(rows.outer_iter())
            .map(|(env, row)| env.action(&row.to_vec()))
            .collect::<PyResult<_>>()?;
        let outcomes = self.run(py, |i, env| {
            if env.done() {
                env.reset(None).map(Outcome::Reset)
            } else {
                env.step(&parsed[i]).map(Outcome::Step)
            }
        })?;
        let steps: Vec<Option<&M::Step>> = outcomes.iter().map(Outcome::step).collect();
        let field = |f: &dyn Fn(&M::Step) -> bool| -> Vec<bool> {
            steps.iter().map(|s| s.is_some_and(f)).collect()
        };
        let rewards: Vec<f64> = steps
            .iter()
            .map(|s| s.map_or(0.0, |s| M::summary(s).1))
            .collect();
        let terminated = field(&|s| M::summary(s).2);
        let truncated = field(&|s| M::summary(s).3);
        let info = PyDict::new(py);
        let stepped: Vec<bool> = steps.iter().map(Option::is_some).collect();
        for (key, f) in M::STEP_FLAGS {
            info.set_item(*key, numpy_array(py, &field(f), &[n])?)?;
            info.set_item(format!("_{key}"), numpy_array(py, &stepped, &[n])?)?;
        }
        let reset: Vec<bool> = stepped.iter().map(|s| !s).collect();
        if reset.iter().any(|&r| r) {
            self.reset_info(py, &info, &reset)?;
        }
        let obs: Vec<&M::Obs> = outcomes.iter().map(Outcome::obs).collect();
        Ok((
            self.envs.get()[0].batch_obs(py, &obs)?,
            numpy_array(py, &rewards, &[n])?,
            numpy_array(py, &terminated, &[n])?,
            numpy_array(py, &truncated, &[n])?,
            info,
        ))
    }
}

/// The `#[pymethods]` block of a vector env class over `members: Members<_>`: the class's own
/// methods as given, then `num_envs`, `threads`, `reset` and `step`, which every one shares.
macro_rules! vector_pymethods {
    (impl $class:ty { $($own:tt)* }) => {
        #[pymethods]
        impl $class {
            $($own)*

            #[getter]
            fn num_envs(&mut self) -> usize {
                self.members.envs().len()
            }

            #[getter]
            fn threads(&self) -> usize {
                self.members.threads()
            }

            /// Resets every env (`seeds[i]` as in the single env's `reset`): `(obs, info)`,
            /// info holding the envs' `Member::RESET_INFO`, (n,) int64.
            fn reset<'py>(
                &mut self,
                py: Python<'py>,
                seeds: Vec<Option<u64>>,
            ) -> PyResult<$crate::vector::VecResetTuple<'py>> {
                self.members.reset(py, seeds)
            }

            /// `(obs, rewards, terminated, truncated, info)` of float64 actions (n,
            /// action_dim), see `Members::step`.
            fn step<'py>(
                &mut self,
                py: Python<'py>,
                actions: numpy::PyReadonlyArray2<'py, f64>,
            ) -> PyResult<$crate::vector::VecStepTuple<'py>> {
                self.members.step(py, actions)
            }
        }
    };
}
pub(crate) use vector_pymethods;

impl Member for SeededEnv {
    type Action = Action;
    type Obs = Obs;
    type Step = Step;
    const STEP_FLAGS: InfoEntries<Step, bool> = &[
        ("success", |s| s.info.success),
        ("is_success", |s| s.info.success),
        ("clipped", |s| s.info.motion.clipped),
        ("unreachable", |s| s.info.motion.unreachable),
        ("blocked", |s| s.info.motion.blocked),
    ];
    /// As int64, the dtype `SyncVectorEnv` gives the same info.
    const RESET_INFO: InfoEntries<Self, i64> = &[("episode_seed", |e| e.episode_seed as i64)];

    fn action(&self, values: &[f64]) -> PyResult<Action> {
        SeededEnv::action(self, values)
    }

    fn reset(&mut self, seed: Option<u64>) -> PyResult<Obs> {
        SeededEnv::reset(self, seed).map_err(env_err)
    }

    fn step(&mut self, action: &Action) -> PyResult<Step> {
        SeededEnv::step(self, action).map_err(env_err)
    }

    fn done(&self) -> bool {
        self.done
    }

    fn summary(step: &Step) -> (&Obs, f64, bool, bool) {
        (&step.obs, step.reward, step.terminated, step.truncated)
    }

    fn batch_obs<'py>(&self, py: Python<'py>, obs: &[&Obs]) -> PyResult<Bound<'py, PyDict>> {
        batch_dict(py, obs, true)
    }
}

#[pyclass(module = "vapo._core", name = "VecEnv")]
pub struct PyVecEnv {
    members: Members<SeededEnv>,
}

vector_pymethods! {
impl PyVecEnv {
    /// `threads`: worker threads (default: one per env, at most the machine's cores).
    #[new]
    #[pyo3(signature = (n, task, objects, cameras, config_file=None, overrides=None, threads=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        n: usize,
        task: &str,
        objects: &str,
        cameras: Vec<String>,
        config_file: Option<PathBuf>,
        overrides: Option<&Bound<'_, PyDict>>,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        let cfg = build_config(task, objects, &cameras, config_file, overrides)?;
        let members = Members::new(py, n, threads, || {
            SeededEnv::new(cfg.clone()).map_err(env_err)
        })?;
        Ok(Self { members })
    }

    fn spaces<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        spaces(py, &self.members.envs()[0].env)
    }

    /// The static camera's RGB image of every env, (n, H, W, 3) uint8.
    fn render_static<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let envs = self.members.envs();
        let mut data = Vec::new();
        let mut shape = vec![envs.len()];
        for env in envs.iter() {
            let frame = render_static(&env.env)?;
            if shape.len() == 1 {
                shape.extend([frame.height, frame.width, 3]);
            }
            data.extend_from_slice(&frame.rgb);
        }
        numpy_array(py, &data, &shape)
    }
}
}
