//! Labeller tests on scripted episodes: a simple top-down static camera, the default gripper
//! camera and hand-written TCP/gripper trajectories.

use super::*;
use crate::field::directions_from_centres;
use nalgebra::Quaternion;
use std::path::PathBuf;
use vapo_play::episode::{Calibration, CameraFrames, FrameState, GroundTruth};
use vapo_sim::env::RobotState;
use vapo_sim::math::{Iso, Point3, UnitQuaternion, Vector3};
use vapo_sim::render::{iso_to_rows, Camera as PinholeCamera, GripperCameraConfig};

const STATIC_SIDE: usize = 120;
const OPEN: f64 = 0.08;
const HELD: f64 = 0.04;

/// A top-down static camera 1 m above (0.5, 0, 0): image rows run along -x, columns along -y.
fn static_camera() -> PinholeCamera {
    PinholeCamera::look_at(
        Point3::new(0.5, 0.0, 1.0),
        Point3::new(0.5, 0.0, 0.0),
        Vector3::x(),
        60.0,
        STATIC_SIDE,
        STATIC_SIDE,
    )
    .unwrap()
}

fn calibration(camera: &PinholeCamera, extrinsic: &Iso) -> Calibration {
    let k = &camera.intrinsics;
    Calibration {
        width: k.width,
        height: k.height,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        extrinsic: iso_to_rows(extrinsic),
    }
}

/// The top-down TCP orientation at yaw 0: Rx(pi).
fn top_down() -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0)
}

/// Pinhole projection written out by hand, (row, col).
fn project(world_t_cam: &Iso, camera: &PinholeCamera, p: &Point3<f64>) -> [f64; 2] {
    let q = world_t_cam.inverse_transform_point(p);
    let k = &camera.intrinsics;
    [k.fy * q.y / q.z + k.cy, k.fx * q.x / q.z + k.cx]
}

/// Where a world point appears in [`static_camera`], (row, col).
fn in_static_camera(p: [f64; 3]) -> [f64; 2] {
    let camera = static_camera();
    project(&camera.world_T_cam, &camera, &Point3::from(p))
}

/// Builds an episode frame by frame.
struct Script {
    frames: Vec<FrameState>,
    tcp: Point3<f64>,
    width: f64,
}

impl Script {
    fn new(start: [f64; 3]) -> Script {
        Script {
            frames: Vec::new(),
            tcp: Point3::from(start),
            width: OPEN,
        }
    }

    fn push(&mut self, closed: bool) {
        let q = top_down();
        let t = self.frames.len();
        self.frames.push(FrameState {
            frame_index: t,
            time: t as f64 / 30.0,
            robot: RobotState {
                tcp_pos: self.tcp.coords.into(),
                tcp_quat_xyzw: [q.i, q.j, q.k, q.w],
                tcp_euler: [std::f64::consts::PI, 0.0, 0.0],
                gripper_width: self.width,
                gripper_closed: closed,
                joints: [0.0; 7],
            },
            action_abs: [0.0; 7],
            action_rel: [0.0; 7],
        });
    }

    /// Moves the TCP in a straight line to `to` over `n` frames (the last frame at `to`).
    fn move_to(&mut self, to: [f64; 3], n: usize, closed: bool) -> &mut Self {
        let from = self.tcp;
        for i in 1..=n {
            self.tcp = from + (Point3::from(to) - from) * (i as f64 / n as f64);
            self.push(closed);
        }
        self
    }

    /// Closes the gripper; the fingers reach `final_width` after two frames.
    fn close(&mut self, final_width: f64, frames: usize) -> &mut Self {
        for i in 0..frames {
            self.width = if i < 2 {
                (OPEN + final_width) / 2.0
            } else {
                final_width
            };
            self.push(true);
        }
        self
    }

    fn open(&mut self, frames: usize) -> &mut Self {
        self.width = OPEN;
        for _ in 0..frames {
            self.push(false);
        }
        self
    }

    fn episode(&self, index: usize) -> Episode {
        let static_cam = static_camera();
        let mount = GripperCameraConfig::default().mount().unwrap();
        let t = self.frames.len();
        let images = |w: usize, h: usize, depth: Vec<f32>| CameraFrames {
            width: w,
            height: h,
            // Every frame has its own colour, so frames are told apart after the grayscale.
            rgb: (0..t)
                .flat_map(|f| {
                    let c = [(f * 7 % 256) as u8, (index * 50 % 256) as u8, 90];
                    std::iter::repeat_n(c, w * h).flatten()
                })
                .collect(),
            depth,
        };
        // The cameras see a floor at the objects' grasp height, TABLE_Z.
        let floor_depth = |camera: &PinholeCamera| -> Vec<f32> {
            let k = camera.intrinsics;
            (0..k.height * k.width)
                .map(|i| {
                    let (u, v) = ((i % k.width) as f64 + 0.5, (i / k.width) as f64 + 0.5);
                    let ray = camera.ray_direction(u, v);
                    let along = (TABLE_Z - camera.position().z) / ray.z;
                    let hit = camera.position() + ray * along.max(0.0);
                    camera.world_T_cam.inverse_transform_point(&hit).z as f32
                })
                .collect()
        };
        let static_depth = floor_depth(&static_cam).repeat(t);
        let gripper_depth = self
            .frames
            .iter()
            .flat_map(|f| {
                let [x, y, z, w] = f.robot.tcp_quat_xyzw;
                let world_t_tcp = Iso::from_parts(
                    f.robot.tcp_pos.into(),
                    UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
                );
                floor_depth(&mount.camera(&world_t_tcp))
            })
            .collect();
        let gripper_camera = mount.camera(&Iso::identity());
        Episode {
            index,
            static_calibration: Some(calibration(&static_cam, &static_cam.world_T_cam)),
            gripper_calibration: Some(calibration(&gripper_camera, &mount.tcp_T_cam)),
            static_cam: images(STATIC_SIDE, STATIC_SIDE, static_depth),
            gripper_cam: images(
                mount.intrinsics.width,
                mount.intrinsics.height,
                gripper_depth,
            ),
            frames: self.frames.clone(),
            ground_truth: None,
        }
    }
}

