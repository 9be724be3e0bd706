//! Nothing lost, nothing silently wrong: one writer per dataset, outputs that cannot replace
//! data, refused indexes that point elsewhere, and messages that say what happened once.

mod common;

use common::{collect_and_label, eval_affordance, flip_64_bytes, last_json, path, run, vapo};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn collect_args<'a>(out: &'a Path, seed: &'a str, frames: &'a str) -> Vec<&'a str> {
    vec![
        "collect",
        "--scene",
        "tabletop",
        "--episodes",
        "2",
        "--frames",
        frames,
        "--seed",
        seed,
        "--out",
        path(out),
    ]
}

#[test]
fn a_second_collect_into_a_folder_being_written_is_refused_with_the_holder_named() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("play");
    let mut first = Command::new(env!("CARGO_BIN_EXE_vapo"))
        .args(collect_args(&data, "1", "300"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let lock = data.join(".vapo.lock");
    let began = Instant::now();
    while !std::fs::read(&lock).is_ok_and(|b| !b.is_empty()) {
        assert!(
            began.elapsed() < Duration::from_secs(60),
            "no lock appeared"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let second = run(&collect_args(&data, "2", "300"));
    let message = stderr(&second);
    assert!(!second.status.success());
    assert!(
        message.contains(&format!("pid {}", first.id())) && message.contains("collect"),
        "{message}"
    );
    let status = first.wait().unwrap();
    assert!(status.success());
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(data.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["seed"], 1);
    assert!(!lock.exists(), "the lock goes with its writer");
}

#[test]
fn play_view_writes_the_format_its_extension_names_and_never_inside_a_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("play");
    vapo(&collect_args(&data, "3", "20"));
    let manifest = std::fs::read(data.join("manifest.json")).unwrap();
    let view = |out: &Path, frame: Option<&str>| {
        let mut args = vec!["play", "view", path(&data), "--out", path(out)];
        if let Some(t) = frame {
            args.extend(["--frame", t]);
        }
        run(&args)
    };
    let inside = view(&data.join("manifest.json"), None);
    assert!(!inside.status.success());
    assert!(
        stderr(&inside).contains("dataset or run"),
        "{}",
        stderr(&inside)
    );
    assert!(!view(&data.join("episodes/x.gif"), None).status.success());
    assert_eq!(std::fs::read(data.join("manifest.json")).unwrap(), manifest);

    let txt = view(&dir.path().join("a.txt"), None);
    assert!(stderr(&txt).contains(".gif or .png"), "{}", stderr(&txt));
    let gif_for_frame = view(&dir.path().join("a.gif"), Some("5"));
    assert!(
        stderr(&gif_for_frame).contains("FILE.png"),
        "{}",
        stderr(&gif_for_frame)
    );
    for name in ["a.txt", "a.gif"] {
        assert!(!dir.path().join(name).exists(), "{name}");
    }
    vapo(&[
        "play",
        "view",
        path(&data),
        "--out",
        path(&dir.path().join("v.gif")),
    ]);
    let png = dir.path().join("f.png");
    vapo(&[
        "play",
        "view",
        path(&data),
        "--frame",
        "5",
        "--out",
        path(&png),
    ]);
    assert_eq!(
        image::ImageFormat::from_path(&png).unwrap(),
        image::ImageFormat::Png
    );
    let bytes = std::fs::read(dir.path().join("v.gif")).unwrap();
    assert_eq!(&bytes[..3], b"GIF");
}

#[test]
fn collect_messages_name_seeds_plainly_and_missing_files_once() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("play");
    vapo(&collect_args(&data, "7", "10"));
    let other_seed = run(&collect_args(&data, "8", "10"));
    let message = stderr(&other_seed);
    assert!(message.contains("seed 7, not 8"), "{message}");
    assert!(!message.contains("Some("), "{message}");

    let missing = run(&[
        "play",
        "view",
        "/nonexistent/play",
        "--out",
        path(&dir.path().join("a.gif")),
    ]);
    let message = stderr(&missing);
    assert!(message.contains("/nonexistent/play"), "{message}");
    assert_eq!(message.matches("os error 2").count(), 1, "{message}");

    // A missing affordance model is named by its option and its path once, and said to hold no
    // run; run.json is not called a checkpoint.
    let policy_run = dir.path().join("policy");
    let train_policy = [
        "train-policy",
        "--static-model",
        "/nonexistent/static",
        "--steps",
        "1",
        "--out",
        path(&policy_run),
    ];
    for (args, names) in [
        (
            train_policy.as_slice(),
            ["`static_model`", "holds no run.json"],
        ),
        (
            ["eval", "--run", "/nonexistent/run"].as_slice(),
            ["run.json", "os error 2"],
        ),
    ] {
        let message = stderr(&run(args));
        for name in names {
            assert!(message.contains(name), "{message}");
        }
        assert_eq!(message.matches("/nonexistent/").count(), 1, "{message}");
        assert!(!message.contains("checkpoint /"), "{message}");
    }
}

#[test]
fn a_rerun_collect_collects_damaged_episodes_again_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("play");
    vapo(&collect_args(&data, "6", "20"));
    let read = |name: &str| std::fs::read(data.join(name)).unwrap();
    let names = [
        "manifest.json",
        "episodes/episode_000001.npz",
        "ground_truth/episode_000000.npz",
        "ground_truth/episode_000000.json",
    ];
    let before: Vec<Vec<u8>> = names.iter().map(|n| read(n)).collect();
    let npz = data.join(names[1]);
    std::fs::write(&npz, &before[1][..before[1].len() / 2]).unwrap();
    std::fs::remove_file(data.join(names[2])).unwrap();
    let mut args = collect_args(&data, "6", "20");
    args.push("--json");
    let rerun = vapo(&args);
    let summary = last_json(&rerun);
    assert_eq!(summary["recollected_episodes"], 2, "{summary}");
    assert_eq!(summary["collected_episodes"], 2, "{summary}");
    let message = stderr(&rerun);
    assert_eq!(message.matches("collected again").count(), 2, "{message}");
    assert!(
        message.contains("episode_000001.npz") && message.contains("episode_000000.npz"),
        "{message}"
    );
    for (name, bytes) in names.iter().zip(&before) {
        assert!(read(name) == *bytes, "{name} differs from the original");
    }
}

