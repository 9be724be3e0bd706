//! Labels of one episode: grayscale frames with the projected interaction points as centres.

use super::config::{DepthCheck, LabelConfig, Visibility};
use super::events::{detect_events, Events};
use super::recording::Recording;
use super::schedule::{PointSource, Schedule};
use crate::camera::Camera;
use crate::model::rgb_to_gray;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet};
use vapo_sim::math::{Point3, Vector3};
use vapo_sim::render::Projection;

/// The labelled frames of one camera of one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraLabels {
    pub height: usize,
    pub width: usize,
    /// The recorded frame each labelled frame comes from.
    pub frame_index: Vec<usize>,
    /// Row-major grayscale images, `frame_index.len() * height * width`.
    pub gray: Vec<u8>,
    /// Per labelled frame, the centres as continuous (row, col) pixel coordinates.
    pub centres: Vec<Vec<[f32; 2]>>,
    /// Scheduled points that were not labelled, by reason.
    pub dropped: DroppedPoints,
}

/// Counts of scheduled points (one per frame they were due in) that got no centre.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DroppedPoints {
    /// Behind the camera or outside the image.
    pub outside_image: usize,
    /// Something nearer hides it in the recorded depth.
    pub occluded: usize,
    /// The recorded depth shows nothing there: the camera sees past it.
    pub in_free_space: usize,
    /// A release point whose object was taken or pushed away, or an upcoming grasp point
    /// whose object was not there yet (static camera).
    pub moved_away: usize,
}

impl DroppedPoints {
    pub fn add(&mut self, other: &DroppedPoints) {
        self.outside_image += other.outside_image;
        self.occluded += other.occluded;
        self.in_free_space += other.in_free_space;
        self.moved_away += other.moved_away;
    }
}

impl CameraLabels {
    pub fn len(&self) -> usize {
        self.frame_index.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frame_index.is_empty()
    }

    pub fn centre_count(&self) -> usize {
        self.centres.iter().map(Vec::len).sum()
    }

    pub fn gray_frame(&self, i: usize) -> &[u8] {
        let n = self.height * self.width;
        &self.gray[i * n..(i + 1) * n]
    }
}

/// Everything labelled in one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeLabels {
    pub episode: usize,
    pub events: Events,
    pub static_labels: CameraLabels,
    pub gripper_labels: CameraLabels,
}

impl EpisodeLabels {
    pub fn camera(&self, kind: Camera) -> &CameraLabels {
        match kind {
            Camera::Static => &self.static_labels,
            Camera::Gripper => &self.gripper_labels,
        }
    }
}

/// Labels one episode from its robot states, calibrations and images alone.
pub fn label_episode(recording: &Recording, cfg: &LabelConfig) -> EpisodeLabels {
    let mut events = detect_events(recording, &cfg.grasp_check);
    if cfg.land_dropped_objects {
        land_dropped_objects(recording, &mut events, cfg);
    }
    let schedule = Schedule::new(&events.interactions, recording.len(), cfg);
    let [static_labels, gripper_labels] =
        Camera::BOTH.map(|kind| label_camera(recording, &schedule, kind, &cfg.depth_check));
    EpisodeLabels {
        episode: recording.episode,
        events,
        static_labels,
        gripper_labels,
    }
}

/// Where a world point falls in one recorded frame.
struct Sight {
    u: f64,
    v: f64,
    /// The recorded depth at its pixel.
    recorded: f32,
    /// The point's own camera depth.
    depth: f64,
}

/// A world point's pixel (u, v) in frame `t` of `kind`, the recorded depth there and its own
/// camera depth; None behind the camera or outside the image.
fn sight(recording: &Recording, kind: Camera, t: usize, point: &Point3<f64>) -> Option<Sight> {
    let images = recording.images(kind);
    let camera = recording.camera(kind, t);
    let Projection::InImage { u, v, depth } = camera.project(point) else {
        return None;
    };
    let (row, col) = camera.pixel_of(u, v)?;
    let recorded = images.depth[(t * images.height + row) * images.width + col];
    Some(Sight {
        u,
        v,
        recorded,
        depth,
    })
}

