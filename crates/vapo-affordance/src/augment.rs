//! Augmentation of grayscale training images: brightness, contrast and noise, mirroring,
//! shifts and crops.
//!
//! The authors jitter brightness and contrast by up to 5 % twice and add Gaussian noise of
//! sigma 0.01 to the normalised image; they use no geometric augmentation. The same three
//! photometric operations are applied here, once each, in a fixed order. Beyond the authors,
//! images may be mirrored left to right, shifted by a few pixels and cropped: the targets are
//! rebuilt from the stored centres, so the centres simply move with the image (measured in
//! docs/affordance.md). Every random number is drawn from the caller's seeded generator, so
//! a training epoch is reproducible from its seed.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Why an augmentation setting was refused.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("augmentation `{field}` is {value}, expected {expected}")]
pub struct AugmentationError {
    pub field: &'static str,
    pub value: f32,
    pub expected: &'static str,
}

/// Strengths of the three photometric perturbations; zero turns one off.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Augmentation {
    /// Intensities are multiplied by a factor drawn uniformly from [1 - b, 1 + b].
    pub brightness: f32,
    /// Deviations from the image mean are scaled by a factor drawn uniformly from
    /// [1 - c, 1 + c] (torchvision's contrast jitter for one channel).
    pub contrast: f32,
    /// Standard deviation of per-pixel Gaussian noise added to the normalised [-1, 1] image.
    pub noise_std: f32,
    /// Mirror half of the images (and their centres) left to right.
    #[serde(default)]
    pub mirror: bool,
    /// Translate each image (and its centres) by whole pixels drawn uniformly from
    /// [-s, s] in each axis, repeating the edge pixels into the uncovered border.
    #[serde(default)]
    pub max_shift_px: usize,
    /// Train on a square crop this many pixels wide at a uniformly drawn position (0: the
    /// whole image), after the other perturbations. The network is fully convolutional, so
    /// it still infers on whole images; a step costs about the share of pixels kept. A
    /// multiple of 8 (the U-Net's three stride-2 stages).
    #[serde(default)]
    pub crop_px: usize,
}

impl Default for Augmentation {
    /// About the authors' strength: their 5 % jitter applied twice, and their noise; no
    /// mirroring (in 20 minutes of static training it did not help: docs/affordance.md).
    fn default() -> Self {
        Self {
            brightness: 0.1,
            contrast: 0.1,
            noise_std: 0.01,
            mirror: false,
            max_shift_px: 0,
            crop_px: 0,
        }
    }
}

impl Augmentation {
    /// No perturbation at all.
    pub const NONE: Augmentation = Augmentation {
        brightness: 0.0,
        contrast: 0.0,
        noise_std: 0.0,
        mirror: false,
        max_shift_px: 0,
        crop_px: 0,
    };

    /// Factors must lie in [0, 1) (a factor range reaching 0 would blank the image) and the
    /// noise must be finite and non-negative.
    pub fn validate(&self) -> Result<(), AugmentationError> {
        for (field, value) in [("brightness", self.brightness), ("contrast", self.contrast)] {
            if !(0.0..1.0).contains(&value) {
                return Err(AugmentationError {
                    field,
                    value,
                    expected: "a fraction in [0, 1)",
                });
            }
        }
        if !(self.noise_std.is_finite() && self.noise_std >= 0.0) {
            return Err(AugmentationError {
                field: "noise_std",
                value: self.noise_std,
                expected: "a finite value >= 0",
            });
        }
        if !self.crop_px.is_multiple_of(8) {
            return Err(AugmentationError {
                field: "crop_px",
                value: self.crop_px as f32,
                expected: "0 or a multiple of 8",
            });
        }
        Ok(())
    }

    /// The perturbed image, normalised like [`crate::model::images_to_tensor`] (x / 127.5 - 1):
    /// brightness, then contrast, each clamped to the valid intensity range, then noise.
    /// Draws two uniforms per image and one normal per pixel from `rng` whatever the
    /// settings, so changing a strength never shifts the random stream of later images.
    pub fn apply(&self, gray: &[u8], rng: &mut ChaCha8Rng) -> Vec<f32> {
        let brightness = 1.0 + self.brightness * rng.random_range(-1.0f32..=1.0);
        let contrast = 1.0 + self.contrast * rng.random_range(-1.0f32..=1.0);
        let mut values: Vec<f32> = gray
            .iter()
            .map(|&v| (f32::from(v) / 255.0 * brightness).min(1.0))
            .collect();
        let mean = values.iter().sum::<f32>() / values.len().max(1) as f32;
        let noise = Normal::new(0.0f32, 1.0).expect("unit normal is valid");
        for value in &mut values {
            let contrasted = ((*value - mean) * contrast + mean).clamp(0.0, 1.0);
            *value = contrasted * 2.0 - 1.0 + self.noise_std * noise.sample(rng);
        }
        values
    }

    /// Whether to mirror the next image; draws one number from `rng` whatever the setting.
    pub fn draw_mirror(&self, rng: &mut ChaCha8Rng) -> bool {
        rng.random_bool(0.5) && self.mirror
    }

