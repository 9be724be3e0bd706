//! The training-curve PNG of a run: losses on the left, validation metrics on the right.
//!
//! Drawn with plotters' bitmap backend and ab_glyph text (pure Rust, nothing to link). The
//! font is read at run time from the usual system locations (Debian's fonts-dejavu-core,
//! which `scripts/setup` installs when missing, comes first).

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::FontStyle;

/// Font files tried in order; the first that parses is used for all text.
const FONT_CANDIDATES: [&str; 5] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation-sans/LiberationSans-Regular.ttf",
];
const FONT_FAMILY: &str = "sans-serif";
const SIZE: (u32, u32) = (1100, 420);

/// One curve: a name and a value per epoch (None leaves a gap).
pub struct Curve<'a> {
    pub name: &'a str,
    pub values: Vec<Option<f64>>,
}

/// Registers the first usable system font once; the error says where it looked.
fn ensure_font() -> Result<(), String> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            for candidate in FONT_CANDIDATES {
                let Ok(bytes) = std::fs::read(candidate) else {
                    continue;
                };
                // plotters keeps fonts for the whole process: the bytes live as long.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, bytes).is_ok() {
                    return Ok(());
                }
            }
            Err(format!(
                "no usable font for the plot text (tried {}); install fonts-dejavu-core",
                FONT_CANDIDATES.join(", ")
            ))
        })
        .clone()
}

/// Writes a PNG with `losses` in the left panel and `metrics` (fractions, axis 0..1) in the
/// right one, both against the epoch number (1-based), through a temporary file.
pub fn write_training_curves(
    path: &Path,
    losses: &[Curve],
    metrics: &[Curve],
) -> Result<(), String> {
    ensure_font()?;
    let (width, height) = SIZE;
    let mut pixels = vec![255u8; (width * height * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, SIZE).into_drawing_area();
        let (left, right) = root.split_horizontally(width / 2);
        let loss_top = losses
            .iter()
            .flat_map(|c| c.values.iter().flatten())
            .fold(0.0f64, |top, &v| top.max(v));
        draw_panel(&left, "loss", losses, loss_top * 1.05 + 1e-9)?;
        draw_panel(&right, "validation", metrics, 1.0)?;
        root.present().map_err(|e| e.to_string())?;
    }
    let image = image::RgbImage::from_raw(width, height, pixels)
        .expect("the buffer has width * height * 3 bytes");
    let mut png = Vec::new();
    image
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| e.to_string())?;
    vapo_sim::io::write_atomic(path, &png).map_err(|e| e.to_string())
}

fn draw_panel(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    title: &str,
    curves: &[Curve],
    y_top: f64,
) -> Result<(), String> {
    let epochs = curves.iter().map(|c| c.values.len()).max().unwrap_or(0);
    let x_end = epochs.max(2) as f64;
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT_FAMILY, 22))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(1.0..x_end, 0.0..y_top)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("epoch")
        .label_style((FONT_FAMILY, 14))
        .draw()
        .map_err(|e| e.to_string())?;
    for (index, curve) in curves.iter().enumerate() {
        let colour = Palette99::pick(index).to_rgba();
        let points: Vec<(f64, f64)> = curve
            .values
            .iter()
            .enumerate()
            .filter_map(|(epoch, value)| value.map(|v| ((epoch + 1) as f64, v)))
            .collect();
        chart
            .draw_series(LineSeries::new(
                points.iter().copied(),
                colour.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label(curve.name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], colour.stroke_width(2)));
        chart
            .draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))
            .map_err(|e| e.to_string())?;
    }
    chart
        .configure_series_labels()
        .label_font((FONT_FAMILY, 14))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_png_of_the_requested_size() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.png");
        let losses = [Curve {
            name: "train",
            values: vec![Some(3.0), Some(2.0), Some(1.5)],
        }];
        let metrics = [Curve {
            name: "val_iou",
            values: vec![None, Some(0.2), Some(0.4)],
        }];
        write_training_curves(&path, &losses, &metrics).unwrap();
        let image = image::open(&path).unwrap().to_rgb8();
        assert_eq!(image.dimensions(), SIZE);
        // Something besides the white background was drawn in both panels.
        let drawn = |columns: std::ops::Range<u32>| {
            columns
                .flat_map(|x| (0..SIZE.1).map(move |y| (x, y)))
                .filter(|&(x, y)| image.get_pixel(x, y).0 != [255, 255, 255])
                .count()
        };
        assert!(drawn(0..SIZE.0 / 2) > 1000);
        assert!(drawn(SIZE.0 / 2..SIZE.0) > 1000);
        std::fs::remove_file(path).unwrap();
    }
}