/// Height of the grasp and release points: the cameras see a floor there.
const TABLE_Z: f64 = 0.03;
/// The grasp point, straight below the static camera.
const OBJECT: [f64; 3] = [0.5, 0.0, TABLE_Z];
/// Where the object is put down.
const PLACE: [f64; 3] = [0.62, -0.12, TABLE_Z];
/// Where the placed object is grasped again.
const REGRASP: [f64; 3] = [0.615, -0.118, 0.03];

/// Approach and grasp at frame 60, carry and release at frame 100, leave, come back and grasp
/// the placed object again at frame 200, carry it off and release at frame 230.
fn pick_and_place_twice() -> Script {
    let mut s = Script::new([0.45, 0.15, 0.30]);
    s.push(false);
    s.move_to([0.5, 0.0, 0.12], 44, false)
        .move_to(OBJECT, 15, false) // frame 59 at the object
        .close(HELD, 1) // frame 60: the close
        .close(HELD, 14)
        .move_to([0.6, -0.1, 0.2], 15, true)
        .move_to(PLACE, 10, true) // frame 99 at the place
        .open(1) // frame 100: the release
        .move_to([0.62, -0.12, 0.25], 20, false)
        .move_to([0.40, 0.10, 0.25], 40, false)
        .move_to([0.615, -0.118, 0.15], 20, false)
        .move_to(REGRASP, 19, false) // frame 199
        .close(HELD, 16) // frame 200 to 215
        .move_to([0.45, 0.1, TABLE_Z], 14, true)
        .open(10); // frame 230
    s
}

fn no_progress(_: LabelProgress) {}

fn label(episodes: &[Episode], dir: &Path, cfg: &LabelConfig) -> LabelSummary {
    label_dataset(
        episodes
            .iter()
            .cloned()
            .map(Ok::<_, std::convert::Infallible>),
        dir,
        cfg,
        &mut no_progress,
    )
    .unwrap()
}

fn assert_near(actual: [f32; 2], expected: [f64; 2], what: &str) {
    let d = (actual[0] as f64 - expected[0]).hypot(actual[1] as f64 - expected[1]);
    assert!(
        d <= 1.0,
        "{what}: centre {actual:?}, projection {expected:?}"
    );
}

#[test]
fn script_has_the_intended_event_frames() {
    let episode = pick_and_place_twice().episode(0);
    let events = detect_events(&Recording::new(&episode).unwrap(), &GraspCheck::default());
    assert_eq!(events.rejected(), 0);
    let frames: Vec<(usize, Option<usize>)> = events
        .interactions
        .iter()
        .map(|i| (i.grasp_frame, i.release.as_ref().map(|r| r.frame)))
        .collect();
    assert_eq!(frames, vec![(60, Some(100)), (200, Some(230))]);
    assert!((events.interactions[0].grasp_point - Point3::from(OBJECT)).norm() < 1e-9);
}

/// The authors' static labels: an upcoming grasp only in the window of frames before it.
fn authors_window() -> LabelConfig {
    LabelConfig {
        static_grasp_since_placed: false,
        ..LabelConfig::default()
    }
}

/// Asserts that exactly the frames `labelled` of `0..=end` carry one centre, near `expected`.
fn assert_labelled_frames(
    s: &CameraLabels,
    end: usize,
    labelled: std::ops::RangeInclusive<usize>,
    expected: [f64; 2],
) {
    for t in 0..=end {
        let centres = &s.centres[t];
        if labelled.contains(&t) {
            assert_eq!(centres.len(), 1, "frame {t}");
            assert_near(centres[0], expected, &format!("frame {t}"));
        } else {
            assert!(centres.is_empty(), "frame {t}: {centres:?}");
        }
    }
}

#[test]
fn grasp_labels_the_static_frames_before_it_at_the_projected_point() {
    let episode = pick_and_place_twice().episode(0);
    let labels = label_episode(&Recording::new(&episode).unwrap(), &authors_window());
    let s = &labels.static_labels;
    assert_eq!(s.frame_index, (0..episode.frames.len()).collect::<Vec<_>>());
    let object = in_static_camera(OBJECT);
    // Straight below the camera: the image centre.
    assert!((object[0] - 60.0).abs() < 1e-9 && (object[1] - 60.0).abs() < 1e-9);
    assert_labelled_frames(s, 60, 10..=55, object);
    // The grayscale frames are the recorded frames, in order.
    let rgb = &episode.static_cam.rgb[37 * STATIC_SIDE * STATIC_SIDE * 3..][..3];
    let gray = (299 * rgb[0] as u32 + 587 * rgb[1] as u32 + 114 * rgb[2] as u32 + 500) / 1000;
    assert!(s.gray_frame(37).iter().all(|&g| g as u32 == gray));
}

