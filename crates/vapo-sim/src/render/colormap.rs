//! False-colour views of depth and segmentation maps, for inspection and videos.

use super::{check_len, RenderError};

/// Depth (HxW metres) as RGB (HxWx3) with the turbo colour map: `min` is dark blue, `max` dark
/// red, values outside are clamped and non-finite values are black.
pub fn depth_to_colormap(
    depth: &[f32],
    width: usize,
    height: usize,
    min: f32,
    max: f32,
) -> Result<Vec<u8>, RenderError> {
    check_len("depth map", width * height, depth.len())?;
    if !(min.is_finite() && max.is_finite() && min < max) {
        return Err(RenderError::config(
            "depth colour range",
            format!("need finite min < max, got [{min}, {max}]"),
        ));
    }
    Ok(depth
        .iter()
        .flat_map(|&d| {
            if d.is_finite() {
                let t = ((d - min) / (max - min)).clamp(0.0, 1.0);
                colorous::TURBO.eval_continuous(t as f64).as_array()
            } else {
                [0, 0, 0]
            }
        })
        .collect())
}

/// Segmentation ids (HxW) as RGB (HxWx3): background (0) black, every other id a saturated
/// colour of its own (hues spaced by the golden ratio, so consecutive ids differ clearly).
pub fn seg_to_colors(seg: &[u32]) -> Vec<u8> {
    const GOLDEN_RATIO_CONJUGATE: f64 = 0.618_033_988_749_895;
    seg.iter()
        .flat_map(|&id| {
            if id == 0 {
                [0, 0, 0]
            } else {
                let hue = (id as f64 * GOLDEN_RATIO_CONJUGATE).fract();
                colorous::SINEBOW.eval_continuous(hue).as_array()
            }
        })
        .collect()
}
