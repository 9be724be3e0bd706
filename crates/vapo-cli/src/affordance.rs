//! `vapo train-affordance`, `vapo eval-affordance` and `vapo predict-affordance`: training
//! the affordance model of one camera on a labelled dataset, scoring a trained model on any
//! labelled dataset, and drawing its detections on fresh simulator frames.

use crate::config;
use crate::output::{progress, report};
use anyhow::{bail, Result};
use clap::Args;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use vapo_affordance::camera::Camera;
use vapo_affordance::inference::AffordanceDetector;
use vapo_affordance::labels::Split;
use vapo_affordance::model::DeviceChoice;
use vapo_affordance::run::{
    evaluate_run, read_frames, run_config, DataInfo, EpochOutcome, RunConfig, SplitSelection,
    StepReport, TrainingRun, METRICS_PLOT,
};
use vapo_affordance::scenes::draw_detections;
use vapo_sim::env::EnvConfig;
use vapo_sim::scene::SceneKind;

/// Options shared by the three commands.
#[derive(Args)]
pub struct TorchArgs {
    /// Where the network runs: cpu, cuda, or auto (CUDA when available).
    #[arg(long, default_value = "auto")]
    device: DeviceChoice,
    /// libtorch CPU threads. One is fastest on a shared single core (see docs/affordance.md).
    #[arg(long, default_value_t = 1)]
    threads: i32,
}

impl TorchArgs {
    fn device(&self) -> Result<tch::Device> {
        crate::torch::configure(self.threads)?;
        Ok(self.device.resolve()?)
    }
}

