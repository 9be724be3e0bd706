//! `vapo demo`: the pipeline end to end on small built-in defaults, by running the same
//! `vapo` commands a user would (each printed before it runs), so every stage can be
//! repeated or scaled up by hand.
//!
//! Stages: the ground-truth oracle checks the physics; scripted play is collected; it is
//! labelled from gripper events; the static and gripper affordance models train briefly;
//! their predictions are drawn on fresh frames of seen and unseen objects.

use crate::output::report;
use anyhow::{bail, Context, Result};
use clap::Args;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

#[derive(Args)]
pub struct DemoArgs {
    /// Where the demo writes its files.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Play episodes to collect (300 frames each; a quarter of them validate).
    #[arg(long, default_value_t = 4)]
    episodes: usize,
    /// Training epochs of the static model (about 2 minutes each here); the gripper model,
    /// thirty times cheaper, gets four times as many.
    #[arg(long, default_value_t = 3)]
    epochs: usize,
    #[arg(long)]
    json: bool,
}

/// Runs `vapo ARGS --json`, echoing the command on stderr, and returns its JSON summary.
fn vapo(args: &[String]) -> Result<Value> {
    let exe = std::env::current_exe().context("locating the vapo binary")?;
    eprintln!("$ vapo {}", args.join(" "));
    let output = Command::new(&exe)
        .args(args)
        .arg("--json")
        .stderr(std::process::Stdio::inherit())
        .output()
        .with_context(|| format!("running vapo {}", args.join(" ")))?;
    if !output.status.success() {
        bail!("`vapo {}` failed ({})", args.join(" "), output.status);
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    let last = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(last).with_context(|| format!("reading the summary of vapo {}", args[0]))
}

fn s(parts: &[&str]) -> Vec<String> {
    parts.iter().map(|p| p.to_string()).collect()
}

fn path(p: &Path) -> String {
    p.display().to_string()
}

pub fn run(args: DemoArgs) -> Result<()> {
    let started = Instant::now();
    let out = &args.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let seed = args.seed.to_string();
    let (play, labels) = (out.join("play"), out.join("labels"));
    let (static_run, gripper_run) = (out.join("static_model"), out.join("gripper_model"));

    let oracle = vapo(&s(&["sim", "oracle", "--objects", "seen", "--seed", &seed]))?;
    let drawer = vapo(&s(&[
        "sim",
        "oracle",
        "--task",
        "drawer",
        "--episodes",
        "3",
        "--seed",
        &seed,
    ]))?;
    let episodes = args.episodes.to_string();
    let collect = vapo(&s(&[
        "collect",
        "--scene",
        "mixed",
        "--objects",
        "seen",
        "--episodes",
        &episodes,
        "--frames",
        "300",
        "--seed",
        &seed,
        "--out",
        &path(&play),
    ]))?;
    let label = vapo(&s(&[
        "label",
        "--play",
        &path(&play),
        "--out",
        &path(&labels),
        "--viz",
        "4",
    ]))?;
    let mut trained = serde_json::Map::new();
    for (camera, run, epochs) in [
        ("static", &static_run, args.epochs),
        ("gripper", &gripper_run, 4 * args.epochs),
    ] {
        if run.exists() {
            std::fs::remove_dir_all(run).with_context(|| format!("clearing {}", run.display()))?;
        }
        let summary = vapo(&s(&[
            "train-affordance",
            "--data",
            &path(&labels),
            "--camera",
            camera,
            "--out",
            &path(run),
            "--epochs",
            &epochs.to_string(),
            "--set",
            "max_validation_frames=200",
        ]))?;
        trained.insert(camera.into(), summary);
    }
    let mut overlays = serde_json::Map::new();
    for (objects, model) in [
        ("seen", &static_run),
        ("unseen", &static_run),
        ("unseen", &gripper_run),
    ] {
        let name = format!("{}_{objects}", model.file_name().unwrap().to_string_lossy());
        let dir = out.join("overlays").join(&name);
        let summary = vapo(&s(&[
            "predict-affordance",
            "--model",
            &path(model),
            "--objects",
            objects,
            "--seed",
            &seed,
            "--scenes",
            "2",
            "--out",
            &path(&dir),
        ]))?;
        overlays.insert(name, json!({ "dir": path(&dir), "summary": summary }));
    }
    let summary = json!({
        "seconds": started.elapsed().as_secs_f64(),
        "oracle_lift": { "objects": oracle["objects"], "successes": oracle["successes"] },
        "oracle_drawer": drawer,
        "collect": collect,
        "label": label,
        "train": trained,
        "overlays": overlays,
        "files": {
            "play_data": path(&play),
            "labels": path(&labels),
            "label_figures": path(&labels.join("viz")),
            "static_model": path(&static_run),
            "gripper_model": path(&gripper_run),
            "overlays": path(&out.join("overlays")),
        },
    });
    let file = out.join("summary.json");
    vapo_sim::io::write_atomic(&file, serde_json::to_string_pretty(&summary)?.as_bytes())
        .with_context(|| format!("writing {}", file.display()))?;
    if !args.json {
        println!(
            "demo finished in {:.0} s; summary in {}",
            started.elapsed().as_secs_f64(),
            file.display()
        );
        println!("  play data:       {}", play.display());
        println!(
            "  labels:          {} (figures in {})",
            labels.display(),
            labels.join("viz").display()
        );
        println!(
            "  models:          {}, {} (metrics.csv and a plot each)",
            static_run.display(),
            gripper_run.display()
        );
        println!("  overlays:        {}", out.join("overlays").display());
        println!(
            "  oracle lifted {}/{} seen objects; play: {} grasps held of {}; static model val_iou {}, centre_recall {}",
            oracle["successes"], oracle["objects"], collect["grasps_held"], collect["grasp_attempts"],
            trained["static"]["val_iou"], trained["static"]["centre_recall"]
        );
        return Ok(());
    }
    report(true, &summary);
    Ok(())
}