#[test]
fn release_point_persists_until_grasped_again_nearby() {
    let episode = pick_and_place_twice().episode(0);
    let labels = label_episode(&Recording::new(&episode).unwrap(), &LabelConfig::default());
    let s = &labels.static_labels;
    let place = in_static_camera(PLACE);
    let regrasp = in_static_camera(REGRASP);
    // Carrying: nothing labelled. After the release (skipping 5 frames) the placed object is
    // labelled until the re-grasp's own window starts 50 frames before it (frame 150).
    for t in 61..105 {
        assert!(s.centres[t].is_empty(), "frame {t}");
    }
    for t in 105..150 {
        assert_eq!(s.centres[t].len(), 1, "frame {t}");
        assert_near(s.centres[t][0], place, &format!("frame {t}"));
    }
    for t in 150..=195 {
        assert_eq!(s.centres[t].len(), 1, "frame {t}");
        assert_near(s.centres[t][0], regrasp, &format!("frame {t}"));
    }
    // Carried away again: the first release point is gone; the second appears at 235.
    for t in 196..235 {
        assert!(s.centres[t].is_empty(), "frame {t}");
    }
    assert_eq!(s.centres[235].len(), 1);
    assert!(s.centres[episode.frames.len() - 1].len() == 1);
}

#[test]
fn gripper_frames_of_the_approach_label_the_grasp_point() {
    let episode = pick_and_place_twice().episode(0);
    let recording = Recording::new(&episode).unwrap();
    let labels = label_episode(&recording, &LabelConfig::default());
    let g = &labels.gripper_labels;
    let expected: Vec<usize> = (0..=60).chain(100..=200).collect();
    assert_eq!(g.frame_index, expected);
    let mount = GripperCameraConfig::default().mount().unwrap();
    let mut in_view = 0;
    for (i, &t) in g.frame_index.iter().enumerate() {
        let f = &episode.frames[t];
        let [x, y, z, w] = f.robot.tcp_quat_xyzw;
        let world_t_tcp = Iso::from_parts(
            f.robot.tcp_pos.into(),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        );
        let camera = mount.camera(&world_t_tcp);
        let grasp = if t <= 60 {
            Point3::from(OBJECT)
        } else {
            Point3::from(REGRASP)
        };
        let [row, col] = project(&camera.world_T_cam, &camera, &grasp);
        let visible = (0.0..64.0).contains(&row) && (0.0..64.0).contains(&col);
        // The first release point is re-grasped in this approach, so only the grasp point.
        assert_eq!(g.centres[i].len(), visible as usize, "frame {t}");
        if visible {
            assert_near(g.centres[i][0], [row, col], &format!("gripper frame {t}"));
            in_view += 1;
        }
    }
    // Near the object the grasp point is in view.
    assert!(in_view >= 20, "grasp point visible in {in_view} frames");
    let close = g.frame_index.iter().position(|&t| t == 59).unwrap();
    assert_eq!(g.centres[close].len(), 1);
}

#[test]
fn an_object_that_slips_out_leaves_no_release_point() {
    let mut s = Script::new([0.45, 0.15, 0.30]);
    s.push(false);
    s.move_to(OBJECT, 59, false)
        .close(HELD, 16) // frame 60: the close, held
        .move_to([0.6, -0.1, 0.2], 10, true);
    s.width = 0.0; // frame 86 on: the fingers meet, the object is gone
    s.move_to(PLACE, 14, true)
        .open(1) // frame 100
        .move_to([0.3, 0.1, 0.2], 60, false);
    let episode = s.episode(0);
    let recording = Recording::new(&episode).unwrap();
    let events = detect_events(&recording, &GraspCheck::default());
    assert_eq!(events.accepted(), 1);
    let release = events.interactions[0].release.as_ref().unwrap();
    assert_eq!((release.frame, release.point), (100, None));
    let labels = label_episode(&recording, &LabelConfig::default());
    assert!(labels.static_labels.centres[61..].iter().all(Vec::is_empty));

    // Without the check (the authors' behaviour) the release point is kept.
    let unchecked = GraspCheck {
        enabled: false,
        ..Default::default()
    };
    let events = detect_events(&recording, &unchecked);
    let release = events.interactions[0].release.as_ref().unwrap();
    assert_eq!(release.point, Some(Point3::from(PLACE)));
}

#[test]
fn an_object_let_go_above_the_table_is_labelled_on_the_surface_below() {
    // Grasped at frame 60, let go 0.17 m above PLACE at frame 101, the hand then leaves.
    let above = [PLACE[0], PLACE[1], TABLE_Z + 0.17];
    let mut s = Script::new([0.45, 0.15, 0.30]);
    s.push(false);
    s.move_to(OBJECT, 59, false)
        .close(HELD, 16)
        .move_to(above, 25, true)
        .open(1) // frame 101
        .move_to([0.3, 0.1, 0.3], 40, false)
        .open(60);
    let mut episode = s.episode(0);
    // The hand hides the way down until frame 135.
    let pixels = STATIC_SIDE * STATIC_SIDE;
    episode.static_cam.depth[101 * pixels..135 * pixels].fill(0.5);
    let recording = Recording::new(&episode).unwrap();
    let released = LabelConfig::default();
    let labels = label_episode(&recording, &released);
    let release = labels.events.interactions[0].release.as_ref().unwrap();
    assert_eq!(release.frame, 101);
    let landed = release.point.unwrap();
    // Within one 5 mm step of the search.
    assert!(
        (landed - Point3::from(PLACE)).norm() <= 0.0051,
        "landed at {landed}, the floor below is at {PLACE:?}"
    );
    let s = &labels.static_labels;
    assert!(s.centres[101..135].iter().all(Vec::is_empty));
    for t in 135..episode.frames.len() {
        assert_eq!(s.centres[t].len(), 1, "frame {t}");
        assert_near(
            s.centres[t][0],
            in_static_camera(PLACE),
            &format!("frame {t}"),
        );
    }

    // Off, the point stays in mid-air, where the camera sees past it.
    let mut off = released.clone();
    off.land_dropped_objects = false;
    let labels = label_episode(&recording, &off);
    assert_eq!(
        labels.events.interactions[0]
            .release
            .as_ref()
            .unwrap()
            .point,
        Some(Point3::from(above))
    );
    assert!(labels.static_labels.centres[101..]
        .iter()
        .all(Vec::is_empty));
    assert_eq!(
        labels.static_labels.dropped.in_free_space,
        episode.frames.len() - 135
    );
}

