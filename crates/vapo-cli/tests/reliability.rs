//! Careless inputs a new user gives: values out of range are refused by key before anything is
//! written, a writer given another kind of output (or an unrelated folder) refuses it by
//! name, a policy run is written only once its settings and models are known good, moves
//! with its models, records its run.json in its checkpoint, cleans what an interrupted run
//! left, and a diverged run keeps its last good checkpoint.

mod common;

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{collect_and_label, copy_shipped_models, last_json, path, run};

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Runs `vapo` with `args`, killed after `limit` (a hang is a failure).
fn run_within(args: &[&str], limit: Duration) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_vapo"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let began = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if began.elapsed() > limit {
            child.kill().unwrap();
            panic!("vapo {args:?} still ran after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    child.wait_with_output().unwrap()
}

/// Asserts that `args` fails within a minute with every one of `needles` in its message.
fn refused(args: &[&str], needles: &[&str]) -> String {
    let out = run_within(args, Duration::from_secs(60));
    let message = stderr(&out);
    assert!(!out.status.success(), "vapo {args:?} succeeded");
    for needle in needles {
        assert!(message.contains(needle), "vapo {args:?}: {message}");
    }
    message
}

#[test]
fn values_out_of_range_are_refused_by_key_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    for minutes in ["nan", "inf", "1e30", "0"] {
        refused(
            &[
                "train-affordance",
                "--data",
                path(dir.path()),
                "--camera",
                "gripper",
                "--out",
                path(&out),
                "--minutes",
                minutes,
            ],
            &["--minutes"],
        );
    }
    refused(
        &["sim", "oracle", "--set", "physics.control_hz=0.001"],
        &["physics.control_hz"],
    );
    refused(
        &[
            "collect",
            "--episodes",
            "1",
            "--out",
            path(&out),
            "--set",
            "env.physics.control_hz=0.001",
        ],
        &["physics.control_hz"],
    );
    for (setting, key) in [
        ("sac.buffer_size=1000000000000", "buffer_size"),
        ("sac.buffer_size=1000000000000000000", "buffer_size"),
        ("sac.hidden_dim=100000000", "hidden_dim"),
        ("sac.latent_dim=1000000000", "latent_dim"),
        ("sac.layers=100000", "layers"),
        (
            "task.approach.max_steps_per_leg=6148914691236517206",
            "approach.max_steps_per_leg",
        ),
        ("task.approach.hover_height=1000", "approach.hover_height"),
        ("env.physics.control_hz=0.001", "physics.control_hz"),
        (
            "task.max_policy_steps=18446744073709551615",
            "task.max_policy_steps: '18446744073709551615' is out of range",
        ),
    ] {
        refused(
            &[
                "train-policy",
                "--static-model",
                path(dir.path()),
                "--steps",
                "10",
                "--out",
                path(&out),
                "--set",
                setting,
            ],
            &[key],
        );
    }
    assert!(!out.exists());
}

/// `vapo train-policy` of a short VAPO run on the models in `dir` into `out` with `extra`
/// arguments.
fn train_policy(dir: &Path, out: &Path, steps: &str, extra: &[&str]) -> Output {
    let (static_model, gripper_model) = (dir.join("static"), dir.join("gripper"));
    let mut args = vec![
        "train-policy",
        "--static-model",
        path(&static_model),
        "--gripper-model",
        path(&gripper_model),
        "--steps",
        steps,
        "--objects",
        "hammer_1,marker",
        "--device",
        "cpu",
        "--out",
        path(out),
        "--json",
    ];
    for setting in [
        "sac.learning_starts=30",
        "sac.batch_size=16",
        "eval_every_steps=60",
        "checkpoint_every_steps=25",
    ] {
        args.extend_from_slice(&["--set", setting]);
    }
    args.extend_from_slice(extra);
    run(&args)
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap()
}

