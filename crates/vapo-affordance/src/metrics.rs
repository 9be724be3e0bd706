//! Evaluation metrics of the affordance model, accumulated over the frames of a split.
//!
//! Definitions (all pooled over every frame of the split, not averaged per frame, so frames
//! with large regions weigh more, as the authors' batch-wise "mIoU" does):
//! - `iou` = |P ∩ L| / |P ∪ L| and `dice` = 2 |P ∩ L| / (|P| + |L|), with P the predicted
//!   affordance pixels (argmax of the mask logits) and L the label discs;
//! - `centre_recall` = fraction of label centres that have at least one predicted (Hough)
//!   centre of the same frame within the tolerance (inclusive);
//! - `centre_precision` = fraction of predicted centres that lie within the tolerance of at
//!   least one label centre of the same frame. Predictions on a frame without labels are all
//!   false positives.
//!
//! Matching is not one-to-one: two label centres closer than the tolerance may both be found
//! by one prediction, as "a predicted centre within 8 px of a label centre" reads. A ratio
//! whose denominator is zero (no pixels, no centres) is `None`: there is nothing to measure.

use serde::{Deserialize, Serialize};

/// Pixel counts of predicted and labelled affordance masks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MaskCounts {
    pub intersection: u64,
    pub predicted: u64,
    pub labelled: u64,
}

impl MaskCounts {
    /// Counts of one frame; both masks are row-major and of the same size.
    ///
    /// Panics if the lengths differ (a caller bug: both come from the same frame).
    pub fn of(predicted: &[bool], labelled: &[bool]) -> Self {
        assert_eq!(
            predicted.len(),
            labelled.len(),
            "predicted and labelled masks differ in size"
        );
        let mut counts = Self::default();
        for (&p, &l) in predicted.iter().zip(labelled) {
            counts.intersection += u64::from(p && l);
            counts.predicted += u64::from(p);
            counts.labelled += u64::from(l);
        }
        counts
    }

    pub fn add(&mut self, other: &Self) {
        self.intersection += other.intersection;
        self.predicted += other.predicted;
        self.labelled += other.labelled;
    }

    pub fn iou(&self) -> Option<f64> {
        ratio(
            self.intersection,
            self.predicted + self.labelled - self.intersection,
        )
    }

    pub fn dice(&self) -> Option<f64> {
        ratio(2 * self.intersection, self.predicted + self.labelled)
    }
}

/// Counts of predicted and labelled centres and of those matched within a tolerance.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CentreCounts {
    pub predicted: u64,
    /// Predicted centres within the tolerance of some label centre.
    pub predicted_near_label: u64,
    pub labelled: u64,
    /// Label centres with some predicted centre within the tolerance.
    pub labelled_found: u64,
}

impl CentreCounts {
    /// Counts of one frame; centres are (row, col) pixels, `tolerance_px` is inclusive.
    pub fn of(predicted: &[[f32; 2]], labelled: &[[f32; 2]], tolerance_px: f32) -> Self {
        let near = |a: &[f32; 2], b: &[f32; 2]| (a[0] - b[0]).hypot(a[1] - b[1]) <= tolerance_px;
        let count_near = |from: &[[f32; 2]], to: &[[f32; 2]]| {
            from.iter()
                .filter(|a| to.iter().any(|b| near(a, b)))
                .count() as u64
        };
        Self {
            predicted: predicted.len() as u64,
            predicted_near_label: count_near(predicted, labelled),
            labelled: labelled.len() as u64,
            labelled_found: count_near(labelled, predicted),
        }
    }

    pub fn add(&mut self, other: &Self) {
        self.predicted += other.predicted;
        self.predicted_near_label += other.predicted_near_label;
        self.labelled += other.labelled;
        self.labelled_found += other.labelled_found;
    }

    pub fn precision(&self) -> Option<f64> {
        ratio(self.predicted_near_label, self.predicted)
    }

    pub fn recall(&self) -> Option<f64> {
        ratio(self.labelled_found, self.labelled)
    }
}

fn ratio(numerator: u64, denominator: u64) -> Option<f64> {
    (denominator > 0).then(|| numerator as f64 / denominator as f64)
}