/// Approach, a free-space close (fingers meet), open, then a close held for 4 frames only.
fn free_space_closes() -> Script {
    let mut s = Script::new([0.45, 0.15, 0.30]);
    s.push(false);
    s.move_to([0.5, 0.0, TABLE_Z], 30, false)
        .close(0.0, 25) // frame 31: fingers meet
        .open(10)
        .move_to([0.55, 0.05, TABLE_Z], 10, false)
        .close(0.0, 4) // frame 76: reopened after 4 frames
        .open(20);
    s
}

#[test]
fn delta_t_check_rejects_free_space_closes() {
    let episode = free_space_closes().episode(0);
    let recording = Recording::new(&episode).unwrap();
    let events = detect_events(&recording, &GraspCheck::default());
    let verdicts: Vec<(usize, Verdict)> =
        events.closes.iter().map(|c| (c.frame, c.verdict)).collect();
    assert_eq!(
        verdicts,
        vec![
            (
                31,
                Verdict::FullyClosed {
                    frame: 36,
                    width: 0.0
                }
            ),
            (76, Verdict::ReopenedEarly { frame: 80 })
        ]
    );
    let labels = label_episode(&recording, &LabelConfig::default());
    assert_eq!((labels.events.accepted(), labels.events.rejected()), (0, 2));
    assert_eq!(labels.static_labels.centre_count(), 0);
    assert!(labels.gripper_labels.is_empty());

    // Without the check every close is a grasp and gets labels.
    let mut cfg = LabelConfig::default();
    cfg.grasp_check.enabled = false;
    let labels = label_episode(&recording, &cfg);
    assert_eq!((labels.events.accepted(), labels.events.rejected()), (2, 0));
    assert!(labels.static_labels.centre_count() > 0);
    assert!(labels.gripper_labels.centre_count() > 0);
    let close_point = in_static_camera(OBJECT);
    assert_near(labels.static_labels.centres[20][0], close_point, "frame 20");
}

#[test]
fn delta_t_check_rejects_a_gripper_that_never_closes_and_an_unfinished_window() {
    let mut s = Script::new([0.5, 0.0, 0.1]);
    s.push(false);
    s.close(OPEN, 20).open(5).close(HELD, 8);
    let episode = s.episode(0);
    let events = detect_events(&Recording::new(&episode).unwrap(), &GraspCheck::default());
    let verdicts: Vec<Verdict> = events.closes.iter().map(|c| c.verdict).collect();
    assert_eq!(
        verdicts,
        vec![
            Verdict::FullyOpen {
                frame: 6,
                width: OPEN
            },
            Verdict::EpisodeEnded
        ]
    );
}

#[test]
fn points_behind_the_camera_or_outside_the_image_are_dropped() {
    let script = pick_and_place_twice();
    let cfg = LabelConfig::default();
    // Looking up at the sky: every point is behind the camera.
    let up = PinholeCamera::look_at(
        Point3::new(0.5, 0.0, 1.0),
        Point3::new(0.5, 0.0, 2.0),
        Vector3::x(),
        60.0,
        STATIC_SIDE,
        STATIC_SIDE,
    )
    .unwrap();
    // Looking past the objects: they are in front but some 55 degrees off the axis.
    let sideways = PinholeCamera::look_at(
        Point3::new(0.5, -0.5, 0.5),
        Point3::new(1.5, 0.5, 0.5),
        Vector3::z(),
        30.0,
        STATIC_SIDE,
        STATIC_SIDE,
    )
    .unwrap();
    for (camera, behind) in [(up, true), (sideways, false)] {
        let pose = camera.world_T_cam;
        let mut episode = script.episode(0);
        episode.static_calibration = Some(calibration(&camera, &pose));
        for p in [OBJECT, PLACE] {
            let seen = camera.project(&Point3::from(p));
            assert_eq!(
                matches!(seen, vapo_sim::render::Projection::BehindCamera),
                behind
            );
            assert!(!matches!(
                seen,
                vapo_sim::render::Projection::InImage { .. }
            ));
        }
        let labels = label_episode(&Recording::new(&episode).unwrap(), &cfg);
        assert_eq!(labels.static_labels.centre_count(), 0);
        assert!(labels.static_labels.dropped.outside_image > 100);
    }
}

#[test]
fn points_the_recorded_depth_does_not_show_are_dropped() {
    let mut episode = pick_and_place_twice().episode(0);
    // The floor lies 0.97 m from the static camera. Something 0.5 m away hides it in frames
    // 20..30; in frames 45..50 the camera sees 0.5 m past the grasp point (nothing is there);
    // in frame 40 a surface 3 cm in front of the point is the object itself.
    let pixels = STATIC_SIDE * STATIC_SIDE;
    episode.static_cam.depth[20 * pixels..30 * pixels].fill(0.5);
    episode.static_cam.depth[45 * pixels..50 * pixels].fill(1.47);
    episode.static_cam.depth[40 * pixels..41 * pixels].fill(0.94);
    let cfg = LabelConfig::default();
    let labels = label_episode(&Recording::new(&episode).unwrap(), &cfg);
    let s = &labels.static_labels;
    assert!(s.centres[20..30].iter().all(Vec::is_empty));
    assert!(s.centres[45..50].iter().all(Vec::is_empty));
    let kept = [19, 30, 40, 44, 50].map(|t| s.centres[t].len());
    assert_eq!(kept, [1; 5]);
    assert_eq!((s.dropped.occluded, s.dropped.in_free_space), (10, 5));

    // Without depth (imported data may have none: zeros) every point is kept.
    episode.static_cam.depth.fill(0.0);
    let labels = label_episode(&Recording::new(&episode).unwrap(), &cfg);
    assert!(labels.static_labels.centres[0..=55]
        .iter()
        .all(|c| c.len() == 1));
    assert_eq!(labels.static_labels.dropped, DroppedPoints::default());

    let mut off = cfg.clone();
    off.depth_check.enabled = false;
    let labels = label_episode(&Recording::new(&episode).unwrap(), &off);
    let s = &labels.static_labels;
    assert!(s.centres[20..50].iter().all(|c| c.len() == 1));
    assert_eq!(s.dropped, DroppedPoints::default());
}

