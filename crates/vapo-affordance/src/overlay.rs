//! Pictures of a detection like the paper's Figure 2, in the style of the label figures
//! ([`crate::labels::viz`]): the camera frame with the detected centres, the predicted mask over
//! the frame, the predicted direction field in colour-wheel colours, and the wheel as legend.

use image::RgbImage;
use vapo_sim::render::{side_by_side, RenderError, RgbView};

use crate::inference::Detection;
use crate::labels::viz::{colour_wheel, direction_colour, mark, BACKGROUND, PANEL_HEIGHT};

/// Tint of predicted affordance pixels over the frame, blended by foreground probability.
const MASK_TINT: [f32; 3] = [255.0, 220.0, 0.0];

/// Four panels side by side, each [`PANEL_HEIGHT`] tall; centres are marked on the first
/// three. `rgb` is the row-major frame the detection was made on.
pub fn detection_figure(rgb: &[u8], detection: &Detection) -> Result<RgbImage, RenderError> {
    let prediction = &detection.prediction;
    let (h, w) = (prediction.height, prediction.width);
    let frame = RgbView::new(rgb, w, h)?;
    let mask_rgb: Vec<u8> = rgb
        .chunks_exact(3)
        .zip(&prediction.foreground)
        .zip(&prediction.foreground_probability)
        .flat_map(|((pixel, &foreground), &probability)| {
            // Darkened frame; predicted pixels tinted by their probability.
            let alpha = if foreground { probability } else { 0.0 };
            let mut out = [0u8; 3];
            for channel in 0..3 {
                let dimmed = f32::from(pixel[channel]) * 0.45;
                out[channel] = (dimmed * (1.0 - alpha) + MASK_TINT[channel] * alpha) as u8;
            }
            out
        })
        .collect();
    let field_rgb: Vec<u8> = prediction
        .foreground
        .iter()
        .zip(&prediction.directions)
        .flat_map(|(&foreground, &direction)| {
            if foreground {
                direction_colour(direction)
            } else {
                BACKGROUND
            }
        })
        .collect();
    let wheel = colour_wheel(h, w);
    let panels = [
        frame,
        RgbView::new(&mask_rgb, w, h)?,
        RgbView::new(&field_rgb, w, h)?,
        RgbView::new(&wheel, w, h)?,
    ];
    let mut canvas = side_by_side(&panels, PANEL_HEIGHT)?;
    let scale = PANEL_HEIGHT as f32 / h as f32;
    let panel_width = canvas.width() / 4;
    for panel in 0..3 {
        for centre in &detection.centres {
            let x = (panel * panel_width) as f32 + centre.pixel[1] * scale;
            mark(
                &mut canvas,
                x,
                centre.pixel[0] * scale,
                panel * panel_width..(panel + 1) * panel_width,
            );
        }
    }
    Ok(canvas)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inference::DetectedCentre;
    use crate::model::AffordancePrediction;

    #[test]
    fn marks_centres_and_tints_the_mask() {
        let (h, w) = (16, 16);
        let mut foreground = vec![false; h * w];
        foreground[8 * w + 8] = true;
        let detection = Detection {
            prediction: AffordancePrediction {
                height: h,
                width: w,
                foreground,
                foreground_probability: vec![1.0; h * w],
                directions: vec![[1.0, 0.0]; h * w],
            },
            assignment: vec![None; h * w],
            centres: vec![DetectedCentre {
                pixel: [4.5, 4.5],
                score: 0.5,
                robustness: 1.0,
                n_pixels: 1,
                world: None,
            }],
        };
        let figure = detection_figure(&vec![100u8; h * w * 3], &detection).unwrap();
        let scale = (PANEL_HEIGHT / h) as u32;
        assert_eq!(figure.height(), PANEL_HEIGHT as u32);
        assert_eq!(figure.width(), 4 * w as u32 * scale);
        // The centre mark in the frame panel, the tint in the mask panel.
        assert_eq!(
            figure
                .get_pixel(4 * scale + scale / 2, 4 * scale + scale / 2)
                .0,
            [255, 40, 40]
        );
        let tint = figure
            .get_pixel(16 * scale + 8 * scale + 1, 8 * scale + 1)
            .0;
        assert_eq!(tint, [255, 220, 0]);
        let dimmed = figure.get_pixel(16 * scale + 2, 2).0;
        assert_eq!(dimmed, [45, 45, 45]);
    }
}
