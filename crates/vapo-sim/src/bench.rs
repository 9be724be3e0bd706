//! Env throughput: the loop behind `vapo bench sim`'s per-task figure, which
//! `python -m vapo.bench` runs beside the same env stepped from Python.

use crate::control::Action;
use crate::env::{Env, EnvConfig, EnvError};
use rand::Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// Env steps per second over `steps` steps of uniform random actions of the env's mode with
/// the gripper kept open (so a lift never ends early), resetting (seed, seed + 1, ...)
/// whenever an episode ends; resets are timed too.
pub fn env_steps_per_s(cfg: EnvConfig, steps: usize, seed: u64) -> Result<f64, EnvError> {
    let mut env = Env::new(cfg)?;
    let space = env.action_space();
    let gripper = space.mode.gripper_index();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut episode = seed;
    let start = Instant::now();
    env.reset(episode)?;
    for _ in 0..steps {
        let values: Vec<f64> = (0..space.dim())
            .map(|i| {
                if i == gripper {
                    space.high[i]
                } else {
                    rng.random_range(space.low[i]..=space.high[i])
                }
            })
            .collect();
        let step = env.step(&Action::from_values(space.mode, &values)?)?;
        if step.terminated || step.truncated {
            episode += 1;
            env.reset(episode)?;
        }
    }
    Ok(steps as f64 / start.elapsed().as_secs_f64())
}