#[test]
fn a_release_point_ends_when_its_surface_recedes() {
    let mut episode = pick_and_place_twice().episode(0);
    // From frame 120 the floor under the placed object lies 2 cm farther for 10 frames: the
    // object was pushed away. Later frames look as before, but the point stays gone.
    let pixels = STATIC_SIDE * STATIC_SIDE;
    for d in &mut episode.static_cam.depth[120 * pixels..130 * pixels] {
        *d += 0.02;
    }
    let labels = label_episode(&Recording::new(&episode).unwrap(), &authors_window());
    let s = &labels.static_labels;
    assert!(s.centres[105..120].iter().all(|c| c.len() == 1));
    assert!(s.centres[120..150].iter().all(Vec::is_empty));
    assert_eq!(s.dropped.moved_away, 30);
    // The re-grasp's own point is not a release point and is labelled as before.
    assert!(s.centres[150..=195].iter().all(|c| c.len() == 1));
}

#[test]
fn an_upcoming_grasp_is_labelled_back_to_where_its_object_was_placed() {
    let mut episode = pick_and_place_twice().episode(0);
    let object = in_static_camera(OBJECT);
    let regrasp = in_static_camera(REGRASP);
    let labels = label_episode(&Recording::new(&episode).unwrap(), &LabelConfig::default());
    let s = &labels.static_labels;
    // The first object lay there since the episode start; the placed one since its release
    // (frame 100, labelled from 105), with the re-grasp's point in place of the release point.
    assert_labelled_frames(s, 60, 0..=55, object);
    assert!(s.centres[61..105].iter().all(Vec::is_empty));
    for t in 105..=195 {
        assert_eq!(s.centres[t].len(), 1, "frame {t}");
        assert_near(s.centres[t][0], regrasp, &format!("frame {t}"));
    }

    // Until frame 20 the table shows 2 cm behind the surface seen just before the grasp: the
    // object was not there yet, so the labels start at frame 20.
    let pixels = STATIC_SIDE * STATIC_SIDE;
    for d in &mut episode.static_cam.depth[..20 * pixels] {
        *d += 0.02;
    }
    let labels = label_episode(&Recording::new(&episode).unwrap(), &LabelConfig::default());
    assert_labelled_frames(&labels.static_labels, 60, 20..=55, object);
    assert_eq!(labels.static_labels.dropped.moved_away, 20);
}

#[test]
fn a_grasp_point_hidden_throughout_its_window_takes_its_surface_from_the_frames_before() {
    let mut episode = pick_and_place_twice().episode(0);
    let object = in_static_camera(OBJECT);
    // The hand hides the first grasp point in its whole window (frames 10..=55 before the
    // close at 60); before frame 4 the table shows 2 cm behind the surface.
    let pixels = STATIC_SIDE * STATIC_SIDE;
    episode.static_cam.depth[10 * pixels..56 * pixels].fill(0.5);
    for d in &mut episode.static_cam.depth[..4 * pixels] {
        *d += 0.02;
    }
    let labels = label_episode(&Recording::new(&episode).unwrap(), &LabelConfig::default());
    let s = &labels.static_labels;
    assert!(s.centres[..4].iter().all(Vec::is_empty));
    for t in 4..10 {
        assert_eq!(s.centres[t].len(), 1, "frame {t}");
        assert_near(s.centres[t][0], object, &format!("frame {t}"));
    }
    assert!(s.centres[10..=55].iter().all(Vec::is_empty));
    assert_eq!((s.dropped.moved_away, s.dropped.occluded), (4, 46));
}

#[test]
fn split_holds_a_quarter_of_the_episodes_and_at_least_one() {
    for n in 2..=13 {
        let episodes: Vec<usize> = (0..n).map(|i| 3 * i + 1).collect();
        let (training, validation) = split_episodes(&episodes, 0.25, 7).unwrap();
        let expected = ((n as f64 * 0.25).round() as usize).max(1);
        assert_eq!(validation.len(), expected, "n = {n}");
        let mut all: Vec<usize> = training.iter().chain(&validation).copied().collect();
        all.sort_unstable();
        assert_eq!(all, episodes);
        assert_eq!(split_episodes(&episodes, 0.25, 7).unwrap().1, validation);
    }
    let episodes: Vec<usize> = (0..40).collect();
    let chosen: BTreeSet<Vec<usize>> = (0..5)
        .map(|seed| split_episodes(&episodes, 0.25, seed).unwrap().1)
        .collect();
    assert!(chosen.len() > 1, "the seed picks the validation episodes");
    assert!(matches!(
        split_episodes(&[4], 0.25, 0),
        Err(LabelError::TooFewEpisodes { found: 1 })
    ));
}

fn three_episodes() -> Vec<Episode> {
    let mut episodes = vec![
        pick_and_place_twice().episode(0),
        free_space_closes().episode(1),
        pick_and_place_twice().episode(2),
    ];
    // Episode 2 starts with the gripper closed: its first open is no release.
    for f in &mut episodes[2].frames[..5] {
        f.robot.gripper_closed = true;
    }
    episodes
}