#[test]
fn a_manifest_pointing_outside_its_dataset_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("play");
    vapo(&collect_args(&data, "4", "10"));
    let manifest_path = data.join("manifest.json");
    let text = std::fs::read_to_string(&manifest_path).unwrap();
    for outside in ["../elsewhere.npz", "/etc/passwd"] {
        let edited = text.replacen("episodes/episode_000000.npz", outside, 1);
        std::fs::write(&manifest_path, &edited).unwrap();
        let out = run(&[
            "play",
            "view",
            path(&data),
            "--out",
            path(&dir.path().join("a.gif")),
        ]);
        let message = stderr(&out);
        assert!(
            message.contains("episodes[0].file") && message.contains("outside the dataset"),
            "{message}"
        );
    }
}

fn train(labels: &Path, out: &[&str], epochs: &str) -> std::process::Output {
    let mut args = vec![
        "train-affordance",
        "--data",
        path(labels),
        "--camera",
        "gripper",
        "--device",
        "cpu",
        "--epochs",
        epochs,
        "--json",
    ];
    args.extend_from_slice(out);
    run(&args)
}

#[test]
fn training_refuses_overlapping_splits_lost_checkpoints_and_outside_paths() {
    let dir = tempfile::tempdir().unwrap();
    let (play, labels) = collect_and_label(dir.path());
    let model = dir.path().join("run");

    // --epochs 0 trains nothing and reports no metrics files.
    let none = train(&labels, &["--out", path(&dir.path().join("empty"))], "0");
    assert!(none.status.success(), "{}", stderr(&none));
    let summary = last_json(&none);
    assert!(summary.get("metrics_csv").is_none(), "{summary}");
    assert_eq!(summary["device"], "cpu", "{summary}");
    let resumed_empty = train(&labels, &["--resume", path(&dir.path().join("empty"))], "0");
    assert!(
        stderr(&resumed_empty).contains("no finished epoch"),
        "{}",
        stderr(&resumed_empty)
    );

    let first = train(&labels, &["--out", path(&model)], "1");
    assert!(first.status.success(), "{}", stderr(&first));
    let checkpoint = model.join("checkpoint.json");
    let saved = std::fs::read_to_string(&checkpoint).unwrap();

    std::fs::write(
        &checkpoint,
        saved.replace(
            "\"epoch_0001.safetensors\"",
            "\"../epoch_0001.safetensors\"",
        ),
    )
    .unwrap();
    for attempt in [
        train(&labels, &["--resume", path(&model)], "2"),
        eval_affordance(&model, &labels),
    ] {
        let message = stderr(&attempt);
        assert!(!attempt.status.success());
        assert!(
            message.contains("checkpoint.json") && message.contains("plain names"),
            "{message}"
        );
    }

    std::fs::write(&checkpoint, &saved).unwrap();

    // 64 bytes flipped inside the weights: eval, predict and --resume refuse them by name.
    let weights = model.join("epoch_0001.safetensors");
    let pristine = flip_64_bytes(&weights);
    for attempt in [
        train(&labels, &["--resume", path(&model)], "2"),
        eval_affordance(&model, &labels),
        run(&[
            "predict-affordance",
            "--model",
            path(&model),
            "--scenes",
            "1",
            "--device",
            "cpu",
            "--out",
            path(&dir.path().join("predicted")),
        ]),
    ] {
        let message = stderr(&attempt);
        assert!(!attempt.status.success(), "{message}");
        assert!(
            message.contains("epoch_0001.safetensors")
                && message.contains("SHA-256")
                && message.contains("checkpoint.json"),
            "{message}"
        );
    }
    std::fs::write(&weights, &pristine).unwrap();

    // A record without its checksums is refused, naming the record and the file it cannot
    // check, before the weights (here with a header that is not JSON) are read.
    let mut unrecorded: serde_json::Value = serde_json::from_str(&saved).unwrap();
    unrecorded.as_object_mut().unwrap().remove("sha256");
    std::fs::write(&checkpoint, serde_json::to_vec(&unrecorded).unwrap()).unwrap();
    let mut not_json = pristine.clone();
    not_json[9] = b'#';
    std::fs::write(&weights, &not_json).unwrap();
    let unchecked = eval_affordance(&model, &labels);
    let message = stderr(&unchecked);
    assert!(!unchecked.status.success());
    assert!(
        message.contains("checkpoint.json") && message.contains("records no SHA-256"),
        "{message}"
    );
    assert!(!message.contains("safetensors error"), "{message}");
    std::fs::write(&weights, &pristine).unwrap();
    std::fs::write(&checkpoint, &saved).unwrap();

    // Labels of the same frames with other centres: as many frames, other data.
    let other = dir.path().join("other-labels");
    vapo(&[
        "label",
        "--play",
        path(&play),
        "--out",
        path(&other),
        "--set",
        "depth_check.enabled=false",
    ]);
    let other_data = train(&other, &["--resume", path(&model)], "2");
    let message = stderr(&other_data);
    assert!(!other_data.status.success());
    assert!(
        message.contains("run.json") && message.contains("other frames than those given"),
        "{message}"
    );

    std::fs::remove_file(&checkpoint).unwrap();
    let lost = train(&labels, &["--resume", path(&model)], "2");
    let message = stderr(&lost);
    assert!(
        !lost.status.success(),
        "a lost checkpoint.json must not restart the run"
    );
    assert!(
        message.contains("checkpoint.json: missing") && message.contains("epoch_0001"),
        "{message}"
    );
    std::fs::write(&checkpoint, &saved).unwrap();

    let split = labels.join("split.json");
    let mut manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&split).unwrap()).unwrap();
    let training = manifest["training"].clone();
    manifest["validation"] = training;
    std::fs::write(&split, serde_json::to_vec(&manifest).unwrap()).unwrap();
    let overlap = train(&labels, &["--out", path(&dir.path().join("overlap"))], "1");
    let message = stderr(&overlap);
    assert!(!overlap.status.success());
    assert!(
        message.contains("split.json") && message.contains("also a training episode"),
        "{message}"
    );
}

