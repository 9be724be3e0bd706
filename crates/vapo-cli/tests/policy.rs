//! `vapo train-policy`, `vapo eval` and `vapo tidy-up`: run files, the summary, an
//! interrupted run resumed to the same metrics byte for byte (lift and drawer), evaluation,
//! the scripted row, the tidy-up report and its videos, refusals.
//!
//! The runs use the shipped affordance models, whose centres are real detections (no drawer
//! model is shipped: the drawer runs use them too, which is all their files and resume need);
//! a one-epoch static model trained on a small play set is the model trained further under a
//! run. That the approach and the pull open the drawer from the handle's true centre is
//! vapo-agent's test of the scripted drawer row.

mod common;

use std::path::Path;

use common::{collect_and_label, copy_shipped_models, last_json, path, run, vapo};

/// Where [`models`] puts the one-epoch static model.
const TINY_STATIC: &str = "tiny-static";

/// The shipped models in `dir/static` and `dir/gripper`, labels in `dir/labels` and a
/// one-epoch static model trained on them in `dir/TINY_STATIC`.
fn models(dir: &Path) {
    copy_shipped_models(dir);
    let (_, labels) = collect_and_label(dir);
    vapo(&[
        "train-affordance",
        "--data",
        path(&labels),
        "--camera",
        "static",
        "--out",
        path(&dir.join(TINY_STATIC)),
        "--epochs",
        "1",
        "--set",
        "max_validation_frames=8",
        "--device",
        "cpu",
    ]);
}

const SMALL: [&str; 8] = [
    "--set",
    "sac.learning_starts=30",
    "--set",
    "sac.batch_size=16",
    "--set",
    "eval_every_steps=60",
    "--set",
    "checkpoint_every_steps=25",
];
const LIFT: [&str; 2] = ["--objects", "hammer_1,marker"];
const DRAWER: [&str; 2] = ["--task", "drawer"];

/// The trainer file checkpoint.json names.
fn current_checkpoint(run_dir: &Path) -> String {
    let record: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run_dir.join("checkpoint.json")).unwrap()).unwrap();
    record["file"].as_str().unwrap().to_string()
}

/// A copy of the run directory `from` (its files are all at the top).
fn copy_run(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), to.join(entry.file_name())).unwrap();
    }
}

/// `vapo eval --run RUN` on one object, whatever its exit status.
fn eval_run(run_dir: &Path) -> std::process::Output {
    run(&[
        "eval",
        "--run",
        path(run_dir),
        "--objects",
        "marker",
        "--episodes-per-object",
        "1",
        "--json",
    ])
}

fn train(dir: &Path, out: &str, steps: &str, task: &[&str]) -> serde_json::Value {
    let (static_model, gripper_model) = (dir.join("static"), dir.join("gripper"));
    let mut args = vec![
        "train-policy",
        "--agent",
        "vapo",
        "--static-model",
        path(&static_model),
        "--gripper-model",
        path(&gripper_model),
        "--steps",
        steps,
        "--seed",
        "4",
        "--device",
        "cpu",
        "--json",
    ];
    let out = dir.join(out);
    args.extend_from_slice(&["--out", path(&out)]);
    args.extend_from_slice(&SMALL);
    args.extend_from_slice(task);
    last_json(&vapo(&args))
}

