//! A trained policy on its own: the networks of a run's last checkpoint without the replay,
//! the optimiser moments and the target critics that only training reads, so that a policy is
//! a few MB to ship (`vapo export-policy`) and evaluates like its run (`vapo eval --policy`).
//!
//! `DIR/policy.json` is the record: the run's configuration, the step and episode of the
//! checkpoint, the SHA-256 of the affordance models' weights the run was trained with (the
//! models are given when the policy is opened, and other weights are refused), and the SHA-256
//! of `DIR/policy.safetensors`, checked before it loads. It is written last, so a directory
//! without it holds no policy. The run's own records (`run.json`, `checkpoint.json`,
//! `evals.json`, `metrics.csv`, `learning_curve.png`) are copied beside them as provenance.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::Tensor;
use vapo_affordance::model::DeviceChoice;

use crate::env::Environment;
use crate::eval::{EvalEpisode, EvalReport, SacPolicy};
use crate::policy_run::{
    changed_model, evaluate_in, run_error, write, EvalScenes, Models, PolicyConfig,
};
use crate::sac::Sac;
use crate::task::TrainingTask;
use crate::AgentError;

pub const RECORD_FILE: &str = "policy.json";
pub const WEIGHTS_FILE: &str = "policy.safetensors";
/// The run's files copied beside the policy, when the run has them.
const PROVENANCE: [&str; 5] = [
    "run.json",
    "checkpoint.json",
    "evals.json",
    "metrics.csv",
    "learning_curve.png",
];
/// The parts of an agent's state (after its prefix) that only training reads: the critic's Q
/// networks and its per-network encoders (acting reads only the encoder the actor shares with
/// the critic in the CPU layout), the target critics, the Adam moments, the noise generator and
/// the update count. A loaded policy takes them from a fresh agent.
const TRAINING_ONLY: [&str; 8] = [
    "critic.q1.",
    "critic.q2.",
    "critic.q1_encoder.",
    "critic.q2_encoder.",
    "target.",
    "adam.",
    "rng",
    "updates",
];
const PREFIX: &str = "agent.";

/// `DIR/policy.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PolicyRecord {
    config: PolicyConfig,
    step: u64,
    episodes: u64,
    /// By `Models` field, as in the run's run.json.
    model_sha256: BTreeMap<String, String>,
    /// Of policy.safetensors.
    sha256: String,
}

fn training_only(name: &str) -> bool {
    let name = name.strip_prefix(PREFIX).unwrap_or(name);
    TRAINING_ONLY.iter().any(|part| name.starts_with(part))
}

/// The tensors of `sac`'s state that acting reads.
fn policy_tensors(sac: &Sac) -> Vec<(String, Tensor)> {
    sac.state(PREFIX)
        .into_iter()
        .filter(|(name, _)| !training_only(name))
        .collect()
}

/// Restores the tensors `stored` of [`policy_tensors`] into `sac`, the training-only rest from
/// `sac`'s own state; the error names a tensor that is missing, extra or of another shape.
fn restore_policy(sac: &mut Sac, mut stored: BTreeMap<String, Tensor>) -> Result<(), String> {
    if let Some(name) = stored.keys().find(|name| training_only(name)) {
        return Err(format!(
            "tensor `{name}` is training state, which an exported policy does not hold"
        ));
    }
    stored.extend(
        sac.state(PREFIX)
            .into_iter()
            .filter(|(name, _)| training_only(name)),
    );
    sac.restore(&mut stored, PREFIX)?;
    match stored.keys().next() {
        Some(name) => Err(format!(
            "tensor `{name}` belongs to nothing this policy has"
        )),
        None => Ok(()),
    }
}

/// Writes the policy of `sac`, trained by the run in `run_dir` under `config` to `step` env
/// steps and `episodes` episodes with models of weights `model_sha256`, into `dir`, which must
/// not hold a policy yet. What [`crate::policy_run::PolicyRun::export`] calls.
pub(crate) fn export(
    dir: &Path,
    run_dir: &Path,
    config: &PolicyConfig,
    (step, episodes): (u64, u64),
    model_sha256: BTreeMap<String, String>,
    sac: &Sac,
) -> Result<PathBuf, AgentError> {
    let record_path = dir.join(RECORD_FILE);
    if record_path.exists() {
        return Err(run_error(
            dir,
            "holds an exported policy already: choose another directory".into(),
        ));
    }
    std::fs::create_dir_all(dir).map_err(|e| run_error(dir, e.to_string()))?;
    for name in PROVENANCE {
        let from = run_dir.join(name);
        if from.is_file() {
            let bytes = std::fs::read(&from).map_err(|e| run_error(&from, e.to_string()))?;
            write(&dir.join(name), &bytes)?;
        }
    }
    let weights = dir.join(WEIGHTS_FILE);
    vapo_nn::optim::write_safetensors(&policy_tensors(sac), &weights)?;
    let record = PolicyRecord {
        config: config.clone(),
        step,
        episodes,
        model_sha256,
        sha256: vapo_io::io::sha256_file(&weights)
            .map_err(|e| run_error(&weights, e.to_string()))?,
    };
    let json = serde_json::to_vec_pretty(&record).expect("a policy record serialises");
    write(&record_path, &json)?;
    Ok(record_path)
}

