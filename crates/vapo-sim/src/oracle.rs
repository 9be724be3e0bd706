//! Scripted oracles that read ground truth (object poses, grasp regions, the drawer handle).
//! They check the physics and serve as upper baselines; no learner uses them. They command
//! absolute TCP poses, so their env's action mode must be [`ActionMode::Absolute`].

use crate::control::{tcp_yaw, top_down, Action, ActionMode};
use crate::env::{Env, EnvConfig, EnvError, Step, TaskKind};
use crate::math::{Iso, Translation3, Vector3};
use crate::objects::{self, ObjectSpec};
use crate::robot::geometry::{GRASP_DEPTH, LOWEST_FINGERTIP};
use crate::scene::SceneKind;
use crate::world::World;
use rand::seq::SliceRandom;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::BTreeMap;
use std::f64::consts::PI;

/// Height above the grasp point from which the oracle descends.
const APPROACH_HEIGHT: f64 = 0.12;
/// Position tolerance for reaching a waypoint.
const WAYPOINT_TOLERANCE: f64 = 0.004;
/// Control steps allowed per waypoint.
const WAYPOINT_STEPS: usize = 60;

/// Outcome of one oracle episode.
#[derive(Clone, Debug, PartialEq)]
pub struct OracleOutcome {
    pub success: bool,
    pub steps: usize,
    /// Ground truth: what the lift raised, if anything.
    pub lifted_object: Option<String>,
}

/// The top-down yaw equivalent to `yaw` (the gripper is symmetric under a half turn) that
/// is closest to `reference`, which keeps joint 7 away from its limits.
pub fn closest_symmetric_yaw(yaw: f64, reference: f64) -> f64 {
    let mut best = yaw;
    for k in -3..=3 {
        let candidate = yaw + k as f64 * PI;
        if (candidate - reference).abs() < (best - reference).abs() {
            best = candidate;
        }
    }
    best
}

/// Moves the TCP to `target` with absolute commands; returns the last step.
fn go_to(env: &mut Env, target: &Iso, close: bool) -> Result<Option<Step>, EnvError> {
    let mut last = None;
    for _ in 0..WAYPOINT_STEPS {
        let step = env.step(&Action::Absolute {
            tcp: *target,
            close_gripper: close,
        })?;
        let done = step.terminated || step.truncated;
        let tcp = step.obs.robot.tcp_pose();
        let reached = (tcp.translation.vector - target.translation.vector).norm()
            < WAYPOINT_TOLERANCE
            && tcp.rotation.angle_to(&target.rotation) < 0.01;
        // A blocked step is retried: the pads stop at first contact, and once touching they
        // may slide on; an unreachable target will not become reachable.
        let unreachable = step.info.motion.unreachable;
        last = Some(step);
        if done || reached || unreachable {
            break;
        }
    }
    Ok(last)
}

fn pose(p: Vector3<f64>, yaw: f64) -> Iso {
    Iso::from_parts(Translation3::from(p), top_down(yaw))
}

/// Tries to lift `target` (placed with `others` in a fresh scene from `seed`) by its first
/// grasp region with a top-down grasp. The env's task must be `lift`; an object without a
/// grasp region is an error.
pub fn lift(
    env: &mut Env,
    seed: u64,
    target: &ObjectSpec,
    others: &[ObjectSpec],
) -> Result<OracleOutcome, EnvError> {
    if let Some(reason) = target.ungraspable_reason() {
        return Err(EnvError::Config(format!(
            "the oracle cannot lift {:?}: {reason}",
            target.name
        )));
    }
    let mut objects = vec![target.clone()];
    objects.extend_from_slice(others);
    let obs = env.reset_with_objects(seed, Some(&objects))?;
    env.set_lift_target(Some(target.name.clone()));
    let world = env.world().expect("reset");
    let (grasp_point, yaw) = target.grasp_pose_topdown(0, &world.object_pose(0));
    let yaw = closest_symmetric_yaw(yaw, tcp_yaw(&obs.robot.tcp_pose().rotation));
    let grasp = Vector3::new(
        grasp_point.x,
        grasp_point.y,
        (grasp_point.z - GRASP_DEPTH).max(LOWEST_FINGERTIP),
    );
    let above = grasp + Vector3::new(0.0, 0.0, APPROACH_HEIGHT);
    go_to(env, &pose(above, yaw), false)?;
    go_to(env, &pose(grasp, yaw), false)?;
    let tcp = env.world().expect("reset").tcp_pose();
    let step = env.step(&Action::Absolute {
        tcp,
        close_gripper: true,
    })?;
    Ok(OracleOutcome {
        success: step.info.success,
        steps: env.steps(),
        lifted_object: step.info.lifted_object,
    })
}