/// Trains `PREFIX-whole` to 120 steps, and `PREFIX-half` to 60 then resumed to 120; asserts
/// that both wrote the same files. Returns the whole run's summary and current checkpoint.
/// `behind`: where to keep a copy of the half run as it stood before the resume.
fn resumed_equals_whole(
    dir: &Path,
    prefix: &str,
    task: &[&str],
    behind: Option<&Path>,
) -> (serde_json::Value, String) {
    let whole = train(dir, &format!("{prefix}-whole"), "120", task);
    assert!(whole["steps"].as_u64().unwrap() >= 120);
    let run_dir = dir.join(format!("{prefix}-whole"));
    let checkpoint = current_checkpoint(&run_dir);
    let half = train(dir, &format!("{prefix}-half"), "60", task);
    assert!(half["steps"].as_u64().unwrap() < whole["steps"].as_u64().unwrap());
    let half_dir = dir.join(format!("{prefix}-half"));
    if let Some(behind) = behind {
        copy_run(&half_dir, behind);
    }
    let resumed = last_json(&vapo(&[
        "train-policy",
        "--resume",
        path(&half_dir),
        "--steps",
        "120",
        "--json",
    ]));
    assert_eq!(resumed["steps"], whole["steps"]);
    assert_eq!(current_checkpoint(&half_dir), checkpoint);
    for file in ["metrics.csv", "evals.json", "checkpoint.json", &checkpoint] {
        assert_eq!(
            std::fs::read(run_dir.join(file)).unwrap(),
            std::fs::read(half_dir.join(file)).unwrap(),
            "{prefix}: {file} differs after the resume"
        );
    }
    (whole, checkpoint)
}

/// Asserts that a `vapo` call fails with a message naming every needle.
fn fails_naming(args: &[&str], needles: &[&str]) {
    let out = run(args);
    let message = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{args:?} succeeded");
    for needle in needles {
        assert!(message.contains(needle), "{needle}: {message}");
    }
}