/// An exported policy with its task, ready to evaluate.
pub struct ExportedPolicy {
    record: PolicyRecord,
    models: Models,
    sac: Sac,
    env: TrainingTask,
}

impl ExportedPolicy {
    /// The policy in `dir` on the affordance models `models` (those it was trained with, by
    /// their weights' SHA-256), its networks on `device`.
    pub fn open(dir: &Path, models: &Models, device: DeviceChoice) -> Result<Self, AgentError> {
        let record_path = dir.join(RECORD_FILE);
        let text =
            std::fs::read(&record_path).map_err(|e| run_error(&record_path, e.to_string()))?;
        let mut record: PolicyRecord =
            serde_json::from_slice(&text).map_err(|e| run_error(&record_path, e.to_string()))?;
        record.config.validate()?;
        record.config.sac.device = device;
        if let Some((field, trained, now)) =
            changed_model(&record.model_sha256, record.config.method, models)?
        {
            return Err(run_error(
                &record_path,
                format!(
                    "the policy was trained with a {field} whose weights have SHA-256 {trained}; \
                     the one given has {now}: give the affordance models it was trained with"
                ),
            ));
        }
        let weights = dir.join(WEIGHTS_FILE);
        let bytes = std::fs::read(&weights).map_err(|e| run_error(&weights, e.to_string()))?;
        vapo_io::io::check_sha256(&bytes, &record.sha256, &record_path.to_string_lossy())
            .map_err(|e| run_error(&weights, e.to_string()))?;
        let env = crate::policy_run::build_env(&record.config, models)?;
        let mut sac = Sac::new(
            record.config.sac.clone(),
            env.obs_spec(),
            env.action_spec(),
            record.config.seed,
        )?;
        let stored = vapo_nn::optim::read_safetensors(&weights)?;
        restore_policy(&mut sac, stored).map_err(|reason| AgentError::Checkpoint {
            path: weights.clone(),
            reason,
        })?;
        Ok(Self {
            record,
            models: models.clone(),
            sac,
            env,
        })
    }

    pub fn config(&self) -> &PolicyConfig {
        &self.record.config
    }

    /// The affordance models it was opened on.
    pub fn models(&self) -> &Models {
        &self.models
    }

    /// The deterministic local policy.
    pub fn policy(&mut self) -> SacPolicy<'_> {
        SacPolicy(&mut self.sac)
    }

    /// Env steps its run had trained.
    pub fn steps(&self) -> u64 {
        self.record.step
    }

    /// The deterministic policy on `scenes`.
    pub fn evaluate(
        &mut self,
        scenes: EvalScenes<'_>,
        seed: u64,
        on_episode: &mut dyn FnMut(&EvalEpisode),
    ) -> Result<EvalReport, AgentError> {
        evaluate_in(
            &mut self.env,
            scenes,
            seed,
            &mut SacPolicy(&mut self.sac),
            on_episode,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::obs::{ActionSpec, ObsSpec, Observation, IMAGE_SIZE};
    use crate::sac::SacConfig;

    fn agent(seed: u64) -> Sac {
        let config = SacConfig {
            hidden_dim: 8,
            layers: 1,
            latent_dim: 4,
            device: DeviceChoice::Cpu,
            ..SacConfig::default()
        };
        let obs = ObsSpec {
            image_channels: 2,
            state_dim: 3,
        };
        let action = ActionSpec {
            continuous: 2,
            gripper: true,
        };
        Sac::new(config, obs, action, seed).unwrap()
    }

    fn observation() -> Observation {
        Observation {
            images: (0..2 * IMAGE_SIZE * IMAGE_SIZE)
                .map(|i| (i * 7 % 251) as u8)
                .collect(),
            state: vec![0.1, -0.2, 0.3],
        }
    }

    #[test]
    fn a_restored_policy_acts_as_the_exported_agent() {
        let (mut trained, mut other) = (agent(1), agent(2));
        let obs = observation();
        let expected = trained.act(&obs, true).unwrap();
        assert_ne!(other.act(&obs, true).unwrap(), expected);
        let stored: BTreeMap<String, Tensor> = policy_tensors(&trained).into_iter().collect();
        assert!(stored.keys().any(|name| name.starts_with("agent.actor.")));
        assert!(!stored.keys().any(|name| training_only(name)));
        restore_policy(&mut other, stored).unwrap();
        assert_eq!(other.act(&obs, true).unwrap(), expected);
    }

    #[test]
    fn a_policy_without_one_of_its_tensors_is_refused_by_name() {
        let mut stored: BTreeMap<String, Tensor> = policy_tensors(&agent(1)).into_iter().collect();
        let name = stored
            .keys()
            .find(|name| name.starts_with("agent.actor."))
            .unwrap()
            .clone();
        stored.remove(&name);
        let err = restore_policy(&mut agent(2), stored).unwrap_err();
        assert!(err.contains(&name), "{err}");
        let with_training_state: BTreeMap<String, Tensor> =
            agent(1).state(PREFIX).into_iter().collect();
        let err = restore_policy(&mut agent(2), with_training_state).unwrap_err();
        assert!(err.contains("training state"), "{err}");
    }
}
