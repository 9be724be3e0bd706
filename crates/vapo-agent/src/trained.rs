//! A trained policy as the commands take it (a policy run at its last checkpoint, or an
//! exported policy on the affordance models it was trained with), the scripted row beside
//! it, and what evaluating either reports ([`Evaluated`], on the settings of [`EvalSettings`]).

use std::path::Path;

use serde::{Deserialize, Serialize};
use vapo_affordance::model::DeviceChoice;
use vapo_sim::env::TaskKind;

use crate::eval::{EvalEpisode, EvalReport};
use crate::exported::ExportedPolicy;
use crate::policy_run::{evaluate_scripted, EvalScenes, Models, PolicyConfig, PolicyRun};
use crate::tidy::{TidyProgress, TidyReport, TidyUp};
use crate::AgentError;

/// The protocol of a final evaluation, whatever is evaluated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalSettings {
    /// Lift: the objects, each the target in turn.
    pub objects: String,
    /// Lift: deterministic episodes per object.
    pub episodes_per_object: usize,
    /// Drawer: episodes, each in a drawer scene of its own (the paper's count).
    pub episodes: usize,
    pub seed: u64,
}

impl Default for EvalSettings {
    fn default() -> Self {
        Self {
            objects: "seen".into(),
            episodes_per_object: 3,
            episodes: 100,
            seed: 0,
        }
    }
}

impl EvalSettings {
    /// The episodes an evaluation on `task` runs; an error names the setting that gives none.
    pub fn episodes_on(&self, task: TaskKind) -> Result<usize, AgentError> {
        let bad = |field, reason: String| Err(AgentError::Config { field, reason });
        match task {
            TaskKind::Drawer if self.episodes == 0 => bad("episodes", "must be at least 1".into()),
            TaskKind::Drawer => Ok(self.episodes),
            _ if self.episodes_per_object == 0 => bad(
                "episodes_per_object",
                "must be at least 1: none would report a success rate of nothing".into(),
            ),
            _ => match vapo_sim::objects::select(&self.objects) {
                Ok(pool) => Ok(pool.len() * self.episodes_per_object),
                Err(e) => bad("objects", e.to_string()),
            },
        }
    }

    /// The scenes of an evaluation on `task`, checked as [`Self::episodes_on`] checks them.
    pub fn scenes_on(&self, task: TaskKind) -> Result<EvalScenes<'_>, AgentError> {
        self.episodes_on(task)?;
        Ok(EvalScenes::of_task(
            task,
            &self.objects,
            self.episodes_per_object,
            self.episodes,
        ))
    }
}

/// What an evaluation scored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Evaluee {
    /// A trained policy (a run or an exported one).
    Trained,
    /// The scripted row: the approach and a fixed grasp, no learning.
    Scripted,
}

/// An evaluation as `vapo eval` reports it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluated {
    pub policy: Evaluee,
    pub task: TaskKind,
    /// Env steps the policy had trained; none for the scripted row.
    pub steps: Option<u64>,
    #[serde(flatten)]
    pub report: EvalReport,
}

/// The scripted row on `config`'s task with `models`: `config.method` VAPO refines the
/// target with the gripper camera as VAPO does, local-SAC uses the static camera's alone.
pub fn evaluate_scripted_row(
    config: &PolicyConfig,
    models: &Models,
    settings: &EvalSettings,
    on_episode: &mut dyn FnMut(&EvalEpisode),
) -> Result<Evaluated, AgentError> {
    let task = config.env.task;
    let report = evaluate_scripted(
        config,
        models,
        settings.scenes_on(task)?,
        settings.seed,
        on_episode,
    )?;
    Ok(Evaluated {
        policy: Evaluee::Scripted,
        task,
        steps: None,
        report,
    })
}

