//! Pictures like the paper's Figure 2: the frame with its centres, the label mask, the
//! direction field in colour-wheel colours, and the wheel itself as a legend.

use super::error::LabelError;
use super::store::{read_episode, read_manifest};
use crate::camera::Camera;
use crate::field::directions_from_centres;
use crate::sample::LabelledFrame;
use image::{Rgb, RgbImage};
use std::path::{Path, PathBuf};
use vapo_sim::render::{save_rgb_image, side_by_side, RgbView};

/// Height in pixels of each panel of a figure.
pub const PANEL_HEIGHT: usize = 256;
const CENTRE_MARK: Rgb<u8> = Rgb([255, 40, 40]);
pub(crate) const BACKGROUND: [u8; 3] = [32, 32, 32];

/// The colour of a (row, col) direction: hue by angle on a cyclic (sinebow) wheel.
pub fn direction_colour(direction: [f32; 2]) -> [u8; 3] {
    let angle = (direction[0] as f64).atan2(direction[1] as f64);
    let c = colorous::SINEBOW.eval_continuous((angle / std::f64::consts::TAU).rem_euclid(1.0));
    [c.r, c.g, c.b]
}

/// Four panels side by side: the frame with its centres marked, the mask, the direction
/// field (background dark), and the legend, where each spot has the colour of a direction
/// pointing from the wheel's centre to that spot. Masks and directions are rebuilt from the
/// centres with `radius_px`, exactly as training does.
pub fn label_figure(frame: &LabelledFrame, radius_px: f32) -> Result<RgbImage, LabelError> {
    let (h, w) = (frame.height, frame.width);
    let (mask, directions) = directions_from_centres(h, w, &frame.centres, radius_px)?;
    let gray: Vec<u8> = frame.gray.iter().flat_map(|&g| [g, g, g]).collect();
    let mask_rgb: Vec<u8> = mask
        .iter()
        .flat_map(|&m| if m { [255; 3] } else { [0; 3] })
        .collect();
    let field_rgb: Vec<u8> = mask
        .iter()
        .zip(&directions)
        .flat_map(|(&m, &d)| if m { direction_colour(d) } else { BACKGROUND })
        .collect();
    let wheel = colour_wheel(h, w);
    let panels = [&gray, &mask_rgb, &field_rgb, &wheel]
        .map(|rgb| RgbView::new(rgb, w, h))
        .into_iter()
        .collect::<Result<Vec<_>, _>>()?;
    let mut canvas = side_by_side(&panels, PANEL_HEIGHT)?;
    let scale = PANEL_HEIGHT as f32 / h as f32;
    let panel_width = canvas.width() / 4;
    for panel in 0..3 {
        for &[row, col] in &frame.centres {
            let x = (panel * panel_width) as f32 + col * scale;
            mark(
                &mut canvas,
                x,
                row * scale,
                panel * panel_width..(panel + 1) * panel_width,
            );
        }
    }
    Ok(canvas)
}

/// The legend wheel in an h x w panel.
pub(crate) fn colour_wheel(h: usize, w: usize) -> Vec<u8> {
    let (cr, cc) = (h as f32 / 2.0, w as f32 / 2.0);
    let radius = cr.min(cc) - 1.0;
    (0..h * w)
        .flat_map(|i| {
            let (dr, dc) = ((i / w) as f32 + 0.5 - cr, (i % w) as f32 + 0.5 - cc);
            let dist = dr.hypot(dc);
            if dist <= radius && dist > 0.0 {
                direction_colour([dr / dist, dc / dist])
            } else {
                BACKGROUND
            }
        })
        .collect()
}

/// A cross at canvas position (x, y), clipped to the columns of its panel.
pub fn mark(canvas: &mut RgbImage, x: f32, y: f32, columns: std::ops::Range<u32>) {
    const ARM: i64 = 6;
    let (x, y) = (x.floor() as i64, y.floor() as i64);
    for d in -ARM..=ARM {
        for (px, py) in [(x + d, y), (x, y + d)] {
            let inside = px >= columns.start as i64
                && px < columns.end as i64
                && py >= 0
                && py < canvas.height() as i64;
            if inside {
                canvas.put_pixel(px as u32, py as u32, CENTRE_MARK);
            }
        }
    }
}

/// Writes up to `per_camera` figures per camera from the label directory `label_dir` into
/// `out_dir`, spread evenly over the episodes and, within each, over the frames that have
/// centres. Returns the files written.
pub fn write_visualisations(
    label_dir: &Path,
    out_dir: &Path,
    per_camera: usize,
) -> Result<Vec<PathBuf>, LabelError> {
    let manifest = read_manifest(label_dir)?;
    std::fs::create_dir_all(out_dir).map_err(|source| LabelError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let episodes: Vec<usize> = manifest.episodes.iter().map(|e| e.index).collect();
    let mut picks_per_episode = vec![0usize; episodes.len()];
    for slot in 0..per_camera {
        picks_per_episode[slot * episodes.len() / per_camera] += 1;
    }
    let mut written = Vec::new();
    for kind in Camera::BOTH {
        let radius = manifest.camera(kind).radius_px;
        for (&episode, &picks) in episodes.iter().zip(&picks_per_episode) {
            if picks == 0 {
                continue;
            }
            let file = read_episode(label_dir, &manifest, kind, episode)?;
            let candidates: Vec<usize> = (0..file.frames.len())
                .filter(|&i| !file.frames[i].centres.is_empty())
                .collect();
            let mut chosen: Vec<usize> = (0..picks.min(candidates.len()))
                .map(|p| candidates[(2 * p + 1) * candidates.len() / (2 * picks)])
                .collect();
            chosen.dedup();
            for i in chosen {
                let figure = label_figure(&file.frames[i], radius)?;
                let path = out_dir.join(format!(
                    "{kind}_episode_{episode:06}_frame_{:06}.png",
                    file.frame_index[i]
                ));
                save_rgb_image(&path, &figure)?;
                written.push(path);
            }
        }
    }
    Ok(written)
}