#[test]
fn outputs_of_another_kind_are_refused_and_a_policy_run_is_written_only_when_it_can_run() {
    let dir = tempfile::tempdir().unwrap();
    let (play, labels) = collect_and_label(dir.path());
    copy_shipped_models(dir.path());
    let static_model = dir.path().join("static");
    let label = |play: &Path, out: &Path| run(&["label", "--play", path(play), "--out", path(out)]);

    // Every writer refuses another kind's folder, naming what is there.
    let message = stderr(&label(&play, &static_model));
    assert!(
        message.contains("holds an affordance training run"),
        "{message}"
    );
    refused(
        &[
            "train-affordance",
            "--data",
            path(&labels),
            "--camera",
            "gripper",
            "--out",
            path(&play),
            "--device",
            "cpu",
        ],
        &["holds play data (manifest.json)"],
    );
    refused(
        &[
            "collect",
            "--episodes",
            "1",
            "--frames",
            "40",
            "--out",
            path(&labels),
        ],
        &["holds labels (split.json)"],
    );
    refused(
        &["demo", "--out", path(&play)],
        &["refusing to write inside"],
    );
    let notes = dir.path().join("notes");
    std::fs::create_dir(&notes).unwrap();
    std::fs::write(notes.join("thesis.tex"), "mine").unwrap();
    let message = stderr(&label(&play, &notes));
    assert!(message.contains("holds thesis.tex"), "{message}");
    assert_eq!(std::fs::read_dir(&notes).unwrap().count(), 1);
    let huge = dir.path().join("huge");
    refused(
        &[
            "train-affordance",
            "--data",
            path(&labels),
            "--camera",
            "gripper",
            "--out",
            path(&huge),
            "--device",
            "cpu",
            "--set",
            "model.encoder_channels=[100000,16,32,64]",
        ],
        &["encoder_channels", "1..=1024"],
    );
    assert!(!huge.exists());

    // Labels of other play data are refused; a relabelling of the same play data removes
    // episode files its manifest does not list.
    let other_play = dir.path().join("other-play");
    std::fs::create_dir(&other_play).unwrap();
    for entry in walk(&play) {
        let to = other_play.join(entry.strip_prefix(&play).unwrap());
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        std::fs::copy(&entry, &to).unwrap();
    }
    // The same episodes recorded under another seed: other play data.
    let manifest_path = other_play.join("manifest.json");
    let mut manifest: serde_json::Value = serde_json::from_slice(&read(&manifest_path)).unwrap();
    manifest["seed"] = 7.into();
    std::fs::write(
        &manifest_path,
        serde_json::to_vec_pretty(&manifest).unwrap(),
    )
    .unwrap();
    let other_labels = dir.path().join("other-labels");
    assert!(label(&other_play, &other_labels).status.success());
    let split = read(&other_labels.join("split.json"));
    let message = stderr(&label(&play, &other_labels));
    assert!(
        message.contains("holds the labels of other play data"),
        "{message}"
    );
    assert_eq!(read(&other_labels.join("split.json")), split);
    let stale = other_labels.join("static/episode_000099.npz");
    std::fs::write(&stale, "left behind").unwrap();
    assert!(label(&other_play, &other_labels).status.success());
    assert!(!stale.exists());

    // A failed start writes nothing, so a retry is not refused.
    let out = dir.path().join("run");
    let swapped = run(&[
        "train-policy",
        "--static-model",
        path(&dir.path().join("gripper")),
        "--steps",
        "10",
        "--agent",
        "local-sac",
        "--device",
        "cpu",
        "--out",
        path(&out),
    ]);
    let message = stderr(&swapped);
    assert!(
        message.contains("static_model") && message.contains("gripper-camera model"),
        "{message}"
    );
    let empty = train_policy(dir.path(), &out, "10", &["--set", "env.scene.n_objects=0"]);
    assert!(
        stderr(&empty).contains("env.scene.n_objects"),
        "{}",
        stderr(&empty)
    );
    assert!(!out.exists());
    let message = stderr(&train_policy(dir.path(), &labels, "10", &[]));
    assert!(message.contains("holds labels (split.json)"), "{message}");

    let trained = train_policy(dir.path(), &out, "60", &[]);
    assert!(trained.status.success(), "{}", stderr(&trained));
    // Its models are recorded relative to it: evaluated from anywhere.
    let run_file: serde_json::Value = serde_json::from_slice(&read(&out.join("run.json"))).unwrap();
    assert_eq!(run_file["models"]["static_model"], "../static");
    let evaluated = Command::new(env!("CARGO_BIN_EXE_vapo"))
        .args([
            "eval",
            "--run",
            path(&out),
            "--objects",
            "marker",
            "--episodes-per-object",
            "1",
            "--json",
        ])
        .current_dir("/")
        .output()
        .unwrap();
    assert!(evaluated.status.success(), "{}", stderr(&evaluated));

    // A resume refuses what cannot apply to it, and a run.json edited since its checkpoint.
    let resume = |extra: &[&str]| {
        let mut args = vec!["train-policy", "--resume", path(&out), "--steps", "90"];
        args.extend_from_slice(extra);
        run(&args)
    };
    for extra in [
        &["--seed", "3"][..],
        &["--agent", "local-sac"],
        &["--static-model", path(&static_model)],
    ] {
        let out = resume(extra);
        assert!(!out.status.success(), "{extra:?}");
        assert!(stderr(&out).contains("--resume"), "{}", stderr(&out));
    }
    let pristine = read(&out.join("run.json"));
    let edited =
        String::from_utf8(pristine.clone())
            .unwrap()
            .replacen("\"seed\": 0", "\"seed\": 1", 1);
    assert_ne!(edited.as_bytes(), pristine.as_slice());
    std::fs::write(out.join("run.json"), edited).unwrap();
    let message = stderr(&resume(&[]));
    assert!(
        message.contains("run.json") && message.contains("SHA-256"),
        "{message}"
    );
    std::fs::write(out.join("run.json"), &pristine).unwrap();

    // What an interrupted run left is removed at the next checkpoint.
    let leftovers = [
        out.join("checkpoint_000001.safetensors.tmp12345"),
        out.join("checkpoint_000000.safetensors"),
    ];
    for file in &leftovers {
        std::fs::write(file, "left behind").unwrap();
    }
    let resumed = resume(&["--json"]);
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    assert!(last_json(&resumed)["steps"].as_u64().unwrap() >= 90);
    for file in &leftovers {
        assert!(!file.exists(), "{}", file.display());
    }

    // A diverged run says so and keeps its last good checkpoint (learning starts late, so
    // that checkpoints of the random warm-up come first).
    let diverging = dir.path().join("diverging");
    let out = train_policy(
        dir.path(),
        &diverging,
        "400",
        &[
            "--set",
            "sac.learning_starts=150",
            "--set",
            "sac.critic_learning_rate=1e30",
            "--set",
            "sac.actor_learning_rate=1e30",
        ],
    );
    let message = stderr(&out);
    assert!(message.contains("training diverged at step"), "{message}");
    let kept: u64 = message
        .split("last good checkpoint, step ")
        .nth(1)
        .and_then(|rest| rest.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|step| step.parse().ok())
        .unwrap_or_else(|| panic!("no kept step in: {message}"));
    assert!(kept > 0 && kept < 150, "{message}");
    let evaluated = run(&[
        "eval",
        "--run",
        path(&diverging),
        "--objects",
        "marker",
        "--episodes-per-object",
        "1",
        "--json",
    ]);
    assert!(evaluated.status.success(), "{}", stderr(&evaluated));
}

/// Every file under `dir`.
fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(folder) = stack.pop() {
        for entry in std::fs::read_dir(&folder).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                files.push(path);
            }
        }
    }
    files
}
