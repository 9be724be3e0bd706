//! Deterministic evaluations of a trained policy and the scripted rows on the same scenes.

use super::*;

/// `sac`'s deterministic policy on the lift of every object of `selection` in `env`.
pub(crate) fn evaluate_lift_with(
    env: &mut TrainingTask,
    sac: &mut Sac,
    selection: &str,
    episodes_per_object: usize,
    seed: u64,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<EvalReport, AgentError> {
    let pool = objects::select(selection).map_err(AgentError::env)?;
    evaluate(
        &mut env.task,
        &pool,
        episodes_per_object,
        seed,
        &mut SacPolicy(sac),
        progress,
    )
    .map_err(AgentError::env)
}

/// `sac`'s deterministic policy on `episodes` drawer scenes of `env`.
pub(crate) fn evaluate_drawer_with(
    env: &mut TrainingTask,
    sac: &mut Sac,
    episodes: usize,
    seed: u64,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<EvalReport, AgentError> {
    evaluate_drawer(&mut env.task, episodes, seed, &mut SacPolicy(sac), progress)
        .map_err(AgentError::env)
}

/// The scripted row of the lift task: no learning, the affordance alone. The episodes of
/// [`evaluate`] with [`ScriptedGrasp`] acting after the approach: VAPO's gripper-camera
/// refinement of the target when `config.method` is VAPO, the static camera's target alone
/// for local-SAC.
pub fn evaluate_scripted(
    config: &PolicyConfig,
    models: &Models,
    selection: &str,
    episodes_per_object: usize,
    seed: u64,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<EvalReport, AgentError> {
    let mut env = scripted_env(config, models, TaskKind::Lift)?;
    let pool = objects::select(selection).map_err(AgentError::env)?;
    evaluate(
        &mut env.task,
        &pool,
        episodes_per_object,
        seed,
        &mut ScriptedGrasp::default(),
        progress,
    )
    .map_err(AgentError::env)
}

/// The scripted row of the drawer task: the episodes of [`evaluate_drawer`] with
/// [`ScriptedPull`] acting after the approach, the target refined as for
/// [`evaluate_scripted`].
pub fn evaluate_scripted_drawer(
    config: &PolicyConfig,
    models: &Models,
    episodes: usize,
    seed: u64,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<EvalReport, AgentError> {
    let mut env = scripted_env(config, models, TaskKind::Drawer)?;
    evaluate_drawer(
        &mut env.task,
        episodes,
        seed,
        &mut ScriptedPull::default(),
        progress,
    )
    .map_err(AgentError::env)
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
