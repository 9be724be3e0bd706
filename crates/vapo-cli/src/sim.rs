//! `vapo sim`: forward kinematics and the scripted ground-truth oracles.

use crate::config;
use crate::output::{progress, report};
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use serde_json::json;
use vapo_io::io::Sha256;
use vapo_sim::control::Action;
use vapo_sim::env::{Env, EnvConfig, TaskKind};
use vapo_sim::math::quat_xyzw;
use vapo_sim::observation;
use vapo_sim::oracle;
use vapo_sim::robot::kinematics;

#[derive(Args)]
pub struct SimArgs {
    #[command(subcommand)]
    command: SimCommand,
}

#[derive(Subcommand)]
enum SimCommand {
    /// Forward kinematics of the Panda (robot base frame).
    Fk {
        /// Seven joint angles in radians, comma separated.
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        joints: Vec<f64>,
        #[arg(long)]
        json: bool,
    },
    /// A ground-truth oracle: lift every selected object once, or open the drawer.
    Oracle(OracleArgs),
    /// Steps an env through recorded actions from one seed and hashes what it observed (the
    /// Python binding's observations hash the same; `vapo.rollout_digest`).
    Rollout(RolloutArgs),
}

#[derive(Args)]
pub struct RolloutArgs {
    /// The episode's seed (as `reset(seed=...)` in Python).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Actions, a float64 or float32 .npy of shape (steps, action_dim), applied until the
    /// episode ends.
    #[arg(long)]
    actions: std::path::PathBuf,
    #[command(flatten)]
    config: config::ConfigArgs,
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct OracleArgs {
    /// lift (one attempt per object) or drawer.
    #[arg(long, default_value = "lift")]
    task: TaskKind,
    /// Object selection: seen, unseen, all, names, or OBJ paths
    /// (PATH.obj[@SCALE][@grasp=X:Y:Z], docs/objects.md).
    #[arg(long, default_value = "all")]
    objects: String,
    /// Drawer episodes.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    config: config::ConfigArgs,
    #[arg(long)]
    json: bool,
}

pub fn run(args: SimArgs) -> Result<()> {
    match args.command {
        SimCommand::Fk { joints, json } => fk(&joints, json),
        SimCommand::Oracle(args) => run_oracle(args),
        SimCommand::Rollout(args) => rollout(args),
    }
}

fn fk(joints: &[f64], json: bool) -> Result<()> {
    let q: [f64; 7] = joints
        .try_into()
        .map_err(|_| anyhow::anyhow!("--joints needs 7 values, got {}", joints.len()))?;
    if q.iter().any(|v| !v.is_finite()) {
        bail!("--joints must be finite numbers");
    }
    let kin = kinematics::forward(&q);
    let t = |iso: &vapo_sim::math::Iso| {
        let v = iso.translation.vector;
        [v.x, v.y, v.z]
    };
    report(
        json,
        &json!({
            "flange_pos": t(&kin.flange),
            "flange_quat_xyzw": quat_xyzw(&kin.flange.rotation),
            "tcp_pos": t(&kin.tcp),
            "tcp_quat_xyzw": quat_xyzw(&kin.tcp.rotation),
            "within_limits": kinematics::within_limits(&q),
        }),
    );
    Ok(())
}

/// A (steps, action_dim) array of float64, or of float32 (numpy's other common float), as f64.
fn read_actions(path: &std::path::Path) -> Result<ndarray::Array2<f64>> {
    let expected = || {
        format!(
            "reading actions {}: expected a 2-D float64 or float32 .npy of shape (steps, \
             action_dim)",
            path.display()
        )
    };
    match ndarray_npy::read_npy::<_, ndarray::Array2<f64>>(path) {
        Ok(actions) => Ok(actions),
        Err(ndarray_npy::ReadNpyError::WrongDescriptor(_)) => {
            let actions: ndarray::Array2<f32> =
                ndarray_npy::read_npy(path).with_context(expected)?;
            Ok(actions.mapv(f64::from))
        }
        Err(e) => Err(anyhow::Error::new(e).context(expected())),
    }
}

/// `obs_sha256`: SHA-256 over the observations of the reset and of every step, each as its
/// arrays in name order (`vapo_sim::observation::obs_arrays`), little-endian bytes.
fn rollout(args: RolloutArgs) -> Result<()> {
    let cfg: EnvConfig = args.config.load()?;
    let actions = read_actions(&args.actions)?;
    let mut env = Env::new(cfg)?;
    let mode = env.config().action_mode();
    let mut hasher = Sha256::default();
    let mut hash = |obs: &vapo_sim::env::Obs| {
        let state = observation::robot_state_vector(&obs.robot);
        for array in observation::obs_arrays(obs, &state) {
            hasher.update(&array.le_bytes());
        }
    };
    hash(&env.reset(args.seed)?);
    let (mut rewards, mut terminated, mut truncated) = (Vec::new(), false, false);
    // A row is not contiguous in an array saved in Fortran order (numpy's `np.save(a.T)`).
    for (t, row) in actions.outer_iter().enumerate() {
        let action = Action::from_values(mode, &row.to_vec())
            .with_context(|| format!("{}: action {t}", args.actions.display()))?;
        let step = env.step(&action)?;
        hash(&step.obs);
        rewards.push(step.reward);
        (terminated, truncated) = (step.terminated, step.truncated);
        if terminated || truncated {
            break;
        }
    }
    let digest = hasher.finish();
    report(
        args.json,
        &json!({
            "steps": rewards.len(),
            "obs_sha256": digest,
            "rewards": rewards,
            "terminated": terminated,
            "truncated": truncated,
        }),
    );
    Ok(())
}

fn run_oracle(args: OracleArgs) -> Result<()> {
    let mut cfg: EnvConfig = args.config.load()?;
    cfg.task = args.task;
    match args.task {
        TaskKind::Lift => lift_every_object(cfg, &args),
        TaskKind::Drawer => open_drawer(cfg, &args),
        TaskKind::Play => bail!("the oracle runs the lift or drawer task"),
    }
}

fn lift_every_object(cfg: EnvConfig, args: &OracleArgs) -> Result<()> {
    let bar = progress(0, "oracle lift");
    let lifted = oracle::lift_every_object(&cfg, &args.objects, args.seed, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    report(args.json, &serde_json::to_value(&lifted)?);
    Ok(())
}

fn open_drawer(cfg: EnvConfig, args: &OracleArgs) -> Result<()> {
    let bar = progress(args.episodes as u64, "oracle drawer");
    let opened = oracle::open_every_drawer(
        &cfg,
        &args.objects,
        args.episodes,
        args.seed,
        &mut |done, _| bar.set_position(done as u64),
    )?;
    bar.finish_and_clear();
    report(args.json, &serde_json::to_value(&opened)?);
    Ok(())
}
