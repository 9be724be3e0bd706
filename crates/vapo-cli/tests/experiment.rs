//! `vapo experiment` end to end on tiny stages: play collected by hand is adopted, the report
//! and summary are computed from the runs (the drawer claim's from its own play, models and
//! runs), a rerun reuses every stage and changes no file, a longer policy budget continues the
//! policy runs, a changed policy setting reruns only the policy stages and those after them,
//! runs trained at once (`--jobs`) equal runs trained alone, an unknown key is refused by
//! name, a copy of the experiment is reused where it lies, an out-of-date stage that took over
//! a minute stops the experiment with nothing changed, and a damaged policy run stops it
//! before its evaluation is touched. With models given (the shipped ones) and a list of
//! seeds, the lift claims skip play, labels and models and train exactly those seeds, and the
//! report tests the methods against each other.
//!
//! The tiny stages' static models find centres that are mostly noise, but centres the approach
//! reaches, which is all the bookkeeping checked here needs; the shipped models' are real
//! detections.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use common::{collect_small, last_json, path, run, shipped};
use serde_json::Value;

const TINY: [&str; 27] = [
    "play.episodes=2",
    "play.seed=5",
    "play.collect.frames_per_episode=160",
    "static_model.epochs=1",
    "static_model.run.max_validation_frames=8",
    "gripper_model.epochs=1",
    "gripper_model.run.max_validation_frames=8",
    "gripper_model.run.read_frame_stride=4",
    "objects.seen=hammer_1,marker",
    "objects.unseen=flashlight,screwdriver_1",
    "policy.steps=20",
    "policy.run.sac.learning_starts=10",
    "policy.run.sac.batch_size=16",
    "policy.run.sac.hidden_dim=64",
    "policy.run.sac.layers=2",
    "policy.run.sac.buffer_size=1000",
    "policy.run.eval_every_steps=20",
    "policy.run.checkpoint_every_steps=10",
    "policy.run.task.max_policy_steps=8",
    "evaluation.episodes_per_object=1",
    "zero_shot.attempts=1",
    "device=cpu",
    "drawer.steps=20",
    "drawer.periodic_eval_episodes=1",
    "drawer.evaluation_episodes=2",
    "drawer.play.episodes=2",
    "drawer.play.collect.frames_per_episode=160",
];

/// `vapo experiment CLAIM` in `dir` on the tiny stages, with `extra` settings and `flags`.
fn experiment(dir: &Path, claim: &str, extra: &[&str], flags: &[&str]) -> std::process::Output {
    let mut args = vec![
        "experiment",
        claim,
        "--seeds",
        "1",
        "--out",
        path(dir),
        "--json",
    ];
    args.extend_from_slice(flags);
    for item in TINY.iter().chain(extra) {
        args.extend_from_slice(&["--set", item]);
    }
    run(&args)
}

fn ok(out: std::process::Output) -> Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    last_json(&out)
}

fn read_json(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// Every file under `dir` but the experiment's own records, with its bytes.
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(folder) = stack.pop() {
        for entry in std::fs::read_dir(&folder).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let name = path.strip_prefix(dir).unwrap().display().to_string();
                if !["stages.json", "summary.json", "report.md"].contains(&name.as_str()) {
                    out.insert(name, std::fs::read(&path).unwrap());
                }
            }
        }
    }
    out
}

fn actions(summary: &Value) -> BTreeMap<String, String> {
    summary["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|row| {
            let name = row["name"].as_str().unwrap().to_string();
            (name, row["last"].as_str().unwrap().to_string())
        })
        .collect()
}