/// Opens the policy run in `dir` to use its policy. A run opens at step 0 without a
/// checkpoint; using it would score the untrained policy's random initial weights as if they
/// were the run's.
pub fn open_trained_run(dir: &Path) -> Result<PolicyRun, AgentError> {
    let run = PolicyRun::open_to_read(dir)?;
    if run.steps() == 0 {
        return Err(AgentError::Checkpoint {
            path: dir.to_path_buf(),
            reason: format!(
                "no checkpoint of a trained policy yet (0 env steps trained): train it with \
                 `vapo train-policy --resume {} --steps N` (`vapo eval --scripted` scores the \
                 approach without a policy)",
                dir.display()
            ),
        });
    }
    Ok(run)
}

/// A trained policy: a run at its last checkpoint, or an exported policy.
pub enum Trained {
    Run(Box<PolicyRun>),
    Exported(Box<ExportedPolicy>),
}

impl Trained {
    /// The policy run in `dir` ([`open_trained_run`]).
    pub fn run(dir: &Path) -> Result<Self, AgentError> {
        Ok(Self::Run(Box::new(open_trained_run(dir)?)))
    }

    /// The exported policy in `dir` on `models`, its networks on `device`.
    pub fn exported(dir: &Path, models: &Models, device: DeviceChoice) -> Result<Self, AgentError> {
        Ok(Self::Exported(Box::new(ExportedPolicy::open(
            dir, models, device,
        )?)))
    }

    pub fn config(&self) -> &PolicyConfig {
        match self {
            Self::Run(run) => run.config(),
            Self::Exported(policy) => policy.config(),
        }
    }

    /// Env steps its run had trained.
    pub fn steps(&self) -> u64 {
        match self {
            Self::Run(run) => run.steps(),
            Self::Exported(policy) => policy.steps(),
        }
    }

    /// The deterministic policy on its own task: every object of `settings.objects`
    /// `settings.episodes_per_object` times (the lift), or `settings.episodes` drawer scenes.
    pub fn evaluate(
        &mut self,
        settings: &EvalSettings,
        on_episode: &mut dyn FnMut(&EvalEpisode),
    ) -> Result<Evaluated, AgentError> {
        let task = self.config().env.task;
        let (scenes, seed) = (settings.scenes_on(task)?, settings.seed);
        let report = match self {
            Self::Run(run) => run.evaluate(scenes, seed, on_episode)?,
            Self::Exported(policy) => policy.evaluate(scenes, seed, on_episode)?,
        };
        Ok(Evaluated {
            policy: Evaluee::Trained,
            task,
            steps: Some(self.steps()),
            report,
        })
    }

    /// The tidy-up protocol with it.
    pub fn tidy_up(
        &mut self,
        tidy: &TidyUp,
        progress: &mut dyn FnMut(&TidyProgress),
    ) -> Result<TidyReport, AgentError> {
        let config = self.config().clone();
        let models = match self {
            Self::Run(run) => run.models().clone(),
            Self::Exported(policy) => policy.models().clone(),
        };
        let mut policy = match self {
            Self::Run(run) => run.policy(),
            Self::Exported(policy) => policy.policy(),
        };
        tidy.run(&config, &models, &mut policy, progress)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_episodes_of_an_evaluation_follow_its_task_and_none_is_refused_by_name() {
        let settings = EvalSettings {
            objects: "hammer_1,marker".into(),
            ..EvalSettings::default()
        };
        assert_eq!(settings.episodes_on(TaskKind::Lift).unwrap(), 6);
        assert_eq!(settings.episodes_on(TaskKind::Drawer).unwrap(), 100);
        let none = EvalSettings {
            episodes: 0,
            episodes_per_object: 0,
            ..settings
        };
        for (task, field) in [
            (TaskKind::Drawer, "`episodes`"),
            (TaskKind::Lift, "`episodes_per_object`"),
        ] {
            let err = none.episodes_on(task).unwrap_err().to_string();
            assert!(err.contains(field), "{err}");
        }
    }
}
