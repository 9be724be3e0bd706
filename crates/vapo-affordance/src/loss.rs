//! The affordance loss of the paper: `w_ce * CE + w_dice * dice + w_dir * direction`, and the
//! tensor-side training targets it compares against.
//!
//! Differences from the authors' code, on purpose: dice is computed per image and class over
//! the whole image (their label layout made it per image column), and the cross-entropy class
//! weights they configured but never applied with dice are not offered.

use tch::{Device, Kind, Reduction, Tensor};

use crate::model::ModelError;
use crate::unet::{UNetOutput, NUM_CLASSES};

/// The direction every background pixel is trained towards: (row, col) = (1, 0), +row.
pub const BACKGROUND_DIRECTION: [f32; 2] = [1.0, 0.0];

/// Keeps the dice ratio finite when a class is absent from both prediction and label.
const DICE_EPSILON: f64 = 1e-7;
/// Norm floor of the cosine similarity, PyTorch's default for `cosine_similarity`.
const COSINE_EPSILON: f64 = 1e-8;

/// Per-pixel training targets for a batch.
#[derive(Debug)]
pub struct AffordanceTargets {
    /// Class index per pixel `[B, H, W]` (int64): 1 = affordance, 0 = background.
    pub labels: Tensor,
    /// Target direction `[B, 2, H, W]` (float): the given unit vector on affordance pixels,
    /// [`BACKGROUND_DIRECTION`] elsewhere.
    pub directions: Tensor,
}

impl AffordanceTargets {
    /// Builds targets from per-image row-major (mask, direction) fields of `height x width`
    /// pixels, as the label field builder produces them. Directions of background pixels are
    /// ignored and replaced by [`BACKGROUND_DIRECTION`]; foreground directions must be finite.
    pub fn from_fields(
        height: usize,
        width: usize,
        fields: &[(Vec<bool>, Vec<[f32; 2]>)],
        device: Device,
    ) -> Result<Self, ModelError> {
        if fields.is_empty() {
            return Err(ModelError::EmptyBatch);
        }
        let pixels = height * width;
        let mut labels = Vec::with_capacity(fields.len() * pixels);
        // Channel-first per image: all row components, then all col components.
        let mut directions = Vec::with_capacity(fields.len() * 2 * pixels);
        for (index, (mask, field)) in fields.iter().enumerate() {
            let size_error = |field_name, actual| ModelError::TargetSize {
                index,
                field: field_name,
                height,
                width,
                expected: pixels,
                actual,
            };
            if mask.len() != pixels {
                return Err(size_error("mask", mask.len()));
            }
            if field.len() != pixels {
                return Err(size_error("directions", field.len()));
            }
            let target_direction = |pixel: usize| -> Result<[f32; 2], ModelError> {
                let value = field[pixel];
                match mask[pixel] {
                    false => Ok(BACKGROUND_DIRECTION),
                    true if value.iter().all(|v| v.is_finite()) => Ok(value),
                    true => Err(ModelError::NonFiniteDirection {
                        index,
                        pixel,
                        value,
                    }),
                }
            };
            let image_directions = (0..pixels)
                .map(target_direction)
                .collect::<Result<Vec<_>, _>>()?;
            labels.extend(mask.iter().map(|&foreground| i64::from(foreground)));
            directions.extend(image_directions.iter().map(|d| d[0]));
            directions.extend(image_directions.iter().map(|d| d[1]));
        }
        let (batch, height, width) = (fields.len() as i64, height as i64, width as i64);
        Ok(Self {
            labels: Tensor::from_slice(&labels)
                .view([batch, height, width])
                .to_device(device),
            directions: Tensor::from_slice(&directions)
                .view([batch, 2, height, width])
                .to_device(device),
        })
    }
}

/// Weights of the loss terms; the defaults are the authors' (1, 5, 2.5) and lambda_b = 0.1.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossWeights {
    pub cross_entropy: f64,
    pub dice: f64,
    pub direction: f64,
    /// lambda_b: weight of the background pixels' pull towards [`BACKGROUND_DIRECTION`]
    /// relative to the foreground direction term.
    pub background_direction: f64,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            cross_entropy: 1.0,
            dice: 5.0,
            direction: 2.5,
            background_direction: 0.1,
        }
    }
}

/// The total loss and its unweighted terms (scalar tensors; `total` carries the graph).
#[derive(Debug)]
pub struct LossTerms {
    pub total: Tensor,
    pub cross_entropy: Tensor,
    pub dice: Tensor,
    /// Foreground mean plus lambda_b times background mean.
    pub direction: Tensor,
}

/// The paper's loss of a network output against its targets.
pub fn affordance_loss(
    output: &UNetOutput,
    targets: &AffordanceTargets,
    weights: &LossWeights,
) -> LossTerms {
    let cross_entropy = output.mask_logits.cross_entropy_loss::<Tensor>(
        &targets.labels,
        None,
        Reduction::Mean,
        -100,
        0.0,
    );
    let dice = dice_loss(&output.mask_logits, &targets.labels);
    let direction = direction_loss(
        &output.directions,
        &targets.directions,
        &targets.labels,
        weights.background_direction,
    );
    let total = &cross_entropy * weights.cross_entropy
        + &dice * weights.dice
        + &direction * weights.direction;
    LossTerms {
        total,
        cross_entropy,
        dice,
        direction,
    }
}

