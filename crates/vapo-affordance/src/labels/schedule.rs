//! The interaction-point set over time: which world points are labelled in which frame.
//!
//! Static camera: an upcoming grasp point is labelled in the frames shortly before its grasp
//! (the nearest few skipped: the arm hides the object), and each release point from a few
//! frames after its release until an object is grasped again near it. Gripper camera: during
//! each approach (from the previous release, or the episode start, to the grasp) the grasp
//! point and the release points still in place.
//!
//! A release point "replaced" by a nearby grasp stops being labelled where that grasp's own
//! labels start, so one object never carries two nearby centres.

use super::config::LabelConfig;
use super::events::Interaction;
use super::recording::CameraKind;
use std::ops::Range;
use vapo_sim::math::Point3;

/// A world point to label in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScheduledPoint {
    pub point: Point3<f64>,
    /// For a release point, the index of the interaction that released it.
    pub release_of: Option<usize>,
}

impl ScheduledPoint {
    fn grasp(point: Point3<f64>) -> Self {
        ScheduledPoint {
            point,
            release_of: None,
        }
    }

    fn release(point: Point3<f64>, interaction: usize) -> Self {
        ScheduledPoint {
            point,
            release_of: Some(interaction),
        }
    }
}

/// Frame ranges of every labelled point of one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Schedule {
    frames: usize,
    /// Static camera: (frames, point), grasp points and release points alike.
    static_points: Vec<(Range<usize>, ScheduledPoint)>,
    /// Gripper camera, one entry per approach.
    approaches: Vec<Approach>,
}

/// The open-gripper frames leading to one grasp and what is labelled in them.
#[derive(Clone, Debug, PartialEq)]
struct Approach {
    frames: Range<usize>,
    grasp_point: ScheduledPoint,
    /// Release points in place during the whole approach (all were released before it).
    release_points: Vec<ScheduledPoint>,
}

impl Schedule {
    pub fn new(interactions: &[Interaction], frames: usize, cfg: &LabelConfig) -> Schedule {
        // Approach i starts where the previous interaction ended.
        let approach_start = |i: usize| -> usize {
            match i {
                0 => 0,
                _ => {
                    let previous = interactions[i - 1].release.as_ref();
                    previous
                        .expect("a close needs an open gripper before it")
                        .frame
                }
            }
        };
        let [nearest, farthest] = cfg.static_frames_before_grasp;
        let static_grasp_frames = |i: usize| -> Range<usize> {
            let grasp = interactions[i].grasp_frame;
            let start = grasp.saturating_sub(farthest).max(approach_start(i));
            start..(grasp + 1).saturating_sub(nearest).max(start)
        };
        // The first later grasp within the removal radius of each release point.
        let release_point = |i: usize| interactions[i].release.as_ref().and_then(|r| r.point);
        let replaced_by = |i: usize| -> Option<usize> {
            let point = release_point(i)?;
            (i + 1..interactions.len()).find(|&j| {
                (interactions[j].grasp_point - point).norm() <= cfg.release_point_removal_radius_m
            })
        };

        let mut static_points = Vec::new();
        for (i, interaction) in interactions.iter().enumerate() {
            let grasp = ScheduledPoint::grasp(interaction.grasp_point);
            static_points.push((static_grasp_frames(i), grasp));
            if let (Some(release), Some(point)) = (&interaction.release, release_point(i)) {
                let start = release.frame + cfg.static_frames_skipped_after_release;
                let end = replaced_by(i).map_or(frames, |j| static_grasp_frames(j).start);
                static_points.push((start.min(end)..end, ScheduledPoint::release(point, i)));
            }
        }
        let approaches = (0..interactions.len())
            .map(|i| Approach {
                frames: approach_start(i)..interactions[i].grasp_frame + 1,
                grasp_point: ScheduledPoint::grasp(interactions[i].grasp_point),
                release_points: (0..i)
                    .filter(|&m| replaced_by(m).is_none_or(|j| j > i))
                    .filter_map(|m| Some(ScheduledPoint::release(release_point(m)?, m)))
                    .collect(),
            })
            .collect();
        Schedule {
            frames,
            static_points,
            approaches,
        }
    }

    /// The frames of `camera` that go into the labelled dataset: every static frame, and the
    /// gripper frames of approaches (the only ones whose labels are known).
    pub fn labelled_frames(&self, camera: CameraKind) -> Vec<usize> {
        match camera {
            CameraKind::Static => (0..self.frames).collect(),
            CameraKind::Gripper => self
                .approaches
                .iter()
                .flat_map(|a| a.frames.clone())
                .collect(),
        }
    }

    /// Points labelled in frame `t` of `camera`.
    pub fn points(&self, camera: CameraKind, t: usize) -> Vec<ScheduledPoint> {
        match camera {
            CameraKind::Static => self
                .static_points
                .iter()
                .filter(|(frames, _)| frames.contains(&t))
                .map(|&(_, point)| point)
                .collect(),
            CameraKind::Gripper => self
                .approaches
                .iter()
                .filter(|a| a.frames.contains(&t))
                .flat_map(|a| std::iter::once(a.grasp_point).chain(a.release_points.clone()))
                .collect(),
        }
    }
}