/// The objects of one lift scene: `target` first, then up to `n_objects - 1` others of `pool`
/// (every object but the target), shuffled by `seed`. The oracle protocol and the policy
/// evaluation draw their scenes with it.
pub fn scene_for_target(
    pool: &[ObjectSpec],
    target: &ObjectSpec,
    n_objects: usize,
    seed: u64,
) -> Vec<ObjectSpec> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut others: Vec<ObjectSpec> = pool
        .iter()
        .filter(|o| o.name != target.name)
        .cloned()
        .collect();
    others.shuffle(&mut rng);
    others.truncate(n_objects.saturating_sub(1));
    let mut objects = vec![target.clone()];
    objects.extend(others);
    objects
}

/// The figures of [`lift_every_object`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LiftReport {
    /// Objects attempted.
    pub objects: usize,
    pub successes: usize,
    /// Per attempted object, whether the lift held it.
    pub per_object: BTreeMap<String, bool>,
    /// Objects of the selection not attempted, with the reason: meshes without a grasp region
    /// (they still appear in the other objects' scenes).
    pub skipped: BTreeMap<String, String>,
}

/// The oracle protocol behind the README's lift figure: every object of `selection` that has a
/// grasp region is lifted once, object `i` (its index in the selection) in a tabletop scene
/// seeded `seed * 1_000_003 + i` together with `scene.n_objects - 1` other objects of the
/// selection drawn from that seed ([`scene_for_target`]). `cfg` gives everything else
/// (physics, control, lift); its task, scene kind, objects and action mode are set here.
/// `progress` is called after every object with (done, total).
pub fn lift_every_object(
    cfg: &EnvConfig,
    selection: &str,
    seed: u64,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<LiftReport, EnvError> {
    let cfg = oracle_config(cfg, TaskKind::Lift, SceneKind::Tabletop, selection);
    let pool = objects::select(selection)?;
    let mut env = Env::new(cfg.clone())?;
    let skipped: BTreeMap<String, String> = pool
        .iter()
        .filter_map(|o| o.ungraspable_reason().map(|r| (o.name.clone(), r)))
        .collect();
    let mut report = LiftReport {
        objects: pool.len() - skipped.len(),
        successes: 0,
        per_object: BTreeMap::new(),
        skipped,
    };
    for (i, target) in pool.iter().enumerate() {
        if report.skipped.contains_key(&target.name) {
            progress(i + 1, pool.len());
            continue;
        }
        let seed = seed.wrapping_mul(1_000_003).wrapping_add(i as u64);
        let scene = scene_for_target(&pool, target, cfg.scene.n_objects, seed);
        let outcome = lift(&mut env, seed, target, &scene[1..])?;
        report.successes += usize::from(outcome.success);
        report
            .per_object
            .insert(target.name.clone(), outcome.success);
        progress(i + 1, pool.len());
    }
    Ok(report)
}

/// `cfg` on `task` in `kind` scenes of the objects of `selection`, commanded by absolute poses.
fn oracle_config(cfg: &EnvConfig, task: TaskKind, kind: SceneKind, selection: &str) -> EnvConfig {
    let mut cfg = cfg.clone();
    cfg.task = task;
    cfg.action_mode = Some(ActionMode::Absolute);
    cfg.scene.kind = kind;
    cfg.scene.objects = selection.to_string();
    cfg
}

/// The figures of [`open_every_drawer`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DrawerReport {
    pub episodes: usize,
    pub successes: usize,
}

