//! `vapo train-policy`, `vapo eval`, `vapo export-policy` and `vapo compare`: the VAPO policy
//! and the local-SAC baseline, on the lift and the drawer task.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use serde_json::json;
use vapo_affordance::model::DeviceChoice;
use vapo_agent::compare::compare_runs;
use vapo_agent::eval::EvalEpisode;
use vapo_agent::experiment::EvalFile;
use vapo_agent::policy_run::{Models, PolicyConfig, PolicyRun};
use vapo_agent::task::Method;
use vapo_agent::trained::{evaluate_scripted_row, open_trained_run, EvalSettings, Trained};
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
    /// Scripted row: vapo (the target refined by the gripper camera as VAPO refines it; needs
    /// --gripper-model) or local-sac (the static camera's target alone); unset: the
    /// configuration's `method`, vapo by default.
    #[arg(long, requires = "scripted")]
    agent: Option<Method>,
    /// Scripted row or exported policy: the static-camera affordance run (a run uses its own).
    #[arg(long, conflicts_with = "run")]
    static_model: Option<PathBuf>,
    /// Scripted row of vapo or exported VAPO policy: the gripper-camera affordance run.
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
    /// The seed of the evaluation scenes (default 0).
    #[arg(long)]
    seed: Option<u64>,
    /// Run: also writes the report with the settings it ran with to this JSON file, the
    /// record `vapo experiment` keeps of a final evaluation (`DIR/CLAIM/eval/RUN.json`).
    #[arg(long, requires = "run")]
    record: Option<PathBuf>,
    /// Also writes one CSV row per episode to this file: the target and scene seed, how the
    /// episode ended (success, left-neighbourhood, failed, step-limit, no-approach), its
    /// steps and summed reward, the steps that commanded the gripper closed and those that
    /// held something, the TCP's final distance to the target, and the drawer's largest
    /// opening (read from the simulator, for the record only).
    #[arg(long)]
    episodes_csv: Option<PathBuf>,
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

/// The trained policy of `vapo eval` and `vapo tidy-up`: the run `run` at its last
/// checkpoint, else the exported policy `policy` on the models given, its networks on
/// `device` (a run uses its own models and device).
pub fn open_trained(
    run: Option<&Path>,
    policy: Option<&Path>,
    static_model: &Option<PathBuf>,
    gripper_model: &Option<PathBuf>,
    device: DeviceChoice,
) -> Result<Trained> {
    Ok(match (run, policy) {
        (Some(dir), _) => Trained::run(dir)?,
        (None, Some(dir)) => {
            let models = models(static_model, gripper_model, "--policy needs --static-model")?;
            Trained::exported(dir, &models, device)?
        }
        (None, None) => bail!("give --run RUN or --policy DIR"),
    })
}

/// The preset on `--task` (unset: the lift), before the config file and `--set`.
fn task_preset(task: Option<TaskKind>) -> PolicyConfig {
    PolicyConfig::default().on_task(task.unwrap_or(TaskKind::Lift))
}

pub fn eval(args: EvalArgs) -> Result<()> {
    crate::torch::configure(args.threads)?;
    let defaults = EvalSettings::default();
    let settings = EvalSettings {
        objects: args.objects.clone().unwrap_or(defaults.objects),
        episodes_per_object: args
            .episodes_per_object
            .unwrap_or(defaults.episodes_per_object),
        episodes: args.episodes.unwrap_or(defaults.episodes),
        seed: args.seed.unwrap_or(defaults.seed),
    };
    // The task's own arguments, checked before anything loads; `what` names what is evaluated.
    let check = |what: &str, task: TaskKind| -> Result<u64> {
        if task == TaskKind::Drawer {
            if args.objects.is_some() || args.episodes_per_object.is_some() {
                bail!("{what} is on the drawer task: its evaluation has no objects; give --episodes N");
            }
        } else if args.episodes.is_some() {
            bail!("{what} is on the lift task: give --objects and --episodes-per-object, not --episodes");
        }
        Ok(settings.episodes_on(task)? as u64)
    };
    if let Some(file) = &args.episodes_csv {
        output_extension(file, &["csv"])?;
        check_outside_data(file)?;
    }
    let mut episodes = Vec::new();
    let evaluated = if args.scripted {
        let mut config = args.config.load_onto(task_preset(args.task))?;
        if let Some(agent) = args.agent {
            config.method = agent;
        }
        config.sac.device = args.device;
        let static_model = args
            .static_model
            .clone()
            .context("--scripted needs --static-model")?;
        let gripper_model = match (config.method, &args.gripper_model) {
            (Method::Vapo, None) => bail!(
                "the scripted row of vapo refines the target with the gripper camera: give \
                 --gripper-model, or --agent local-sac for the static camera's target alone"
            ),
            (Method::LocalSac, Some(_)) => bail!(
                "the scripted row of local-sac uses the static camera's target alone: drop \
                 --gripper-model, or give --agent vapo to refine it with the gripper camera"
            ),
            (_, gripper) => gripper.clone(),
        };
        let models = Models {
            static_model,
            gripper_model,
        };
        let bar = progress(check("the scripted row", config.env.task)?, "eval");
        let evaluated = evaluate_scripted_row(&config, &models, &settings, &mut |episode| {
            bar.set_position(episode.done as u64);
            episodes.push(episode.clone());
        })?;
        bar.finish_and_clear();
        evaluated
    } else {
        if args.config.is_set() {
            bail!(
                "a trained policy is evaluated with its own configuration: drop --config and --set"
            );
        }
        let mut trained = open_trained(
            args.run.as_deref(),
            args.policy.as_deref(),
            &args.static_model,
            &args.gripper_model,
            args.device,
        )?;
        let what = (args.run.as_ref().or(args.policy.as_ref()))
            .expect("clap requires --run or --policy without --scripted")
            .display()
            .to_string();
        let bar = progress(check(&what, trained.config().env.task)?, "eval");
        let evaluated = trained.evaluate(&settings, &mut |episode| {
            bar.set_position(episode.done as u64);
            episodes.push(episode.clone());
        })?;
        bar.finish_and_clear();
        if let Some(file) = &args.record {
            let lift = evaluated.task != TaskKind::Drawer;
            EvalFile {
                selection: lift.then(|| settings.objects.clone()),
                episodes_per_object: if lift {
                    settings.episodes_per_object
                } else {
                    settings.episodes
                },
                seed: settings.seed,
                report: evaluated.report.clone(),
            }
            .write(file)?;
        }
        evaluated
    };
    if let Some(file) = &args.episodes_csv {
        write_episodes_csv(file, &episodes)?;
    }
    report(args.json, &serde_json::to_value(&evaluated)?);
    Ok(())
}

/// One CSV row per episode (the fields of [`EvalEpisode`], empty where absent), written
/// atomically.
fn write_episodes_csv(file: &Path, episodes: &[EvalEpisode]) -> Result<()> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    for episode in episodes {
        writer.serialize(episode)?;
    }
    let bytes = writer.into_inner().context("finishing the episodes' CSV")?;
    vapo_io::io::write_atomic(file, &bytes).with_context(|| format!("writing {}", file.display()))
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
    let run = open_trained_run(&args.run)?;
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
