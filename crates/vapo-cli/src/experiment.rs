//! `vapo experiment`: the paper's claims end to end (vapo_agent::experiment), with the report.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use serde::Serialize;
use serde_json::{json, Value};
use vapo_affordance::model::DeviceChoice;
use vapo_agent::experiment::{
    self, method_name, Action, Claim, ExperimentConfig, GivenModels, Options, Plan, Reruns, Scale,
    Seeds,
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
    /// Makes the stages before the policy runs (play, labels, models), then prints the policy
    /// runs and final evaluations that are not up to date as `vapo train-policy` and `vapo
    /// eval` commands instead of running them (`python -m vapo.experiment` runs them as Ray
    /// tasks); the same `vapo experiment` without --plan then adopts what they made and
    /// writes the report.
    #[arg(long)]
    plan: bool,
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
    if args.plan {
        let plan = experiment::plan(&options, &mut |event| bars.show(event))?;
        bars.finish();
        return print_plan(&plan, args.threads, args.json);
    }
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

/// The plan's runs and evaluations, each with the `vapo` arguments that make it (`train` starts
/// a run, `resume` continues one whose directory holds a run.json); without `json`, the
/// commands one a line.
fn print_plan(plan: &Plan, threads: i32, json: bool) -> Result<()> {
    let text = |path: &Path| path.display().to_string();
    let threads = threads.to_string();
    let runs: Vec<Value> = plan
        .runs
        .iter()
        .map(|run| {
            let config = &run.config;
            let steps = run.steps.to_string();
            let until = ["--steps", &steps, "--threads", &threads, "--json"];
            let (dir, config_file) = (text(&run.dir), text(&run.config_file));
            let (seed, static_model) = (config.seed.to_string(), text(&run.models.static_model));
            let (task, device) = (word(&config.env.task), word(&config.sac.device));
            let mut train = vec!["train-policy", "--out", &dir, "--config", &config_file];
            train.extend(["--task", &task, "--agent", method_name(config.method)]);
            train.extend(["--seed", &seed, "--device", &device]);
            if let Some(objects) = &config.objects {
                train.extend(["--objects", objects]);
            }
            train.extend(["--static-model", &static_model]);
            let gripper_model = run.models.gripper_model.as_deref().map(text);
            if let Some(gripper_model) = &gripper_model {
                train.extend(["--gripper-model", gripper_model]);
            }
            train.extend(until);
            let mut resume = vec!["train-policy", "--resume", &dir];
            resume.extend(until);
            json!({ "stage": run.stage, "dir": run.dir, "train": train, "resume": resume })
        })
        .collect();
    let evaluations: Vec<Value> = plan
        .evaluations
        .iter()
        .map(|evaluation| {
            let (run, file) = (text(&evaluation.run), text(&evaluation.file));
            let (episodes, seed) = (evaluation.episodes.to_string(), evaluation.seed.to_string());
            let mut command = vec!["eval", "--run", &run];
            match &evaluation.selection {
                Some(objects) => {
                    command.extend(["--objects", objects, "--episodes-per-object", &episodes])
                }
                None => command.extend(["--episodes", &episodes]),
            }
            command.extend([
                "--seed",
                &seed,
                "--threads",
                &threads,
                "--record",
                &file,
                "--json",
            ]);
            json!({
                "stage": evaluation.stage,
                "file": evaluation.file,
                "after": evaluation.after,
                "command": command,
            })
        })
        .collect();
    if json {
        println!(
            "{}",
            json!({ "out": plan.out, "runs": runs, "evaluations": evaluations })
        );
        return Ok(());
    }
    let commands = runs
        .iter()
        .map(|run| &run["train"])
        .chain(evaluations.iter().map(|e| &e["command"]));
    for command in commands {
        let words: Vec<&str> = std::iter::once("vapo")
            .chain(
                command
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter_map(Value::as_str),
            )
            .collect();
        println!(
            "{}",
            shlex::try_join(words).context("quoting a planned command")?
        );
    }
    Ok(())
}

/// A setting as its command-line word (`lift`, `cpu`): its serde name.
fn word<T: Serialize>(value: &T) -> String {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .expect("a unit enum serialises to its name")
}
