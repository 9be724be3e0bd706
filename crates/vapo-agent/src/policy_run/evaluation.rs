//! Deterministic evaluations of a trained policy and the scripted rows on the same scenes.

use super::*;
use crate::eval::LocalPolicy;

/// What an evaluation runs: the lift of every object of `selection`, each
/// `episodes_per_object` times, or `episodes` drawer scenes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EvalScenes<'a> {
    Lift {
        selection: &'a str,
        episodes_per_object: usize,
    },
    Drawer {
        episodes: usize,
    },
}

impl<'a> EvalScenes<'a> {
    /// The scenes of `task`: the lift's of `selection`, or `episodes` drawer scenes.
    pub fn of_task(
        task: TaskKind,
        selection: &'a str,
        episodes_per_object: usize,
        episodes: usize,
    ) -> Self {
        match task {
            TaskKind::Drawer => Self::Drawer { episodes },
            _ => Self::Lift {
                selection,
                episodes_per_object,
            },
        }
    }

    fn task(self) -> TaskKind {
        match self {
            Self::Lift { .. } => TaskKind::Lift,
            Self::Drawer { .. } => TaskKind::Drawer,
        }
    }
}

/// `policy` on `scenes` of `env` (its deterministic evaluation protocol: [`evaluate`] or
/// [`evaluate_drawer`]); `on_episode` is called after each episode.
pub fn evaluate_in(
    env: &mut TrainingTask,
    scenes: EvalScenes<'_>,
    seed: u64,
    policy: &mut dyn LocalPolicy,
    on_episode: &mut dyn FnMut(&EvalEpisode),
) -> Result<EvalReport, AgentError> {
    match scenes {
        EvalScenes::Lift {
            selection,
            episodes_per_object,
        } => {
            let pool = objects::select(selection).map_err(AgentError::env)?;
            evaluate(
                &mut env.task,
                &pool,
                episodes_per_object,
                seed,
                policy,
                on_episode,
            )
        }
        EvalScenes::Drawer { episodes } => {
            evaluate_drawer(&mut env.task, episodes, seed, policy, on_episode)
        }
    }
    .map_err(AgentError::env)
}

/// A scripted row: no learning, the affordance alone. The episodes of [`evaluate`] (the
/// lift, [`ScriptedGrasp`] acting after the approach) or [`evaluate_drawer`] ([`ScriptedPull`]),
/// with VAPO's gripper-camera refinement of the target when `config.method` is VAPO, the
/// static camera's target alone for local-SAC.
pub fn evaluate_scripted(
    config: &PolicyConfig,
    models: &Models,
    scenes: EvalScenes<'_>,
    seed: u64,
    on_episode: &mut dyn FnMut(&EvalEpisode),
) -> Result<EvalReport, AgentError> {
    let mut env = scripted_env(config, models, scenes.task())?;
    script_in(&mut env, scenes, seed, on_episode)
}

/// The script of `scenes` on them in `env`: the episodes of [`evaluate_scripted`] once its
/// env is built.
pub(crate) fn script_in(
    env: &mut TrainingTask,
    scenes: EvalScenes<'_>,
    seed: u64,
    on_episode: &mut dyn FnMut(&EvalEpisode),
) -> Result<EvalReport, AgentError> {
    let (mut grasp, mut pull) = (ScriptedGrasp::default(), ScriptedPull::default());
    let script: &mut dyn LocalPolicy = match scenes {
        EvalScenes::Lift { .. } => &mut grasp,
        EvalScenes::Drawer { .. } => &mut pull,
    };
    evaluate_in(env, scenes, seed, script, on_episode)
}

/// The env of a scripted row, whose script is `task`'s.
fn scripted_env(
    config: &PolicyConfig,
    models: &Models,
    task: TaskKind,
) -> Result<TrainingTask, AgentError> {
    config.validate()?;
    if config.env.task != task {
        return Err(AgentError::Config {
            field: "env.task",
            reason: format!(
                "is {}: this scripted row is the {} task's",
                task_name(config.env.task),
                task_name(task)
            ),
        });
    }
    build_env(config, models)
}
