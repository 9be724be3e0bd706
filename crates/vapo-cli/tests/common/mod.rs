//! Helpers shared by the binary's integration tests: run `vapo`, read its JSON summary,
//! collect the small play dataset several tests start from, and find the shipped models.
#![allow(dead_code)] // each test file uses its own subset

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `vapo` with `args`, whatever its exit status.
pub fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vapo"))
        .args(args)
        .output()
        .expect("runs vapo")
}

/// Runs `vapo` with `args` and asserts that it succeeded, showing its stderr otherwise.
pub fn vapo(args: &[&str]) -> Output {
    let out = run(args);
    assert!(
        out.status.success(),
        "vapo {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The JSON object on the last line of stdout (every `--json` summary).
pub fn last_json(out: &Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().last().expect("some output");
    serde_json::from_str(line).unwrap_or_else(|e| panic!("last line is not JSON ({e}): {line}"))
}

pub fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The shipped artefact `name` of assets/pretrained (`static_model`, `gripper_model`,
/// `lift_policy`).
pub fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets/pretrained")
        .join(name)
}

/// The shipped static and gripper affordance models, trained ones whose centres are real
/// detections, copied into `dir/static` and `dir/gripper` (each run's files lie at its top).
pub fn copy_shipped_models(dir: &Path) {
    for (name, camera) in [("static_model", "static"), ("gripper_model", "gripper")] {
        let to = dir.join(camera);
        std::fs::create_dir_all(&to).unwrap();
        for entry in std::fs::read_dir(shipped(name)).unwrap() {
            let entry = entry.unwrap();
            std::fs::copy(entry.path(), to.join(entry.file_name())).unwrap();
        }
    }
}

/// Two tabletop episodes of 160 frames with the seen objects (seed 5) into `play`.
pub fn collect_small(play: &Path) {
    vapo(&[
        "collect",
        "--scene",
        "tabletop",
        "--objects",
        "seen",
        "--episodes",
        "2",
        "--frames",
        "160",
        "--seed",
        "5",
        "--out",
        path(play),
    ]);
}

/// [`collect_small`] into `dir/play`, labelled into `dir/labels`; returns both folders.
pub fn collect_and_label(dir: &Path) -> (PathBuf, PathBuf) {
    let (play, labels) = (dir.join("play"), dir.join("labels"));
    collect_small(&play);
    vapo(&["label", "--play", path(&play), "--out", path(&labels)]);
    (play, labels)
}

/// `vapo eval-affordance` of the run `model` on `labels`, on the CPU, whatever its exit status.
pub fn eval_affordance(model: &Path, labels: &Path) -> Output {
    run(&[
        "eval-affordance",
        "--model",
        path(model),
        "--data",
        path(labels),
        "--device",
        "cpu",
        "--json",
    ])
}

/// Flips 64 bytes in the middle of the file at `path`; returns its previous contents.
pub fn flip_64_bytes(path: &Path) -> Vec<u8> {
    let pristine = std::fs::read(path).unwrap();
    let mut flipped = pristine.clone();
    let middle = flipped.len() / 2;
    for b in &mut flipped[middle..middle + 64] {
        *b ^= 0x5a;
    }
    std::fs::write(path, &flipped).unwrap();
    pristine
}