/// The drawer oracle protocol: [`open_drawer`] in `episodes` drawer scenes with objects of
/// `selection` beside the cabinet, episode `e` seeded `seed + e`. `cfg` gives everything
/// else; its task, scene kind, objects and action mode are set here. `progress` is called
/// after every episode with (done, total).
pub fn open_every_drawer(
    cfg: &EnvConfig,
    selection: &str,
    episodes: usize,
    seed: u64,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<DrawerReport, EnvError> {
    let cfg = oracle_config(cfg, TaskKind::Drawer, SceneKind::Drawer, selection);
    let mut env = Env::new(cfg)?;
    let mut report = DrawerReport {
        episodes,
        successes: 0,
    };
    for e in 0..episodes {
        let outcome = open_drawer(&mut env, seed.wrapping_add(e as u64))?;
        report.successes += usize::from(outcome.success);
        progress(e + 1, episodes);
    }
    Ok(report)
}

/// Where the drawer oracle closes on the handle: the grasp point (1 cm below the handle's
/// centre), the top-down yaw that closes the fingers across the pull axis (the one nearest
/// `tcp_yaw`), and the pull direction (the drawer's opening direction, world frame).
pub fn drawer_grasp(world: &World, tcp_yaw: f64) -> Option<(Vector3<f64>, f64, Vector3<f64>)> {
    let drawer_pose = world.drawer_pose()?;
    let handle = drawer_pose * world.drawer()?.handle_centre;
    let pull_dir = drawer_pose.rotation * -Vector3::x();
    // Fingers close along the handle's cross-section: TCP y perpendicular to the pull axis.
    let yaw = closest_symmetric_yaw(pull_dir.y.atan2(pull_dir.x), tcp_yaw);
    Some((handle.coords - Vector3::new(0.0, 0.0, 0.01), yaw, pull_dir))
}

/// Opens the drawer by its handle: top-down pinch across the vertical bar, then pull.
/// The env's scene must be `drawer` and its task `drawer`.
pub fn open_drawer(env: &mut Env, seed: u64) -> Result<OracleOutcome, EnvError> {
    let obs = env.reset(seed)?;
    let world = env.world().expect("reset");
    let (grasp, yaw, pull_dir) = drawer_grasp(world, tcp_yaw(&obs.robot.tcp_pose().rotation))
        .ok_or_else(|| EnvError::Config("scene has no drawer".into()))?;
    go_to(
        env,
        &pose(grasp + Vector3::new(0.0, 0.0, APPROACH_HEIGHT), yaw),
        false,
    )?;
    go_to(env, &pose(grasp, yaw), false)?;
    let mut last = go_to(env, &pose(grasp, yaw), true)?;
    for _ in 0..8 {
        let tcp = env.world().expect("reset").tcp_pose();
        last = Some(env.step(&Action::Absolute {
            tcp,
            close_gripper: true,
        })?);
    }
    // The pull: one relative step's length (`max_rel_pos`) along the pull direction per
    // control step, the orientation held.
    let pull = Vector3::new(pull_dir.x, pull_dir.y, 0.0) * env.config().control.max_rel_pos;
    while let Some(step) = &last {
        if step.terminated || step.truncated {
            break;
        }
        let mut tcp = env.world().expect("reset").tcp_pose();
        tcp.translation.vector += pull;
        last = Some(env.step(&Action::Absolute {
            tcp,
            close_gripper: true,
        })?);
    }
    let step = last.expect("at least one step");
    Ok(OracleOutcome {
        success: step.info.success,
        steps: env.steps(),
        lifted_object: None,
    })
}
