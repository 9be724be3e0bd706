//! Labels of one episode: grayscale frames with the projected interaction points as centres.

use super::config::LabelConfig;
use super::events::{detect_events, Events};
use super::recording::{CameraKind, Recording};
use super::schedule::Schedule;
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
    /// Scheduled points that fell behind the camera or outside the image.
    pub points_dropped: usize,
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
    pub fn camera(&self, kind: CameraKind) -> &CameraLabels {
        match kind {
            CameraKind::Static => &self.static_labels,
            CameraKind::Gripper => &self.gripper_labels,
        }
    }
}

/// Labels one episode from its robot states, calibrations and images alone.
pub fn label_episode(recording: &Recording, cfg: &LabelConfig) -> EpisodeLabels {
    let events = detect_events(recording, &cfg.grasp_check);
    let schedule = Schedule::new(&events.interactions, recording.len(), cfg);
    let [static_labels, gripper_labels] =
        CameraKind::BOTH.map(|kind| label_camera(recording, &schedule, kind));
    EpisodeLabels {
        episode: recording.episode,
        events,
        static_labels,
        gripper_labels,
    }
}

fn label_camera(recording: &Recording, schedule: &Schedule, kind: CameraKind) -> CameraLabels {
    let images = recording.images(kind);
    let pixels = images.height * images.width;
    let frame_index = schedule.labelled_frames(kind);
    let mut gray = Vec::with_capacity(frame_index.len() * pixels);
    let mut centres = Vec::with_capacity(frame_index.len());
    let mut points_dropped = 0;
    for &t in &frame_index {
        gray.extend(rgb_to_gray(
            &images.rgb[t * pixels * 3..(t + 1) * pixels * 3],
        ));
        let camera = recording.camera(kind, t);
        let mut frame_centres = Vec::new();
        for point in schedule.points(kind, t) {
            match camera.project(&point) {
                Projection::InImage { u, v, .. } => frame_centres.push([v as f32, u as f32]),
                Projection::OutsideImage { .. } | Projection::BehindCamera => points_dropped += 1,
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
        points_dropped,
    }
}

/// ITU-R 601 luma, as torchvision's Grayscale that the authors use.
pub fn rgb_to_gray(rgb: &[u8]) -> impl Iterator<Item = u8> + '_ {
    rgb.chunks_exact(3).map(|p| {
        let luma = 299 * p[0] as u32 + 587 * p[1] as u32 + 114 * p[2] as u32;
        ((luma + 500) / 1000) as u8
    })
}