/// 1 - mean over images and classes of `2 sum(p y) / (sum(p + y) + 1e-7)`, with p the softmax
/// probabilities and y the one-hot labels, each sum over a whole image.
///
/// A class absent from an image's labels scores 0 there however well it is predicted, with
/// zero gradient: blank frames add a constant, not a pull.
pub fn dice_loss(mask_logits: &Tensor, labels: &Tensor) -> Tensor {
    let probabilities = mask_logits.softmax(1, Kind::Float);
    let one_hot = labels
        .one_hot(NUM_CLASSES)
        .permute([0, 3, 1, 2])
        .to_kind(Kind::Float);
    let intersection =
        (&probabilities * &one_hot).sum_dim_intlist(&[2i64, 3][..], false, Kind::Float);
    let total = (&probabilities + &one_hot).sum_dim_intlist(&[2i64, 3][..], false, Kind::Float);
    let dice = intersection * 2.0 / (total + DICE_EPSILON);
    1.0 - dice.mean(Kind::Float)
}

/// Direction loss (from UOIS): per pixel `0.5 (1 - cos(pred, target))`; the mean over
/// foreground pixels plus `background_weight` times the mean over background pixels, whose
/// target is [`BACKGROUND_DIRECTION`]. A term whose pixel set is empty is 0.
///
/// `predicted`, `target`: `[B, 2, H, W]`; `labels`: `[B, H, W]` with 1 on foreground.
pub fn direction_loss(
    predicted: &Tensor,
    target: &Tensor,
    labels: &Tensor,
    background_weight: f64,
) -> Tensor {
    let per_pixel = (1.0 - Tensor::cosine_similarity(predicted, target, 1, COSINE_EPSILON)) * 0.5;
    let foreground = labels.eq(1).to_kind(Kind::Float);
    let background = 1.0 - &foreground;
    let masked_mean = |weights: &Tensor| {
        (&per_pixel * weights).sum(Kind::Float) / weights.sum(Kind::Float).clamp_min(1.0)
    };
    masked_mean(&foreground) + masked_mean(&background) * background_weight
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A filled disc of `radius` px around `centre` (row, col): its pixels (centres at
    /// +0.5) point to the centre, the rest is background.
    pub(crate) fn disc_field(
        height: usize,
        width: usize,
        centres: &[[f32; 2]],
        radius: f32,
    ) -> (Vec<bool>, Vec<[f32; 2]>) {
        let mut mask = vec![false; height * width];
        let mut directions = vec![BACKGROUND_DIRECTION; height * width];
        for centre in centres {
            for row in 0..height {
                for col in 0..width {
                    let offset = [
                        centre[0] - (row as f32 + 0.5),
                        centre[1] - (col as f32 + 0.5),
                    ];
                    let distance = offset[0].hypot(offset[1]);
                    if distance <= radius {
                        mask[row * width + col] = true;
                        let norm = distance.max(1e-10);
                        directions[row * width + col] = [offset[0] / norm, offset[1] / norm];
                    }
                }
            }
        }
        (mask, directions)
    }

    fn targets(
        height: usize,
        width: usize,
        fields: &[(Vec<bool>, Vec<[f32; 2]>)],
    ) -> AffordanceTargets {
        AffordanceTargets::from_fields(height, width, fields, Device::Cpu).unwrap()
    }

    /// Logits of +-`confidence` that make the softmax pick `labels` almost surely.
    fn confident_logits(labels: &Tensor, confidence: f64) -> Tensor {
        (labels
            .one_hot(NUM_CLASSES)
            .permute([0, 3, 1, 2])
            .to_kind(Kind::Float)
            * 2.0
            - 1.0)
            * confidence
    }

    fn scalar(t: &Tensor) -> f64 {
        t.double_value(&[])
    }

    #[test]
    fn perfect_prediction_has_near_zero_loss_and_a_wrong_one_does_not() {
        let fields = [
            disc_field(16, 16, &[[5.0, 6.0]], 3.0),
            disc_field(16, 16, &[[10.0, 10.0], [3.0, 12.5]], 2.5),
        ];
        let targets = targets(16, 16, &fields);
        let perfect = UNetOutput {
            mask_logits: confident_logits(&targets.labels, 20.0),
            // Cosine ignores the length, so a scaled target is perfect too.
            directions: &targets.directions * 3.0,
        };
        let terms = affordance_loss(&perfect, &targets, &LossWeights::default());
        assert!(
            scalar(&terms.total).abs() < 1e-5,
            "{}",
            scalar(&terms.total)
        );

        let wrong = UNetOutput {
            mask_logits: confident_logits(&(1 - &targets.labels), 2.0),
            directions: -&targets.directions,
        };
        let terms = affordance_loss(&wrong, &targets, &LossWeights::default());
        assert!(scalar(&terms.cross_entropy) > 1.0);
        assert!(scalar(&terms.dice) > 0.5);
        // Every pixel points opposite its target: 1 (foreground) + 0.1 * 1 (background).
        assert!((scalar(&terms.direction) - 1.1).abs() < 1e-5);
        let expected = scalar(&terms.cross_entropy) + 5.0 * scalar(&terms.dice) + 2.5 * 1.1;
        assert!((scalar(&terms.total) - expected).abs() < 1e-4);
    }

    #[test]
    fn dice_is_per_image_and_class_over_the_whole_image() {
        // 4x4 image, label: column 0; prediction: rows 0-1 of column 0.
        let mut mask = vec![false; 16];
        let mut predicted = vec![0i64; 16];
        for row in 0..4 {
            mask[row * 4] = true;
            if row < 2 {
                predicted[row * 4] = 1;
            }
        }
        let targets = targets(4, 4, &[(mask, vec![BACKGROUND_DIRECTION; 16])]);
        let logits = confident_logits(&Tensor::from_slice(&predicted).view([1, 4, 4]), 30.0);
        // Foreground 2*2/(2+4), background 2*12/(14+12). A per-column reduction (the
        // authors' layout bug) would give 1 - (3 + 2/3) / 8 = 0.542 instead.
        let expected = 1.0 - (2.0 / 3.0 + 12.0 / 13.0) / 2.0;
        let dice = scalar(&dice_loss(&logits, &targets.labels));
        assert!(
            (dice - expected).abs() < 1e-6,
            "dice loss {dice}, expected {expected}"
        );
    }

    #[test]
    fn direction_loss_weighs_background_by_lambda_only() {
        let fields = [disc_field(8, 8, &[[4.0, 4.0]], 2.0)];
        let targets = targets(8, 8, &fields);
        let foreground = targets.labels.eq(1).unsqueeze(1);
        // Correct on the disc, opposite (loss 1 per pixel) on the background.
        let predicted = targets
            .directions
            .where_self(&foreground, &(-&targets.directions));
        for lambda in [0.0, 0.1, 0.7] {
            let loss = scalar(&direction_loss(
                &predicted,
                &targets.directions,
                &targets.labels,
                lambda,
            ));
            assert!((loss - lambda).abs() < 1e-6, "lambda {lambda}: loss {loss}");
        }
        // Opposite on the disc only: the foreground mean is 1 whatever lambda is.
        let predicted = (-&targets.directions).where_self(&foreground, &targets.directions);
        let loss = scalar(&direction_loss(
            &predicted,
            &targets.directions,
            &targets.labels,
            0.1,
        ));
        assert!((loss - 1.0).abs() < 1e-6, "{loss}");
    }

    #[test]
    fn direction_loss_terms_vanish_for_empty_pixel_sets() {
        let all_background = targets(4, 4, &[(vec![false; 16], vec![[0.0, 1.0]; 16])]);
        let loss = direction_loss(
            &all_background.directions,
            &all_background.directions,
            &all_background.labels,
            0.1,
        );
        assert_eq!(scalar(&loss), 0.0);
        let all_foreground = targets(4, 4, &[(vec![true; 16], vec![[0.0, 1.0]; 16])]);
        let upwards = Tensor::from_slice(&[-1.0f32, 0.0])
            .view([1, 2, 1, 1])
            .expand([1, 2, 4, 4], false);
        let loss = direction_loss(
            &upwards,
            &all_foreground.directions,
            &all_foreground.labels,
            0.1,
        );
        assert!((scalar(&loss) - 0.5).abs() < 1e-6, "{}", scalar(&loss));
    }

    #[test]
    fn targets_use_the_background_direction_and_reject_bad_fields() {
        let mut directions = vec![[f32::NAN, 7.0]; 4];
        directions[1] = [0.0, -1.0];
        let built = targets(
            2,
            2,
            &[(vec![false, true, false, false], directions.clone())],
        );
        let values = Vec::<f32>::try_from(&built.directions.view(-1)).unwrap();
        assert_eq!(values, [1.0, 0.0, 1.0, 1.0, 0.0, -1.0, 0.0, 0.0]);
        assert_eq!(
            Vec::<i64>::try_from(&built.labels.view(-1)).unwrap(),
            [0, 1, 0, 0]
        );

        let error = AffordanceTargets::from_fields(
            2,
            2,
            &[(vec![true; 4], directions.clone())],
            Device::Cpu,
        )
        .unwrap_err();
        assert!(
            matches!(
                error,
                ModelError::NonFiniteDirection {
                    index: 0,
                    pixel: 0,
                    ..
                }
            ),
            "{error}"
        );
        let error =
            AffordanceTargets::from_fields(2, 3, &[(vec![true; 6], directions)], Device::Cpu)
                .unwrap_err();
        assert!(
            matches!(
                error,
                ModelError::TargetSize {
                    field: "directions",
                    actual: 4,
                    ..
                }
            ),
            "{error}"
        );
    }
}
