//! `vapo tidy-up`: the paper's tidy-up experiment in simulation, with a trained policy run or
//! an exported policy.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use serde_json::json;
use vapo_affordance::model::DeviceChoice;
use vapo_agent::tidy::{TidyConfig, TidyUp};

use crate::config::ConfigArgs;
use crate::output::{check_outside_data, progress, report};
use crate::policy::open_trained;

#[derive(Args, Debug)]
pub struct TidyUpArgs {
    /// A run of `vapo train-policy` (VAPO or local-SAC).
    #[arg(long, required_unless_present = "policy")]
    run: Option<PathBuf>,
    /// A policy exported by `vapo export-policy`, on the affordance models it was trained with
    /// (--static-model, --gripper-model).
    #[arg(long, conflicts_with = "run", requires = "static_model")]
    policy: Option<PathBuf>,
    /// Exported policy: the static-camera affordance run.
    #[arg(long, requires = "policy")]
    static_model: Option<PathBuf>,
    /// Exported policy: the gripper-camera affordance run (VAPO).
    #[arg(long, requires = "policy")]
    gripper_model: Option<PathBuf>,
    /// Exported policy: where the networks run (cpu, cuda, or auto).
    #[arg(long, default_value = "auto", requires = "policy")]
    device: DeviceChoice,
    /// The objects the tables are drawn from: seen, unseen, or a comma list of names.
    #[arg(long, default_value = "seen")]
    objects: String,
    /// Tables to clear, each a fresh scene.
    #[arg(
        long,
        default_value_t = 5,
        value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..)
    )]
    scenes: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// A GIF per scene in this folder: the static camera (the current target marked) and the
    /// gripper camera side by side.
    #[arg(long)]
    video: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    threads: i32,
    #[arg(long)]
    json: bool,
    /// The protocol's settings (objects_per_scene, bin, the caps, the carry).
    #[command(flatten)]
    config: ConfigArgs,
}

pub fn run(args: TidyUpArgs) -> Result<()> {
    crate::torch::configure(args.threads)?;
    let config: TidyConfig = args.config.load()?;
    vapo_sim::objects::select(&args.objects)?;
    if let Some(dir) = &args.video {
        check_outside_data(&dir.join("scene_00.gif"))?;
    }
    let bar = progress(args.scenes as u64, "tidy-up");
    let started = std::time::Instant::now();
    let mut advance = |p: &vapo_agent::tidy::TidyProgress| {
        bar.set_position(p.scene as u64);
        bar.set_message(format!("attempt {}, {} steps", p.attempts, p.policy_steps));
    };
    let mut trained = open_trained(
        args.run.as_deref(),
        args.policy.as_deref(),
        &args.static_model,
        &args.gripper_model,
        args.device,
    )?;
    let tidy = trained.tidy_up(
        &TidyUp {
            objects: &args.objects,
            scenes: args.scenes,
            seed: args.seed,
            config: &config,
            video_dir: args.video.as_deref(),
        },
        &mut advance,
    )?;
    bar.finish_and_clear();
    let mut value = serde_json::to_value(&tidy)?;
    value["policy_run_steps"] = json!(trained.steps());
    value["wall_s"] = json!(started.elapsed().as_secs_f64());
    report(args.json, &value);
    Ok(())
}
