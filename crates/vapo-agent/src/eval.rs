//! Deterministic evaluation of a local policy. The lift task: every object of a set is the
//! target in turn, `episodes_per_object` times, each in a scene of its own. The drawer task:
//! `episodes` scenes of their own, each approaching the static camera's most robust centre
//! (the authors' drawer test), so that the handle is found by the affordance model alone.
//!
//! The lift evaluation reads ground truth in two places, both as the protocol needs: it names
//! the object that must be lifted (the env's lift target), and among the static camera's
//! centres it approaches the one nearest to that object. The drawer evaluation reads none
//! but the simulator's success test. The policy itself sees only what [`LocalTask`] gives it.

use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use vapo_sim::control::Action;
use vapo_sim::env::{Obs, TaskKind};
use vapo_sim::objects::ObjectSpec;
use vapo_sim::oracle::scene_for_target;

use crate::approach::TargetChoice;
use crate::sac::Sac;
use crate::task::{env_action, LocalObs, LocalTask, Start, TaskError};
use crate::AgentError;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Task(#[from] TaskError),
    #[error("the policy: {0}")]
    Policy(AgentError),
    #[error("this evaluation is for the {expected:?} task; the env's task is {got:?}")]
    WrongTask { expected: TaskKind, got: TaskKind },
}

/// How one object fared (the drawer evaluation has one row, the drawer).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectResult {
    pub name: String,
    pub episodes: usize,
    pub successes: usize,
    /// Episodes whose approach failed (no centre, out of reach).
    pub approach_failures: usize,
}

impl ObjectResult {
    fn new(name: &str, episodes: usize) -> Self {
        Self {
            name: name.to_string(),
            episodes,
            successes: 0,
            approach_failures: 0,
        }
    }

    fn count(&mut self, episode: &EvalEpisode) {
        match episode.end {
            EpisodeEnd::NoApproach => self.approach_failures += 1,
            end => self.successes += usize::from(end == EpisodeEnd::Success),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: f64,
    pub approach_failures: usize,
    /// Objects lifted in at least one of their episodes (the paper's count; the drawer
    /// evaluation counts the drawer, opened at least once).
    pub objects_lifted: usize,
    pub per_object: Vec<ObjectResult>,
}

/// A policy of the local task. It is given the task for its target (the affordance's, never
/// ground truth) and must act deterministically for a deterministic evaluation.
pub trait LocalPolicy {
    /// Called before the first action of each episode.
    fn begin_episode(&mut self) {}
    /// An action of the task's mode ([`LocalTask::action_mode`]).
    fn act(&mut self, task: &LocalTask, obs: &LocalObs) -> Result<Action, AgentError>;
}

/// How an evaluation episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum EpisodeEnd {
    /// The task's success test passed.
    Success,
    /// The TCP left the target's neighbourhood.
    LeftNeighbourhood,
    /// The env ended it without success (a lift whose close did not hold the object).
    Failed,
    /// Out of local-policy steps.
    StepLimit,
    /// No local policy: the static camera found no centre, or the approach failed.
    NoApproach,
}

/// One finished evaluation episode, as the evaluation's callback receives it: where it ended
/// and what the hand did on the way. `max_opening` reads the simulator's drawer (ground truth,
/// for the evaluation's record only; the policy never sees it).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalEpisode {
    /// Episodes finished so far, this one included.
    pub done: usize,
    /// Episodes of the evaluation.
    pub total: usize,
    /// The object to lift, or the drawer.
    pub target: String,
    pub scene_seed: u64,
    pub end: EpisodeEnd,
    /// Local-policy steps.
    pub steps: usize,
    /// The task's reward summed over them.
    pub reward: f64,
    /// Steps that commanded the gripper closed.
    pub closed_steps: usize,
    /// Steps after which the gripper was closed on something.
    pub holding_steps: usize,
    /// The TCP's distance to the target at the end, metres (none without an approach).
    pub final_distance: Option<f64>,
    /// The drawer's largest opening during the episode, metres (the drawer task).
    pub max_opening: Option<f64>,
}