/// The detection figures of a split, with the counts they come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DetectionMetrics {
    pub frames: u64,
    pub iou: Option<f64>,
    pub dice: Option<f64>,
    pub centre_precision: Option<f64>,
    pub centre_recall: Option<f64>,
    pub mask: MaskCounts,
    pub centres: CentreCounts,
}

impl DetectionMetrics {
    /// The figures of accumulated counts over `frames` frames.
    pub fn from_counts(frames: u64, mask: MaskCounts, centres: CentreCounts) -> Self {
        Self {
            frames,
            iou: mask.iou(),
            dice: mask.dice(),
            centre_precision: centres.precision(),
            centre_recall: centres.recall(),
            mask,
            centres,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask(width: usize, pixels: &[(usize, usize)], height: usize) -> Vec<bool> {
        let mut mask = vec![false; height * width];
        for &(row, col) in pixels {
            mask[row * width + col] = true;
        }
        mask
    }

    #[test]
    fn iou_and_dice_of_hand_made_masks() {
        // Label: 4 pixels; prediction: 3 of them and 3 others.
        let labelled = mask(4, &[(0, 0), (0, 1), (1, 0), (1, 1)], 4);
        let predicted = mask(4, &[(0, 0), (0, 1), (1, 0), (3, 3), (3, 2), (2, 3)], 4);
        let counts = MaskCounts::of(&predicted, &labelled);
        assert_eq!(
            counts,
            MaskCounts {
                intersection: 3,
                predicted: 6,
                labelled: 4
            }
        );
        assert!((counts.iou().unwrap() - 3.0 / 7.0).abs() < 1e-12);
        assert!((counts.dice().unwrap() - 6.0 / 10.0).abs() < 1e-12);
        let empty = MaskCounts::of(&[false; 4], &[false; 4]);
        assert_eq!((empty.iou(), empty.dice()), (None, None));
    }

    #[test]
    fn masks_pool_over_frames_rather_than_averaging() {
        // Frame 1 perfect (1 pixel), frame 2 disjoint (1 + 1 pixels): per-frame mean would be
        // 0.5, pooled IoU is 1/3.
        let mut total = MaskCounts::of(&[true, false], &[true, false]);
        total.add(&MaskCounts::of(&[true, false], &[false, true]));
        assert!((total.iou().unwrap() - 1.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn centre_precision_and_recall_use_the_tolerance_inclusively() {
        let labelled = [[10.0, 10.0], [50.0, 50.0], [90.0, 20.0]];
        // One exactly at the tolerance, one just outside, one far off, one duplicate.
        let predicted = [[10.0, 18.0], [50.0, 58.01], [0.0, 90.0], [12.0, 10.0]];
        let counts = CentreCounts::of(&predicted, &labelled, 8.0);
        assert_eq!(
            counts,
            CentreCounts {
                predicted: 4,
                predicted_near_label: 2,
                labelled: 3,
                labelled_found: 1
            }
        );
        assert_eq!(counts.precision(), Some(0.5));
        assert!((counts.recall().unwrap() - 1.0 / 3.0).abs() < 1e-12);
        // A tighter tolerance loses the match at 8 px but keeps the one at 2 px.
        let tight = CentreCounts::of(&predicted, &labelled, 5.0);
        assert_eq!((tight.predicted_near_label, tight.labelled_found), (1, 1));
    }

    #[test]
    fn predictions_on_unlabelled_frames_are_false_positives() {
        let mut counts = CentreCounts::of(&[[5.0, 5.0]], &[[5.0, 6.0]], 8.0);
        counts.add(&CentreCounts::of(&[[5.0, 5.0]], &[], 8.0));
        assert_eq!(counts.precision(), Some(0.5));
        assert_eq!(counts.recall(), Some(1.0));
        let nothing = CentreCounts::of(&[], &[], 8.0);
        assert_eq!((nothing.precision(), nothing.recall()), (None, None));
        let metrics = DetectionMetrics::from_counts(2, MaskCounts::default(), counts);
        assert_eq!(metrics.centre_precision, Some(0.5));
        assert_eq!(metrics.iou, None);
    }
}