#[test]
fn dataset_is_deterministic_and_reads_back() {
    let episodes = three_episodes();
    let cfg = LabelConfig::default();
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let mut reports = Vec::new();
    let summary = label_dataset(
        episodes
            .iter()
            .cloned()
            .map(Ok::<_, std::convert::Infallible>),
        a.path(),
        &cfg,
        &mut |p| reports.push(p.episodes_done),
    )
    .unwrap();
    assert_eq!(reports, vec![1, 2, 3]);
    label(&episodes, b.path(), &cfg);
    let mut files = 0;
    for entry in walk(a.path()) {
        let relative = entry.strip_prefix(a.path()).unwrap();
        let other = std::fs::read(b.path().join(relative)).unwrap();
        let bytes = std::fs::read(&entry).unwrap();
        assert!(
            bytes == other,
            "{} differs between runs",
            relative.display()
        );
        if entry.extension().is_some_and(|e| e == "npz") {
            // Two runs a second apart only differ if the zip entries carry the time of day:
            // the first local header's DOS time and date must be the fixed 1980-01-01 00:00.
            assert_eq!(bytes[10..14], [0, 0, 33, 0], "{}", relative.display());
        }
        files += 1;
    }
    assert_eq!(files, 1 + 2 * 3);

    assert_eq!(summary.episodes, 3);
    assert_eq!(
        (summary.training_episodes, summary.validation_episodes),
        (2, 1)
    );
    assert_eq!((summary.events_accepted, summary.events_rejected), (4, 2));
    assert_eq!(summary.label_precision_static, None);
    let frames: usize = episodes.iter().map(|e| e.frames.len()).sum();
    assert_eq!((summary.frames, summary.static_frames), (frames, frames));

    let manifest = read_manifest(a.path()).unwrap();
    assert_eq!(manifest.static_camera.radius_px, cfg.static_radius_px);
    assert_eq!(manifest.config, cfg);
    for kind in Camera::BOTH {
        let mut read: Vec<LabelledFrame> = Vec::new();
        for split in [Split::Training, Split::Validation] {
            read.extend(read_split(a.path(), kind, split, 1).unwrap());
        }
        read.sort_by_key(|f| f.episode);
        let expected: Vec<LabelledFrame> = episodes
            .iter()
            .flat_map(|e| {
                let labels = label_episode(&Recording::new(e).unwrap(), &cfg);
                let c = labels.camera(kind).clone();
                (0..c.len())
                    .map(|i| LabelledFrame {
                        height: c.height,
                        width: c.width,
                        gray: c.gray_frame(i).to_vec(),
                        centres: c.centres[i].clone(),
                        episode: e.index,
                    })
                    .collect::<Vec<_>>()
            })
            .collect();
        assert_eq!(read, expected, "{kind}");
        let centres: usize = read.iter().map(|f| f.centres.len()).sum();
        let counted = match kind {
            Camera::Static => summary.static_centres,
            Camera::Gripper => summary.gripper_centres,
        };
        assert_eq!(centres, counted);

        // A stride keeps frames 0, 3, 6, ... of each episode.
        let strided = read_split(a.path(), kind, Split::Training, 3).unwrap();
        let training: Vec<&LabelledFrame> = expected
            .iter()
            .filter(|f| manifest.training.contains(&f.episode))
            .collect();
        let mut kept = Vec::new();
        for &episode in &manifest.training {
            let frames = training.iter().filter(|f| f.episode == episode);
            kept.extend(frames.step_by(3).map(|f| (*f).clone()));
        }
        assert!(
            kept.len() < training.len(),
            "{kind}: the stride must drop frames"
        );
        assert_eq!(strided, kept, "{kind}");
    }
}

use crate::sample::LabelledFrame;

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files.extend(walk(&path));
        } else {
            files.push(path);
        }
    }
    files.sort();
    files
}

/// Rewrites one field of a stored episode file.
fn rewrite_field(
    path: &Path,
    field: &str,
    write: impl Fn(&mut ndarray_npy::NpzWriter<std::fs::File>),
) {
    let mut reader = ndarray_npy::NpzReader::new(std::fs::File::open(path).unwrap()).unwrap();
    let gray: ndarray::Array3<u8> = reader.by_name("gray").unwrap();
    let frame_index: ndarray::Array1<u32> = reader.by_name("frame_index").unwrap();
    let offsets: ndarray::Array1<u32> = reader.by_name("centre_offsets").unwrap();
    let centres: ndarray::Array2<f32> = reader.by_name("centres").unwrap();
    let mut npz = ndarray_npy::NpzWriter::new(std::fs::File::create(path).unwrap());
    if field != "gray" {
        npz.add_array("gray", &gray).unwrap();
    }
    if field != "frame_index" {
        npz.add_array("frame_index", &frame_index).unwrap();
    }
    if field != "centre_offsets" {
        npz.add_array("centre_offsets", &offsets).unwrap();
    }
    if field != "centres" {
        npz.add_array("centres", &centres).unwrap();
    }
    write(&mut npz);
    npz.finish().unwrap();
}