#[test]
fn settings_that_crashed_or_made_nonsense_are_refused_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    for (set, field) in [
        ("physics.finger_speed=nan", "physics.finger_speed"),
        ("physics.finger_speed=-1", "physics.finger_speed"),
        ("physics.finger_speed=0", "physics.finger_speed"),
        ("scene.region=[0.5,0.4,0.3,-0.3]", "scene.region"),
        ("physics.gravity=nan", "physics.gravity"),
        ("physics.gravity=inf", "physics.gravity"),
        ("physics.gravity=-9.81", "physics.gravity"),
        ("physics.grip_force=-70", "physics.grip_force"),
        ("physics.solver_iterations=0", "physics.solver_iterations"),
        ("physics.table_friction=nan", "physics.table_friction"),
        ("physics.finger_friction=-1", "physics.finger_friction"),
        ("physics.physics_hz=2400000", "physics.physics_hz"),
        ("max_steps=0", "max_steps"),
    ] {
        let out = run(&["sim", "oracle", "--objects", "marker", "--set", set]);
        let message = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "{set}: {message}");
        assert!(message.contains(field), "{set}: {message}");
        if field == "max_steps" {
            continue; // collection sets the episode length from --frames
        }
        let data = dir.path().join("never");
        let env_set = format!("env.{set}");
        let collect = run(&[
            "collect",
            "--episodes",
            "1",
            "--frames",
            "5",
            "--out",
            path(&data),
            "--set",
            &env_set,
        ]);
        assert_eq!(
            collect.status.code(),
            Some(1),
            "{env_set}: {}",
            stderr(&collect)
        );
        assert!(
            !data.exists(),
            "{env_set}: a refused collect writes nothing"
        );
    }
    for frames in ["18446744073709551615", "10000000"] {
        let data = dir.path().join("huge");
        let out = run(&[
            "collect",
            "--episodes",
            "1",
            "--frames",
            frames,
            "--out",
            path(&data),
        ]);
        let message = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "{frames}: {message}");
        assert!(
            message.contains("frames_per_episode") && message.contains("memory"),
            "{message}"
        );
        assert!(!data.exists());
    }
}