/// How far below a release point [`land_dropped_objects`] looks for a surface, and in what
/// steps (well inside the depth check's tolerance, so no surface is stepped over), and how far
/// the TCP must have moved away first (the hand's own surfaces lie within the depth check's
/// tolerance of its TCP).
const LANDING_SEARCH_M: f64 = 0.5;
const LANDING_STEP_M: f64 = 0.005;
const LANDING_HAND_CLEARANCE_M: f64 = 0.15;

/// Moves every release point the static camera sees past (the recorded depth lies beyond
/// it: the object was let go above the table, or the TCP was above the object's top) straight
/// down onto the first surface the recorded depth shows below it. It is judged in the first
/// frame, from `dropped_object_settle_frames` after the release to the next close, in which
/// the hand has moved away and nothing nearer hides the way down; a point on or behind the
/// recorded surface, or whose way down stays hidden or leaves the image, is kept. Only the
/// static camera's depth and calibration are read, as a real robot's. (Objects that slip
/// out of the fingers while carried stay without a point: the TCP where the fingers met,
/// dropped the same way, put 0.6 % of the static centres on the table in 24 episodes.)
fn land_dropped_objects(recording: &Recording, events: &mut Events, cfg: &LabelConfig) {
    let check = &cfg.depth_check;
    if !check.enabled {
        return;
    }
    // The first surface straight below `point` in frame t: Err(()) when something nearer
    // hides the way down (the arm), Ok(None) when the frame cannot tell.
    let surface_below = |t: usize, point: &Point3<f64>| -> Result<Option<Point3<f64>>, ()> {
        let steps = (LANDING_SEARCH_M / LANDING_STEP_M).round() as usize;
        for k in 0..=steps {
            let below = point - Vector3::z() * (k as f64 * LANDING_STEP_M);
            let Some(s) = sight(recording, Camera::Static, t, &below) else {
                return Ok(None);
            };
            if s.recorded <= 0.0 {
                return Ok(None);
            }
            match check.judge(s.recorded, s.depth) {
                // The surface itself: where the way down first reaches the recorded depth.
                Visibility::Visible if s.recorded as f64 <= s.depth => return Ok(Some(below)),
                Visibility::Visible | Visibility::InFreeSpace => {}
                Visibility::Occluded => return Err(()),
            }
        }
        Ok(None)
    };
    for interaction in &mut events.interactions {
        let Some(release) = interaction.release.as_mut() else {
            continue;
        };
        let Some(point) = release.point else {
            continue;
        };
        let next_close = events
            .closes
            .iter()
            .map(|close| close.frame)
            .find(|&frame| frame > release.frame)
            .unwrap_or(recording.len());
        let first_clear = (release.frame + cfg.dropped_object_settle_frames..next_close)
            .filter(|&t| (recording.tcp_position(t) - point).norm() > LANDING_HAND_CLEARANCE_M)
            .find_map(|t| surface_below(t, &point).ok());
        if let Some(Some(landed)) = first_clear {
            release.point = Some(landed);
        }
    }
}

