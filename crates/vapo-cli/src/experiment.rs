//! `vapo experiment`: the paper's claims end to end (vapo_agent::experiment), with the report.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use serde_json::json;
use vapo_affordance::model::DeviceChoice;
use vapo_agent::experiment::{
    self, Action, Claim, ExperimentConfig, GivenModels, Options, Reruns, Scale, Seeds,
};

use crate::config::ConfigArgs;
use crate::output::{check_outside_data, report, StageBars};

#[derive(Args)]
pub struct ExperimentArgs {
    /// lift-seen, lift-unseen, zero-shot, drawer, or all.
    claim: Claim,
    /// The policy seeds of each method: a count K (seeds 0 to K-1), a range A..B (A to B-1),
    /// A..=B, or a list 3,5,8 (default: the scale's).
    #[arg(long)]
    seeds: Option<Seeds>,
    /// The experiment's folder; a rerun reuses every stage that is up to date there.
    #[arg(long)]
    out: PathBuf,
    /// The preset the configuration starts from: cpu or paper.
    #[arg(long, default_value = "cpu")]
    scale: Scale,
    /// Where the networks run: cpu, cuda, or auto (default: the configuration's, auto).
    #[arg(long)]
    device: Option<DeviceChoice>,
    /// libtorch CPU threads.
    #[arg(long, default_value_t = 1)]
    threads: i32,
    /// Policy runs of a claim that train at once, each on its own core (the results are
    /// those of one at a time).
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// Lets an out-of-date stage (`play`, `lift-seen/vapo-seed0`, or a claim's every stage:
    /// `lift-seen`) be removed and made again though it took more than a minute to make;
    /// without it the experiment says which stages would be rerun and why, and stops.
    #[arg(long, value_name = "STAGE")]
    rerun: Vec<String>,
    /// Lets every out-of-date stage be removed and made again.
    #[arg(long)]
    force: bool,
    /// A trained static affordance model (a `vapo train-affordance` run) for the lift claims,
    /// instead of the experiment's own play, labels and models; needs --gripper-model.
    #[arg(long, requires = "gripper_model")]
    static_model: Option<PathBuf>,
    /// The gripper camera's model that goes with --static-model.
    #[arg(long, requires = "static_model")]
    gripper_model: Option<PathBuf>,
    /// OBJ meshes (`PATH.obj[@SCALE],...`) the zero-shot evaluation adds to the unseen set.
    #[arg(long)]
    objects: Option<String>,
    #[command(flatten)]
    config: ConfigArgs,
    #[arg(long)]
    json: bool,
}

pub fn run(args: ExperimentArgs) -> Result<()> {
    crate::torch::configure(args.threads)?;
    check_outside_data(&args.out.join("summary.json"))?;
    let mut config: ExperimentConfig = args
        .config
        .load_onto(ExperimentConfig::preset(args.scale))?;
    if let Some(seeds) = args.seeds {
        config.seeds = seeds;
    }
    if let Some(device) = args.device {
        config.device = device;
    }
    if let (Some(static_model), Some(gripper_model)) = (&args.static_model, &args.gripper_model) {
        config.lift_models = Some(GivenModels {
            static_model: std::path::absolute(static_model)?,
            gripper_model: std::path::absolute(gripper_model)?,
        });
    }
    if let Some(objects) = &args.objects {
        config.zero_shot.meshes = objects.clone();
    }
    let options = Options {
        claim: args.claim,
        dir: args.out.clone(),
        config,
        command: std::env::args().collect::<Vec<_>>().join(" "),
        jobs: args.jobs,
        reruns: Reruns {
            stages: args.rerun,
            all: args.force,
        },
    };
    let mut bars = StageBars::default();
    let summary = experiment::run(&options, &mut |event| bars.show(event))?;
    bars.finish();
    let stages_run = summary
        .stages
        .iter()
        .filter(|s| !matches!(s.record.last, Action::Reused | Action::Adopted))
        .count();
    report(
        args.json,
        &json!({
            "out": summary.out,
            "report": summary.report,
            "summary": summary.out.join("summary.json"),
            "stages": summary.stages.len(),
            "stages_run": stages_run,
            "rerun": summary.rerun,
        }),
    );
    Ok(())
}
