//! `vapo train-policy`, `vapo eval`, `vapo export-policy` and `vapo compare`: the VAPO policy
//! and the local-SAC baseline, on the lift and the drawer task.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use serde_json::json;
use vapo_affordance::model::DeviceChoice;
use vapo_agent::compare::compare_runs;
use vapo_agent::eval::EvalReport;
use vapo_agent::experiment::EvalFile;
use vapo_agent::exported::ExportedPolicy;
use vapo_agent::policy_run::{evaluate_scripted, EvalScenes, Models, PolicyConfig, PolicyRun};
use vapo_agent::task::Method;
use vapo_agent::tidy::{TidyProgress, TidyReport, TidyUp};
use vapo_sim::env::TaskKind;

use crate::config::ConfigArgs;
use crate::output::{check_outside_data, output_extension, progress, report};

#[derive(Args, Debug)]
pub struct TrainPolicyArgs {
    /// vapo or local-sac.
    #[arg(long, default_value = "vapo", conflicts_with = "resume")]
    agent: Method,
    /// lift or drawer (the drawer scene, the 7-D relative action); unset: the
    /// configuration's `env.task`, lift by default.
    #[arg(long, conflicts_with = "resume")]
    task: Option<TaskKind>,
    /// The lift task's objects, of the training scenes and the periodic evaluation (default
    /// seen). Refused with the drawer task, whose target is the handle.
    #[arg(long, conflicts_with = "resume")]
    objects: Option<String>,
    /// The static-camera affordance run (`vapo train-affordance --camera static`).
    #[arg(long, required_unless_present = "resume", conflicts_with = "resume")]
    static_model: Option<PathBuf>,
    /// The gripper-camera affordance run (VAPO only).
    #[arg(long, conflicts_with = "resume")]
    gripper_model: Option<PathBuf>,
    /// Train until the first episode end at or after this many env steps in total.
    #[arg(long)]
    steps: u64,
    #[arg(long, default_value_t = 0, conflicts_with = "resume")]
    seed: u64,
    /// A new run directory.
    #[arg(long, conflicts_with = "resume", required_unless_present = "resume")]
    out: Option<PathBuf>,
    /// Continue the run in this directory from its last checkpoint.
    #[arg(long)]
    resume: Option<PathBuf>,
    /// Where the networks run: cpu, cuda, or auto (a resumed run keeps its own).
    #[arg(long, default_value = "auto", conflicts_with = "resume")]
    device: DeviceChoice,
    /// libtorch CPU threads.
    #[arg(long, default_value_t = 1)]
    threads: i32,
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    config: ConfigArgs,
}