#[test]
fn an_experiment_reports_its_runs_reuses_them_and_reruns_only_what_a_change_touches() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("exp");
    // Play collected by hand with the experiment's settings and linked in is adopted.
    let play = tmp.path().join("play");
    collect_small(&play);
    std::fs::create_dir_all(&dir).unwrap();
    std::os::unix::fs::symlink(&play, dir.join("play")).unwrap();

    let printed = ok(experiment(&dir, "all", &[], &[]));
    assert_eq!(
        printed["stages_run"].as_u64().unwrap() + 1,
        printed["stages"].as_u64().unwrap()
    );
    assert_eq!(
        actions(&read_json(&dir.join("summary.json")))["play"],
        "adopted"
    );
    let summary = read_json(&dir.join("summary.json"));
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();

    // The lift-seen figures are those of the runs' own files.
    let lift = &summary["lift"][0];
    assert_eq!(lift["claim"], "lift-seen");
    let evals = read_json(&dir.join("lift-seen/vapo-seed0/evals.json"));
    let first_at = |threshold: f64| {
        evals
            .as_array()
            .unwrap()
            .iter()
            .find(|e| e["success_rate"].as_f64().unwrap() >= threshold)
            .map_or(Value::Null, |e| e["step"].clone())
    };
    assert_eq!(lift["vapo"]["steps_to"][0]["per_seed"][0], first_at(0.5));
    assert_eq!(lift["vapo"]["steps_to"][1]["per_seed"][0], first_at(0.6));
    // VAPO's curve against local-SAC's, evaluation by evaluation (one seed each).
    let rates = |method: &str| -> Vec<f64> {
        read_json(&dir.join(format!("lift-seen/{method}-seed0/evals.json")))
            .as_array()
            .unwrap()
            .iter()
            .map(|e| e["success_rate"].as_f64().unwrap())
            .collect()
    };
    let (vapo_rates, local_rates) = (rates("vapo"), rates("local-sac"));
    let points = vapo_rates.len().min(local_rates.len());
    let at_or_above = (0..points)
        .filter(|&i| vapo_rates[i] >= local_rates[i])
        .count();
    assert!(points > 1, "{vapo_rates:?}");
    assert_eq!(lift["standing"]["points"], points);
    assert_eq!(lift["standing"]["at_or_above"], at_or_above);
    let standing_text = format!("at or above local-SAC's at {at_or_above} of {points} evaluations");
    assert!(report.contains(&standing_text), "{report}");
    let final_eval = read_json(&dir.join("lift-seen/eval/vapo-seed0.json"));
    assert_eq!(
        lift["vapo"]["success"]["mean"],
        final_eval["report"]["success_rate"]
    );
    let objects: Vec<&str> = lift["per_object"]
        .as_array()
        .unwrap()
        .iter()
        .map(|row| row["object"].as_str().unwrap())
        .collect();
    assert_eq!(objects, ["hammer_1", "marker"]);
    assert!(dir.join("lift-seen/learning_curves.png").is_file());
    assert_eq!(summary["lift"][1]["claim"], "lift-unseen");
    assert_eq!(summary["lift"][1]["objects"], "flashlight,screwdriver_1");
    let zero_shot = &summary["zero_shot"]["sets"][0];
    assert_eq!(zero_shot["objects"], 2);
    let lifted = read_json(&dir.join("zero-shot/unseen/local-sac-seed0.json"));
    assert_eq!(
        zero_shot["local_sac"]["objects_lifted"]["mean"].as_f64(),
        lifted["report"]["objects_lifted"].as_f64()
    );
    // One seed pair: the paired difference is that pair's, its interval that one value.
    let vapo_lifted = read_json(&dir.join("zero-shot/unseen/vapo-seed0.json"));
    let difference = vapo_lifted["report"]["objects_lifted"].as_f64().unwrap()
        - lifted["report"]["objects_lifted"].as_f64().unwrap();
    for bound in ["value", "low", "high"] {
        assert_eq!(
            zero_shot["lifted_difference"][bound].as_f64(),
            Some(difference)
        );
    }
    assert!(
        report.contains(&format!(
            "paired by seed (bootstrap 95 % over seeds): {difference:.1} [{difference:.1}, {difference:.1}]"
        )),
        "{report}"
    );
    // The drawer claim: its own play and models, its runs evaluated on drawer scenes.
    let drawer = &summary["drawer"];
    assert_eq!(drawer["episodes"], 2);
    for method in ["vapo", "local-sac"] {
        let final_eval = read_json(&dir.join(format!("drawer/eval/{method}-seed0.json")));
        assert_eq!(final_eval["report"]["episodes"], 2);
        assert!(final_eval.get("selection").is_none(), "{final_eval}");
        let key = method.replace('-', "_");
        assert_eq!(
            drawer[&key]["success"]["mean"],
            final_eval["report"]["success_rate"]
        );
        let run_file = read_json(&dir.join(format!("drawer/{method}-seed0/run.json")));
        assert_eq!(run_file["config"]["env"]["task"], "drawer");
        // Recorded relative to the run, so that the experiment can be moved or copied.
        assert_eq!(run_file["models"]["static_model"], "../static_model");
    }
    let stages = actions(&summary);
    for stage in [
        "drawer/play",
        "drawer/labels",
        "drawer/static_model",
        "drawer/gripper_model",
    ] {
        assert!(stages.contains_key(stage), "{stage}: {stages:?}");
    }
    for text in [
        "## lift-seen",
        "## lift-unseen",
        "## zero-shot",
        "## drawer",
        "0.90 (VAPO)",
        "13 of 15",
        "0.84 (VAPO), 0.52 (local-SAC)",
        "drawer/learning_curves.png",
        "lift-seen/learning_curves.png",
        "vapo experiment all --out",
    ] {
        assert!(report.contains(text), "report.md lacks {text:?}:\n{report}");
    }
    let per_seed = |method: &str| {
        let steps: Vec<String> = lift[method]["steps_trained"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s.as_u64().unwrap().to_string())
            .collect();
        steps.join(", ")
    };
    let steps_row = format!(
        "| env steps trained, per seed | 400k | {} | {} |",
        per_seed("vapo"),
        per_seed("local_sac")
    );
    assert!(
        report.contains(&steps_row),
        "report.md lacks {steps_row:?}:\n{report}"
    );
    assert!(dir.join("experiment.toml").is_file());

    // A rerun reuses every stage and rewrites none of their files.
    let before = files(&dir);
    let again = ok(experiment(&dir, "all", &[], &[]));
    assert_eq!(again["stages_run"], 0);
    let summary = read_json(&dir.join("summary.json"));
    assert!(actions(&summary).values().all(|a| a == "reused"));
    assert_eq!(files(&dir), before);

    // More policy steps continue the lift-seen runs; a changed policy setting reruns them,
    // and their evaluations after them, but nothing before.
    ok(experiment(&dir, "lift-seen", &["policy.steps=30"], &[]));
    let continued = actions(&read_json(&dir.join("summary.json")));
    assert_eq!(continued["lift-seen/vapo-seed0"], "continued");
    assert_eq!(continued["lift-seen/eval/vapo-seed0"], "reran");
    let trained = &read_json(&dir.join("summary.json"))["lift"][0]["vapo"]["steps_trained"][0];
    assert!(trained.as_u64().unwrap() >= 30, "{trained}");

    // Two runs at once (--jobs 2) train and evaluate as they would one after another:
    // retrained alone, a run gives the same files, so its evaluation is reused; evaluated
    // alone, a run gives the same report. `--rerun lift-seen` lets the claim's stages be
    // removed however long they took.
    let changed_policy = ["policy.steps=30", "policy.run.sac.batch_size=8"];
    ok(experiment(
        &dir,
        "lift-seen",
        &changed_policy,
        &["--jobs", "2", "--rerun", "lift-seen"],
    ));
    let changed = actions(&read_json(&dir.join("summary.json")));
    let together = files(&dir);
    std::fs::remove_dir_all(dir.join("lift-seen/vapo-seed0")).unwrap();
    let evaluation = "lift-seen/eval/local-sac-seed0.json";
    std::fs::remove_file(dir.join(evaluation)).unwrap();
    ok(experiment(&dir, "lift-seen", &changed_policy, &[]));
    let alone = actions(&read_json(&dir.join("summary.json")));
    assert_eq!(alone["lift-seen/vapo-seed0"], "ran");
    assert_eq!(alone["lift-seen/eval/vapo-seed0"], "reused");
    assert_eq!(alone["lift-seen/eval/local-sac-seed0"], "ran");
    let metrics = "lift-seen/vapo-seed0/metrics.csv";
    assert_eq!(files(&dir)[metrics], together[metrics]);
    assert_eq!(files(&dir)[evaluation], together[evaluation]);
    for stage in ["play", "labels", "static_model", "gripper_model"] {
        assert_eq!(changed[stage], "reused", "{stage}");
    }
    for stage in [
        "lift-seen/vapo-seed0",
        "lift-seen/local-sac-seed0",
        "lift-seen/eval/vapo-seed0",
        "lift-seen/eval/local-sac-seed0",
    ] {
        assert_eq!(changed[stage], "reran", "{stage}");
    }
    let after = files(&dir);
    for file in [
        "play/manifest.json",
        "labels/split.json",
        "static_model/checkpoint.json",
    ] {
        assert_eq!(after[file], before[file], "{file}");
    }
    let run_file = read_json(&dir.join("lift-seen/vapo-seed0/run.json"));
    assert_eq!(run_file["config"]["sac"]["batch_size"], 8);

    // Linked play data of other settings is never removed: the experiment stops.
    let linked = experiment(&dir, "lift-seen", &["play.seed=6"], &[]);
    assert!(!linked.status.success());
    let stderr = String::from_utf8_lossy(&linked.stderr);
    assert!(stderr.contains("is a link to data"), "{stderr}");
    assert!(
        stderr.contains("collected with seed 5, the experiment's seed is 6"),
        "{stderr}"
    );
    assert!(play.join("manifest.json").is_file());

    // An unknown key is refused by name before anything runs.
    let refused = experiment(&dir, "lift-seen", &["policy.run.sac.no_such_key=1"], &[]);
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("no_such_key"), "{stderr}");
    let invalid = experiment(&dir, "lift-seen", &["policy.steps=0"], &[]);
    assert!(String::from_utf8_lossy(&invalid.stderr).contains("policy.steps"));

    // A copy of the experiment is reused where it lies: its records name its inputs
    // relative to it.
    let copy = tmp.path().join("copy");
    copy_tree(&dir, &copy);
    let reused = ok(experiment(&copy, "lift-seen", &changed_policy, &[]));
    assert_eq!(reused["stages_run"], 0, "{reused}");

    // An out-of-date stage that took over a minute is not removed unasked: the experiment
    // says which and why, and stops with nothing changed.
    let stages_file = copy.join("stages.json");
    let mut stages = read_json(&stages_file);
    stages["static_model"]["wall_s"] = 3600.0.into();
    std::fs::write(&stages_file, serde_json::to_vec_pretty(&stages).unwrap()).unwrap();
    let before = files(&copy);
    let mut other_model = changed_policy.to_vec();
    other_model.push("static_model.run.max_validation_frames=9");
    let stopped = experiment(&copy, "lift-seen", &other_model, &[]);
    assert!(!stopped.status.success());
    let stderr = String::from_utf8_lossy(&stopped.stderr);
    for needle in [
        "stopped, nothing changed",
        "static_model (trained with other settings; made in 60 min)",
        "--rerun static_model",
    ] {
        assert!(stderr.contains(needle), "{needle}: {stderr}");
    }
    assert_eq!(files(&copy), before);

    // A damaged policy record stops the experiment at that stage, before its evaluation
    // (a later stage) is touched.
    let metrics = copy.join("lift-seen/vapo-seed0/metrics.csv");
    let text = std::fs::read_to_string(&metrics).unwrap();
    std::fs::write(&metrics, text.replacen("step,", "stop,", 1)).unwrap();
    let damaged = experiment(&copy, "lift-seen", &changed_policy, &[]);
    assert!(!damaged.status.success());
    let stderr = String::from_utf8_lossy(&damaged.stderr);
    assert!(stderr.contains("metrics.csv"), "{stderr}");
    assert!(copy.join("lift-seen/eval/vapo-seed0.json").is_file());
    assert_eq!(read_json(&stages_file), stages);
}