#[derive(Args)]
pub struct TrainArgs {
    /// Labelled dataset (written by `vapo label`).
    #[arg(long)]
    data: PathBuf,
    /// Which camera's model to train: static or gripper.
    #[arg(long)]
    camera: Camera,
    /// Directory of a new run.
    #[arg(long, conflicts_with = "resume")]
    out: Option<PathBuf>,
    /// Continue the run in this directory from its last finished epoch.
    #[arg(long)]
    resume: Option<PathBuf>,
    /// Epochs the run should have in total (a resumed run trains the missing ones).
    #[arg(long, default_value_t = 10)]
    epochs: usize,
    /// Wall-clock budget in minutes: no epoch is started that, at the pace of the last one,
    /// would end after it.
    #[arg(long)]
    minutes: Option<f64>,
    #[command(flatten)]
    config: config::ConfigArgs,
    #[command(flatten)]
    torch: TorchArgs,
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct EvalArgs {
    /// A training run directory.
    #[arg(long)]
    model: PathBuf,
    /// Labelled dataset to score on (any: seen or unseen objects).
    #[arg(long)]
    data: PathBuf,
    /// Which frames of the dataset: all (for data never trained on), training or validation.
    #[arg(long, default_value = "all")]
    split: SplitSelection,
    /// Score at most this many frames, evenly spaced over the split (0: all).
    #[arg(long, default_value_t = 0)]
    max_frames: usize,
    #[command(flatten)]
    torch: TorchArgs,
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct PredictArgs {
    /// A training run directory; its camera decides which camera is rendered.
    #[arg(long)]
    model: PathBuf,
    #[arg(long, default_value = "tabletop")]
    scene: SceneKind,
    /// Object selection: seen, unseen, all, names, or OBJ paths
    /// (PATH.obj[@SCALE][@grasp=X:Y:Z], docs/objects.md).
    #[arg(long, default_value = "unseen")]
    objects: String,
    /// Seed of the first scene; scene i uses seed + i.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Number of scenes.
    #[arg(long, default_value_t = 4)]
    scenes: u64,
    /// Folder for the figures and detections.json.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    config: config::ConfigArgs,
    #[command(flatten)]
    torch: TorchArgs,
    #[arg(long)]
    json: bool,
}

fn ratio(value: Option<f64>) -> String {
    value.map_or("-".into(), |v| format!("{v:.3}"))
}

/// The most `--minutes` a training run may be given (about two years).
const MAX_MINUTES: f64 = 1e6;

pub fn train(args: TrainArgs) -> Result<()> {
    let budget = match args.minutes {
        Some(minutes) if !(minutes > 0.0 && minutes <= MAX_MINUTES) => {
            bail!("--minutes must be in (0, {MAX_MINUTES}], got {minutes}")
        }
        minutes => minutes.map(|m| Duration::from_secs_f64(m * 60.0)),
    };
    let device = args.torch.device()?;
    let (dir, config) = match (&args.resume, &args.out) {
        (Some(dir), _) => {
            if args.config.is_set() {
                bail!("--config and --set apply to new runs; a resumed run keeps its run.json");
            }
            (dir, run_config(dir)?)
        }
        (None, Some(out)) => (
            out,
            args.config.load_onto(RunConfig::for_camera(args.camera))?,
        ),
        (None, None) => bail!("give --out RUN for a new run or --resume RUN"),
    };
    let read = |split| read_frames(&args.data, args.camera, &[split], config.read_frame_stride);
    let training = read(Split::Training)?;
    let validation = read(Split::Validation)?;
    for (frames, split) in [(&training, "training"), (&validation, "validation")] {
        if frames.is_empty() {
            bail!(
                "{} holds no {} {split} frames to train on",
                args.data.display(),
                args.camera
            );
        }
    }
    let data = DataInfo::of(args.data.display().to_string(), &training, &validation);
    let mut run = if args.resume.is_some() {
        TrainingRun::resume(dir, args.camera, &data, device)?
    } else {
        TrainingRun::create(dir, config, data, device)?
    };
    let epochs_before = run.epochs_done();
    if args.resume.is_some() && epochs_before == 0 {
        eprintln!(
            "warning: {} has no finished epoch yet: training starts at epoch 1",
            dir.display()
        );
    }
    let batches_per_epoch = run.batches_per_epoch(training.len());
    let missing = args.epochs.saturating_sub(run.epochs_done());
    let bar = progress((missing * batches_per_epoch) as u64, "train");
    let started = Instant::now();
    let mut plot_warned = false;
    let on_step = |step: StepReport| {
        bar.inc(1);
        bar.set_message(format!("epoch {} loss {:.3}", step.epoch, step.loss.total));
    };
    let on_epoch = |outcome: &EpochOutcome| {
        if let (Some(problem), false) = (&outcome.plot_problem, plot_warned) {
            bar.println(format!("warning: {METRICS_PLOT} not written: {problem}"));
            plot_warned = true;
        }
        let record = &outcome.record;
        let metrics = &record.validation.metrics;
        if !args.json {
            bar.println(format!(
                "epoch {}: train loss {:.4}, val loss {:.4}, val_iou {}, val_dice {}, \
                 centre precision {} recall {} ({:.0} s + {:.0} s)",
                record.epoch,
                record.train.total,
                record.validation.loss.total,
                ratio(metrics.iou),
                ratio(metrics.dice),
                ratio(metrics.centre_precision),
                ratio(metrics.centre_recall),
                record.train_seconds,
                record.validation_seconds,
            ));
        }
    };
    run.train_epochs(
        &training,
        &validation,
        args.epochs,
        budget,
        on_step,
        on_epoch,
    )?;
    bar.finish_and_clear();
    let summary = run.summary(epochs_before, started.elapsed().as_secs_f64());
    report(args.json, &serde_json::to_value(&summary)?);
    Ok(())
}

pub fn eval(args: EvalArgs) -> Result<()> {
    let device = args.torch.device()?;
    let evaluation = evaluate_run(&args.model, &args.data, args.split, args.max_frames, device)?;
    report(args.json, &serde_json::to_value(&evaluation)?);
    Ok(())
}

pub fn predict(args: PredictArgs) -> Result<()> {
    let device = args.torch.device()?;
    let detector = AffordanceDetector::from_run(&args.model, device)?;
    let mut base: EnvConfig = args.config.load()?;
    base.scene.kind = args.scene;
    base.scene.objects = args.objects.clone();
    crate::output::check_outside_data(&args.out.join("detections.json"))?;
    let bar = progress(args.scenes, "predict");
    let drawn = draw_detections(
        &detector,
        &base,
        args.seed,
        args.scenes,
        &args.out,
        &mut |done, _| bar.set_position(done),
    )?;
    bar.finish_and_clear();
    if !args.json {
        for file in &drawn.files {
            println!("wrote {}", file.display());
        }
    }
    report(args.json, &serde_json::to_value(&drawn)?);
    Ok(())
}
