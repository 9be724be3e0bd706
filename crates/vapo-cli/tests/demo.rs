//! `vapo demo` from a copy of the binary in a folder of its own, run from another working
//! directory: everything it needs (the shipped models, the policy when one is shipped) comes
//! from the binary itself. Then the demo of a pretrained directory that holds a lift policy,
//! exported from the first demo's brief training: its row, its summary field and its GIF.

mod common;

use std::path::Path;
use std::process::Command;

use common::{last_json, path, vapo};

/// `vapo demo` with small settings (two play episodes, no affordance training, one seen and
/// one unseen object) and `extra` flags; returns its summary, checked to be summary.json's.
fn small_demo(exe: &Path, cwd: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "demo",
        "--out",
        path(out),
        "--episodes",
        "2",
        "--epochs",
        "0",
        "--seen-objects",
        "marker",
        "--unseen-objects",
        "flashlight",
        "--json",
    ];
    args.extend_from_slice(extra);
    let run = Command::new(exe)
        .current_dir(cwd)
        .args(&args)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(last_json(&run), summary);
    summary
}

/// A copy of the directory `from` (one level of subdirectories) at `to`.
fn copy_tree(from: &Path, to: &Path) {
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.path().is_dir() {
            std::fs::create_dir_all(&target).unwrap();
            for file in std::fs::read_dir(entry.path()).unwrap() {
                let file = file.unwrap();
                std::fs::copy(file.path(), target.join(file.file_name())).unwrap();
            }
        }
    }
}

#[test]
fn a_copied_binary_runs_the_demo_from_another_working_directory() {
    let dir = tempfile::tempdir().unwrap();
    let (bin, cwd, out) = (
        dir.path().join("bin"),
        dir.path().join("elsewhere"),
        dir.path().join("demo"),
    );
    for folder in [&bin, &cwd] {
        std::fs::create_dir_all(folder).unwrap();
    }
    let exe = bin.join("vapo");
    std::fs::copy(env!("CARGO_BIN_EXE_vapo"), &exe).unwrap();
    let summary = small_demo(
        &exe,
        &cwd,
        &out,
        &["--policy-steps", "20", "--video-scenes", "0"],
    );
    let pretrained = out.join("pretrained");
    assert_eq!(summary["policy"]["pretrained"], path(&pretrained));
    for model in ["static_model", "gripper_model"] {
        assert!(
            pretrained.join(model).join("checkpoint.json").is_file(),
            "{model}"
        );
    }
    for row in ["brief", "scripted"] {
        for column in ["seen", "unseen"] {
            let eval = &summary["policy"][row][column];
            assert_eq!(eval["episodes"], 1, "{row} {column}: {eval}");
        }
    }
    let objects = |eval: &serde_json::Value| -> Vec<String> {
        let per_object = eval["per_object"].as_array().expect("a list per object");
        per_object
            .iter()
            .map(|o| o["name"].as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(objects(&summary["policy"]["brief"]["seen"]), ["marker"]);
    assert_eq!(
        objects(&summary["policy"]["scripted"]["unseen"]),
        ["flashlight"]
    );
    assert_eq!(
        summary["success_rate"],
        summary["policy"]["brief"]["seen"]["success_rate"]
    );
    let shipped = pretrained.join("lift_policy").join("policy.json").is_file();
    assert_eq!(summary["pretrained_success_rate"].is_null(), !shipped);
    if shipped {
        assert_eq!(
            summary["pretrained_success_rate"]["unseen"],
            summary["policy"]["shipped"]["unseen"]["success_rate"]
        );
    }
    // Nothing the demo wrote or reports points into the source tree.
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let text = serde_json::to_string(&summary).unwrap();
    assert!(!text.contains(path(source)), "{text}");
    assert!(
        summary["files"]["static_model"].is_null(),
        "--epochs 0 trains none"
    );
    assert!(summary["overlays"]["shipped_static_model_unseen"].is_object());
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("| scripted row"), "{report}");

    shipped_policy_demo(dir.path(), &exe, &cwd, &summary);
}

/// The demo of a copy of the first demo's pretrained directory with its brief run exported
/// as `lift_policy`: the shipped row scores as the brief row did (the same policy, objects and
/// scenes), `pretrained_success_rate` holds it, and the GIF of it clearing a table is written
/// and shown in report.md.
fn shipped_policy_demo(dir: &Path, exe: &Path, cwd: &Path, first: &serde_json::Value) {
    let first_out = dir.join("demo");
    let pretrained = dir.join("pretrained");
    std::fs::create_dir_all(&pretrained).unwrap();
    copy_tree(&first_out.join("pretrained"), &pretrained);
    // The policy vapo ships, if any, gives way to the brief run's.
    let lift_policy = pretrained.join("lift_policy");
    if lift_policy.exists() {
        std::fs::remove_dir_all(&lift_policy).unwrap();
    }
    vapo(&[
        "export-policy",
        "--run",
        path(&first_out.join("policy")),
        "--out",
        path(&lift_policy),
    ]);
    let out = dir.join("shipped");
    let summary = small_demo(
        exe,
        cwd,
        &out,
        &[
            "--policy-steps",
            "0",
            "--video-scenes",
            "1",
            "--pretrained",
            path(&pretrained),
        ],
    );
    let policy = &summary["policy"];
    assert!(policy["brief"].is_null(), "--policy-steps 0 trains none");
    assert_eq!(policy["shipped"]["seen"], first["policy"]["brief"]["seen"]);
    assert_eq!(
        policy["shipped"]["unseen"],
        first["policy"]["brief"]["unseen"]
    );
    assert_eq!(policy["scripted"], first["policy"]["scripted"]);
    for column in ["seen", "unseen"] {
        assert_eq!(
            summary["pretrained_success_rate"][column], policy["shipped"][column]["success_rate"],
            "{column}"
        );
    }
    assert_eq!(summary["success_rate"], serde_json::Value::Null);
    let video = policy["shipped"]["tidy_up"]["scenes"][0]["video"]
        .as_str()
        .expect("a GIF of the scene");
    assert!(video.starts_with(path(&out)), "{video}");
    assert!(std::fs::read(video).unwrap().starts_with(b"GIF89a"));
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("| VAPO shipped, "), "{report}");
    assert!(
        report.contains("shipped_policy_video/scene_00.gif"),
        "{report}"
    );
    assert!(!report.contains("ships no trained policy"), "{report}");
}