/// One evaluation episode from an observation of a freshly reset env: the approach, then
/// `policy` until the episode ends. Its `done` and `total` are the caller's to set.
fn evaluation_episode(
    task: &mut LocalTask,
    obs: Obs,
    (target, scene_seed): (&str, u64),
    choice: TargetChoice,
    rng: &mut ChaCha8Rng,
    policy: &mut dyn LocalPolicy,
) -> Result<EvalEpisode, EvalError> {
    let drawer = task.kind() == TaskKind::Drawer;
    let opening = |task: &LocalTask| {
        drawer.then(|| {
            task.env()
                .world()
                .map_or(0.0, |world| world.drawer_opening())
        })
    };
    let mut episode = EvalEpisode {
        done: 0,
        total: 0,
        target: target.to_string(),
        scene_seed,
        end: EpisodeEnd::NoApproach,
        steps: 0,
        reward: 0.0,
        closed_steps: 0,
        holding_steps: 0,
        final_distance: None,
        max_opening: opening(task),
    };
    let Start::Ready { mut obs, .. } = task.start(obs, choice, rng)? else {
        return Ok(episode);
    };
    policy.begin_episode();
    loop {
        let action = policy.act(task, &obs).map_err(EvalError::Policy)?;
        let step = task.step(&action)?;
        episode.steps += 1;
        episode.reward += step.reward;
        episode.closed_steps += usize::from(action.close_gripper());
        episode.holding_steps += usize::from(step.holding);
        episode.final_distance = Some(step.distance);
        if let (Some(max), Some(now)) = (&mut episode.max_opening, opening(task)) {
            *max = max.max(now);
        }
        if step.terminated || step.truncated {
            episode.end = if step.success {
                EpisodeEnd::Success
            } else if step.left_neighbourhood {
                EpisodeEnd::LeftNeighbourhood
            } else if step.terminated {
                EpisodeEnd::Failed
            } else {
                EpisodeEnd::StepLimit
            };
            return Ok(episode);
        }
        obs = step.obs;
    }
}

/// The scene seed of evaluation episode `index` (a stream apart from training's
/// [`crate::run::reset_seed`]).
fn scene_seed(seed: u64, index: usize) -> u64 {
    seed.wrapping_mul(1_000_003).wrapping_add(index as u64)
}

fn require(task: &LocalTask, expected: TaskKind) -> Result<(), EvalError> {
    match task.kind() {
        got if got == expected => Ok(()),
        got => Err(EvalError::WrongTask { expected, got }),
    }
}

fn report(per_object: Vec<ObjectResult>) -> EvalReport {
    let total: usize = per_object.iter().map(|r| r.episodes).sum();
    let successes: usize = per_object.iter().map(|r| r.successes).sum();
    EvalReport {
        episodes: total,
        successes,
        success_rate: if total == 0 {
            0.0
        } else {
            successes as f64 / total as f64
        },
        approach_failures: per_object.iter().map(|r| r.approach_failures).sum(),
        objects_lifted: per_object.iter().filter(|r| r.successes > 0).count(),
        per_object,
    }
}

/// Evaluates `policy` on the lift of every object of `objects`. `on_episode` is called after
/// each episode.
pub fn evaluate(
    task: &mut LocalTask,
    objects: &[ObjectSpec],
    episodes_per_object: usize,
    seed: u64,
    policy: &mut dyn LocalPolicy,
    on_episode: &mut dyn FnMut(&EvalEpisode),
) -> Result<EvalReport, EvalError> {
    require(task, TaskKind::Lift)?;
    let n_objects = task.env().config().scene.n_objects;
    let total = objects.len() * episodes_per_object;
    let mut per_object = Vec::with_capacity(objects.len());
    // Evaluation choices draw nothing at random, but the task's interface takes an rng.
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut done = 0;
    for (i, target) in objects.iter().enumerate() {
        let mut result = ObjectResult::new(&target.name, episodes_per_object);
        for k in 0..episodes_per_object {
            let episode_seed = scene_seed(seed, i * episodes_per_object + k);
            let scene = scene_for_target(objects, target, n_objects, episode_seed);
            let env = task.env_mut();
            let obs = env
                .reset_with_objects(episode_seed, Some(&scene))
                .map_err(TaskError::from)?;
            env.set_lift_target(Some(target.name.clone()));
            let world = env.world().expect("the env was just reset");
            let object_position = Point3::from(world.object_pose(0).translation.vector);
            let choice = TargetChoice::NearestTo(object_position);
            let mut episode = evaluation_episode(
                task,
                obs,
                (&target.name, episode_seed),
                choice,
                &mut rng,
                policy,
            )?;
            result.count(&episode);
            done += 1;
            (episode.done, episode.total) = (done, total);
            on_episode(&episode);
        }
        per_object.push(result);
    }
    task.env_mut().set_lift_target(None);
    Ok(report(per_object))
}

