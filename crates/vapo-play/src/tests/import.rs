//! The plain-layout importer: a small synthetic real-robot recording round-trips.

use std::path::Path;

use image::{ImageBuffer, Luma, Rgb};

use super::{scratch_dir, small_cameras};
use crate::format::{depth_to_mm, to_json_bytes, Cameras, Compression};
use crate::import::{import, ImportError, RobotRow, CALIBRATION_FILE};
use crate::reader::Dataset;

const FRAMES: usize = 4;

fn rgb_value(frame: usize, row: usize, col: usize, channel: usize) -> u8 {
    (frame * 50 + row * 7 + col * 3 + channel * 11) as u8
}

fn depth_mm(frame: usize, row: usize, col: usize) -> u16 {
    (300 + frame * 100 + row * 10 + col) as u16
}

fn write_frames(dir: &Path, cam: &str, width: usize, height: usize, with_depth: bool) {
    std::fs::create_dir_all(dir.join(format!("{cam}_rgb"))).unwrap();
    if with_depth {
        std::fs::create_dir_all(dir.join(format!("{cam}_depth"))).unwrap();
    }
    for t in 0..FRAMES {
        let rgb = ImageBuffer::from_fn(width as u32, height as u32, |c, r| {
            Rgb(std::array::from_fn(|ch| {
                rgb_value(t, r as usize, c as usize, ch)
            }))
        });
        rgb.save(dir.join(format!("{cam}_rgb/{t:04}.png"))).unwrap();
        if with_depth {
            let depth: ImageBuffer<Luma<u16>, Vec<u16>> =
                ImageBuffer::from_fn(width as u32, height as u32, |c, r| {
                    Luma([depth_mm(t, r as usize, c as usize)])
                });
            depth
                .save(dir.join(format!("{cam}_depth/{t:04}.png")))
                .unwrap();
        }
    }
}

fn row(t: usize) -> RobotRow {
    let half_yaw = 0.05 * t as f64;
    // The top-down rotation Rz(yaw) * Rx(pi) is (x, y, z, w) = (cos(yaw/2), sin(yaw/2), 0, 0).
    RobotRow {
        tcp_x: 0.4 + 0.01 * t as f64,
        tcp_y: -0.1,
        tcp_z: 0.2 - 0.02 * t as f64,
        qx: half_yaw.cos(),
        qy: half_yaw.sin(),
        qz: 0.0,
        qw: 0.0,
        gripper_width: 0.08 - 0.01 * t as f64,
        gripper_closed: u8::from(t >= 2),
        joint_0: Some(0.1 * t as f64),
        joint_1: Some(0.0),
        joint_2: Some(0.0),
        joint_3: Some(-1.5),
        joint_4: Some(0.0),
        joint_5: Some(1.5),
        joint_6: Some(0.7),
    }
}

fn write_plain_layout(input: &Path, cameras: &Cameras) {
    let calibration = input.join(CALIBRATION_FILE);
    std::fs::write(&calibration, to_json_bytes(&calibration, cameras).unwrap()).unwrap();
    let (s, g) = (&cameras.static_camera, &cameras.gripper);
    let csv_episode = input.join("run_a");
    write_frames(&csv_episode, "static", s.width, s.height, true);
    write_frames(&csv_episode, "gripper", g.width, g.height, true);
    let mut csv = csv::Writer::from_path(csv_episode.join("robot.csv")).unwrap();
    for t in 0..FRAMES {
        csv.serialize(row(t)).unwrap();
    }
    csv.flush().unwrap();
    let jsonl_episode = input.join("run_b");
    write_frames(&jsonl_episode, "static", s.width, s.height, false);
    write_frames(&jsonl_episode, "gripper", g.width, g.height, false);
    let lines: Vec<String> = (0..FRAMES)
        .map(|t| {
            let mut r = row(t);
            r.joint_6 = None;
            serde_json::to_string(&r).unwrap()
        })
        .collect();
    std::fs::write(jsonl_episode.join("robot.jsonl"), lines.join("\n")).unwrap();
}