pub fn train(args: TrainPolicyArgs) -> Result<()> {
    crate::torch::configure(args.threads)?;
    let mut run = match (&args.out, &args.resume) {
        (Some(dir), None) => {
            let mut config = args.config.load_onto(task_preset(args.task))?;
            config.method = args.agent;
            config.seed = args.seed;
            if let Some(objects) = &args.objects {
                if config.env.task == TaskKind::Drawer {
                    bail!(
                        "--objects {objects}: the drawer task's target is the handle, so no \
                         object selection applies (the objects beside the cabinet are \
                         env.scene.objects: --set env.scene.objects=...)"
                    );
                }
                config.objects = Some(objects.clone());
            }
            config.sac.device = args.device;
            let models = models(
                &args.static_model,
                &args.gripper_model,
                "--static-model is required for a new run",
            )?;
            PolicyRun::create(dir, config, models)?
        }
        (None, Some(dir)) => {
            if args.config.is_set() {
                bail!(
                    "--resume continues a run with its own configuration: drop --config and --set"
                );
            }
            let run = PolicyRun::open(dir)?;
            if run.steps() == 0 {
                eprintln!(
                    "warning: {} has no checkpoint yet: training starts at step 0",
                    dir.display()
                );
            }
            run
        }
        _ => bail!("give either --out for a new run or --resume RUN"),
    };
    let bar = progress(args.steps, "train-policy");
    bar.set_position(run.steps().min(args.steps));
    let started = std::time::Instant::now();
    let summary = run.train(args.steps, &mut |p| {
        bar.set_position(p.step.min(args.steps));
        let eval = p
            .last_eval
            .as_ref()
            .map_or(String::new(), |e| format!(", eval {:.2}", e.success_rate));
        bar.set_message(format!("success {:.2}{eval}", p.train_success_rate));
    })?;
    bar.finish_and_clear();
    let mut value = serde_json::to_value(&summary)?;
    value["wall_s"] = json!(started.elapsed().as_secs_f64());
    report(args.json, &value);
    Ok(())
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// A run of `vapo train-policy`, at its last checkpoint (a run with no trained steps yet is
    /// refused).
    #[arg(long, required_unless_present_any = ["scripted", "policy"])]
    run: Option<PathBuf>,
    /// A policy exported by `vapo export-policy` (such as the lift policy `vapo demo` writes
    /// to DIR/pretrained/lift_policy), on the affordance models it was trained with, given by
    /// --static-model and --gripper-model.
    #[arg(long, conflicts_with = "run", requires = "static_model")]
    policy: Option<PathBuf>,
    /// The scripted row instead of a trained policy: the approach, then straight down onto the
    /// target and close (the lift), or close and pull straight back (the drawer); no learning,
    /// the affordance models alone.
    #[arg(long, conflicts_with_all = ["run", "policy"], requires = "static_model")]
    scripted: bool,
    /// Scripted row: lift or drawer (the drawer scene, the 7-D relative action); unset: the
    /// configuration's `env.task`, lift by default. A run or an exported policy is evaluated
    /// on its own task.
    #[arg(long, requires = "scripted")]
    task: Option<TaskKind>,
    /// Scripted row or exported policy: the static-camera affordance run (a run uses its own).
    #[arg(long, conflicts_with = "run")]
    static_model: Option<PathBuf>,
    /// Scripted row or exported policy: the gripper-camera affordance run; the scripted row
    /// with it refines the target as VAPO does, without it uses the static camera's target
    /// alone.
    #[arg(long, conflicts_with = "run")]
    gripper_model: Option<PathBuf>,
    /// Lift: the objects, each the target in turn (default seen).
    #[arg(long)]
    objects: Option<String>,
    /// Lift: episodes per object (default 3; at least 1, since none would report a success
    /// rate of nothing).
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    episodes_per_object: Option<usize>,
    /// Drawer: episodes, each in a drawer scene of its own (default 100, the paper's count).
    #[arg(
        long,
        conflicts_with_all = ["objects", "episodes_per_object"],
        value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..)
    )]
    episodes: Option<usize>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Run: also writes the report with the settings it ran with to this JSON file, the
    /// record `vapo experiment` keeps of a final evaluation (`DIR/CLAIM/eval/RUN.json`).
    #[arg(long, requires = "run")]
    record: Option<PathBuf>,
    /// Scripted row or exported policy: where the networks run (cpu, cuda, or auto).
    #[arg(long, default_value = "auto", conflicts_with = "run")]
    device: DeviceChoice,
    #[arg(long, default_value_t = 1)]
    threads: i32,
    #[arg(long)]
    json: bool,
    /// Scripted row: the env and task settings (a run's own are used otherwise).
    #[command(flatten)]
    config: ConfigArgs,
}

/// The affordance models given on the command line; `missing` says why a static model is
/// needed.
fn models(
    static_model: &Option<PathBuf>,
    gripper_model: &Option<PathBuf>,
    missing: &'static str,
) -> Result<Models> {
    Ok(Models {
        static_model: static_model.clone().context(missing)?,
        gripper_model: gripper_model.clone(),
    })
}

/// Opens a run to use its policy. A run opens at step 0 without a checkpoint; using it would
/// score the untrained policy's random initial weights as if they were the run's.
pub fn open_trained(dir: &Path) -> Result<PolicyRun> {
    let run = PolicyRun::open_to_read(dir)?;
    if run.steps() == 0 {
        bail!(
            "{}: no checkpoint of a trained policy yet (0 env steps trained): train it with \
             `vapo train-policy --resume {} --steps N` (`vapo eval --scripted` scores the \
             approach without a policy)",
            dir.display(),
            dir.display()
        );
    }
    Ok(run)
}

/// A trained policy as `vapo eval` and `vapo tidy-up` take it: a run at its last checkpoint
/// (`--run`), or an exported policy on the affordance models it was trained with (`--policy`,
/// `--static-model`, `--gripper-model`).
pub enum Trained {
    Run(Box<PolicyRun>),
    Exported(Box<ExportedPolicy>),
}

