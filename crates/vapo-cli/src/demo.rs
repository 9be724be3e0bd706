//! `vapo demo`: the pipeline end to end on small built-in defaults, by running the same
//! `vapo` commands a user would (each printed before it runs), so every stage can be
//! repeated or scaled up by hand.
//!
//! Stages: the ground-truth oracle checks the physics; scripted play is collected; it is
//! labelled from gripper events; the static and gripper affordance models train briefly;
//! their predictions, and the shipped static model's, are drawn on fresh frames of seen and
//! unseen objects; then VAPO trains briefly on the shipped affordance models, and it, the
//! shipped VAPO policy (when the binary ships one) and the scripted row are evaluated on the
//! seen and the unseen objects, and the shipped policy clears a table in a GIF. A few minutes
//! of play cannot give a static model that finds objects (that takes hundreds of scenes), so
//! the policy stage uses the models shipped inside the binary (assets/pretrained, made by the
//! commands in its README), written out to DIR/pretrained, and says so. DIR/report.md lists
//! every figure and file.

use crate::output::report;
use crate::pretrained::Pretrained;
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
    /// Training epochs of the static model (about 2 minutes each on one core); the gripper
    /// model, thirty times cheaper, gets four times as many. 0 skips training them (the
    /// shipped models' detections are still drawn).
    #[arg(long, default_value_t = 3)]
    epochs: usize,
    /// Env steps of the brief VAPO training (0 skips it; the shipped policy and the scripted
    /// row are still evaluated).
    #[arg(long, default_value_t = 1000)]
    policy_steps: u64,
    /// The seen objects: of the oracle, the brief training and the first evaluation column (a
    /// comma list of names makes a quicker demo; the play always has every seen object).
    #[arg(long, default_value = "seen")]
    seen_objects: String,
    /// The unseen objects of the second evaluation column.
    #[arg(long, default_value = "unseen")]
    unseen_objects: String,
    /// Tables the shipped policy clears in its GIF (0: no GIF).
    #[arg(long, default_value_t = 1)]
    video_scenes: usize,
    /// The pretrained artefacts the policy stage uses (`static_model`, `gripper_model` and, if
    /// present, `lift_policy` inside); by default those shipped inside `vapo`, written out to
    /// DIR/pretrained.
    #[arg(long)]
    pretrained: Option<PathBuf>,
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
    let pretrained = match &args.pretrained {
        Some(dir) => Pretrained::at(dir)?,
        None => crate::pretrained::write(&out.join("pretrained"))?,
    };
    let seed = args.seed.to_string();
    let (play, labels) = (out.join("play"), out.join("labels"));
    let (static_run, gripper_run) = (out.join("static_model"), out.join("gripper_model"));

    let oracle = vapo(&s(&[
        "sim",
        "oracle",
        "--objects",
        &args.seen_objects,
        "--seed",
        &seed,
    ]))?;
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
    let cameras = [
        ("static", &static_run, args.epochs),
        ("gripper", &gripper_run, 4 * args.epochs),
    ];
    for (camera, run, epochs) in cameras.into_iter().filter(|_| args.epochs > 0) {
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
    let trained = Value::Object(trained);
    let mut overlays = serde_json::Map::new();
    let shipped_static = pretrained.static_model();
    let brief_models = [
        ("static_model_seen", "seen", &static_run),
        ("static_model_unseen", "unseen", &static_run),
        ("gripper_model_unseen", "unseen", &gripper_run),
    ];
    let shipped_models = [
        ("shipped_static_model_seen", "seen", &shipped_static),
        ("shipped_static_model_unseen", "unseen", &shipped_static),
    ];
    let brief_models = brief_models.into_iter().filter(|_| args.epochs > 0);
    for (name, objects, model) in brief_models.chain(shipped_models) {
        let dir = out.join("overlays").join(name);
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
        overlays.insert(
            name.into(),
            json!({ "dir": path(&dir), "summary": summary }),
        );
    }
    let policy = policy_stage(out, &pretrained, &args, &seed)?;
    let success = |row: &str, column: &str| policy[row][column]["success_rate"].clone();
    let pretrained_success_rate = if policy["shipped"].is_null() {
        Value::Null
    } else {
        json!({ "seen": success("shipped", "seen"), "unseen": success("shipped", "unseen") })
    };
    let summary = json!({
        "seconds": started.elapsed().as_secs_f64(),
        "success_rate": success("brief", "seen"),
        "pretrained_success_rate": pretrained_success_rate,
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
            "static_model": (args.epochs > 0).then(|| path(&static_run)),
            "gripper_model": (args.epochs > 0).then(|| path(&gripper_run)),
            "overlays": path(&out.join("overlays")),
            "pretrained": path(&pretrained.dir),
            "policy_run": policy["brief"]["run"].clone(),
            "shipped_policy_video": policy["shipped"]["video"].clone(),
            "report": path(&out.join("report.md")),
        },
    });
    let file = out.join("summary.json");
    vapo_io::io::write_atomic(&file, serde_json::to_string_pretty(&summary)?.as_bytes())
        .with_context(|| format!("writing {}", file.display()))?;
    let report_file = out.join("report.md");
    vapo_io::io::write_atomic(&report_file, report_md(out, &summary).as_bytes())
        .with_context(|| format!("writing {}", report_file.display()))?;
    if args.json {
        report(true, &summary);
        return Ok(());
    }
    println!(
        "demo finished in {:.0} s; summary in {}",
        started.elapsed().as_secs_f64(),
        file.display()
    );
    println!(
        "  oracle lifted {}/{} seen objects; play: {} grasps held of {}",
        oracle["successes"], oracle["objects"], collect["grasps_held"], collect["grasp_attempts"],
    );
    if !trained["static"].is_null() {
        println!(
            "  static model trained here: val_iou {}, centre_recall {}",
            trained["static"]["val_iou"], trained["static"]["centre_recall"]
        );
    }
    println!("  evaluation success (seen / unseen objects):");
    for (row, label) in rows(&policy) {
        println!(
            "    {label}: {} / {}",
            rate(&policy[row]["seen"]),
            rate(&policy[row]["unseen"])
        );
    }
    println!("  report:          {}", report_file.display());
    Ok(())
}

