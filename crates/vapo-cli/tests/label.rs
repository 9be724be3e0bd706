//! `vapo label` on a small collected dataset: JSON summary, files, determinism, config errors.

mod common;

use common::{collect_small, last_json, path, run, vapo};
use std::path::Path;

fn label(play: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["label", "--play", path(play), "--out", path(out), "--json"];
    args.extend_from_slice(extra);
    last_json(&vapo(&args))
}

#[test]
fn labels_collected_play_data() {
    let dir = tempfile::tempdir().unwrap();
    let play = dir.path().join("play");
    collect_small(&play);
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let summary = label(&play, &a, &["--viz", "1"]);
    assert_eq!(summary["episodes"], 2);
    assert_eq!(summary["frames"], 320);
    assert_eq!(summary["static_frames"], 320);
    assert_eq!(summary["validation_episodes"], 1);
    assert!(
        summary["events_accepted"].as_u64().unwrap() >= 1,
        "{summary}"
    );
    assert!(summary["static_centres"].as_u64().unwrap() > 0, "{summary}");
    assert!(summary["frames_per_s"].as_f64().unwrap() > 0.0);
    // Collected data has ground truth, so precision and coverage are measured.
    for figure in ["label_precision_static", "label_coverage_static"] {
        let value = summary[figure].as_f64();
        assert!(value.is_some_and(|v| v > 0.0 && v <= 1.0), "{summary}");
    }
    assert!(summary["viz_files"].as_u64().unwrap() >= 1, "{summary}");

    label(&play, &b, &[]);
    for file in [
        "split.json",
        "static/episode_000000.npz",
        "gripper/episode_000001.npz",
    ] {
        let same = std::fs::read(a.join(file)).unwrap() == std::fs::read(b.join(file)).unwrap();
        assert!(same, "{file} differs between runs");
    }

    let c = dir.path().join("c");
    let bad = run(&[
        "label",
        "--play",
        path(&play),
        "--out",
        path(&c),
        "--set",
        "static_radius=3",
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("static_radius"));
}