#[test]
fn a_resumed_policy_run_writes_the_uninterrupted_runs_metrics_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    models(dir.path());

    // The half run as it stood before the resume, for the interrupted-checkpoint checks.
    let behind = dir.path().join("lift-behind");
    let (whole, checkpoint) = resumed_equals_whole(dir.path(), "lift", &LIFT, Some(&behind));
    for key in [
        "steps",
        "episodes",
        "train_success_rate",
        "eval_success_rate",
        "wall_s",
    ] {
        assert!(whole.get(key).is_some(), "{key} missing: {whole}");
    }
    let run_dir = dir.path().join("lift-whole");
    for file in [
        "run.json",
        "checkpoint.json",
        "evals.json",
        "metrics.csv",
        "learning_curve.png",
    ] {
        assert!(run_dir.join(file).exists(), "{file}");
    }
    let half_dir = dir.path().join("lift-half");

    let evaluated = last_json(&vapo(&[
        "eval",
        "--run",
        path(&run_dir),
        "--objects",
        "hammer_1,marker",
        "--episodes-per-object",
        "1",
        "--json",
    ]));
    assert_eq!(evaluated["episodes"], 2);
    assert_eq!(evaluated["policy"], "trained");
    assert_eq!(evaluated["task"], "lift");
    let objects: Vec<&str> = evaluated["per_object"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["name"].as_str().unwrap())
        .collect();
    assert_eq!(objects, ["hammer_1", "marker"]);
    tidy_up_on(dir.path(), &run_dir);
    exported_policy_on(dir.path(), &run_dir, &evaluated);

    // Evaluations read a run beside other readers, never beside its training.
    let reader = vapo_io::lock::DirLock::share(&run_dir).unwrap();
    let beside_reader = eval_run(&run_dir);
    assert!(
        beside_reader.status.success(),
        "{}",
        String::from_utf8_lossy(&beside_reader.stderr)
    );
    let resumed = run(&[
        "train-policy",
        "--resume",
        path(&run_dir),
        "--steps",
        "1000",
    ]);
    let message = String::from_utf8_lossy(&resumed.stderr);
    assert!(
        !resumed.status.success() && message.contains("is being read"),
        "{message}"
    );
    drop(reader);
    let writer = vapo_io::lock::DirLock::acquire(&run_dir).unwrap();
    let refused = eval_run(&run_dir);
    let message = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success() && message.contains("in use by another writer"),
        "{message}"
    );
    drop(writer);

    // A run with no checkpoint yet is refused by eval and tidy-up, not scored as if its
    // initial weights were trained.
    let created = dir.path().join("created");
    std::fs::create_dir_all(&created).unwrap();
    std::fs::copy(run_dir.join("run.json"), created.join("run.json")).unwrap();
    let tidied = run(&[
        "tidy-up",
        "--run",
        path(&created),
        "--objects",
        "seen",
        "--scenes",
        "1",
    ]);
    for untrained in [eval_run(&created), tidied] {
        let message = String::from_utf8_lossy(&untrained.stderr);
        assert!(!untrained.status.success(), "{message}");
        assert!(
            message.contains(path(&created)) && message.contains("no checkpoint"),
            "{message}"
        );
    }

    // The scripted row evaluates the affordance models alone, repeatably.
    let scripted = || {
        last_json(&vapo(&[
            "eval",
            "--scripted",
            "--static-model",
            path(&dir.path().join("static")),
            "--gripper-model",
            path(&dir.path().join("gripper")),
            "--objects",
            "hammer_1,marker",
            "--episodes-per-object",
            "1",
            "--device",
            "cpu",
            "--json",
        ]))
    };
    let row = scripted();
    assert_eq!(row["policy"], "scripted");
    assert_eq!(row["episodes"], 2);
    assert!(row["steps"].is_null());
    assert_eq!(row, scripted());
    let no_model = run(&["eval", "--scripted", "--objects", "marker"]);
    assert!(!no_model.status.success());
    assert!(String::from_utf8_lossy(&no_model.stderr).contains("--static-model"));
    // The scripted row's method is chosen, never read off the models given.
    let (static_model, gripper_model) = (dir.path().join("static"), dir.path().join("gripper"));
    let static_only = [
        "eval",
        "--scripted",
        "--static-model",
        path(&static_model),
        "--objects",
        "marker",
    ];
    fails_naming(&static_only, &["--gripper-model", "--agent local-sac"]);
    fails_naming(
        &[
            &static_only[..],
            &[
                "--agent",
                "local-sac",
                "--gripper-model",
                path(&gripper_model),
            ],
        ]
        .concat(),
        &["local-sac", "drop --gripper-model"],
    );

    // The drawer task: the same files, an exact resume, evaluation on drawer scenes.
    let (drawer, _) = resumed_equals_whole(dir.path(), "drawer", &DRAWER, None);
    let drawer_dir = dir.path().join("drawer-whole");
    let run_file: serde_json::Value =
        serde_json::from_slice(&std::fs::read(drawer_dir.join("run.json")).unwrap()).unwrap();
    assert_eq!(run_file["config"]["env"]["task"], "drawer");
    assert_eq!(run_file["config"]["env"]["scene"]["kind"], "drawer");
    assert!(run_file["config"].get("objects").is_none(), "{run_file}");
    assert!(drawer["episodes"].as_u64().unwrap() > 0);
    let evaluated = last_json(&vapo(&[
        "eval",
        "--run",
        path(&drawer_dir),
        "--episodes",
        "2",
        "--json",
    ]));
    assert_eq!(evaluated["task"], "drawer");
    assert_eq!(evaluated["episodes"], 2);
    let rate = evaluated["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&rate));
    fails_naming(
        &["eval", "--run", path(&drawer_dir), "--objects", "marker"],
        &["drawer task", "--episodes"],
    );
    fails_naming(
        &["eval", "--run", path(&run_dir), "--episodes", "2"],
        &["lift task", "--objects"],
    );
    // The drawer's scripted row.
    let static_model = dir.path().join("static");
    let scripted_drawer = [
        "eval",
        "--scripted",
        "--task",
        "drawer",
        "--agent",
        "local-sac",
        "--static-model",
        path(&static_model),
        "--device",
        "cpu",
    ];
    let pulled = last_json(&vapo(
        &[&scripted_drawer[..], &["--episodes", "2", "--json"]].concat(),
    ));
    assert_eq!(pulled["policy"], "scripted");
    assert_eq!(pulled["task"], "drawer");
    assert_eq!(pulled["episodes"], 2);
    let successes = pulled["successes"].as_u64().unwrap();
    assert_eq!(pulled["success_rate"], successes as f64 / 2.0, "{pulled}");
    fails_naming(
        &[&scripted_drawer[..], &["--objects", "marker"]].concat(),
        &["scripted row", "drawer task", "--episodes"],
    );
    // Lift-only settings on a drawer run are refused by name.
    let refused_dir = dir.path().join("refused");
    let new_drawer = |extra: &[&str]| {
        let mut args = vec![
            "train-policy",
            "--agent",
            "local-sac",
            "--static-model",
            path(&static_model),
            "--steps",
            "10",
            "--out",
        ];
        args.push(path(&refused_dir));
        args.extend_from_slice(extra);
        args.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let drawer_config = ["--set", "env.task=drawer", "--set", "env.scene.kind=drawer"];
    for (extra, needles) in [
        (
            &["--task", "drawer", "--objects", "marker"][..],
            &["--objects", "handle"][..],
        ),
        (
            &[&drawer_config[..], &["--set", "objects=marker"]].concat()[..],
            &["`objects`", "handle"],
        ),
        (
            &["--task", "drawer", "--set", "env.lift.hold_seconds=1"],
            &["env.lift", "lift-only"],
        ),
        (
            &["--task", "drawer", "--set", "env.action_mode=pickup"],
            &["env.action_mode", "relative"],
        ),
        (&["--set", "env.task=drawer"], &["env.scene.kind"]),
    ] {
        let args = new_drawer(extra);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        fails_naming(&args, needles);
    }
    assert!(!refused_dir.exists());
    // A missing affordance model is refused before the run's directory is made.
    let nothing = dir.path().join("nothing");
    fails_naming(
        &[
            "train-policy",
            "--static-model",
            path(&nothing),
            "--steps",
            "10",
            "--out",
            path(&refused_dir),
        ],
        &[path(&nothing)],
    );
    assert!(!refused_dir.exists());

    // A second run into the same directory and a resume of nothing are refused by name.
    let again = run(&[
        "train-policy",
        "--static-model",
        path(&dir.path().join("static")),
        "--steps",
        "10",
        "--out",
        path(&run_dir),
    ]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("holds a run already"));
    let missing = run(&[
        "train-policy",
        "--resume",
        path(&dir.path().join("nothing")),
        "--steps",
        "10",
    ]);
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("run.json"));

    // A damaged trainer file and a lost checkpoint.json are refused by name; neither restarts
    // the run.
    let resume = || {
        run(&[
            "train-policy",
            "--resume",
            path(&half_dir),
            "--steps",
            "200",
        ])
    };
    let refused = |needles: &[&str]| {
        let out = resume();
        let message = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(!out.status.success(), "{message}");
        for needle in needles {
            assert!(message.contains(needle), "{needle}: {message}");
        }
    };
    let trainer = half_dir.join(&checkpoint);
    let pristine = common::flip_64_bytes(&trainer);
    refused(&[&checkpoint, "SHA-256", "checkpoint.json"]);
    std::fs::write(&trainer, &pristine).unwrap();
    let record = half_dir.join("checkpoint.json");
    let saved = std::fs::read(&record).unwrap();
    std::fs::remove_file(&record).unwrap();
    refused(&["checkpoint.json: missing", &checkpoint]);
    std::fs::write(&record, &saved).unwrap();

    // evals.json and metrics.csv truncated or edited are refused by name.
    for (name, damage) in [
        ("evals.json", "truncated"),
        ("evals.json", "edited"),
        ("metrics.csv", "truncated"),
    ] {
        let file = half_dir.join(name);
        let pristine = std::fs::read(&file).unwrap();
        let damaged = match damage {
            "truncated" => pristine[..pristine.len() - 10].to_vec(),
            _ => String::from_utf8(pristine.clone())
                .unwrap()
                .replacen("\"step\": 0,", "\"step\": 1,", 1)
                .into_bytes(),
        };
        assert_ne!(damaged, pristine);
        std::fs::write(&file, &damaged).unwrap();
        refused(&[name, "SHA-256", "checkpoint.json"]);
        std::fs::write(&file, &pristine).unwrap();
    }
    // A run stopped after writing a later checkpoint's evals.json and metrics.csv, before its
    // checkpoint.json: their part up to its checkpoint is what checkpoint.json records.
    for name in ["evals.json", "metrics.csv"] {
        std::fs::copy(run_dir.join(name), behind.join(name)).unwrap();
    }
    let stopped = eval_run(&behind);
    assert!(
        stopped.status.success(),
        "{}",
        String::from_utf8_lossy(&stopped.stderr)
    );
    // `vapo compare` reads such a run (or one still training) at its checkpoint too.
    let compared = last_json(&vapo(&["compare", path(&behind), "--json"]));
    let method = &compared["methods"][0];
    assert_eq!(method["method"], "vapo");
    let trained = method["steps_trained"][0].as_u64().unwrap();
    let later: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(run_dir.join("evals.json")).unwrap()).unwrap();
    let committed: Vec<f64> = later
        .iter()
        .filter(|e| e["step"].as_u64().unwrap() <= trained)
        .map(|e| e["success_rate"].as_f64().unwrap())
        .collect();
    assert!(committed.len() < later.len(), "{compared}");
    let mean: Vec<f64> = method["mean"]
        .as_array()
        .unwrap()
        .iter()
        .map(|point| point[1].as_f64().unwrap())
        .collect();
    assert_eq!(mean, committed);
    assert!(compared["standing"].is_null(), "one method: {compared}");
    let plot = dir.path().join("curves.png");
    vapo(&[
        "compare",
        path(&run_dir),
        path(&behind),
        "--plot",
        path(&plot),
    ]);
    assert!(image::open(&plot).is_ok());
    fails_naming(
        &["compare", path(&run_dir), path(&drawer_dir)],
        &[path(&run_dir), path(&drawer_dir), "one task"],
    );
    let inside = run_dir.join("curves.png");
    fails_naming(
        &["compare", path(&run_dir), "--plot", path(&inside)],
        &["refusing to write inside"],
    );
    // A checkpoint.json without the checksums of the records it commits is refused.
    let mut unchecked: serde_json::Value = serde_json::from_slice(&saved).unwrap();
    unchecked
        .as_object_mut()
        .unwrap()
        .remove("records_sha256")
        .expect("checkpoint.json records evals.json and metrics.csv");
    std::fs::write(&record, serde_json::to_vec_pretty(&unchecked).unwrap()).unwrap();
    let unchecked_eval = eval_run(&half_dir);
    let message = String::from_utf8_lossy(&unchecked_eval.stderr);
    assert!(!unchecked_eval.status.success());
    assert!(message.contains("records_sha256"), "{message}");
    std::fs::write(&record, &saved).unwrap();
    // A run's affordance model trained further is refused by name.
    let tiny_static = dir.path().join(TINY_STATIC);
    let on_tiny = dir.path().join("on-tiny");
    vapo(
        &[
            &["train-policy", "--agent", "local-sac", "--static-model"][..],
            &[path(&tiny_static), "--steps", "30", "--out", path(&on_tiny)],
            &["--device", "cpu"],
            &SMALL,
        ]
        .concat(),
    );
    vapo(&[
        "train-affordance",
        "--data",
        path(&dir.path().join("labels")),
        "--camera",
        "static",
        "--resume",
        path(&tiny_static),
        "--epochs",
        "2",
        "--device",
        "cpu",
    ]);
    fails_naming(
        &["train-policy", "--resume", path(&on_tiny), "--steps", "60"],
        &["static_model", "trained further"],
    );
}

