//! `vapo train-affordance`, `eval-affordance` and `predict-affordance` on a small collected
//! and labelled dataset: JSON summaries, run files, resume, refusals.

mod common;

use common::{collect_and_label, last_json, path, run, vapo};

fn as_refs(args: &[String]) -> Vec<&str> {
    args.iter().map(String::as_str).collect()
}

#[test]
fn trains_resumes_evaluates_and_predicts_a_gripper_model() {
    let dir = tempfile::tempdir().unwrap();
    let (_, labels) = collect_and_label(dir.path());
    let model = dir.path().join("run");
    let train = |extra: &[&str]| {
        let mut args = vec![
            "train-affordance",
            "--data",
            path(&labels),
            "--camera",
            "gripper",
            "--device",
            "cpu",
            "--json",
        ];
        args.extend_from_slice(extra);
        args.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    };

    let first = last_json(&vapo(&as_refs(&train(&[
        "--out",
        path(&model),
        "--epochs",
        "1",
    ]))));
    assert_eq!(first["epochs"], 1);
    assert_eq!(first["camera"], "gripper");
    for key in [
        "val_iou",
        "val_dice",
        "centre_precision",
        "centre_recall",
        "train_loss",
    ] {
        assert!(first.get(key).is_some(), "{key} missing: {first}");
    }
    for file in ["run.json", "checkpoint.json", "metrics.csv", "metrics.png"] {
        assert!(model.join(file).exists(), "{file}");
    }

    let resumed = last_json(&vapo(&as_refs(&train(&[
        "--resume",
        path(&model),
        "--epochs",
        "2",
    ]))));
    assert_eq!(resumed["epochs"], 2);
    let steps = first["steps"].as_u64().unwrap();
    assert_eq!(resumed["steps"].as_u64().unwrap(), 2 * steps);

    // A run that keeps every 3rd frame of each episode in memory; its resume reads the
    // same frames again (from run.json's stride) or the frame counts would not match.
    let strided_run = dir.path().join("strided");
    let strided = last_json(&vapo(&as_refs(&train(&[
        "--out",
        path(&strided_run),
        "--epochs",
        "1",
        "--set",
        "read_frame_stride=3",
    ]))));
    let all_frames = first["training_frames"].as_u64().unwrap();
    let kept = strided["training_frames"].as_u64().unwrap();
    assert!(
        kept < all_frames && 3 * kept >= all_frames,
        "{kept} of {all_frames}"
    );
    let strided = last_json(&vapo(&as_refs(&train(&[
        "--resume",
        path(&strided_run),
        "--epochs",
        "2",
    ]))));
    assert_eq!(
        (
            strided["epochs"].as_u64(),
            strided["training_frames"].as_u64()
        ),
        (Some(2), Some(kept))
    );

    // The run trains the gripper camera; a new run may not overwrite it.
    let mut wrong = train(&["--resume", path(&model)]);
    wrong[4] = "static".into();
    let out = run(&as_refs(&wrong));
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("gripper camera"));
    let out = run(&as_refs(&train(&["--out", path(&model)])));
    assert!(String::from_utf8_lossy(&out.stderr).contains("already holds a run"));

    let eval = last_json(&common::eval_affordance(&model, &labels));
    let frames =
        first["training_frames"].as_u64().unwrap() + first["validation_frames"].as_u64().unwrap();
    assert_eq!(eval["val_frames"].as_u64().unwrap(), frames);
    assert_eq!(eval["split"], "all");
    let mut keys: Vec<&str> = eval
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        [
            "camera",
            "centre_precision",
            "centre_recall",
            "centre_tolerance_px",
            "data",
            "label_centres",
            "label_radius_px",
            "model",
            "predicted_centres",
            "seconds",
            "split",
            "val_dice",
            "val_frames",
            "val_iou",
            "val_loss"
        ]
    );
    assert_eq!(eval["model"], path(&model));
    let sampled = last_json(&vapo(&[
        "eval-affordance",
        "--model",
        path(&model),
        "--data",
        path(&labels),
        "--max-frames",
        "7",
        "--device",
        "cpu",
        "--json",
    ]));
    assert_eq!(sampled["val_frames"], 7);

    let figures = dir.path().join("figures");
    let predicted = last_json(&vapo(&[
        "predict-affordance",
        "--model",
        path(&model),
        "--objects",
        "unseen",
        "--scenes",
        "1",
        "--out",
        path(&figures),
        "--device",
        "cpu",
        "--json",
    ]));
    assert_eq!(predicted["camera"], "gripper");
    assert!(figures.join("gripper_seed_0000.png").exists());
    assert!(figures.join("detections.json").exists());
}
