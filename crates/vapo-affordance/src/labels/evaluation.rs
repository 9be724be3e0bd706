//! Evaluation only: how many labelled centres land on something graspable, and how many of
//! the graspable things in view carry a centre, according to the simulator's ground-truth
//! segmentation. The labeller never reads ground truth; this module
//! is the one place that does, after the labels are made.

use super::error::LabelError;
use super::labeller::CameraLabels;
use vapo_sim::world::seg;

/// A graspable part is in view in a frame from this many pixels of it on.
pub const VISIBLE_PIXELS: usize = 50;

/// Label centres against the ground truth of the frames they were made for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GroundTruthCount {
    /// Centres on an object or the drawer handle, out of all centres.
    pub on_target: usize,
    pub centres: usize,
    /// (frame, graspable part in view) pairs, and those with a centre on that part.
    pub parts_in_view: usize,
    pub parts_labelled: usize,
}

impl GroundTruthCount {
    pub fn add(&mut self, other: GroundTruthCount) {
        self.on_target += other.on_target;
        self.centres += other.centres;
        self.parts_in_view += other.parts_in_view;
        self.parts_labelled += other.parts_labelled;
    }

    /// None without centres.
    pub fn precision(&self) -> Option<f64> {
        (self.centres > 0).then(|| self.on_target as f64 / self.centres as f64)
    }

    /// The fraction of graspable parts in view that carry a centre; None if none was in view.
    pub fn coverage(&self) -> Option<f64> {
        (self.parts_in_view > 0).then(|| self.parts_labelled as f64 / self.parts_in_view as f64)
    }
}

/// Whether a simulator segmentation id is an object or the drawer handle (the drawer's
/// graspable part); the table, robot, cabinet and drawer body are not.
pub fn is_graspable(id: u32) -> bool {
    id == seg::DRAWER_HANDLE || id >= seg::OBJECT_SEG_BASE
}

/// Counts, over the labelled frames, the centres of `labels` whose pixel in the ground-truth
/// segmentation `seg` (T x H x W ids over all `frames` recorded frames) belongs to a
/// graspable part, and the graspable parts with at least [`VISIBLE_PIXELS`] pixels with
/// and without a centre on them.
pub fn count_against_truth(
    labels: &CameraLabels,
    seg: &[u32],
    frames: usize,
    episode: usize,
    field: &str,
) -> Result<GroundTruthCount, LabelError> {
    let pixels = labels.height * labels.width;
    if seg.len() != frames * pixels {
        return Err(LabelError::Episode {
            episode,
            field: field.to_string(),
            reason: format!(
                "expected {frames} x {} x {} ids, got {}",
                labels.height,
                labels.width,
                seg.len()
            ),
        });
    }
    let mut count = GroundTruthCount::default();
    let mut part_pixels: Vec<usize> = Vec::new();
    let mut part_labelled: Vec<bool> = Vec::new();
    for (&t, centres) in labels.frame_index.iter().zip(&labels.centres) {
        let frame_seg = &seg[t * pixels..(t + 1) * pixels];
        part_pixels.fill(0);
        part_labelled.fill(false);
        for &id in frame_seg.iter().filter(|&&id| is_graspable(id)) {
            let id = id as usize;
            if id >= part_pixels.len() {
                part_pixels.resize(id + 1, 0);
                part_labelled.resize(id + 1, false);
            }
            part_pixels[id] += 1;
        }
        for &[row, col] in centres {
            // Centres are inside the image (the labeller drops the others); the clamp only
            // guards the f32 rounding of a coordinate just below the last edge.
            let r = (row as usize).min(labels.height - 1);
            let c = (col as usize).min(labels.width - 1);
            let id = frame_seg[r * labels.width + c];
            count.centres += 1;
            if is_graspable(id) {
                count.on_target += 1;
                part_labelled[id as usize] = true;
            }
        }
        for (&pixels, &labelled) in part_pixels.iter().zip(&part_labelled) {
            if pixels >= VISIBLE_PIXELS {
                count.parts_in_view += 1;
                count.parts_labelled += labelled as usize;
            }
        }
    }
    Ok(count)
}