    /// The translation of the next image; draws two numbers from `rng` whatever the setting
    /// (the modulo's bias is below 1e-8 for any sensible shift).
    pub fn draw_shift(&self, rng: &mut ChaCha8Rng) -> Shift {
        let span = 2 * self.max_shift_px as u64 + 1;
        let mut draw = || (rng.random::<u32>() as u64 % span) as i32 - self.max_shift_px as i32;
        (draw(), draw())
    }

    /// The (rows, cols) size of the training images cut from `height` x `width` frames.
    pub fn crop_size(&self, height: usize, width: usize) -> (usize, usize) {
        match self.crop_px {
            0 => (height, width),
            crop => (crop.min(height), crop.min(width)),
        }
    }

    /// The top-left corner of the next crop from a `height` x `width` image; draws two
    /// numbers from `rng` whatever the setting.
    pub fn draw_crop_origin(&self, height: usize, width: usize, rng: &mut ChaCha8Rng) -> Shift {
        let (rows, cols) = self.crop_size(height, width);
        let mut draw = |free: usize| (rng.random::<u32>() as u64 % (free as u64 + 1)) as i32;
        (draw(height - rows), draw(width - cols))
    }
}

/// A translation by whole pixels, (rows, cols).
pub type Shift = (i32, i32);

/// The `size` (rows, cols) window of a row-major `height` x `width` image whose top-left
/// pixel is `origin`; where the window reaches past the image, the nearest edge pixel is
/// repeated. A shift by `s` is the full-size window at `-s`; a crop, a smaller window inside
/// the image; a shift then a crop at `o`, one window at `o - s`.
pub fn window_image<T: Copy>(
    values: &[T],
    height: usize,
    width: usize,
    origin: Shift,
    size: (usize, usize),
) -> Vec<T> {
    let source = |index: usize, from: i32, len: usize| {
        (index as i64 + i64::from(from)).clamp(0, len as i64 - 1) as usize
    };
    let mut window = Vec::with_capacity(size.0 * size.1);
    for row in 0..size.0 {
        let start = source(row, origin.0, height) * width;
        window.extend((0..size.1).map(|col| values[start + source(col, origin.1, width)]));
    }
    window
}

/// Centres moved by `shift`: after [`window_image`], by the negated origin (they may leave
/// the image; their discs are then cut off).
pub fn shift_centres(centres: &[[f32; 2]], shift: Shift) -> Vec<[f32; 2]> {
    centres
        .iter()
        .map(|&[row, col]| [row + shift.0 as f32, col + shift.1 as f32])
        .collect()
}

/// Reverses each row of a row-major image `width` pixels wide.
pub fn mirror_image<T>(values: &mut [T], width: usize) {
    for row in values.chunks_exact_mut(width) {
        row.reverse();
    }
}