/// Evaluates `policy` on `episodes` drawer scenes, each approaching the static camera's most
/// robust centre. `on_episode` is called after each episode.
pub fn evaluate_drawer(
    task: &mut LocalTask,
    episodes: usize,
    seed: u64,
    policy: &mut dyn LocalPolicy,
    on_episode: &mut dyn FnMut(&EvalEpisode),
) -> Result<EvalReport, EvalError> {
    require(task, TaskKind::Drawer)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut result = ObjectResult::new(vapo_play::teleop::DRAWER_TARGET, episodes);
    for k in 0..episodes {
        let episode_seed = scene_seed(seed, k);
        let obs = task
            .env_mut()
            .reset(episode_seed)
            .map_err(TaskError::from)?;
        let mut episode = evaluation_episode(
            task,
            obs,
            (vapo_play::teleop::DRAWER_TARGET, episode_seed),
            TargetChoice::MostRobust,
            &mut rng,
            policy,
        )?;
        result.count(&episode);
        (episode.done, episode.total) = (k + 1, episodes);
        on_episode(&episode);
    }
    Ok(report(vec![result]))
}

/// Straight down from the hover point until the TCP is `depth` below the target point (a
/// surface point, so the fingers reach around it) or stops moving down.
#[derive(Clone, Debug)]
struct Descent {
    depth: f64,
    last_z: Option<f64>,
}

impl Descent {
    /// Moves of less than this per step count as stopped.
    const STALL: f64 = 0.002;

    fn new(depth: f64) -> Self {
        Self {
            depth,
            last_z: None,
        }
    }

    fn begin_episode(&mut self) {
        self.last_z = None;
    }

    /// Whether this step still goes down.
    fn going_down(&mut self, task: &LocalTask, obs: &LocalObs) -> bool {
        let z = f64::from(obs.state[2]);
        let stalled = self.last_z.is_some_and(|last| last - z < Self::STALL);
        self.last_z = Some(z);
        !stalled
            && task
                .target()
                .is_some_and(|target| z > target.z - self.depth)
    }
}

/// The lift's scripted row: no learning, the affordance alone. Straight down onto the target
/// ([`Descent`]), then close.
#[derive(Clone, Debug)]
pub struct ScriptedGrasp {
    descent: Descent,
}

impl ScriptedGrasp {
    /// `depth`: how far below the target point the descent aims.
    pub fn new(depth: f64) -> Self {
        Self {
            descent: Descent::new(depth),
        }
    }
}

impl Default for ScriptedGrasp {
    fn default() -> Self {
        Self::new(0.015)
    }
}

impl LocalPolicy for ScriptedGrasp {
    fn begin_episode(&mut self) {
        self.descent.begin_episode();
    }

    fn act(&mut self, task: &LocalTask, obs: &LocalObs) -> Result<Action, AgentError> {
        const DOWN: Action = Action::Pickup([0.0, 0.0, -1.0, 0.0, 1.0]);
        const CLOSE: Action = Action::Pickup([0.0, 0.0, 0.0, 0.0, -1.0]);
        Ok(if self.descent.going_down(task, obs) {
            DOWN
        } else {
            CLOSE
        })
    }
}

/// The drawer's scripted row: no learning, the affordance alone. Straight down onto the
/// target ([`Descent`]), close for `close_steps` (the fingers take 9 to shut on the handle),
/// then pull straight back along the robot's -x axis, the way the cabinet faces it, at half
/// the step limit.
#[derive(Clone, Debug)]
pub struct ScriptedPull {
    descent: Descent,
    close_steps: usize,
    closed_for: Option<usize>,
}

impl ScriptedPull {
    /// `depth` as for [`ScriptedGrasp::new`]; `close_steps` closing before the pull begins.
    pub fn new(depth: f64, close_steps: usize) -> Self {
        Self {
            descent: Descent::new(depth),
            close_steps,
            closed_for: None,
        }
    }
}

impl Default for ScriptedPull {
    fn default() -> Self {
        Self::new(0.015, 12)
    }
}

impl LocalPolicy for ScriptedPull {
    fn begin_episode(&mut self) {
        self.descent.begin_episode();
        self.closed_for = None;
    }