#[test]
fn plain_layout_round_trips_through_import() {
    let input = scratch_dir("import-in");
    let out = scratch_dir("import-out");
    let cameras = small_cameras();
    write_plain_layout(&input, &cameras);
    let mut calls = Vec::new();
    let summary = import(&input, &out, Compression::default(), &mut |done, total| {
        calls.push((done, total))
    })
    .unwrap();
    assert_eq!((summary.episodes, summary.frames), (2, 2 * FRAMES));
    assert_eq!(calls, vec![(1, 2), (2, 2)]);

    let dataset = Dataset::open(&out).unwrap();
    assert_eq!(dataset.manifest().source, "import");
    assert_eq!(dataset.manifest().cameras, cameras);
    let with_depth = dataset.episode(0).unwrap();
    let s = &cameras.static_camera;
    for t in 0..FRAMES {
        let frame = with_depth.static_cam.rgb_frame(t);
        let depth = with_depth.static_cam.depth_frame(t);
        for (r, c) in [(0, 0), (s.height - 1, s.width - 1), (3, 5)] {
            let i = r * s.width + c;
            assert_eq!(frame[i * 3 + 2], rgb_value(t, r, c, 2));
            assert_eq!(depth_to_mm(depth[i]), depth_mm(t, r, c));
        }
        let state = &with_depth.frames[t];
        let expected = row(t);
        assert_eq!(
            state.robot.tcp_pos,
            [expected.tcp_x, expected.tcp_y, expected.tcp_z]
        );
        assert!((state.robot.gripper_width - expected.gripper_width).abs() < 1e-12);
        // The state's gripper flag is the previous command; the action carries this frame's.
        assert_eq!(state.robot.gripper_closed, t >= 3);
        assert_eq!(state.action_abs[6], if t >= 2 { -1.0 } else { 1.0 });
        let next = row((t + 1).min(FRAMES - 1));
        assert!((state.action_abs[0] - next.tcp_x).abs() < 1e-12);
        assert!(
            (state.robot.tcp_euler[2] - 0.1 * t as f64).abs() < 1e-9,
            "{:?}",
            state.robot.tcp_euler
        );
    }
    // 1 cm steps at a 2 cm scale, 0.1 rad yaw steps clipped at 0.05 rad.
    assert!((with_depth.frames[0].action_rel[0] - 0.5).abs() < 1e-9);
    assert!((with_depth.frames[0].action_rel[5] - 1.0).abs() < 1e-9);

    let without_depth = dataset.episode(1).unwrap();
    assert!(without_depth.gripper_cam.depth.iter().all(|&d| d == 0.0));
    assert!(without_depth
        .frames
        .iter()
        .all(|f| f.robot.joints[6].is_nan()));
    assert!(dataset.ground_truth(1).is_err());
}

#[test]
fn frame_count_mismatch_names_the_folder() {
    let input = scratch_dir("import-mismatch");
    let out = scratch_dir("import-mismatch-out");
    write_plain_layout(&input, &small_cameras());
    std::fs::remove_file(input.join("run_b/gripper_rgb/0002.png")).unwrap();
    let error = import(&input, &out, Compression::default(), &mut |_, _| {}).unwrap_err();
    assert!(
        matches!(&error, ImportError::Layout { path, reason }
            if path.ends_with("run_b/gripper_rgb") && reason.contains("3 PNG frames")),
        "{error}"
    );
}

fn import_error(input: &Path, out: &Path, level: u32) -> String {
    import(input, out, Compression { level }, &mut |_, _| {})
        .unwrap_err()
        .to_string()
}

#[test]
fn an_episode_folder_without_a_robot_file_is_an_error_not_skipped() {
    let input = scratch_dir("import-no-robot");
    let out = scratch_dir("import-no-robot-out");
    write_plain_layout(&input, &small_cameras());
    std::fs::remove_file(input.join("run_b/robot.jsonl")).unwrap();
    let message = import_error(&input, &out.join("data"), 1);
    assert!(
        message.contains("run_b") && message.contains("without robot.csv or robot.jsonl"),
        "{message}"
    );
    assert!(!out.join("data").exists(), "a failed import leaves nothing");
}

#[test]
fn both_robot_files_in_one_episode_are_an_error() {
    let input = scratch_dir("import-two-robots");
    let out = scratch_dir("import-two-robots-out");
    write_plain_layout(&input, &small_cameras());
    std::fs::copy(
        input.join("run_b/robot.jsonl"),
        input.join("run_a/robot.jsonl"),
    )
    .unwrap();
    let message = import_error(&input, &out.join("data"), 1);
    assert!(
        message.contains("run_a") && message.contains("both"),
        "{message}"
    );
}

