//! n envs stepped in parallel threads with the GIL released, autoresetting the Gymnasium way
//! (`AutoresetMode.NEXT_STEP`: the step after an episode ends resets that env and ignores its
//! action).

use crate::arrays::{batch_dict, numpy_array};
use crate::env::{build_config, env_err, render_static, spaces, Exclusive, SeededEnv};
use numpy::{PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use std::path::PathBuf;
use vapo_sim::control::Action;
use vapo_sim::env::{EnvError, Obs, Step};

enum Outcome {
    Reset(Obs),
    Step(Step),
}

impl Outcome {
    fn obs(&self) -> &Obs {
        match self {
            Outcome::Reset(obs) => obs,
            Outcome::Step(step) => &step.obs,
        }
    }

    fn step(&self) -> Option<&Step> {
        match self {
            Outcome::Reset(_) => None,
            Outcome::Step(step) => Some(step),
        }
    }
}

/// One boolean info entry of a step.
type StepFlag = fn(&Step) -> bool;

/// `(obs, rewards, terminated, truncated, info)`, each batched.
type VecStepTuple<'py> = (
    Bound<'py, PyDict>,
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
    Bound<'py, PyDict>,
);

#[pyclass(module = "vapo._core", name = "VecEnv")]
pub struct PyVecEnv {
    envs: Exclusive<Vec<SeededEnv>>,
    pool: rayon::ThreadPool,
}

impl PyVecEnv {
    fn run<F>(&mut self, py: Python<'_>, f: F) -> PyResult<Vec<Outcome>>
    where
        F: Fn(usize, &mut SeededEnv) -> Result<Outcome, EnvError> + Sync,
    {
        let (envs, pool) = (self.envs.get(), &self.pool);
        let outcomes: Vec<Result<Outcome, EnvError>> = py.detach(|| {
            pool.install(|| {
                envs.par_iter_mut()
                    .enumerate()
                    .map(|(i, env)| f(i, env))
                    .collect()
            })
        });
        outcomes
            .into_iter()
            .collect::<Result<_, _>>()
            .map_err(env_err)
    }

    /// As int64, the dtype `SyncVectorEnv` gives the same info.
    fn episode_seeds(&mut self) -> Vec<i64> {
        self.envs
            .get()
            .iter()
            .map(|e| e.episode_seed as i64)
            .collect()
    }
}

#[pymethods]
impl PyVecEnv {
    /// `threads`: worker threads (default: one per env, at most the machine's cores).
    #[new]
    #[pyo3(signature = (n, task, objects, cameras, config_file=None, overrides=None, threads=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        n: usize,
        task: &str,
        objects: &str,
        cameras: Vec<String>,
        config_file: Option<PathBuf>,
        overrides: Option<&Bound<'_, PyDict>>,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        if n == 0 {
            return Err(PyValueError::new_err("a vector env needs at least one env"));
        }
        let cfg = build_config(task, objects, &cameras, config_file, overrides)?;
        let envs = (0..n)
            .map(|_| SeededEnv::new(cfg.clone()))
            .collect::<Result<Vec<_>, _>>()
            .map_err(env_err)?;
        let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
        let threads = threads.unwrap_or(n.min(cores));
        if threads == 0 {
            return Err(PyValueError::new_err("threads must be at least 1"));
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("vapo-env-{i}"))
            .build()
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(Self {
            envs: Exclusive::new(envs),
            pool,
        })
    }

    fn spaces<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        spaces(py, &self.envs.get()[0].env)
    }

    #[getter]
    fn num_envs(&mut self) -> usize {
        self.envs.get().len()
    }

    #[getter]
    fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// Resets every env (`seeds[i]` as in `Env.reset`); `(obs, {"episode_seed": (n,) int64})`.
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seeds: Vec<Option<u64>>,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        let n = self.envs.get().len();
        if seeds.len() != n {
            return Err(PyValueError::new_err(format!(
                "{} seeds for {n} envs",
                seeds.len()
            )));
        }
        let outcomes = self.run(py, |i, env| env.reset(seeds[i]).map(Outcome::Reset))?;
        let obs: Vec<&Obs> = outcomes.iter().map(Outcome::obs).collect();
        let info = PyDict::new(py);
        info.set_item(
            "episode_seed",
            numpy_array(py, &self.episode_seeds(), &[n])?,
        )?;
        info.set_item("_episode_seed", numpy_array(py, &vec![true; n], &[n])?)?;
        Ok((batch_dict(py, &obs, true)?, info))
    }

    /// `(obs, rewards, terminated, truncated, info)` of float64 actions (n, action_dim). Every
    /// action is checked before any env moves. Info holds `success`, `is_success`, `clipped`,
    /// `unreachable`, `blocked` of the envs that stepped and `episode_seed` of those that
    /// reset, each with its `_key` mask.
    fn step<'py>(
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
        let parsed: Vec<Action> = self
            .envs
            .get()
            .iter()
            .zip(rows.outer_iter())
            .map(|(env, row)| env.action(&row.to_vec()))
            .collect::<PyResult<_>>()?;
        let outcomes = self.run(py, |i, env| {
            if env.done {
                env.reset(None).map(Outcome::Reset)
            } else {
                env.step(&parsed[i]).map(Outcome::Step)
            }
        })?;
        let steps: Vec<Option<&Step>> = outcomes.iter().map(Outcome::step).collect();
        let field = |f: &dyn Fn(&Step) -> bool| -> Vec<bool> {
            steps.iter().map(|s| s.is_some_and(f)).collect()
        };
        let rewards: Vec<f64> = steps.iter().map(|s| s.map_or(0.0, |s| s.reward)).collect();
        let terminated = field(&|s| s.terminated);
        let truncated = field(&|s| s.truncated);
        let info = PyDict::new(py);
        let stepped: Vec<bool> = steps.iter().map(Option::is_some).collect();
        let reset: Vec<bool> = stepped.iter().map(|s| !s).collect();
        let flags: [(&str, StepFlag); 5] = [
            ("success", |s| s.info.success),
            ("is_success", |s| s.info.success),
            ("clipped", |s| s.info.motion.clipped),
            ("unreachable", |s| s.info.motion.unreachable),
            ("blocked", |s| s.info.motion.blocked),
        ];
        for (key, f) in flags {
            info.set_item(key, numpy_array(py, &field(&f), &[n])?)?;
            info.set_item(format!("_{key}"), numpy_array(py, &stepped, &[n])?)?;
        }
        if reset.iter().any(|&r| r) {
            info.set_item(
                "episode_seed",
                numpy_array(py, &self.episode_seeds(), &[n])?,
            )?;
            info.set_item("_episode_seed", numpy_array(py, &reset, &[n])?)?;
        }
        let obs: Vec<&Obs> = outcomes.iter().map(Outcome::obs).collect();
        Ok((
            batch_dict(py, &obs, true)?,
            numpy_array(py, &rewards, &[n])?,
            numpy_array(py, &terminated, &[n])?,
            numpy_array(py, &truncated, &[n])?,
            info,
        ))
    }

    /// The static camera's RGB image of every env, (n, H, W, 3) uint8.
    fn render_static<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let envs = self.envs.get();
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