    fn act(&mut self, task: &LocalTask, obs: &LocalObs) -> Result<Action, AgentError> {
        const DOWN: Action = Action::Relative([0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0]);
        const CLOSE: Action = Action::Relative([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
        const PULL: Action = Action::Relative([-0.5, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
        // Once the descent has stopped it stays stopped: the pull does not go down again.
        let closed_for = match self.closed_for {
            None if self.descent.going_down(task, obs) => return Ok(DOWN),
            None => 0,
            Some(steps) => steps + 1,
        };
        self.closed_for = Some(closed_for);
        Ok(if closed_for < self.close_steps {
            CLOSE
        } else {
            PULL
        })
    }
}

/// A trained SAC agent acting deterministically.
pub struct SacPolicy<'a>(pub &'a mut Sac);

impl LocalPolicy for SacPolicy<'_> {
    fn act(&mut self, task: &LocalTask, obs: &LocalObs) -> Result<Action, AgentError> {
        let observation = obs.to_observation()?;
        env_action(&self.0.act(&observation, true)?, task.action_mode())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::targets::GroundTruthTargets;
    use crate::task::tests::{local_task, task_of, FAST};
    use crate::task::Method;
    use vapo_sim::objects;

    #[test]
    fn an_evaluation_visits_every_object_and_repeats_exactly() {
        let pool = objects::select("seen").unwrap();
        let run = || {
            let mut task = local_task(Method::Vapo, FAST);
            let mut episodes = Vec::new();
            let report = evaluate(
                &mut task,
                &pool[..2],
                1,
                5,
                &mut ScriptedGrasp::default(),
                &mut |episode| episodes.push(episode.clone()),
            )
            .unwrap();
            (report, episodes)
        };
        let (report, episodes) = run();
        assert_eq!(report.episodes, 2);
        // The records agree with the report, and the scripted grasp ends by closing.
        let ends = |end| episodes.iter().filter(|e| e.end == end).count();
        assert_eq!(ends(EpisodeEnd::Success), report.successes);
        assert_eq!(ends(EpisodeEnd::NoApproach), report.approach_failures);
        for (k, episode) in episodes.iter().enumerate() {
            assert_eq!((episode.done, episode.total), (k + 1, 2));
            assert_eq!(episode.target, pool[k].name);
            assert!(episode.max_opening.is_none());
            if episode.end != EpisodeEnd::NoApproach {
                assert!(matches!(
                    episode.end,
                    EpisodeEnd::Success | EpisodeEnd::Failed
                ));
                assert!(
                    episode.steps > 0 && episode.closed_steps == 1,
                    "{episode:?}"
                );
            }
        }
        let names: Vec<_> = report.per_object.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names, [pool[0].name.as_str(), pool[1].name.as_str()]);
        assert!(report.successes + report.approach_failures <= 2);
        assert_eq!(report.success_rate, report.successes as f64 / 2.0);
        assert_eq!((report, episodes), run());
    }

    #[test]
    fn a_drawer_evaluation_counts_its_episodes_and_repeats_exactly() {
        let run = || {
            let mut task = task_of(
                TaskKind::Drawer,
                Method::LocalSac,
                100,
                Box::new(GroundTruthTargets),
            );
            let lift = evaluate(
                &mut task,
                &objects::select("marker").unwrap(),
                1,
                5,
                &mut ScriptedPull::default(),
                &mut |_| {},
            );
            assert!(matches!(lift, Err(EvalError::WrongTask { .. })));
            let mut episodes = Vec::new();
            let report = evaluate_drawer(
                &mut task,
                2,
                5,
                &mut ScriptedPull::default(),
                &mut |episode| episodes.push(episode.clone()),
            )
            .unwrap();
            (report, episodes)
        };
        let (report, episodes) = run();
        // Each record: the pull held the handle closed and carried the drawer past 15 cm.
        assert_eq!(episodes.len(), 2);
        for (k, episode) in episodes.iter().enumerate() {
            assert_eq!((episode.done, episode.total), (k + 1, 2));
            assert_eq!(episode.end, EpisodeEnd::Success, "{episode:?}");
            assert!(episode.closed_steps >= 12, "{episode:?}");
            assert!(episode.holding_steps > 0, "{episode:?}");
            assert!(episode.max_opening.unwrap() >= 0.15, "{episode:?}");
        }
        assert_ne!(episodes[0].scene_seed, episodes[1].scene_seed);
        assert_eq!(report.episodes, 2);
        assert_eq!(report.per_object.len(), 1);
        assert_eq!(report.per_object[0].name, "drawer");
        // The handle's true centre as the target: the scripted pull opens every drawer.
        assert_eq!((report.successes, report.success_rate), (2, 1.0));
        assert_eq!((report, episodes), run());
    }
}
