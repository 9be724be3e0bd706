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
            state.tcp_pos,
            [expected.tcp_x, expected.tcp_y, expected.tcp_z]
        );
        assert!((state.gripper_width - expected.gripper_width).abs() < 1e-12);
        // The state's gripper flag is the previous command; the action carries this frame's.
        assert_eq!(state.gripper_closed, t >= 3);
        assert_eq!(state.action_abs[6], if t >= 2 { -1.0 } else { 1.0 });
        let next = row((t + 1).min(FRAMES - 1));
        assert!((state.action_abs[0] - next.tcp_x).abs() < 1e-12);
        assert!(
            (state.tcp_euler[2] - 0.1 * t as f64).abs() < 1e-9,
            "{:?}",
            state.tcp_euler
        );
    }
    // 1 cm steps at a 2 cm scale, 0.1 rad yaw steps clipped at 0.05 rad.
    assert!((with_depth.frames[0].action_rel[0] - 0.5).abs() < 1e-9);
    assert!((with_depth.frames[0].action_rel[5] - 1.0).abs() < 1e-9);

    let without_depth = dataset.episode(1).unwrap();
    assert!(without_depth.gripper_cam.depth.iter().all(|&d| d == 0.0));
    assert!(without_depth.frames.iter().all(|f| f.joints[6].is_nan()));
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
