//! Evaluation only: how many labelled centres land on something graspable according to the
//! simulator's ground-truth segmentation. The labeller never reads ground truth; this module
//! is the one place that does, after the labels are made.

use super::labeller::CameraLabels;
use super::LabelError;
use vapo_sim::world::seg;

/// Centres on an object or the drawer handle, out of all centres.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PrecisionCount {
    pub on_target: usize,
    pub centres: usize,
}

impl PrecisionCount {
    pub fn add(&mut self, other: PrecisionCount) {
        self.on_target += other.on_target;
        self.centres += other.centres;
    }

    /// None without centres.
    pub fn precision(&self) -> Option<f64> {
        (self.centres > 0).then(|| self.on_target as f64 / self.centres as f64)
    }
}

/// Whether a simulator segmentation id is an object or the drawer handle (the drawer's
/// graspable part); the table, robot, cabinet and drawer body are not.
pub fn is_graspable(id: u32) -> bool {
    id == seg::DRAWER_HANDLE || id >= seg::OBJECT_SEG_BASE
}

/// Counts the centres of `labels` whose pixel in the ground-truth segmentation `seg`
/// (T x H x W ids over all `frames` recorded frames) belongs to a graspable part.
pub fn count_on_target(
    labels: &CameraLabels,
    seg: &[u32],
    frames: usize,
    episode: usize,
    field: &str,
) -> Result<PrecisionCount, LabelError> {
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
    let mut count = PrecisionCount::default();
    for (&t, centres) in labels.frame_index.iter().zip(&labels.centres) {
        for &[row, col] in centres {
            // Centres are inside the image (the labeller drops the others); the clamp only
            // guards the f32 rounding of a coordinate just below the last edge.
            let r = (row as usize).min(labels.height - 1);
            let c = (col as usize).min(labels.width - 1);
            count.centres += 1;
            count.on_target += is_graspable(seg[t * pixels + r * labels.width + c]) as usize;
        }
    }
    Ok(count)
}
