//! The `vapo` binary: JSON output, config errors, files it writes.

mod common;

use common::{last_json, run, vapo};

#[test]
fn fk_prints_flange_and_tcp_in_the_base_frame() {
    let out = vapo(&[
        "sim",
        "fk",
        "--joints",
        "0,0,0,-1.5708,0,1.5708,0.7854",
        "--json",
    ]);
    let v = last_json(&out);
    let tcp: Vec<f64> = serde_json::from_value(v["tcp_pos"].clone()).unwrap();
    let flange: Vec<f64> = serde_json::from_value(v["flange_pos"].clone()).unwrap();
    // With the elbow at -90 deg the forearm points forward and the flange points down:
    // the TCP sits 0.1034 m straight below the flange.
    assert!(
        (flange[2] - tcp[2] - 0.1034).abs() < 1e-3,
        "flange {flange:?} tcp {tcp:?}"
    );
    assert!((flange[0] - tcp[0]).abs() < 1e-3 && tcp[1].abs() < 1e-9);
    assert_eq!(v["tcp_quat_xyzw"].as_array().unwrap().len(), 4);
}

#[test]
fn bad_joints_and_unknown_config_keys_are_errors() {
    let out = run(&["sim", "fk", "--joints", "0,0,0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("7 values"));
    let out = run(&[
        "sim",
        "oracle",
        "--set",
        "physics.solver_iterationz=3",
        "--json",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("solver_iterationz"), "{err}");
    let out = run(&["sim", "oracle", "--config", "/nonexistent/env.toml"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/env.toml"));
}

#[test]
fn oracle_honours_config_overrides() {
    let out = vapo(&[
        "sim",
        "oracle",
        "--objects",
        "marker,bowl",
        "--set",
        "scene.n_objects=2",
        "--json",
    ]);
    let v = last_json(&out);
    assert_eq!(v["objects"], 2);
    assert!(v["per_object"]["marker"].is_boolean());
}

#[test]
fn render_writes_images_and_calibration() {
    let dir = tempfile::tempdir().unwrap();
    vapo(&[
        "render",
        "--seed",
        "3",
        "--out",
        dir.path().to_str().unwrap(),
        "--json",
    ]);
    for name in [
        "static_rgb",
        "static_depth",
        "static_seg",
        "gripper_rgb",
        "gripper_depth",
        "gripper_seg",
    ] {
        let img = image::open(dir.path().join(format!("{name}.png"))).unwrap();
        assert!(
            img.width() == 200 || img.width() == 64,
            "{name}: {}",
            img.width()
        );
    }
    let cams: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("cameras.json")).unwrap()).unwrap();
    assert_eq!(cams["static"]["width"], 200);
    assert_eq!(cams["gripper"]["width"], 64);
}

/// A float64 .npy of `rows` (each 5 values), in C or Fortran order.
fn npy(rows: &[[f64; 5]], fortran_order: bool) -> Vec<u8> {
    let values: Vec<f64> = if fortran_order {
        (0..5)
            .flat_map(|j| rows.iter().map(move |r| r[j]))
            .collect()
    } else {
        rows.iter().flatten().copied().collect()
    };
    let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    npy_of("<f8", fortran_order, (rows.len(), 5), bytes)
}

#[test]
fn rollout_reads_actions_saved_in_fortran_order_as_those_in_c_order() {
    let dir = tempfile::tempdir().unwrap();
    let rows = [[0.2, -0.1, 0.3, 0.0, 1.0], [0.1, 0.4, -0.2, 0.5, -1.0]];
    let digests: Vec<serde_json::Value> = [false, true]
        .into_iter()
        .map(|fortran_order| {
            let file = dir.path().join(format!("actions-{fortran_order}.npy"));
            std::fs::write(&file, npy(&rows, fortran_order)).unwrap();
            let out = vapo(&[
                "sim",
                "rollout",
                "--actions",
                file.to_str().unwrap(),
                "--json",
            ]);
            let summary = last_json(&out);
            assert_eq!(summary["steps"], 2, "{summary}");
            summary["obs_sha256"].clone()
        })
        .collect();
    assert_eq!(digests[0], digests[1]);
}

/// An `.npy` of `shape` with the dtype descriptor `descr`, the values' bytes as given.
fn npy_of(descr: &str, fortran_order: bool, shape: (usize, usize), values: Vec<u8>) -> Vec<u8> {
    let order = if fortran_order { "True" } else { "False" };
    let (rows, cols) = shape;
    let mut header =
        format!("{{'descr': '{descr}', 'fortran_order': {order}, 'shape': ({rows}, {cols}), }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend((header.len() as u16).to_le_bytes());
    bytes.extend(header.as_bytes());
    bytes.extend(values);
    bytes
}

#[test]
fn rollout_reads_float32_actions_as_their_float64_values_and_refuses_other_dtypes_by_file() {
    let dir = tempfile::tempdir().unwrap();
    // Values a float32 holds exactly, so both files are the same actions.
    let rows = [[0.25, -0.5, 0.125, 0.0, 1.0], [0.5, 0.75, -0.25, 0.5, -1.0]];
    let values = || rows.iter().flatten().copied();
    let files = [
        (
            "f64",
            npy_of(
                "<f8",
                false,
                (2, 5),
                values().flat_map(f64::to_le_bytes).collect(),
            ),
        ),
        (
            "f32",
            npy_of(
                "<f4",
                false,
                (2, 5),
                values().flat_map(|v| (v as f32).to_le_bytes()).collect(),
            ),
        ),
        (
            "i64",
            npy_of(
                "<i8",
                false,
                (2, 5),
                values().flat_map(|v| (v as i64).to_le_bytes()).collect(),
            ),
        ),
    ];
    let mut digests = Vec::new();
    for (name, bytes) in files {
        let file = dir.path().join(format!("{name}.npy"));
        std::fs::write(&file, bytes).unwrap();
        let out = run(&[
            "sim",
            "rollout",
            "--actions",
            file.to_str().unwrap(),
            "--json",
        ]);
        if name == "i64" {
            let message = String::from_utf8_lossy(&out.stderr);
            assert!(!out.status.success());
            assert!(
                message.contains("i64.npy") && message.contains("float64 or float32"),
                "{message}"
            );
        } else {
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            digests.push(last_json(&out)["obs_sha256"].clone());
        }
    }
    assert_eq!(digests[0], digests[1]);
}

#[test]
fn eval_refuses_zero_episodes_per_object_before_loading_anything() {
    let out = run(&[
        "eval",
        "--scripted",
        "--static-model",
        "/nonexistent/static",
        "--episodes-per-object",
        "0",
    ]);
    let message = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(message.contains("--episodes-per-object"), "{message}");
    assert!(!message.contains("/nonexistent/static"), "{message}");
}
