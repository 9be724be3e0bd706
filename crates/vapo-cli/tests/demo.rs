//! `vapo demo` from a copy of the binary in a folder of its own, run from another working
//! directory: everything it needs (the shipped models, the policy when one is shipped) comes
//! from the binary itself.

mod common;

use std::path::Path;
use std::process::Command;

use common::path;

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
    let run = Command::new(&exe)
        .current_dir(&cwd)
        .args([
            "demo",
            "--out",
            path(&out),
            "--episodes",
            "2",
            "--epochs",
            "0",
            "--policy-steps",
            "20",
            "--seen-objects",
            "marker",
            "--unseen-objects",
            "flashlight",
            "--video-scenes",
            "0",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(common::last_json(&run), summary);
    let pretrained = out.join("pretrained");
    assert_eq!(summary["policy"]["pretrained"], path(&pretrained));
    for model in ["static_model", "gripper_model"] {
        assert!(pretrained.join(model).join("checkpoint.json").is_file(), "{model}");
    }
    for row in ["brief", "scripted"] {
        for column in ["seen", "unseen"] {
            let eval = &summary["policy"][row][column];
            assert_eq!(eval["episodes"], 1, "{row} {column}: {eval}");
        }
    }
    assert!(summary["policy"]["brief"]["seen"]["per_object"]["marker"].is_object());
    assert!(summary["policy"]["scripted"]["unseen"]["per_object"]["flashlight"].is_object());
    assert_eq!(summary["success_rate"], summary["policy"]["brief"]["seen"]["success_rate"]);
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
    assert!(summary["files"]["static_model"].is_null(), "--epochs 0 trains none");
    assert!(summary["overlays"]["shipped_static_model_unseen"].is_object());
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("| scripted row"), "{report}");
}