#[test]
fn reader_names_the_file_and_field_of_bad_data() {
    let episodes = three_episodes();
    let dir = tempfile::tempdir().unwrap();
    label(&episodes, dir.path(), &LabelConfig::default());
    let manifest = read_manifest(dir.path()).unwrap();
    let path = episode_path(dir.path(), Camera::Static, 0);
    let original = std::fs::read(&path).unwrap();
    let expect_error = |field: &str| {
        let err = read_episode(dir.path(), &manifest, Camera::Static, 0).unwrap_err();
        let message = err.to_string();
        assert!(
            message.contains("episode_000000.npz") && message.contains(field),
            "expected {field} in: {message}"
        );
        std::fs::write(&path, &original).unwrap();
    };

    rewrite_field(&path, "gray", |npz| {
        npz.add_array("gray", &ndarray::Array3::<u8>::zeros((272, 10, 10)))
            .unwrap()
    });
    expect_error("gray");
    rewrite_field(&path, "gray", |npz| {
        npz.add_array("gray", &ndarray::Array2::<u8>::zeros((10, 10)))
            .unwrap()
    });
    expect_error("gray");
    rewrite_field(&path, "centre_offsets", |npz| {
        npz.add_array("centre_offsets", &ndarray::Array1::<u32>::zeros(3))
            .unwrap()
    });
    expect_error("centre_offsets");
    rewrite_field(&path, "centres", |npz| {
        npz.add_array("centres", &ndarray::Array2::<f32>::zeros((4, 3)))
            .unwrap()
    });
    expect_error("centres");
    rewrite_field(&path, "frame_index", |_| {});
    expect_error("frame_index");
    rewrite_field(&path, "centres", |npz| {
        npz.add_array("centres", &ndarray::Array2::<f64>::zeros((4, 2)))
            .unwrap()
    });
    expect_error("centres");
    std::fs::write(&path, &original[..original.len() / 2]).unwrap();
    expect_error("zip");

    // Unknown manifest keys are refused.
    let manifest_path = dir.path().join(MANIFEST_FILE);
    let text = std::fs::read_to_string(&manifest_path).unwrap();
    std::fs::write(&manifest_path, text.replacen('{', "{\"extra\": 1,", 1)).unwrap();
    let message = read_manifest(dir.path()).unwrap_err().to_string();
    assert!(
        message.contains("split.json") && message.contains("extra"),
        "{message}"
    );
}

#[test]
fn relabelling_removes_the_old_manifest_first() {
    let episodes = three_episodes();
    let dir = tempfile::tempdir().unwrap();
    label(&episodes, dir.path(), &LabelConfig::default());
    let mut broken = episodes.clone();
    broken[1].static_cam.rgb.pop();
    let err = label_dataset(
        broken.into_iter().map(Ok::<_, std::convert::Infallible>),
        dir.path(),
        &LabelConfig::default(),
        &mut no_progress,
    )
    .unwrap_err();
    assert!(err.to_string().contains("static_cam.rgb"), "{err}");
    assert!(!dir.path().join(MANIFEST_FILE).exists());
}

#[test]
fn precision_and_coverage_count_centres_on_objects_and_the_drawer_handle() {
    let mut episode = pick_and_place_twice().episode(0);
    let cfg = LabelConfig::default();
    let labels = label_episode(&Recording::new(&episode).unwrap(), &cfg);
    let s = &labels.static_labels;
    let (t, pixels) = (episode.frames.len(), STATIC_SIDE * STATIC_SIDE);
    // An object under the first grasp point in every frame, the table elsewhere.
    let mut static_seg = vec![1u32; t * pixels];
    let [row, col] = s.centres[30][0];
    for f in 0..t {
        static_seg[f * pixels + row as usize * STATIC_SIDE + col as usize] = 10;
    }
    let count = evaluation::count_against_truth(s, &static_seg, t, 0, "seg").unwrap();
    let on_first_grasp = (0..=55).count();
    assert_eq!(count.centres, s.centre_count());
    assert_eq!(count.on_target, on_first_grasp);
    // One pixel is too small to count as in view.
    assert_eq!((count.parts_in_view, count.coverage()), (0, None));

    // In view: object 11, a 9x9 block around the first grasp point (labelled in the frames
    // up to its grasp), and object 12, a 10x10 block in the corner (never labelled).
    let mut seg_in_view = vec![1u32; t * pixels];
    let in_block =
        |r: usize, c: usize| r.abs_diff(row as usize) < 5 && c.abs_diff(col as usize) < 5;
    for f in 0..t {
        for r in 0..STATIC_SIDE {
            for c in 0..STATIC_SIDE {
                let id = match (in_block(r, c), r < 10 && c < 10) {
                    (true, _) => 11,
                    (false, true) => 12,
                    (false, false) => continue,
                };
                seg_in_view[f * pixels + r * STATIC_SIDE + c] = id;
            }
        }
    }
    let count = evaluation::count_against_truth(s, &seg_in_view, t, 0, "seg").unwrap();
    let frames_labelled_on_11 = s
        .centres
        .iter()
        .filter(|frame| frame.iter().any(|&[r, c]| in_block(r as usize, c as usize)))
        .count();
    assert!(frames_labelled_on_11 >= on_first_grasp);
    assert!(s
        .centres
        .iter()
        .flatten()
        .all(|&[r, c]| r >= 10.0 || c >= 10.0));
    assert_eq!(count.parts_in_view, 2 * s.len());
    assert_eq!(count.parts_labelled, frames_labelled_on_11);
    assert!(evaluation::is_graspable(6) && evaluation::is_graspable(12));
    assert!(!evaluation::is_graspable(5) && !evaluation::is_graspable(2));

    let gripper_pixels = 64 * 64;
    episode.ground_truth = Some(GroundTruth {
        static_seg,
        gripper_seg: vec![6; t * gripper_pixels],
        seg_names: vec![
            (1, "table".into()),
            (6, "drawer_handle".into()),
            (10, "mug".into()),
        ],
        ..Default::default()
    });
    let dir = tempfile::tempdir().unwrap();
    let summary = label(
        &[episode.clone(), pick_and_place_twice().episode(1)],
        dir.path(),
        &cfg,
    );
    let expected = on_first_grasp as f64 / s.centre_count() as f64;
    assert!((summary.label_precision_static.unwrap() - expected).abs() < 1e-12);
    assert_eq!(summary.label_precision_gripper, Some(1.0));
    // The drawer handle fills every gripper frame, so coverage is the share of approach
    // frames with a centre.
    let gripper_labels = &labels.gripper_labels;
    let with_centres = gripper_labels
        .centres
        .iter()
        .filter(|c| !c.is_empty())
        .count();
    let coverage = with_centres as f64 / gripper_labels.len() as f64;
    assert!(coverage > 0.0);
    assert_eq!(summary.label_coverage_gripper, Some(coverage));

    episode.ground_truth.as_mut().unwrap().gripper_seg.pop();
    let err = evaluation::count_against_truth(
        &labels.gripper_labels,
        &episode.ground_truth.as_ref().unwrap().gripper_seg,
        t,
        0,
        "ground_truth.gripper_seg",
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("ground_truth.gripper_seg"),
        "{err}"
    );
}

