//! An env checker in the spirit of Gymnasium's `check_env`: run it on any [`EnvConfig`] to
//! catch non-determinism, state leaking across resets, stepping after the end and accepted
//! bad actions (non-finite, out of range, or of another mode).

use crate::control::{Action, ActionMode, ActionSpace};
use crate::env::{Env, EnvConfig, EnvError, Obs, Step};
use crate::math::Iso;
use crate::scene::describe;
use rand::Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[derive(Debug, thiserror::Error)]
pub enum CheckError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error("check failed: {0}")]
    Failed(String),
}

fn fail(msg: impl Into<String>) -> CheckError {
    CheckError::Failed(msg.into())
}

/// Everything an observation holds, as bits, so equality is exact.
fn obs_bits(obs: &Obs) -> Vec<u64> {
    let r = &obs.robot;
    let mut bits: Vec<u64> = r
        .tcp_pos
        .iter()
        .chain(&r.tcp_quat_xyzw)
        .chain(&r.tcp_euler)
        .chain(&r.joints)
        .chain(std::iter::once(&r.gripper_width))
        .map(|v| v.to_bits())
        .collect();
    bits.push(r.gripper_closed as u64);
    for frame in [&obs.images.static_cam, &obs.images.gripper_cam]
        .into_iter()
        .flatten()
    {
        bits.extend(frame.rgb.iter().map(|&v| v as u64));
        bits.extend(frame.depth.iter().map(|v| v.to_bits() as u64));
        bits.extend(frame.seg.iter().map(|&v| v as u64));
    }
    bits
}

/// A seeded random action of `space`, uniform within its bounds, with the gripper open (so a
/// lift episode runs on).
pub fn random_action(space: &ActionSpace, rng: &mut ChaCha8Rng) -> Action {
    let gripper = space.mode.gripper_index();
    let values: Vec<f64> = (0..space.dim())
        .map(|i| {
            if i == gripper {
                1.0
            } else {
                rng.random_range(space.low[i]..space.high[i])
            }
        })
        .collect();
    Action::from_values(space.mode, &values).expect("a sample within the bounds is valid")
}

/// Actions `step` must reject in an env of `space`: non-finite or out-of-range components of
/// its mode, and an action of another mode.
fn bad_actions(space: &ActionSpace) -> Vec<Action> {
    let (nan, inf) = (f64::NAN, f64::INFINITY);
    let mut bad = match space.mode {
        ActionMode::Pickup => vec![
            Action::Pickup([nan, 0.0, 0.0, 0.0, 1.0]),
            Action::Pickup([0.0, 0.0, 2.0, 0.0, 1.0]),
        ],
        ActionMode::Relative => vec![
            Action::Relative([0.0, 0.0, 0.0, inf, 0.0, 0.0, 1.0]),
            Action::Relative([0.0, -1.5, 0.0, 0.0, 0.0, 0.0, 1.0]),
        ],
        ActionMode::Absolute => {
            let mut tcp = Iso::identity();
            tcp.translation.vector.x = nan;
            vec![Action::Absolute {
                tcp,
                close_gripper: false,
            }]
        }
    };
    bad.push(match space.mode {
        ActionMode::Pickup => Action::Relative([0.0; 7]),
        ActionMode::Relative | ActionMode::Absolute => Action::Pickup([0.0; 5]),
    });
    bad
}

/// Runs `steps` seeded random steps from `reset(seed)`; returns the observation bits of
/// every step and whether the episode ended.
fn rollout(env: &mut Env, seed: u64, steps: usize) -> Result<(Vec<Vec<u64>>, bool), CheckError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let mut trace = vec![obs_bits(&env.reset(seed)?)];
    for _ in 0..steps {
        let action = random_action(&env.action_space(), &mut rng);
        let Step {
            obs,
            terminated,
            truncated,
            reward,
            ..
        } = env.step(&action)?;
        if !reward.is_finite() {
            return Err(fail(format!("reward {reward} is not finite")));
        }
        trace.push(obs_bits(&obs));
        if terminated || truncated {
            return Ok((trace, true));
        }
    }
    Ok((trace, false))
}

/// Checks an env configuration; `steps` random steps per rollout.
pub fn check_env(cfg: &EnvConfig, steps: usize) -> Result<(), CheckError> {
    let mut env = Env::new(cfg.clone())?;
    let space = env.action_space();
    if space.dim() != space.low.len() || space.dim() != space.high.len() {
        return Err(fail("the action bounds do not match the action length"));
    }
    if !matches!(
        env.step(&random_action(&space, &mut ChaCha8Rng::seed_from_u64(0))),
        Err(EnvError::NotReset)
    ) {
        return Err(fail("step() before reset() must be an error"));
    }
    // Determinism: the same seed gives a bit-identical trajectory, also in a fresh env.
    let (first, _) = rollout(&mut env, 7, steps)?;
    let (again, _) = rollout(&mut env, 7, steps)?;
    let (fresh, _) = rollout(&mut Env::new(cfg.clone())?, 7, steps)?;
    if first != again || first != fresh {
        return Err(fail("the same seed gave different trajectories"));
    }
    // Independence: a different seed gives a different scene (ground truth, since a scene
    // may look the same to proprioception), and resetting after another episode gives the
    // same first observation and scene as before it.
    let scene_of = |env: &Env| {
        let world = env.world().expect("reset");
        format!("{:?}", describe(world, cfg.scene.kind))
    };
    let (_, _) = rollout(&mut env, 7, 0)?;
    let scene_7 = scene_of(&env);
    rollout(&mut env, 8, steps)?;
    if scene_of(&env) == scene_7 && !env.object_pool().is_empty() {
        return Err(fail("different seeds gave identical scenes"));
    }
    let (reset_again, _) = rollout(&mut env, 7, 0)?;
    if reset_again[0] != first[0] || scene_of(&env) != scene_7 {
        return Err(fail("reset() depends on the previous episode"));
    }
    // Bad actions are rejected, and leave the episode usable.
    env.reset(3)?;
    for bad in bad_actions(&space) {
        let rejected = if bad.mode() == space.mode {
            matches!(env.step(&bad), Err(EnvError::Action(_)))
        } else {
            matches!(env.step(&bad), Err(EnvError::ActionMode { .. }))
        };
        if !rejected {
            return Err(fail(format!("bad action {bad:?} was accepted")));
        }
    }
    if env.steps() != 0 {
        return Err(fail("a rejected action counted as a step"));
    }
    // Stepping after the end is an error.
    let mut short = cfg.clone();
    short.max_steps = 2;
    let mut env = Env::new(short)?;
    let (_, ended) = rollout(&mut env, 1, 10)?;
    if !ended {
        return Err(fail("the episode did not end at max_steps"));
    }
    if !matches!(
        env.step(&random_action(&space, &mut ChaCha8Rng::seed_from_u64(1))),
        Err(EnvError::EpisodeOver)
    ) {
        return Err(fail("step() after the episode ended must be an error"));
    }
    Ok(())
}
