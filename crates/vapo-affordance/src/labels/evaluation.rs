//! Evaluation only: how many labelled centres land on something graspable according to the
//! simulator's ground-truth segmentation. The labeller never reads ground truth; this module
//! is the one place that does, after the labels are made.

use super::labeller::CameraLabels;
use super::LabelError;

/// Segmentation names of the scene's fixed parts (`vapo_sim::world::seg`); every other name
/// is an object. The drawer handle is the drawer's graspable part.
const NOT_GRASPABLE: [&str; 6] = [
    "background",
    "table",
    "robot",
    "fingers",
    "cabinet",
    "drawer",
];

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

/// Whether a segmentation name is an object or the drawer handle.
pub fn is_graspable(name: &str) -> bool {
    !NOT_GRASPABLE.contains(&name)
}

/// Counts the centres of `labels` whose pixel in the ground-truth segmentation `seg`
/// (T x H x W ids over all `frames` recorded frames) belongs to a graspable part.
pub fn count_on_target(
    labels: &CameraLabels,
    seg: &[u32],
    seg_names: &[(u32, String)],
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
            let id = seg[t * pixels + r * labels.width + c];
            let graspable = seg_names
                .iter()
                .find(|(known, _)| *known == id)
                .is_some_and(|(_, name)| is_graspable(name));
            count.centres += 1;
            count.on_target += graspable as usize;
        }
    }
    Ok(count)
}