/// The policy rows present in `policy`, by key, with their labels.
fn rows(policy: &Value) -> Vec<(&'static str, String)> {
    let mut rows = Vec::new();
    if !policy["brief"].is_null() {
        rows.push((
            "brief",
            format!(
                "VAPO trained here, {} env steps",
                policy["brief"]["train"]["steps"]
            ),
        ));
    }
    if !policy["shipped"].is_null() {
        rows.push((
            "shipped",
            format!("VAPO shipped, {} env steps", policy["shipped"]["steps"]),
        ));
    }
    rows.push((
        "scripted",
        "scripted row (approach, straight down, close)".to_string(),
    ));
    rows
}

/// An evaluation's success rate and its count, as `0.40 (6 of 15)`.
fn rate(eval: &Value) -> String {
    let rate = eval["success_rate"].as_f64().unwrap_or(f64::NAN);
    let episodes = eval["episodes"].as_u64().unwrap_or(0);
    format!(
        "{rate:.2} ({} of {episodes})",
        (rate * episodes as f64).round()
    )
}

/// The policy rows: a brief VAPO training on the pretrained affordance models (unless
/// `--policy-steps 0`), the shipped lift policy when there is one, and the scripted row, each
/// evaluated on the seen and the unseen objects (one episode per object, the same scenes for
/// every row); the shipped policy also clears tables for the GIF.
fn policy_stage(out: &Path, pretrained: &Pretrained, args: &DemoArgs, seed: &str) -> Result<Value> {
    let models = s(&[
        "--static-model",
        &path(&pretrained.static_model()),
        "--gripper-model",
        &path(&pretrained.gripper_model()),
    ]);
    let evaluate = |policy: &[String]| -> Result<Value> {
        let mut both = serde_json::Map::new();
        for (column, objects) in [
            ("seen", &args.seen_objects),
            ("unseen", &args.unseen_objects),
        ] {
            let mut eval = s(&["eval", "--objects", objects, "--episodes-per-object", "1"]);
            eval.extend_from_slice(&s(&["--seed", seed]));
            eval.extend_from_slice(policy);
            both.insert(column.into(), vapo(&eval)?);
        }
        Ok(Value::Object(both))
    };
    let run = out.join("policy");
    if run.exists() {
        std::fs::remove_dir_all(&run).with_context(|| format!("clearing {}", run.display()))?;
    }
    let brief = if args.policy_steps > 0 {
        let every = (args.policy_steps / 2).max(1).to_string();
        let mut train = s(&[
            "train-policy",
            "--agent",
            "vapo",
            "--objects",
            &args.seen_objects,
            "--steps",
            &args.policy_steps.to_string(),
            "--seed",
            seed,
            "--out",
            &path(&run),
            "--set",
            &format!("eval_every_steps={every}"),
        ]);
        train.extend_from_slice(&models);
        let train = vapo(&train)?;
        let mut row = evaluate(&s(&["--run", &path(&run)]))?;
        row["train"] = train;
        row["run"] = json!(path(&run));
        row["learning_curve"] = json!(path(&run.join("learning_curve.png")));
        row
    } else {
        Value::Null
    };
    let shipped = match pretrained.lift_policy() {
        None => Value::Null,
        Some(dir) => {
            let mut policy = s(&["--policy", &path(&dir)]);
            policy.extend_from_slice(&models);
            let mut row = evaluate(&policy)?;
            row["dir"] = json!(path(&dir));
            row["steps"] = row["seen"]["steps"].clone();
            if args.video_scenes > 0 {
                let video = out.join("shipped_policy_video");
                let mut tidy = s(&[
                    "tidy-up",
                    "--objects",
                    &args.seen_objects,
                    "--scenes",
                    &args.video_scenes.to_string(),
                    "--seed",
                    seed,
                    "--video",
                    &path(&video),
                ]);
                tidy.extend_from_slice(&policy);
                row["tidy_up"] = vapo(&tidy)?;
                row["video"] = json!(path(&video));
            }
            row
        }
    };
    let mut scripted = s(&["--scripted"]);
    scripted.extend_from_slice(&models);
    Ok(json!({
        "pretrained": path(&pretrained.dir),
        "brief": brief,
        "shipped": shipped,
        "scripted": evaluate(&scripted)?,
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
    md.push_str("## Affordance models trained by the demo\n\n");
    if summary["train"].as_object().is_none_or(|t| t.is_empty()) {
        md.push_str("Skipped (`--epochs 0`).\n");
    } else {
        md.push_str("| camera | val_iou | centre_recall |\n|---|---|---|\n");
    }
    for (camera, t) in summary["train"].as_object().into_iter().flatten() {
        md.push_str(&format!(
            "| {camera} | {:.3} | {:.3} |\n",
            t["val_iou"].as_f64().unwrap_or(f64::NAN),
            t["centre_recall"].as_f64().unwrap_or(f64::NAN)
        ));
    }
    md.push_str(
        "\nDetections on fresh scenes, by the models above and by the shipped static model \
         (`shipped_static_model_*`, trained on 360 play scenes), the same scenes for each:\n\n",
    );
    if let Some(overlays) = summary["overlays"].as_object() {
        for (name, overlay) in overlays {
            for file in overlay["summary"]["files"].as_array().into_iter().flatten() {
                if file.as_str().is_some_and(|f| f.ends_with(".png")) {
                    md.push_str(&format!("![{name}]({})\n", rel(file)));
                }
            }
        }
    }
    let policy = &summary["policy"];
    md.push_str(&format!(
        "\n## Policy\n\nEvery row on the affordance models in `{}` (those shipped with vapo \
         unless `--pretrained` named others; the brief models above cannot yet find objects \
         from the static camera), one deterministic episode per object, the same scenes for \
         every row. A brief training shows the loop working, not the method's result; the \
         shipped policy is a full run's (assets/pretrained/README.md).\n\n\
         | policy | seen objects | unseen objects |\n|---|---|---|\n",
        rel(&policy["pretrained"])
    ));
    for (row, label) in rows(policy) {
        md.push_str(&format!(
            "| {label} | {} | {} |\n",
            rate(&policy[row]["seen"]),
            rate(&policy[row]["unseen"])
        ));
    }
    if policy["shipped"].is_null() {
        md.push_str("\nThis vapo ships no trained policy.\n");
    }
    if !policy["brief"].is_null() {
        md.push_str(&format!(
            "\n![learning curve of the brief training]({})\n",
            rel(&policy["brief"]["learning_curve"])
        ));
    }
    let tidy = &policy["shipped"]["tidy_up"];
    for scene in tidy["scenes"].as_array().into_iter().flatten() {
        md.push_str(&format!(
            "\nThe shipped policy clearing a table (the static camera, the current target marked, and the gripper camera): \
             {} of {} objects into the bin.\n\n![shipped policy]({})\n",
            scene["cleared"],
            scene["placed"],
            rel(&scene["video"])
        ));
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
