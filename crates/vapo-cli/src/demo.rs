//! `vapo demo`: the pipeline end to end on small built-in defaults, by running the same
//! `vapo` commands a user would (each printed before it runs), so every stage can be
//! repeated or scaled up by hand.
//!
//! Stages: the ground-truth oracle checks the physics; scripted play is collected; it is
//! labelled from gripper events; the static and gripper affordance models train briefly;
//! their predictions are drawn on fresh frames of seen and unseen objects; then VAPO trains
//! briefly and is evaluated beside the scripted row. A few minutes of play cannot give a
//! static model that finds objects (that takes hundreds of scenes), so the policy stage uses
//! the affordance models the repository ships (assets/pretrained, made by the commands in its
//! README), and says so. DIR/report.md lists every figure and file.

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
    /// Env steps of the brief VAPO training (0 skips the policy stage).
    #[arg(long, default_value_t = 1000)]
    policy_steps: u64,
    /// The static and gripper affordance runs the policy stage uses (`static_model` and
    /// `gripper_model` inside).
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/pretrained"))]
    pretrained: PathBuf,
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
    crate::output::check_outside_data(&out.join("summary.json"))?;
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
    let policy = if args.policy_steps > 0 {
        Some(policy_stage(
            out,
            &args.pretrained,
            args.policy_steps,
            &seed,
        )?)
    } else {
        None
    };
    let summary = json!({
        "seconds": started.elapsed().as_secs_f64(),
        "success_rate": policy.as_ref().map(|p| p["eval"]["success_rate"].clone()),
        "policy": policy,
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
            "policy_run": policy.as_ref().map(|_| path(&out.join("policy"))),
            "report": path(&out.join("report.md")),
        },
    });
    let file = out.join("summary.json");
    vapo_sim::io::write_atomic(&file, serde_json::to_string_pretty(&summary)?.as_bytes())
        .with_context(|| format!("writing {}", file.display()))?;
    let report_file = out.join("report.md");
    vapo_sim::io::write_atomic(&report_file, report_md(out, &summary).as_bytes())
        .with_context(|| format!("writing {}", report_file.display()))?;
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
        if let Some(policy) = &policy {
            println!(
                "  VAPO after {} env steps (affordance models shipped in {}): evaluation success {:.2}; the scripted row {:.2}",
                policy["train"]["steps"],
                args.pretrained.display(),
                policy["eval"]["success_rate"].as_f64().unwrap_or(0.0),
                policy["scripted"]["success_rate"].as_f64().unwrap_or(0.0)
            );
        }
        println!("  report:          {}", report_file.display());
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

/// A brief VAPO training on the shipped affordance models, its evaluation on every seen
/// object, and the scripted row on the same objects.
fn policy_stage(out: &Path, pretrained: &Path, steps: u64, seed: &str) -> Result<Value> {
    let (static_model, gripper_model) = (
        pretrained.join("static_model"),
        pretrained.join("gripper_model"),
    );
    for model in [&static_model, &gripper_model] {
        if !model.join("checkpoint.json").exists() {
            bail!(
                "{} holds no trained affordance run: the policy stage needs the repository's \
                 assets/pretrained (or --pretrained DIR, or --policy-steps 0 to skip it)",
                model.display()
            );
        }
    }
    let run = out.join("policy");
    if run.exists() {
        std::fs::remove_dir_all(&run).with_context(|| format!("clearing {}", run.display()))?;
    }
    let models = [
        "--static-model".to_string(),
        path(&static_model),
        "--gripper-model".to_string(),
        path(&gripper_model),
    ];
    let every = (steps / 2).max(1).to_string();
    let mut train = s(&[
        "train-policy",
        "--agent",
        "vapo",
        "--steps",
        &steps.to_string(),
        "--seed",
        seed,
        "--out",
        &path(&run),
        "--set",
        &format!("eval_every_steps={every}"),
    ]);
    train.extend_from_slice(&models);
    let train = vapo(&train)?;
    // Both rows on the same objects and scenes.
    let evaluate = |policy: &[String]| {
        let mut args = s(&["eval", "--objects", "seen", "--episodes-per-object", "1"]);
        args.extend_from_slice(&s(&["--seed", seed]));
        args.extend_from_slice(policy);
        vapo(&args)
    };
    let eval = evaluate(&s(&["--run", &path(&run)]))?;
    let mut scripted = s(&["--scripted"]);
    scripted.extend_from_slice(&models);
    let scripted = evaluate(&scripted)?;
    Ok(json!({
        "pretrained": path(pretrained),
        "train": train,
        "eval": eval,
        "scripted": scripted,
        "learning_curve": path(&run.join("learning_curve.png")),
    }))
}