#[test]
fn frames_named_without_zero_padding_are_read_in_numeric_order() {
    let input = scratch_dir("import-unpadded");
    let out = scratch_dir("import-unpadded-out");
    let cameras = small_cameras();
    write_plain_layout(&input, &cameras);
    let padded = import(
        &input,
        &out.join("padded"),
        Compression::default(),
        &mut |_, _| {},
    )
    .map(|_| {
        Dataset::open(out.join("padded"))
            .unwrap()
            .episode(0)
            .unwrap()
    })
    .unwrap();
    // 12 frames named 0.png .. 11.png: text order would put 10 and 11 before 2.
    let episode = input.join("run_a");
    let rows: Vec<RobotRow> = (0..12).map(|t| row(t % FRAMES)).collect();
    for cam in ["static", "gripper"] {
        for sub in ["rgb", "depth"] {
            let folder = episode.join(format!("{cam}_{sub}"));
            let first: Vec<_> = (0..FRAMES)
                .map(|t| std::fs::read(folder.join(format!("{t:04}.png"))).unwrap())
                .collect();
            std::fs::remove_dir_all(&folder).unwrap();
            std::fs::create_dir_all(&folder).unwrap();
            for t in 0..12 {
                std::fs::write(folder.join(format!("{t}.png")), &first[t % FRAMES]).unwrap();
            }
        }
    }
    let mut csv = csv::Writer::from_path(episode.join("robot.csv")).unwrap();
    for r in &rows {
        csv.serialize(r).unwrap();
    }
    csv.flush().unwrap();
    std::fs::remove_dir_all(input.join("run_b")).unwrap();
    import(
        &input,
        &out.join("unpadded"),
        Compression::default(),
        &mut |_, _| {},
    )
    .unwrap();
    let read = Dataset::open(out.join("unpadded"))
        .unwrap()
        .episode(0)
        .unwrap();
    for t in 0..12 {
        assert_eq!(
            read.static_cam.rgb_frame(t),
            padded.static_cam.rgb_frame(t % FRAMES),
            "frame {t}"
        );
    }
}

#[test]
fn a_bad_compression_level_is_refused_before_anything_is_written() {
    let input = scratch_dir("import-level");
    let out = scratch_dir("import-level-out");
    write_plain_layout(&input, &small_cameras());
    let message = import_error(&input, &out.join("data"), 10);
    assert!(message.contains("0..=9"), "{message}");
    assert!(!out.join("data").exists());
}

#[test]
fn import_refuses_a_folder_holding_other_data_and_rewrites_its_own_import() {
    let input = scratch_dir("import-over");
    let out = scratch_dir("import-over-out");
    write_plain_layout(&input, &small_cameras());
    let data = out.join("data");
    import(&input, &data, Compression::default(), &mut |_, _| {}).unwrap();
    let manifest = std::fs::read(data.join("manifest.json")).unwrap();
    import(&input, &data, Compression::default(), &mut |_, _| {}).unwrap();
    assert_eq!(std::fs::read(data.join("manifest.json")).unwrap(), manifest);

    let message = import_error(&input, &data, 0);
    assert!(
        message.contains("holds play data (manifest.json) and not this same import"),
        "{message}"
    );
    let other = out.join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "mine").unwrap();
    let message = import_error(&input, &other, 1);
    assert!(message.contains("not empty"), "{message}");
    assert_eq!(std::fs::read(other.join("notes.txt")).unwrap(), b"mine");
    assert!(!other.join("episodes").exists());
    assert_eq!(std::fs::read(data.join("manifest.json")).unwrap(), manifest);
}

#[test]
fn import_refuses_other_recordings_under_the_same_folder_names() {
    let (input, shorter) = (
        scratch_dir("import-names"),
        scratch_dir("import-names-short"),
    );
    let out = scratch_dir("import-names-out");
    write_plain_layout(&input, &small_cameras());
    write_plain_layout(&shorter, &small_cameras());
    // The same folder names and calibration, one frame fewer in run_b.
    let last = FRAMES - 1;
    for cam in ["static", "gripper"] {
        std::fs::remove_file(shorter.join(format!("run_b/{cam}_rgb/{last:04}.png"))).unwrap();
    }
    let jsonl = shorter.join("run_b/robot.jsonl");
    let text = std::fs::read_to_string(&jsonl).unwrap();
    let kept: Vec<&str> = text.lines().take(last).collect();
    std::fs::write(&jsonl, kept.join("\n")).unwrap();
    let data = out.join("data");
    import(&input, &data, Compression::default(), &mut |_, _| {}).unwrap();
    let manifest = std::fs::read(data.join("manifest.json")).unwrap();
    let message = import_error(&shorter, &data, Compression::default().level);
    assert!(message.contains("not this same import"), "{message}");
    assert_eq!(std::fs::read(data.join("manifest.json")).unwrap(), manifest);
}