impl Trained {
    /// The run `run`, else the exported policy `policy` on the models given, its networks on
    /// `device` (a run uses its own models and device).
    pub fn open(
        run: Option<&Path>,
        policy: Option<&Path>,
        static_model: &Option<PathBuf>,
        gripper_model: &Option<PathBuf>,
        device: DeviceChoice,
    ) -> Result<Self> {
        match (run, policy) {
            (Some(dir), _) => Ok(Self::Run(Box::new(open_trained(dir)?))),
            (None, Some(dir)) => {
                let models = models(static_model, gripper_model, "--policy needs --static-model")?;
                Ok(Self::Exported(Box::new(ExportedPolicy::open(
                    dir, &models, device,
                )?)))
            }
            (None, None) => bail!("give --run RUN or --policy DIR"),
        }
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

    /// The deterministic policy on its own task: every object of `objects`
    /// `episodes_per_object` times (the lift), or `episodes` drawer scenes.
    pub fn evaluate(
        &mut self,
        objects: &str,
        episodes_per_object: usize,
        episodes: usize,
        seed: u64,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<EvalReport> {
        let task = self.config().env.task;
        let scenes = EvalScenes::of_task(task, objects, episodes_per_object, episodes);
        Ok(match self {
            Self::Run(run) => run.evaluate(scenes, seed, progress)?,
            Self::Exported(policy) => policy.evaluate(scenes, seed, progress)?,
        })
    }

    /// The tidy-up protocol with it.
    pub fn tidy_up(
        &mut self,
        tidy: &TidyUp,
        progress: &mut dyn FnMut(&TidyProgress),
    ) -> Result<TidyReport> {
        let config = self.config().clone();
        let models = match self {
            Self::Run(run) => run.models().clone(),
            Self::Exported(policy) => policy.models().clone(),
        };
        let mut policy = match self {
            Self::Run(run) => run.policy(),
            Self::Exported(policy) => policy.policy(),
        };
        Ok(tidy.run(&config, &models, &mut policy, progress)?)
    }
}

/// The preset on `--task` (unset: the lift), before the config file and `--set`.
fn task_preset(task: Option<TaskKind>) -> PolicyConfig {
    PolicyConfig::default().on_task(task.unwrap_or(TaskKind::Lift))
}

pub fn eval(args: EvalArgs) -> Result<()> {
    crate::torch::configure(args.threads)?;
    let objects = args.objects.as_deref().unwrap_or("seen");
    let episodes_per_object = args.episodes_per_object.unwrap_or(3);
    let episodes = args.episodes.unwrap_or(100);
    // What is evaluated, as the errors name it, and its task's arguments checked.
    let check = |what: &str, task: TaskKind| -> Result<u64> {
        if task == TaskKind::Drawer {
            if args.objects.is_some() || args.episodes_per_object.is_some() {
                bail!("{what} is on the drawer task: its evaluation has no objects; give --episodes N");
            }
            return Ok(episodes as u64);
        }
        if args.episodes.is_some() {
            bail!("{what} is on the lift task: give --objects and --episodes-per-object, not --episodes");
        }
        Ok((vapo_sim::objects::select(objects)?.len() * episodes_per_object) as u64)
    };
    let (task, steps, report_value) = if args.run.is_none() && args.policy.is_none() {
        let mut config = args.config.load_onto(task_preset(args.task))?;
        config.method = if args.gripper_model.is_some() {
            Method::Vapo
        } else {
            Method::LocalSac
        };
        config.sac.device = args.device;
        let models = models(
            &args.static_model,
            &args.gripper_model,
            "--scripted needs --static-model",
        )?;
        let task = config.env.task;
        let bar = progress(check("the scripted row", task)?, "eval");
        let mut advance = |done: usize, _| bar.set_position(done as u64);
        let scenes = EvalScenes::of_task(task, objects, episodes_per_object, episodes);
        let report_value = evaluate_scripted(&config, &models, scenes, args.seed, &mut advance)?;
        bar.finish_and_clear();
        (task, None, report_value)
    } else {
        if args.config.is_set() {
            bail!(
                "a trained policy is evaluated with its own configuration: drop --config and --set"
            );
        }
        let what = (args.run.as_ref().or(args.policy.as_ref()))
            .expect("--run or --policy is given")
            .display()
            .to_string();
        let mut trained = Trained::open(
            args.run.as_deref(),
            args.policy.as_deref(),
            &args.static_model,
            &args.gripper_model,
            args.device,
        )?;
        let task = trained.config().env.task;
        let bar = progress(check(&what, task)?, "eval");
        let mut advance = |done: usize, _| bar.set_position(done as u64);
        let report_value = trained.evaluate(
            objects,
            episodes_per_object,
            episodes,
            args.seed,
            &mut advance,
        )?;
        bar.finish_and_clear();
        if let Some(file) = &args.record {
            let lift = task != TaskKind::Drawer;
            EvalFile {
                selection: lift.then(|| objects.to_string()),
                episodes_per_object: if lift { episodes_per_object } else { episodes },
                seed: args.seed,
                report: report_value.clone(),
            }
            .write(file)?;
        }
        (task, Some(trained.steps()), report_value)
    };
    let policy = if args.scripted { "scripted" } else { "trained" };
    if task == TaskKind::Drawer {
        report(
            args.json,
            &json!({
                "policy": policy,
                "task": "drawer",
                "steps": steps,
                "episodes": report_value.episodes,
                "success_rate": report_value.success_rate,
                "approach_failures": report_value.approach_failures,
            }),
        );
        return Ok(());
    }
    let per_object: serde_json::Map<String, serde_json::Value> = report_value
        .per_object
        .iter()
        .map(|r| {
            (
                r.name.clone(),
                json!({ "successes": r.successes, "episodes": r.episodes, "approach_failures": r.approach_failures }),
            )
        })
        .collect();
    report(
        args.json,
        &json!({
            "policy": policy,
            "steps": steps,
            "episodes": report_value.episodes,
            "success_rate": report_value.success_rate,
            "objects_lifted": report_value.objects_lifted,
            "approach_failures": report_value.approach_failures,
            "per_object": per_object,
        }),
    );
    Ok(())
}

#[derive(Args, Debug)]
pub struct ExportPolicyArgs {
    /// A run of `vapo train-policy`, at its last checkpoint.
    #[arg(long)]
    run: PathBuf,
    /// A new directory for the policy: policy.json (configuration, step, the affordance
    /// models' SHA-256, the weights' SHA-256), policy.safetensors, and the run's records.
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    json: bool,
}

pub fn export(args: ExportPolicyArgs) -> Result<()> {
    let run = open_trained(&args.run)?;
    let record = run.export(&args.out)?;
    let weights = args.out.join(vapo_agent::exported::WEIGHTS_FILE);
    let bytes = std::fs::metadata(&weights)
        .with_context(|| format!("reading {}", weights.display()))?
        .len();
    report(
        args.json,
        &json!({
            "steps": run.steps(),
            "record": record.display().to_string(),
            "weights": weights.display().to_string(),
            "weights_bytes": bytes,
            "weights_sha256": vapo_io::io::sha256_file(&weights)?,
        }),
    );
    Ok(())
}

#[derive(Args, Debug)]
pub struct CompareArgs {
    /// Runs of `vapo train-policy` on one task, VAPO's and local-SAC's, any number of seeds
    /// and settings each (a run still training is read at its last checkpoint).
    #[arg(required = true, num_args = 1..)]
    runs: Vec<PathBuf>,
    /// Writes the learning curves here: each method's mean over seeds, the band between its
    /// lowest and highest seed.
    #[arg(long)]
    plot: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

pub fn compare(args: CompareArgs) -> Result<()> {
    if let Some(plot) = &args.plot {
        output_extension(plot, &["png"])?;
        check_outside_data(plot)?;
    }
    let comparison = compare_runs(&args.runs, args.plot.as_deref())?;
    if args.json {
        report(true, &serde_json::to_value(&comparison)?);
        return Ok(());
    }
    for m in &comparison.methods {
        println!(
            "{}: {} runs (seeds {:?}), env steps trained {:?}",
            m.label,
            m.runs.len(),
            m.seeds,
            m.steps_trained
        );
        for steps in &m.steps_to {
            println!("  steps to {:.1}: {}", steps.threshold, steps.text());
        }
        let mean: Vec<String> = m.mean.iter().map(|(_, s)| format!("{s:.2}")).collect();
        println!("  mean curve: {}", mean.join(" "));
        if let Some(area) = &m.area {
            println!(
                "  area under the curve: {} (bootstrap 95 % over seeds)",
                area.text(3)
            );
        }
    }
    for speed_up in &comparison.speed_up {
        println!(
            "local-SAC's steps over VAPO's to {:.1}: {}",
            speed_up.threshold, speed_up.text
        );
    }
    for sooner in &comparison.sooner {
        if let Some(test) = &sooner.test {
            println!(
                "VAPO sooner to {:.1}: {} of {} seed pairs, one-sided p {:.3} (exact rank test)",
                sooner.threshold, test.u, test.pairs, test.p_one_sided
            );
        }
    }
    if let Some(standing) = &comparison.standing {
        println!("VAPO's mean curve: {}", standing.text());
    }
    if let Some(plot) = &args.plot {
        println!("plot: {}", plot.display());
    }
    Ok(())
}