/// DIR/report.md: what ran, the figures, and links to the pictures (relative to DIR).
fn report_md(out: &Path, summary: &Value) -> String {
    let rel = |p: &Value| {
        let p = Path::new(p.as_str().unwrap_or_default());
        p.strip_prefix(out).unwrap_or(p).display().to_string()
    };
    let mut md = String::from("# vapo demo\n\n");
    md.push_str(&format!(
        "Ran in {:.0} s. Every stage is a `vapo` command, printed as it ran; rerun any of them \
         by hand, larger.\n\n",
        summary["seconds"].as_f64().unwrap_or(0.0)
    ));
    md.push_str("## Simulator and play\n\n");
    md.push_str(&format!(
        "- Ground-truth oracle (evaluation only): lifted {}/{} seen objects; drawer opened {}/{}.\n\
         - Play: {} episodes, {} of {} grasps held.\n\n",
        summary["oracle_lift"]["successes"],
        summary["oracle_lift"]["objects"],
        summary["oracle_drawer"]["successes"],
        summary["oracle_drawer"]["episodes"],
        summary["collect"]["episodes"],
        summary["collect"]["grasps_held"],
        summary["collect"]["grasp_attempts"],
    ));
    md.push_str("## Affordance models trained here\n\n| camera | val_iou | centre_recall |\n|---|---|---|\n");
    for camera in ["static", "gripper"] {
        let t = &summary["train"][camera];
        md.push_str(&format!(
            "| {camera} | {:.3} | {:.3} |\n",
            t["val_iou"].as_f64().unwrap_or(f64::NAN),
            t["centre_recall"].as_f64().unwrap_or(f64::NAN)
        ));
    }
    md.push_str("\nTheir detections on fresh scenes:\n\n");
    if let Some(overlays) = summary["overlays"].as_object() {
        for (name, overlay) in overlays {
            for file in overlay["summary"]["files"].as_array().into_iter().flatten() {
                if file.as_str().is_some_and(|f| f.ends_with(".png")) {
                    md.push_str(&format!("![{name}]({})\n", rel(file)));
                }
            }
        }
    }
    md.push_str("\n## Policy\n\n");
    match summary["policy"].as_object() {
        None => md.push_str("Skipped (`--policy-steps 0`).\n"),
        Some(policy) => {
            md.push_str(&format!(
                "VAPO trained for {} env steps ({} episodes) on the affordance models shipped in \
                 `{}` (the brief models above cannot yet find objects from the static camera). \
                 A brief run shows the loop working, not the method's result: see \
                 docs/agent.md for full runs.\n\n\
                 | policy | evaluation success on the 15 seen objects (1 episode each) |\n|---|---|\n\
                 | VAPO, {} steps | {:.2} |\n| scripted row (approach, straight down, close) | {:.2} |\n\n\
                 ![learning curve]({})\n",
                policy["train"]["steps"],
                policy["train"]["episodes"],
                policy["pretrained"].as_str().unwrap_or_default(),
                policy["train"]["steps"],
                policy["eval"]["success_rate"].as_f64().unwrap_or(f64::NAN),
                policy["scripted"]["success_rate"].as_f64().unwrap_or(f64::NAN),
                rel(&policy["learning_curve"]),
            ));
        }
    }
    md.push_str("\n## Files\n\n");
    if let Some(files) = summary["files"].as_object() {
        for (name, file) in files {
            if !file.is_null() {
                md.push_str(&format!("- {name}: `{}`\n", rel(file)));
            }
        }
    }
    md
}
