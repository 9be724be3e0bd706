//! PNG stills and GIF videos, encoded in memory and written with [`vapo_io::io::write_atomic`],
//! so a reader never sees a half-written file.

use super::{check_len, RenderError};
use image::codecs::gif::{GifEncoder, Repeat};
use image::imageops::{self, FilterType};
use image::{Delay, ExtendedColorType, ImageFormat, RgbImage};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// A borrowed RGB image (HxWx3, row-major) whose size has been checked.
#[derive(Clone, Copy, Debug)]
pub struct RgbView<'a> {
    rgb: &'a [u8],
    width: usize,
    height: usize,
}

impl<'a> RgbView<'a> {
    pub fn new(rgb: &'a [u8], width: usize, height: usize) -> Result<RgbView<'a>, RenderError> {
        check_len("rgb image", width * height * 3, rgb.len())?;
        if width == 0 || height == 0 || width > u16::MAX as usize || height > u16::MAX as usize {
            return Err(RenderError::config(
                "image size",
                format!("{width}x{height} is empty or too large"),
            ));
        }
        Ok(RgbView { rgb, width, height })
    }

    fn to_image(self) -> RgbImage {
        RgbImage::from_raw(self.width as u32, self.height as u32, self.rgb.to_vec())
            .expect("size checked in RgbView::new")
    }
}

/// Writes an `image` RGB buffer (a composed figure) as PNG, atomically.
pub fn save_rgb_image(path: &Path, image: &RgbImage) -> Result<(), RenderError> {
    save_png(
        path,
        image.as_raw(),
        image.width() as usize,
        image.height() as usize,
    )
}

/// Writes an RGB image as PNG, atomically.
pub fn save_png(path: &Path, rgb: &[u8], width: usize, height: usize) -> Result<(), RenderError> {
    let view = RgbView::new(rgb, width, height)?;
    let mut png = std::io::Cursor::new(Vec::new());
    image::write_buffer_with_format(
        &mut png,
        view.rgb,
        view.width as u32,
        view.height as u32,
        ExtendedColorType::Rgb8,
        ImageFormat::Png,
    )
    .map_err(|source| RenderError::Image {
        path: path.to_path_buf(),
        source,
    })?;
    write_atomically(path, &png.into_inner())
}

/// Panels scaled (nearest neighbour, aspect kept) to `panel_height` and placed left to right,
/// e.g. the 200x200 static view beside the 64x64 gripper view scaled to 200x200.
pub fn side_by_side(panels: &[RgbView], panel_height: usize) -> Result<RgbImage, RenderError> {
    if panels.is_empty() || panel_height == 0 {
        return Err(RenderError::config(
            "side_by_side",
            "needs at least one panel and a panel height > 0",
        ));
    }
    let scaled: Vec<RgbImage> = panels
        .iter()
        .map(|p| {
            let width = (p.width * panel_height + p.height / 2) / p.height;
            imageops::resize(
                &p.to_image(),
                width.max(1) as u32,
                panel_height as u32,
                FilterType::Nearest,
            )
        })
        .collect();
    let total_width = scaled.iter().map(|s| s.width()).sum();
    let mut canvas = RgbImage::new(total_width, panel_height as u32);
    let mut x = 0;
    for panel in &scaled {
        imageops::replace(&mut canvas, panel, x, 0);
        x += panel.width() as i64;
    }
    Ok(canvas)
}

/// An animated GIF built frame by frame; nothing reaches the disk until [`GifWriter::finish`].
pub struct GifWriter {
    path: PathBuf,
    buffer: SharedBuffer,
    encoder: GifEncoder<SharedBuffer>,
    frame_delay: Delay,
    frame_size: Option<(usize, usize)>,
    frames: usize,
}

impl GifWriter {
    /// Speed of the colour quantiser (1 best quality .. 30 fastest).
    const QUANTIZER_SPEED: i32 = 10;

    /// A GIF to be written to `path` at `fps` frames per second (GIF timing is in 1/100 s, so
    /// at most 100).
    pub fn new(path: &Path, fps: f64) -> Result<GifWriter, RenderError> {
        if !(fps.is_finite() && fps > 0.0 && fps <= 100.0) {
            return Err(RenderError::config(
                "gif fps",
                format!("must be in (0, 100], got {fps}"),
            ));
        }
        let buffer = SharedBuffer::default();
        let mut encoder = GifEncoder::new_with_speed(buffer.clone(), Self::QUANTIZER_SPEED);
        encoder
            .set_repeat(Repeat::Infinite)
            .map_err(|source| RenderError::Image {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(GifWriter {
            path: path.to_path_buf(),
            buffer,
            encoder,
            frame_delay: Delay::from_numer_denom_ms((1000.0 / fps).round() as u32, 1),
            frame_size: None,
            frames: 0,
        })
    }

    /// Appends a frame; every frame must have the size of the first.
    pub fn push(&mut self, frame: RgbView) -> Result<(), RenderError> {
        self.push_image(frame.to_image())
    }

    /// Appends the panels side by side (see [`side_by_side`]).
    pub fn push_side_by_side(
        &mut self,
        panels: &[RgbView],
        panel_height: usize,
    ) -> Result<(), RenderError> {
        self.push_image(side_by_side(panels, panel_height)?)
    }

    pub fn frames(&self) -> usize {
        self.frames
    }

    fn push_image(&mut self, image: RgbImage) -> Result<(), RenderError> {
        let size = (image.width() as usize, image.height() as usize);
        match self.frame_size {
            Some(first) if first != size => {
                return Err(RenderError::config(
                    format!("frame {} of {}", self.frames, self.path.display()),
                    format!(
                        "size {}x{} differs from the first frame's {}x{}",
                        size.0, size.1, first.0, first.1
                    ),
                ))
            }
            _ => self.frame_size = Some(size),
        }
        let rgba = image::DynamicImage::ImageRgb8(image).into_rgba8();
        self.encoder
            .encode_frame(image::Frame::from_parts(rgba, 0, 0, self.frame_delay))
            .map_err(|source| RenderError::Image {
                path: self.path.clone(),
                source,
            })?;
        self.frames += 1;
        Ok(())
    }

    /// Closes the animation and writes it atomically; returns its path.
    pub fn finish(self) -> Result<PathBuf, RenderError> {
        if self.frames == 0 {
            return Err(RenderError::config(
                format!("gif {}", self.path.display()),
                "no frames were added",
            ));
        }
        // Dropping the encoder writes the GIF trailer into the in-memory buffer.
        drop(self.encoder);
        let bytes = std::mem::take(&mut *self.buffer.0.lock().expect("buffer lock poisoned"));
        write_atomically(&self.path, &bytes)?;
        Ok(self.path)
    }
}

/// The encoder's sink: image's GIF encoder never hands its writer back, so it writes into a
/// buffer shared with the [`GifWriter`].
#[derive(Clone, Default)]
struct SharedBuffer(Arc<Mutex<Vec<u8>>>);

impl Write for SharedBuffer {
    fn write(&mut self, data: &[u8]) -> std::io::Result<usize> {
        self.0
            .lock()
            .expect("buffer lock poisoned")
            .extend_from_slice(data);
        Ok(data.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), RenderError> {
    vapo_io::io::write_atomic(path, bytes).map_err(|source| RenderError::Io {
        path: path.to_path_buf(),
        source,
    })
}