/// `vapo tidy-up` with the lift run: one table of two objects and its GIF, capped small; a
/// missing run and bad arguments are refused.
fn tidy_up_on(dir: &Path, run_dir: &Path) {
    let videos = dir.join("tidy-videos");
    let tidy = |extra: &[&str]| {
        let mut args = vec![
            "tidy-up",
            "--run",
            path(run_dir),
            "--objects",
            "hammer_1,marker,flashlight",
            "--scenes",
            "1",
            "--seed",
            "2",
            "--set",
            "objects_per_scene=2",
            "--set",
            "policy_steps_per_object=5",
            "--set",
            "max_attempts_per_object=2",
            "--json",
        ];
        args.extend_from_slice(extra);
        run(&args)
    };
    let out = tidy(&["--video", path(&videos)]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = last_json(&out);
    assert_eq!(report["method"], "vapo");
    let scene = &report["scenes"][0];
    assert_eq!(scene["placed"], 2);
    let cleared = scene["cleared"].as_u64().unwrap();
    let left = scene["left_on_table"].as_array().unwrap().len() as u64;
    let fell = scene["fell_off"].as_array().unwrap().len() as u64;
    assert_eq!(cleared + left + fell, 2, "{scene}");
    assert!(scene["policy_steps"].as_u64().unwrap() <= 10, "{scene}");
    assert!(scene["attempts"].as_u64().unwrap() <= 4, "{scene}");
    let stop = scene["stop"].as_str().unwrap();
    assert!(
        [
            "table_clear",
            "step_cap",
            "detection_failures",
            "attempt_cap"
        ]
        .contains(&stop),
        "{stop}"
    );
    assert_eq!(report["totals"]["placed"], 2);
    assert!(videos.join("scene_00.gif").is_file());

    let refused = |out: std::process::Output, needle: &str| {
        let message = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(!out.status.success(), "{needle}: {message}");
        assert!(message.contains(needle), "{needle}: {message}");
    };
    refused(
        run(&["tidy-up", "--run", path(&dir.join("no-run"))]),
        "run.json",
    );
    refused(tidy(&["--set", "bogus=1"]), "bogus");
    let tidy_only = |extra: &[&str]| {
        let mut args = vec!["tidy-up", "--run", path(run_dir)];
        args.extend_from_slice(extra);
        run(&args)
    };
    refused(tidy_only(&["--scenes", "0"]), "--scenes");
    refused(
        tidy_only(&["--objects", "no_such_object"]),
        "no_such_object",
    );
}

/// `vapo export-policy` of the lift run: the exported policy scores as the run does in `vapo
/// eval` (`run_eval`, its summary on hammer_1 and marker) and in `vapo tidy-up`, on the run's
/// models only, and a damaged weights file or a second export into the same folder is refused.
fn exported_policy_on(dir: &Path, run_dir: &Path, run_eval: &serde_json::Value) {
    let exported = dir.join("exported");
    let summary = last_json(&vapo(&[
        "export-policy",
        "--run",
        path(run_dir),
        "--out",
        path(&exported),
        "--json",
    ]));
    assert_eq!(summary["steps"], run_eval["steps"]);
    let checkpoint = std::fs::metadata(run_dir.join(current_checkpoint(run_dir)))
        .unwrap()
        .len();
    assert!(
        summary["weights_bytes"].as_u64().unwrap() * 4 < checkpoint,
        "{summary}, checkpoint {checkpoint} bytes"
    );
    for file in [
        "policy.json",
        "policy.safetensors",
        "run.json",
        "metrics.csv",
    ] {
        assert!(exported.join(file).is_file(), "{file}");
    }
    let (static_model, gripper_model) = (dir.join("static"), dir.join("gripper"));
    let eval = |static_model: &Path| {
        run(&[
            "eval",
            "--policy",
            path(&exported),
            "--static-model",
            path(static_model),
            "--gripper-model",
            path(&gripper_model),
            "--objects",
            "hammer_1,marker",
            "--episodes-per-object",
            "1",
            "--device",
            "cpu",
            "--json",
        ])
    };
    let out = eval(&static_model);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(&last_json(&out), run_eval);

    let tidy = |policy: &[&str]| {
        let mut args = vec![
            "tidy-up",
            "--objects",
            "hammer_1,marker,flashlight",
            "--scenes",
            "1",
            "--seed",
            "3",
            "--set",
            "objects_per_scene=2",
            "--set",
            "policy_steps_per_object=5",
            "--json",
        ];
        args.extend_from_slice(policy);
        let mut report = last_json(&vapo(&args));
        report.as_object_mut().unwrap().remove("wall_s");
        report
    };
    assert_eq!(
        tidy(&[
            "--policy",
            path(&exported),
            "--static-model",
            path(&static_model),
            "--gripper-model",
            path(&gripper_model),
        ]),
        tidy(&["--run", path(run_dir)])
    );

    let refused = |out: std::process::Output, needles: &[&str]| {
        let message = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(!out.status.success(), "{needles:?}: {message}");
        for needle in needles {
            assert!(message.contains(needle), "{needle}: {message}");
        }
    };
    refused(eval(&gripper_model), &["static_model", "SHA-256"]);
    refused(
        run(&[
            "export-policy",
            "--run",
            path(run_dir),
            "--out",
            path(&exported),
        ]),
        &["exported policy already"],
    );
    common::flip_64_bytes(&exported.join("policy.safetensors"));
    refused(eval(&static_model), &["policy.safetensors", "SHA-256"]);
}

/// `vapo eval --episodes-csv`: one row per episode of the shipped lift policy, agreeing with
/// the report; a file that is not .csv is refused before anything runs.
#[test]
fn an_evaluation_writes_one_csv_row_per_episode_that_agrees_with_its_report() {
    let dir = tempfile::tempdir().unwrap();
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/pretrained");
    let csv = dir.path().join("episodes.csv");
    let eval = |file: &Path| {
        run(&[
            "eval",
            "--policy",
            path(&shipped.join("lift_policy")),
            "--static-model",
            path(&shipped.join("static_model")),
            "--gripper-model",
            path(&shipped.join("gripper_model")),
            "--objects",
            "hammer_1,marker",
            "--episodes-per-object",
            "2",
            "--device",
            "cpu",
            "--episodes-csv",
            path(file),
            "--json",
        ])
    };
    let out = eval(&csv);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().last().unwrap()).unwrap();
    let mut reader = csv::Reader::from_path(&csv).unwrap();
    let header: Vec<String> = reader.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(
        header,
        [
            "done",
            "total",
            "target",
            "scene_seed",
            "end",
            "steps",
            "reward",
            "closed_steps",
            "holding_steps",
            "final_distance",
            "max_opening"
        ]
    );
    let rows: Vec<csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), 4);
    let ends = |end: &str| rows.iter().filter(|r| &r[4] == end).count() as u64;
    assert_eq!(ends("success"), report["successes"].as_u64().unwrap());
    assert_eq!(
        ends("no-approach"),
        report["approach_failures"].as_u64().unwrap()
    );
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(&row[0], (k + 1).to_string());
        assert_eq!(&row[2], ["hammer_1", "hammer_1", "marker", "marker"][k]);
        // The lift's policy closes once: the pickup action then lifts and ends the episode.
        if &row[4] != "no-approach" {
            assert_eq!(&row[7], "1", "{row:?}");
        }
        assert_eq!(&row[10], "", "the lift has no drawer: {row:?}");
    }
    let refused = eval(&dir.path().join("episodes.txt"));
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains(".csv"));
    assert!(!dir.path().join("episodes.txt").exists());
}