/// Centres (row, col) in continuous pixel coordinates after [`mirror_image`]: pixel c covers
/// [c, c + 1), so a column position x becomes width - x.
pub fn mirror_centres(centres: &[[f32; 2]], width: usize) -> Vec<[f32; 2]> {
    centres
        .iter()
        .map(|&[row, col]| [row, width as f32 - col])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn ramp() -> Vec<u8> {
        (0..=255).collect()
    }

    #[test]
    fn mirroring_moves_a_pixel_and_its_centre_together() {
        let (height, width) = (3, 5);
        let mut image = vec![0u8; height * width];
        image[width + 1] = 9; // row 1, col 1
        mirror_image(&mut image, width);
        assert_eq!(image.iter().position(|&v| v == 9), Some(width + 3));
        // The centre of pixel (1, 1) is (1.5, 1.5); of pixel (1, 3), (1.5, 3.5).
        assert_eq!(mirror_centres(&[[1.5, 1.5]], width), vec![[1.5, 3.5]]);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mirroring = Augmentation {
            mirror: true,
            ..Augmentation::NONE
        };
        let draws: Vec<bool> = (0..64).map(|_| mirroring.draw_mirror(&mut rng)).collect();
        assert!(draws.contains(&true) && draws.contains(&false));
        assert!((0..64).all(|_| !Augmentation::NONE.draw_mirror(&mut rng)));
    }

    #[test]
    fn shifting_moves_a_pixel_and_its_centre_together_and_repeats_the_edge() {
        let (height, width) = (4, 5);
        let mut image: Vec<u8> = (0..20).map(|i| 100 + i % 5).collect();
        image[width + 1] = 9; // row 1, col 1
        let shifted = window_image(&image, height, width, (-2, 1), (height, width));
        assert_eq!(shifted.iter().position(|&v| v == 9), Some(3 * width));
        // Rows 0 and 1 repeat the old row 0; the last column repeats the old last column.
        assert_eq!(&shifted[..width], &[101, 102, 103, 104, 104]);
        assert_eq!(&shifted[width..2 * width], &shifted[..width]);
        assert_eq!(shift_centres(&[[1.5, 1.5]], (2, -1)), vec![[3.5, 0.5]]);
        assert_eq!(
            window_image(&image, height, width, (0, 0), (height, width)),
            image
        );

        let shifting = Augmentation {
            max_shift_px: 3,
            ..Augmentation::NONE
        };
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let draws: Vec<Shift> = (0..400).map(|_| shifting.draw_shift(&mut rng)).collect();
        let rows: std::collections::BTreeSet<i32> = draws.iter().map(|d| d.0).collect();
        let cols: std::collections::BTreeSet<i32> = draws.iter().map(|d| d.1).collect();
        let all: std::collections::BTreeSet<i32> = (-3..=3).collect();
        assert_eq!((rows, cols), (all.clone(), all));
        assert!((0..64).all(|_| Augmentation::NONE.draw_shift(&mut rng) == (0, 0)));
    }

    #[test]
    fn cropping_cuts_the_window_and_moves_the_centres_to_it() {
        let (height, width) = (4, 5);
        let image: Vec<u8> = (0..20).collect();
        assert_eq!(
            window_image(&image, height, width, (1, 2), (2, 3)),
            vec![7, 8, 9, 12, 13, 14]
        );
        assert_eq!(shift_centres(&[[1.5, 2.5]], (-1, -2)), vec![[0.5, 0.5]]);

        let cropping = Augmentation {
            crop_px: 16,
            ..Augmentation::NONE
        };
        assert_eq!(cropping.crop_size(200, 200), (16, 16));
        assert_eq!(cropping.crop_size(8, 200), (8, 16));
        assert_eq!(Augmentation::NONE.crop_size(height, width), (height, width));
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let origins: Vec<Shift> = (0..400)
            .map(|_| cropping.draw_crop_origin(20, 24, &mut rng))
            .collect();
        assert!(origins
            .iter()
            .all(|&(r, c)| (0..=4).contains(&r) && (0..=8).contains(&c)));
        assert!(origins.contains(&(0, 0)) && origins.iter().any(|&(r, c)| r == 4 && c == 8));
        assert!((0..64).all(|_| Augmentation::NONE.draw_crop_origin(20, 24, &mut rng) == (0, 0)));
        let odd = Augmentation {
            crop_px: 12,
            ..Augmentation::NONE
        };
        assert_eq!(odd.validate().unwrap_err().field, "crop_px");
    }

    #[test]
    fn no_augmentation_is_plain_normalisation() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let values = Augmentation::NONE.apply(&ramp(), &mut rng);
        for (v, expected) in values.iter().zip(ramp()) {
            assert!((v - (f32::from(expected) / 127.5 - 1.0)).abs() < 1e-6);
        }
    }

    #[test]
    fn same_seed_same_image_other_seed_other_image() {
        let augmentation = Augmentation::default();
        let run = |seed| augmentation.apply(&ramp(), &mut ChaCha8Rng::seed_from_u64(seed));
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
        // Consecutive images of one stream differ too.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let first = augmentation.apply(&ramp(), &mut rng);
        assert_ne!(first, augmentation.apply(&ramp(), &mut rng));
    }

    #[test]
    fn perturbations_stay_within_their_strength() {
        let augmentation = Augmentation {
            brightness: 0.2,
            ..Augmentation::NONE
        };
        let gray = vec![100u8; 16];
        for seed in 0..20 {
            let values = augmentation.apply(&gray, &mut ChaCha8Rng::seed_from_u64(seed));
            let intensity = (values[0] + 1.0) / 2.0 * 255.0;
            assert!(
                (80.0 - 1e-3..=120.0 + 1e-3).contains(&intensity),
                "{intensity}"
            );
            assert!(values.iter().all(|&v| v == values[0]));
        }
        let noisy = Augmentation {
            noise_std: 0.05,
            ..Augmentation::NONE
        };
        let values = noisy.apply(&vec![128u8; 4000], &mut ChaCha8Rng::seed_from_u64(1));
        let base = 128.0 / 127.5 - 1.0;
        let std = (values.iter().map(|v| (v - base).powi(2)).sum::<f32>() / 4000.0).sqrt();
        assert!((std - 0.05).abs() < 0.005, "noise std {std}");
    }

    #[test]
    fn contrast_keeps_the_mean_of_an_unclipped_image() {
        let gray: Vec<u8> = (0..64).map(|i| 96 + i).collect();
        let augmentation = Augmentation {
            contrast: 0.5,
            ..Augmentation::NONE
        };
        let plain = Augmentation::NONE.apply(&gray, &mut ChaCha8Rng::seed_from_u64(0));
        let values = augmentation.apply(&gray, &mut ChaCha8Rng::seed_from_u64(0));
        let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
        assert!((mean(&plain) - mean(&values)).abs() < 1e-5);
        assert_ne!(plain, values);
    }

    #[test]
    fn bad_settings_are_rejected() {
        let bad = Augmentation {
            contrast: 1.0,
            ..Augmentation::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "contrast");
        let bad = Augmentation {
            noise_std: f32::NAN,
            ..Augmentation::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "noise_std");
        Augmentation::default().validate().unwrap();
    }
}
