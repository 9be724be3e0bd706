//! A recorded episode as an animated GIF: the static camera, the gripper camera and a strip
//! showing the gripper (green = open command, red = close command; the grey bar's height is
//! the measured opening width).

use std::path::{Path, PathBuf};

use vapo_sim::render::{save_rgb_image, side_by_side, GifWriter, RenderError, RgbView};

use crate::episode::Episode;

/// Height of every panel in the GIF, pixels.
const PANEL_HEIGHT: usize = 200;
/// The gripper strip, before scaling to the panel height.
const STRIP_WIDTH: usize = 4;
const STRIP_HEIGHT: usize = 40;
/// The Panda hand's largest opening, for the width bar.
const MAX_GRIPPER_WIDTH: f64 = 0.08;
const OPEN_COLOUR: [u8; 3] = [40, 160, 60];
const CLOSED_COLOUR: [u8; 3] = [200, 40, 40];
const WIDTH_COLOUR: [u8; 3] = [220, 220, 220];

/// The strip for one frame: the command as background, the opening width as a bar.
fn gripper_strip(close_command: bool, width: f64) -> Vec<u8> {
    let background = if close_command {
        CLOSED_COLOUR
    } else {
        OPEN_COLOUR
    };
    let filled =
        ((width / MAX_GRIPPER_WIDTH).clamp(0.0, 1.0) * STRIP_HEIGHT as f64).round() as usize;
    (0..STRIP_HEIGHT)
        .flat_map(|row| {
            let colour = if row >= STRIP_HEIGHT - filled {
                WIDTH_COLOUR
            } else {
                background
            };
            std::iter::repeat_n(colour, STRIP_WIDTH).flatten()
        })
        .collect()
}

/// The panels of frame `t`: static camera, gripper camera, gripper strip.
fn panels<'a>(
    episode: &'a Episode,
    t: usize,
    strip: &'a [u8],
) -> Result<[RgbView<'a>; 3], RenderError> {
    let (s, g) = (&episode.static_cam, &episode.gripper_cam);
    Ok([
        RgbView::new(s.rgb_frame(t), s.width, s.height)?,
        RgbView::new(g.rgb_frame(t), g.width, g.height)?,
        RgbView::new(strip, STRIP_WIDTH, STRIP_HEIGHT)?,
    ])
}

fn frame_strip(episode: &Episode, t: usize) -> Vec<u8> {
    let state = &episode.frames[t];
    gripper_strip(state.action_abs[6] < 0.0, state.robot.gripper_width)
}

/// Writes `episode` as a GIF at `fps` frames per second (at most 100); returns its path.
pub fn write_episode_gif(episode: &Episode, path: &Path, fps: f64) -> Result<PathBuf, RenderError> {
    let mut gif = GifWriter::new(path, fps)?;
    for t in 0..episode.len() {
        let strip = frame_strip(episode, t);
        gif.push_side_by_side(&panels(episode, t, &strip)?, PANEL_HEIGHT)?;
    }
    gif.finish()
}

/// Writes frame `t` of `episode` as a PNG with the same panels as the GIF.
pub fn write_frame_png(episode: &Episode, t: usize, path: &Path) -> Result<(), RenderError> {
    if t >= episode.len() {
        return Err(RenderError::InvalidConfig {
            field: "frame".into(),
            reason: format!(
                "the episode has {} frames, there is no frame {t}",
                episode.len()
            ),
        });
    }
    let strip = frame_strip(episode, t);
    let image = side_by_side(&panels(episode, t, &strip)?, PANEL_HEIGHT)?;
    save_rgb_image(path, &image)
}