#[test]
fn config_rejects_unknown_keys_and_bad_values() {
    let err = serde_json::from_str::<LabelConfig>(r#"{"static_radius": 3}"#).unwrap_err();
    assert!(err.to_string().contains("static_radius"), "{err}");
    let cfg: LabelConfig = serde_json::from_str(r#"{"grasp_check": {"hold_frames": 3}}"#).unwrap();
    assert_eq!(cfg.grasp_check.hold_frames, 3);
    assert!(cfg.grasp_check.enabled);
    for broken in [
        LabelConfig {
            static_frames_before_grasp: [9, 3],
            ..Default::default()
        },
        LabelConfig {
            gripper_radius_px: f32::NAN,
            ..Default::default()
        },
        LabelConfig {
            validation_fraction: 1.0,
            ..Default::default()
        },
        LabelConfig {
            grasp_check: GraspCheck {
                closed_width_m: 0.09,
                ..Default::default()
            },
            ..Default::default()
        },
    ] {
        assert!(matches!(
            broken.validate(),
            Err(LabelError::InvalidConfig { .. })
        ));
    }
    assert!(LabelConfig::default().validate().is_ok());
}

#[test]
fn figure_shows_frame_mask_directions_and_centres() {
    let frame = LabelledFrame {
        height: 64,
        width: 64,
        gray: vec![100; 64 * 64],
        centres: vec![[20.0, 40.0]],
        episode: 0,
    };
    let figure = viz::label_figure(&frame, 8.0).unwrap();
    let panel = viz::PANEL_HEIGHT as u32;
    assert_eq!((figure.width(), figure.height()), (4 * panel, panel));
    let scale = panel as f32 / 64.0;
    let (x, y) = ((40.0 * scale) as u32, (20.0 * scale) as u32);
    // The centre is marked on the frame; the mask is white around it and black far away.
    assert_eq!(figure.get_pixel(x, y).0, [255, 40, 40]);
    assert_eq!(figure.get_pixel(x, y + 3 * scale as u32).0, [100; 3]);
    assert_eq!(
        figure
            .get_pixel(panel + x + 3 * scale as u32, y + 3 * scale as u32)
            .0,
        [255; 3]
    );
    assert_eq!(figure.get_pixel(panel + 2, 2).0, [0; 3]);
    // A pixel left of the centre points right (+col); its colour is the wheel's right side.
    let (mask, directions) = directions_from_centres(64, 64, &frame.centres, 8.0).unwrap();
    assert!(mask[20 * 64 + 35]);
    let colour = viz::direction_colour(directions[20 * 64 + 35]);
    let left = figure
        .get_pixel(2 * panel + (35.5 * scale) as u32, (20.5 * scale) as u32)
        .0;
    assert_eq!(left, colour);
    // Legend pixel (32, 60) lies right of the wheel's centre (32, 32).
    let wheel = figure
        .get_pixel(3 * panel + (60.5 * scale) as u32, (32.5 * scale) as u32)
        .0;
    let d = 0.5f32.hypot(28.5);
    assert_eq!(wheel, viz::direction_colour([0.5 / d, 28.5 / d]));
}

mod fuzz {
    //! Byte mutations of a label directory's files (`split.json`, a camera's npz): reading a
    //! split gives frames or an error naming the damaged file, never a panic.

    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 16, failure_persistence: None, rng_seed: proptest::test_runner::RngSeed::Fixed(0), ..ProptestConfig::default() })]

        #[test]
        fn mutated_label_files_give_frames_or_an_error_naming_the_file(
            file in 0usize..3,
            edits in proptest::collection::vec((0usize..1 << 20, 0u8..3, any::<u8>()), 1..5),
        ) {
            let dir = tempfile::tempdir().unwrap();
            let script = pick_and_place_twice();
            label(&[script.episode(0), script.episode(1)], dir.path(), &authors_window());
            let name = ["split.json", "static/episode_000000.npz", "gripper/episode_000001.npz"][file];
            let path = dir.path().join(name);
            let mut bytes = std::fs::read(&path).unwrap();
            for &(at, kind, value) in &edits {
                if bytes.is_empty() {
                    break;
                }
                let at = at % bytes.len();
                match kind {
                    0 => bytes[at] ^= value.max(1),
                    1 => bytes.truncate(at),
                    _ => bytes[at] = value,
                }
            }
            std::fs::write(&path, bytes).unwrap();
            let file_name = path.file_name().unwrap().to_string_lossy().into_owned();
            for (kind, split) in [(Camera::Static, Split::Training), (Camera::Gripper, Split::Validation), (Camera::Static, Split::Validation), (Camera::Gripper, Split::Training)] {
                if let Err(e) = read_split(dir.path(), kind, split, 1) {
                    prop_assert!(e.to_string().contains(&file_name), "{name}: {e}");
                }
            }
        }
    }
}
