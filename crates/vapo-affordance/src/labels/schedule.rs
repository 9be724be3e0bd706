//! The interaction-point set over time: which world points are labelled in which frame.
//!
//! Static camera: an upcoming grasp point is labelled in every frame since its object was put
//! there (the episode start, or the last release near it), up to shortly before its grasp (the
//! nearest few skipped: the arm hides the object); with `static_grasp_since_placed` off, only
//! in the authors' window of frames before the grasp. Each release point is labelled from a
//! few frames after its release until an object is grasped again near it. Gripper camera:
//! during each approach (from the previous release, or the episode start, to the grasp) the
//! grasp point and the release points still in place.
//!
//! A release point "replaced" by a nearby grasp stops being labelled where that grasp's own
//! labels start, so one object never carries two nearby centres.

use super::config::LabelConfig;
use super::events::Interaction;
use crate::camera::Camera;
use std::ops::Range;
use vapo_sim::math::Point3;

/// A world point to label in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScheduledPoint {
    pub point: Point3<f64>,
    pub source: PointSource,
}

/// The interaction (by index) a labelled point comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PointSource {
    /// Where interaction `i` will grasp.
    Grasp(usize),
    /// Where interaction `i` released its object.
    Release(usize),
}

impl ScheduledPoint {
    fn grasp(point: Point3<f64>, interaction: usize) -> Self {
        ScheduledPoint {
            point,
            source: PointSource::Grasp(interaction),
        }
    }

    fn release(point: Point3<f64>, interaction: usize) -> Self {
        ScheduledPoint {
            point,
            source: PointSource::Release(interaction),
        }
    }
}

/// The static frames of one scheduled point.
#[derive(Clone, Debug, PartialEq)]
pub struct StaticEntry {
    pub frames: Range<usize>,
    /// For a grasp point, the tail of `frames` inside the authors' window before the grasp,
    /// where its object is surely in place; empty for a release point.
    pub window: Range<usize>,
    pub point: ScheduledPoint,
}

/// Frame ranges of every labelled point of one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Schedule {
    frames: usize,
    /// Static camera: grasp points and release points alike.
    static_points: Vec<StaticEntry>,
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
        let radius = cfg.release_point_removal_radius_m;
        let release_point = |i: usize| interactions[i].release.as_ref().and_then(|r| r.point);
        let near = |a: Point3<f64>, b: Point3<f64>| (a - b).norm() <= radius;
        let release_label_start = |frame: usize| frame + cfg.static_frames_skipped_after_release;
        // Since when the object grasped by interaction i has been in place: the last earlier
        // interaction near its grasp point put it there (a release) or took another object
        // away (a grasp whose object went elsewhere); with none, the episode start.
        let placed_since = |i: usize| -> usize {
            let p = interactions[i].grasp_point;
            (0..i)
                .rev()
                .find_map(|k| {
                    let release = interactions[k].release.as_ref()?;
                    match release_point(k) {
                        Some(q) if near(q, p) => Some(release_label_start(release.frame)),
                        _ if near(interactions[k].grasp_point, p) => Some(release.frame),
                        _ => None,
                    }
                })
                .unwrap_or(0)
        };
        let static_grasp_frames = |i: usize| -> (Range<usize>, Range<usize>) {
            let grasp = interactions[i].grasp_frame;
            let end = (grasp + 1).saturating_sub(nearest);
            let window_start = grasp.saturating_sub(farthest).max(approach_start(i));
            let start = match cfg.static_grasp_since_placed {
                true => placed_since(i).min(window_start),
                false => window_start,
            };
            (start.min(end)..end, window_start.min(end)..end)
        };
        // The first later grasp within the removal radius of each release point.
        let replaced_by = |i: usize| -> Option<usize> {
            let point = release_point(i)?;
            (i + 1..interactions.len()).find(|&j| near(interactions[j].grasp_point, point))
        };

        let mut static_points = Vec::new();
        for (i, interaction) in interactions.iter().enumerate() {
            let (grasp_frames, window) = static_grasp_frames(i);
            static_points.push(StaticEntry {
                frames: grasp_frames,
                window,
                point: ScheduledPoint::grasp(interaction.grasp_point, i),
            });
            if let (Some(release), Some(point)) = (&interaction.release, release_point(i)) {
                let start = release_label_start(release.frame);
                let end = replaced_by(i).map_or(frames, |j| static_grasp_frames(j).0.start);
                static_points.push(StaticEntry {
                    frames: start.min(end)..end,
                    window: 0..0,
                    point: ScheduledPoint::release(point, i),
                });
            }
        }
        let approaches = (0..interactions.len())
            .map(|i| Approach {
                frames: approach_start(i)..interactions[i].grasp_frame + 1,
                grasp_point: ScheduledPoint::grasp(interactions[i].grasp_point, i),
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
    pub fn labelled_frames(&self, camera: Camera) -> Vec<usize> {
        match camera {
            Camera::Static => (0..self.frames).collect(),
            Camera::Gripper => self
                .approaches
                .iter()
                .flat_map(|a| a.frames.clone())
                .collect(),
        }
    }

    /// The static camera's scheduled points with their frames.
    pub fn static_entries(&self) -> &[StaticEntry] {
        &self.static_points
    }

    /// Points labelled in frame `t` of `camera`.
    pub fn points(&self, camera: Camera, t: usize) -> Vec<ScheduledPoint> {
        match camera {
            Camera::Static => self
                .static_points
                .iter()
                .filter(|entry| entry.frames.contains(&t))
                .map(|entry| entry.point)
                .collect(),
            Camera::Gripper => self
                .approaches
                .iter()
                .filter(|a| a.frames.contains(&t))
                .flat_map(|a| std::iter::once(a.grasp_point).chain(a.release_points.clone()))
                .collect(),
        }
    }
}
