//! Runs the Python test suite (`tests/test_*.py`, through `scripts/pytest`) against the
//! extension `cargo build --release --workspace --all-targets` built, so that the README's test command covers the
//! bindings too; pytest's report is shown when it fails.

use std::path::Path;
use std::process::Command;

#[test]
fn the_python_test_suite_passes() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let out = Command::new("bash")
        .arg(root.join("scripts/pytest"))
        .args(["-q", "-p", "no:cacheprovider"])
        .output()
        .expect("runs bash");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "scripts/pytest failed ({}):\n{stdout}\n{stderr}",
        out.status
    );
    // The summary line, e.g. "25 passed in 80.1s", for the test log.
    eprintln!("{}", stdout.lines().last().unwrap_or_default());
}