/// Copies `from` to `to`, links as links.
fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let (source, target) = (entry.path(), to.join(entry.file_name()));
        let kind = entry.file_type().unwrap();
        if kind.is_symlink() {
            std::os::unix::fs::symlink(std::fs::read_link(&source).unwrap(), &target).unwrap();
        } else if kind.is_dir() {
            copy_tree(&source, &target);
        } else {
            std::fs::copy(&source, &target).unwrap();
        }
    }
}

#[test]
fn given_models_and_a_seed_list_train_those_seeds_on_those_models_and_the_report_tests_them() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("exp");
    let (static_model, gripper_model) = (shipped("static_model"), shipped("gripper_model"));
    let mut args = vec![
        "experiment",
        "lift-seen",
        "--seeds",
        "5,3",
        "--out",
        path(&dir),
    ];
    args.extend_from_slice(&["--static-model", path(&static_model)]);
    args.extend_from_slice(&["--gripper-model", path(&gripper_model), "--json"]);
    for item in TINY {
        args.extend_from_slice(&["--set", item]);
    }
    ok(run(&args));
    assert!(!dir.join("play").exists() && !dir.join("static_model").exists());
    let summary = read_json(&dir.join("summary.json"));
    let stages = actions(&summary);
    assert_eq!(stages.len(), 8, "4 runs and their evaluations: {stages:?}");
    assert!(stages.keys().all(|name| name.starts_with("lift-seen/")));
    let lift = &summary["lift"][0];
    for (method, folder) in [("vapo", "vapo"), ("local_sac", "local-sac")] {
        assert_eq!(lift[method]["seeds"], serde_json::json!([5, 3]));
        for seed in [5, 3] {
            let (recorded, _) = vapo_agent::policy_run::recorded_setup(
                &dir.join(format!("lift-seen/{folder}-seed{seed}")),
            )
            .unwrap();
            assert_eq!(recorded.seed, seed);
        }
        let pooled = &lift[method]["pooled_counts"];
        assert_eq!(pooled[1], 4, "2 seeds x 2 objects x 1 episode: {pooled}");
    }
    let run_file = read_json(&dir.join("lift-seen/vapo-seed3/run.json"));
    let recorded = Path::new(run_file["models"]["static_model"].as_str().unwrap());
    assert!(recorded.is_absolute());
    assert_eq!(
        recorded.canonicalize().unwrap(),
        static_model.canonicalize().unwrap()
    );
    assert_eq!(lift["comparison"]["sooner"].as_array().unwrap().len(), 2);
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(
        report.contains("Policy seeds 5, 3 (2 per method"),
        "{report}"
    );
    assert!(report.contains("one-sided p") && report.contains("Wilson 95 %"));

    // A model of the other camera is refused by its key, before anything is trained.
    let other = tmp.path().join("other");
    let mut args = vec!["experiment", "lift-seen", "--out", path(&other)];
    args.extend_from_slice(&["--static-model", path(&gripper_model)]);
    args.extend_from_slice(&["--gripper-model", path(&gripper_model)]);
    let out = run(&args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("lift_models.static_model"), "{stderr}");
    assert!(!other.join("lift-seen").exists());
}
