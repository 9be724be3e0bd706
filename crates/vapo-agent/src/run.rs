//! The training loop over any [`Environment`], its exact checkpoints, and evaluation.
//!
//! One env step, one transition pushed, then `gradient_steps` updates every `update_every`
//! steps once `learning_starts` transitions have been collected (uniform random actions before
//! that). Each episode's reset
//! seed follows from the run's seed and the episode's index, so the environment holds no state
//! a checkpoint must keep; checkpoints are taken between episodes. A checkpoint is one
//! safetensors file (agent, replay, loop counters and episode records), written atomically:
//! loading it and training on gives the same weights and records as never having stopped.

use std::collections::BTreeMap;
use std::path::Path;

use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::Tensor;
use vapo_nn::optim::{read_safetensors, write_safetensors};

use crate::buffer::ReplayBuffer;
use crate::env::Environment;
use crate::obs::{ActionSpec, ObsSpec};
use crate::sac::{Losses, Sac, SacConfig};
use crate::AgentError;

/// One finished (or cut) training episode.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    pub episode: u64,
    /// Env steps of the run when it ended.
    pub step: u64,
    pub length: u32,
    #[serde(rename = "return")]
    pub episode_return: f64,
    /// Whether it ended in a terminal state (not a time limit).
    pub terminated: bool,
    /// Whether the task's success test passed.
    #[serde(default)]
    pub success: bool,
    /// Attempts that failed before this episode's policy could act (see
    /// [`Environment::take_failed_starts`]).
    #[serde(default)]
    pub failed_starts: u32,
    /// The losses of the last update in it, if any.
    pub losses: Option<Losses>,
}

/// A training run: agent, replay and counters.
#[derive(Debug)]
pub struct Trainer {
    pub sac: Sac,
    pub buffer: ReplayBuffer,
    seed: u64,
    step: u64,
    episodes: Vec<EpisodeRecord>,
}

/// The seed of reset number `index` of the stream `stream` of a run seeded `seed`.
pub fn reset_seed(seed: u64, stream: u64, index: u64) -> u64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng.set_word_pos(u128::from(index) * 2);
    rng.next_u64()
}

/// Seed streams: training resets, evaluation resets, the replay buffer.
const TRAIN_RESETS: u64 = 2;
const EVAL_RESETS: u64 = 3;
const REPLAY: u64 = 4;

impl Trainer {
    pub fn new(
        config: SacConfig,
        obs_spec: ObsSpec,
        action_spec: ActionSpec,
        seed: u64,
    ) -> Result<Self, AgentError> {
        let buffer = ReplayBuffer::new(
            obs_spec,
            action_spec,
            config.buffer_size,
            config.shift_px,
            reset_seed(seed, REPLAY, 0),
        )?;
        Ok(Self {
            sac: Sac::new(config, obs_spec, action_spec, seed)?,
            buffer,
            seed,
            step: 0,
            episodes: Vec::new(),
        })
    }

    /// Env steps taken.
    pub fn step(&self) -> u64 {
        self.step
    }

    pub fn episodes(&self) -> &[EpisodeRecord] {
        &self.episodes
    }

    /// Runs one episode, stopping early when the run reaches `step_limit` env steps (such a
    /// cut episode counts as truncated).
    pub fn run_episode<E: Environment>(
        &mut self,
        env: &mut E,
        step_limit: u64,
    ) -> Result<EpisodeRecord, AgentError> {
        let config = self.sac.config().clone();
        let index = self.episodes.len() as u64;
        let mut obs = env.reset(reset_seed(self.seed, TRAIN_RESETS, index))?;
        let (mut length, mut episode_return, mut losses) = (0u32, 0.0, None);
        let mut success = false;
        let terminated = loop {
            let action = if self.step < config.learning_starts {
                self.sac.random_action()
            } else {
                self.sac.act(&obs, false)?
            };
            if !action.continuous.iter().all(|a| a.is_finite()) {
                return Err(self.diverged("the policy's action is not finite"));
            }
            let out = env.step(&action)?;
            self.buffer.push(
                &obs,
                &action,
                out.reward,
                &out.obs,
                out.terminated,
                out.truncated,
            )?;
            self.step += 1;
            length += 1;
            episode_return += f64::from(out.reward);
            success |= out.success;
            if self.step >= config.learning_starts
                && (self.step - config.learning_starts).is_multiple_of(config.update_every)
            {
                for _ in 0..config.gradient_steps {
                    let batch = self.buffer.sample(config.batch_size, self.sac.device())?;
                    let update = self.sac.update(&batch);
                    let finite = [update.critic, update.actor, update.alpha_loss, update.alpha];
                    if !finite.iter().all(|v| v.is_finite()) {
                        return Err(self.diverged("a loss is not finite"));
                    }
                    losses = Some(update);
                }
            }
            if out.terminated || out.truncated || self.step >= step_limit {
                break out.terminated;
            }
            obs = out.obs;
        };
        let record = EpisodeRecord {
            episode: index,
            step: self.step,
            length,
            episode_return,
            terminated,
            success,
            failed_starts: env.take_failed_starts(),
            losses,
        };
        self.episodes.push(record);
        Ok(record)
    }