fn label_camera(
    recording: &Recording,
    schedule: &Schedule,
    kind: Camera,
    depth_check: &DepthCheck,
) -> CameraLabels {
    let images = recording.images(kind);
    let pixels = images.height * images.width;
    let frame_index = schedule.labelled_frames(kind);
    let mut gray = Vec::with_capacity(frame_index.len() * pixels);
    let mut centres = Vec::with_capacity(frame_index.len());
    let mut dropped = DroppedPoints::default();
    let sight = |t: usize, point: &Point3<f64>| sight(recording, kind, t, point);
    // Static camera: the depth first seen at each release point, and the release points whose
    // object has gone; the first frame each upcoming grasp point's object is in place. The
    // gripper camera moves, so its depths cannot be compared over time.
    let mut release_surface: HashMap<usize, f32> = HashMap::new();
    let mut gone: HashSet<usize> = HashSet::new();
    let placed_from: HashMap<usize, usize> = match kind {
        Camera::Static => grasp_surfaces_placed_from(schedule, depth_check, &sight),
        Camera::Gripper => HashMap::new(),
    };
    for &t in &frame_index {
        gray.extend(rgb_to_gray(
            &images.rgb[t * pixels * 3..(t + 1) * pixels * 3],
        ));
        let mut frame_centres = Vec::new();
        for scheduled in schedule.points(kind, t) {
            let tracked = match (kind, scheduled.source) {
                (Camera::Static, PointSource::Release(m)) => Some(m),
                _ => None,
            };
            let Some(Sight {
                u,
                v,
                recorded,
                depth,
            }) = sight(t, &scheduled.point)
            else {
                dropped.outside_image += 1;
                continue;
            };
            let not_placed_yet = match (kind, scheduled.source) {
                (Camera::Static, PointSource::Grasp(i)) => placed_from.get(&i) > Some(&t),
                _ => false,
            };
            if not_placed_yet || tracked.is_some_and(|m| gone.contains(&m)) {
                dropped.moved_away += 1;
                continue;
            }
            match depth_check.judge(recorded, depth) {
                Visibility::Occluded => dropped.occluded += 1,
                Visibility::InFreeSpace => dropped.in_free_space += 1,
                Visibility::Visible => {
                    if let (Some(m), true) = (tracked, depth_check.enabled && recorded > 0.0) {
                        let first_seen = *release_surface.entry(m).or_insert(recorded);
                        if depth_check.receded(recorded, first_seen) {
                            gone.insert(m);
                            dropped.moved_away += 1;
                            continue;
                        }
                    }
                    frame_centres.push([v as f32, u as f32]);
                }
            }
        }
        centres.push(frame_centres);
    }
    CameraLabels {
        height: images.height,
        width: images.width,
        frame_index,
        gray,
        centres,
        dropped,
    }
}

/// For each upcoming grasp point of the static camera, the first frame from which its object
/// is in place, where the depth says so: the reference surface is the median recorded depth
/// over the visible frames of the authors' window just before the grasp (if the hand hides
/// the point in all of them, over as many of the nearest visible frames before the window),
/// and going back from the grasp the labels end where the depth recedes
/// `release_surface_recede_m` behind it (the table shows: the object was not there yet). A
/// point the recorded depth never shows is labelled in its window only; without recorded
/// depth (zeros) nothing is cut.
fn grasp_surfaces_placed_from(
    schedule: &Schedule,
    depth_check: &DepthCheck,
    sight: &dyn Fn(usize, &Point3<f64>) -> Option<Sight>,
) -> HashMap<usize, usize> {
    let mut placed_from = HashMap::new();
    if !depth_check.enabled {
        return placed_from;
    }
    let visible_depth = |t: usize, point: &Point3<f64>| {
        let s = sight(t, point)?;
        (s.recorded > 0.0 && depth_check.judge(s.recorded, s.depth) == Visibility::Visible)
            .then_some(s.recorded)
    };
    for entry in schedule.static_entries() {
        let PointSource::Grasp(i) = entry.point.source else {
            continue;
        };
        let point = &entry.point.point;
        let mut window: Vec<f32> = entry
            .window
            .clone()
            .filter_map(|t| visible_depth(t, point))
            .collect();
        if window.is_empty() {
            // The hand hid the point throughout the window (it approached along the static
            // camera's line of sight): as many of the nearest visible frames before the
            // window show the surface instead.
            window = (entry.frames.start..entry.window.start)
                .rev()
                .filter_map(|t| visible_depth(t, point))
                .take(entry.window.len().max(1))
                .collect();
        }
        window.sort_by(f32::total_cmp);
        let Some(&reference) = window.get(window.len() / 2) else {
            let depth_recorded = entry
                .window
                .clone()
                .any(|t| sight(t, point).is_some_and(|s| s.recorded > 0.0));
            if depth_recorded {
                placed_from.insert(i, entry.window.start);
            }
            continue;
        };
        let receded =
            entry.frames.clone().rev().find(|&t| {
                visible_depth(t, point).is_some_and(|d| depth_check.receded(d, reference))
            });
        if let Some(t) = receded {
            placed_from.insert(i, t + 1);
        }
    }
    placed_from
}
