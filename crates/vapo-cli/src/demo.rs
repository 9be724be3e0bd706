//! `vapo demo`: the pipeline end to end on small built-in defaults
//! (`vapo_agent::experiment::demo`), its policy stage on the pretrained artefacts built into
//! the binary, written out to DIR/pretrained. DIR/report.md lists every figure and file.

use crate::output::{check_outside_data, report, StageBars};
use crate::pretrained::Pretrained;
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use vapo_agent::experiment::demo::{self, rate, DemoConfig};

#[derive(Args)]
pub struct DemoArgs {
    /// Where the demo writes its files.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    #[arg(long, default_value_t = DemoConfig::default().seed)]
    seed: u64,
    /// Play episodes to collect (300 frames each; a quarter of them validate).
    #[arg(long, default_value_t = DemoConfig::default().episodes)]
    episodes: usize,
    /// Training epochs of the static model (about 2 minutes each on one core); the gripper
    /// model, thirty times cheaper, gets four times as many. 0 skips training them (the
    /// shipped models' detections are still drawn).
    #[arg(long, default_value_t = DemoConfig::default().epochs)]
    epochs: usize,
    /// Env steps of the brief VAPO training (0 skips it; the shipped policy and the scripted
    /// row are still evaluated).
    #[arg(long, default_value_t = DemoConfig::default().policy_steps)]
    policy_steps: u64,
    /// The seen objects: of the oracle, the brief training and the first evaluation column (a
    /// comma list of names makes a quicker demo; the play always has every seen object).
    #[arg(long, default_value_t = DemoConfig::default().seen_objects)]
    seen_objects: String,
    /// The unseen objects of the second evaluation column.
    #[arg(long, default_value_t = DemoConfig::default().unseen_objects)]
    unseen_objects: String,
    /// Tables the shipped policy clears in its GIF (0: no GIF).
    #[arg(long, default_value_t = DemoConfig::default().video_scenes)]
    video_scenes: usize,
    /// The pretrained artefacts the policy stage uses (`static_model`, `gripper_model` and, if
    /// present, `lift_policy` inside); by default those shipped inside `vapo`, written out to
    /// DIR/pretrained.
    #[arg(long)]
    pretrained: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

pub fn run(args: DemoArgs) -> Result<()> {
    crate::torch::configure(1)?;
    let out = &args.out;
    check_outside_data(&out.join("summary.json"))?;
    let pretrained = match &args.pretrained {
        Some(dir) => Pretrained::at(dir)?,
        None => crate::pretrained::write(&out.join("pretrained"))?,
    };
    let config = DemoConfig {
        seed: args.seed,
        episodes: args.episodes,
        epochs: args.epochs,
        policy_steps: args.policy_steps,
        seen_objects: args.seen_objects,
        unseen_objects: args.unseen_objects,
        video_scenes: args.video_scenes,
    };
    let mut bars = StageBars::default();
    let summary = demo::run(out, &config, &pretrained.artefacts(), &mut |e| bars.show(e))?;
    bars.finish();
    if args.json {
        report(true, &serde_json::to_value(&summary)?);
        return Ok(());
    }
    println!(
        "demo finished in {:.0} s; summary in {}",
        summary.seconds,
        out.join("summary.json").display()
    );
    println!(
        "  oracle lifted {}/{} seen objects; play: {} grasps held of {}",
        summary.oracle_lift.successes,
        summary.oracle_lift.objects,
        summary.collect.grasps_held,
        summary.collect.grasp_attempts,
    );
    if let Some(validation) = summary
        .train
        .get("static")
        .and_then(|s| s.last.as_ref())
        .map(|l| &l.validation)
    {
        println!(
            "  static model trained by the demo: val_iou {:?}, centre_recall {:?}",
            validation.val_iou, validation.centre_recall
        );
    }
    println!("  evaluation success (seen / unseen objects):");
    for (label, columns) in summary.policy.rows() {
        println!(
            "    {label}: {} / {}",
            rate(&columns.seen.report),
            rate(&columns.unseen.report)
        );
    }
    println!("  report:          {}", summary.files.report.display());
    Ok(())
}