    /// An error saying the training diverged unless every weight and optimiser value is
    /// finite.
    pub fn check_finite(&self) -> Result<(), AgentError> {
        let state = self.sac.state("");
        if state
            .iter()
            .all(|(_, t)| t.isfinite().all().int64_value(&[]) != 0)
        {
            Ok(())
        } else {
            Err(self.diverged("a weight is not finite"))
        }
    }

    fn diverged(&self, what: &'static str) -> AgentError {
        AgentError::Diverged {
            step: self.step,
            what,
        }
    }

    /// Writes the whole run (agent, replay, counters, records) as one safetensors file,
    /// atomically.
    pub fn save(&self, path: &Path) -> Result<(), AgentError> {
        // A diverged agent is never saved over the last good checkpoint.
        self.check_finite()?;
        let mut named = self.sac.state("agent.");
        named.extend(self.buffer.state("replay."));
        named.push((
            "run.counters".into(),
            Tensor::from_slice(&[self.seed as i64, self.step as i64]),
        ));
        let records = serde_json::to_vec(&self.episodes).expect("serialisable");
        named.push(("run.episodes".into(), Tensor::from_slice(&records)));
        write_safetensors(&named, path)?;
        Ok(())
    }

    /// A run continued from a checkpoint written by [`save`](Self::save) under `config` and
    /// the same specs. Errors name the file and the problem: unreadable, of another
    /// architecture, or missing a tensor.
    pub fn load(
        path: &Path,
        config: SacConfig,
        obs_spec: ObsSpec,
        action_spec: ActionSpec,
    ) -> Result<Self, AgentError> {
        let fail = |reason: String| AgentError::Checkpoint {
            path: path.to_path_buf(),
            reason,
        };
        let mut stored: BTreeMap<String, Tensor> = read_safetensors(path)?;
        let counters = vapo_nn::optim::take_tensor(&mut stored, "run.counters").map_err(fail)?;
        let counters = Vec::<i64>::try_from(counters).map_err(|e| fail(e.to_string()))?;
        let [seed, step] = counters[..] else {
            return Err(fail("`run.counters` must hold 2 values".into()));
        };
        let records = vapo_nn::optim::take_tensor(&mut stored, "run.episodes").map_err(fail)?;
        let records = Vec::<u8>::try_from(records).map_err(|e| fail(e.to_string()))?;
        let episodes: Vec<EpisodeRecord> =
            serde_json::from_slice(&records).map_err(|e| fail(format!("`run.episodes`: {e}")))?;
        let mut run = Self::new(config, obs_spec, action_spec, seed as u64)?;
        run.sac.restore(&mut stored, "agent.").map_err(fail)?;
        run.buffer.restore(&mut stored, "replay.").map_err(fail)?;
        if let Some(name) = stored.keys().next() {
            return Err(fail(format!(
                "tensor `{name}` belongs to nothing this run has"
            )));
        }
        run.step = step as u64;
        run.episodes = episodes;
        Ok(run)
    }
}

/// Mean return of `episodes` deterministic episodes whose resets follow `seed` (a stream of
/// their own: evaluating changes nothing in training), with each episode's return.
pub fn mean_return<E: Environment>(
    sac: &mut Sac,
    env: &mut E,
    episodes: usize,
    seed: u64,
) -> Result<(f64, Vec<f64>), AgentError> {
    let mut returns = Vec::with_capacity(episodes);
    for index in 0..episodes as u64 {
        let mut obs = env.reset(reset_seed(seed, EVAL_RESETS, index))?;
        let mut total = 0.0;
        loop {
            let out = env.step(&sac.act(&obs, true)?)?;
            total += f64::from(out.reward);
            if out.terminated || out.truncated {
                break;
            }
            obs = out.obs;
        }
        returns.push(total);
    }
    Ok((
        returns.iter().sum::<f64>() / episodes.max(1) as f64,
        returns,
    ))
}
