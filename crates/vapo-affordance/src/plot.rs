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
    write_png(path, SIZE, |root| {
        let (left, right) = root.split_horizontally(SIZE.0 / 2);
        let loss_top = losses
            .iter()
            .flat_map(|c| c.values.iter().flatten())
            .fold(0.0f64, |top, &v| top.max(v));
        draw_panel(&left, "loss", losses, loss_top * 1.05 + 1e-9)?;
        draw_panel(&right, "validation", metrics, 1.0)
    })
}

/// One method's curve over several seeds: each seed's (x, y) points.
pub struct SeedCurves<'a> {
    pub name: &'a str,
    pub seeds: Vec<Vec<(f64, f64)>>,
}

/// Writes a PNG of each method's mean over seeds, over the span of steps all its seeds cover,
/// with the band between the lowest and the highest seed shaded, through a temporary file.
/// `y_range` is the vertical axis.
pub fn write_seed_curves(
    path: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    y_range: (f64, f64),
    methods: &[SeedCurves],
) -> Result<(), String> {
    write_png(path, (800, 480), |root| {
        let x_end = methods
            .iter()
            .flat_map(|m| m.seeds.iter().flatten())
            .fold(1.0f64, |end, &(x, _)| end.max(x));
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT_FAMILY, 22))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..x_end, y_range.0..y_range.1)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .label_style((FONT_FAMILY, 14))
            .draw()
            .map_err(|e| e.to_string())?;
        for (index, method) in methods.iter().enumerate() {
            let colour = Palette99::pick(index).to_rgba();
            let summary = seed_summary(&method.seeds);
            let band: Vec<(f64, f64)> = summary
                .iter()
                .map(|&(x, _, low, _)| (x, low))
                .chain(summary.iter().rev().map(|&(x, _, _, high)| (x, high)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(
                    band,
                    colour.mix(0.2).filled(),
                )))
                .map_err(|e| e.to_string())?;
            let mean: Vec<(f64, f64)> = summary.iter().map(|&(x, m, _, _)| (x, m)).collect();
            let label = format!("{} ({} seeds)", method.name, method.seeds.len());
            chart
                .draw_series(LineSeries::new(mean, colour.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 18, y)], colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font((FONT_FAMILY, 14))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())
    })
}

/// (x, mean, lowest, highest) in x order at every x any seed has within the span every seed
/// covers: each seed is read there by linear interpolation between its own points, since
/// seeds evaluate at slightly different steps (an evaluation waits for the episode's end). A
/// mean over fewer seeds past that span would jump to one seed's value at the ends.
fn seed_summary(seeds: &[Vec<(f64, f64)>]) -> Vec<(f64, f64, f64, f64)> {
    let start = seeds
        .iter()
        .filter_map(|curve| curve.first())
        .fold(f64::NEG_INFINITY, |start, &(x, _)| start.max(x));
    let end = seeds
        .iter()
        .filter_map(|curve| curve.last())
        .fold(f64::INFINITY, |end, &(x, _)| end.min(x));
    let mut xs: Vec<f64> = seeds
        .iter()
        .flatten()
        .map(|&(x, _)| x)
        .filter(|x| (start..=end).contains(x))
        .collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    xs.into_iter()
        .map(|x| {
            let ys: Vec<f64> = seeds
                .iter()
                .filter_map(|curve| value_at(curve, x))
                .collect();
            let mean = ys.iter().sum::<f64>() / ys.len() as f64;
            let low = ys.iter().copied().fold(f64::INFINITY, f64::min);
            let high = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (x, mean, low, high)
        })
        .collect()
}

/// A curve (points in x order) read at x by linear interpolation; None outside its range.
fn value_at(curve: &[(f64, f64)], x: f64) -> Option<f64> {
    let after = curve.iter().position(|&(at, _)| at >= x)?;
    let (x1, y1) = curve[after];
    if x1 == x {
        return Some(y1);
    }
    let (x0, y0) = *curve.get(after.checked_sub(1)?)?;
    Some(y0 + (y1 - y0) * (x - x0) / (x1 - x0))
}

/// Draws into a white bitmap of `size` and writes it as a PNG, atomically.
fn write_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend, plotters::coord::Shift>) -> Result<(), String>,
) -> Result<(), String> {
    ensure_font()?;
    let (width, height) = size;
    let mut pixels = vec![255u8; (width * height * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
        draw(&root)?;
        root.present().map_err(|e| e.to_string())?;
    }
    let image = image::RgbImage::from_raw(width, height, pixels)
        .expect("the buffer has width * height * 3 bytes");
    let mut png = Vec::new();
    image
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| e.to_string())?;
    vapo_io::io::write_atomic(path, &png).map_err(|e| e.to_string())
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

    #[test]
    fn the_seed_summary_gives_the_mean_and_the_range_where_every_seed_has_a_curve() {
        let seeds = vec![
            vec![(0.0, 0.0), (10.0, 0.2), (20.0, 0.6)],
            vec![(0.0, 0.0), (10.0, 0.4)],
        ];
        let summary = seed_summary(&seeds);
        assert_eq!(
            summary.len(),
            2,
            "the first seed's 20 is past the second's curve"
        );
        assert_eq!(summary[0], (0.0, 0.0, 0.0, 0.0));
        let (x, mean, low, high) = summary[1];
        assert_eq!((x, low, high), (10.0, 0.2, 0.4));
        assert!((mean - 0.3).abs() < 1e-12);
    }

    #[test]
    fn seeds_evaluated_at_different_steps_are_interpolated_to_each_others_steps() {
        let seeds = vec![
            vec![(0.0, 0.0), (2005.0, 0.0), (4094.0, 0.4)],
            vec![(0.0, 0.0), (2075.0, 0.0), (4028.0, 0.2)],
        ];
        let summary = seed_summary(&seeds);
        let xs: Vec<f64> = summary.iter().map(|s| s.0).collect();
        // The curves end at 4028, where the second seed's last evaluation is.
        assert_eq!(xs, [0.0, 2005.0, 2075.0, 4028.0]);
        // At 4028 the first seed lies between its 2005 and 4094 points.
        let first = 0.4 * (4028.0 - 2005.0) / (4094.0 - 2005.0);
        let (_, mean, low, high) = summary[3];
        assert!((mean - (first + 0.2) / 2.0).abs() < 1e-12);
        assert_eq!((low, high), (0.2, first));
    }

    #[test]
    fn seed_curves_are_drawn() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curves.png");
        let methods = [SeedCurves {
            name: "vapo",
            seeds: vec![
                vec![(0.0, 0.1), (100.0, 0.5)],
                vec![(0.0, 0.2), (100.0, 0.7)],
            ],
        }];
        write_seed_curves(&path, "lift", "env steps", "success", (0.0, 1.0), &methods).unwrap();
        let image = image::open(&path).unwrap().to_rgb8();
        assert_eq!(image.dimensions(), (800, 480));
        let coloured = image
            .pixels()
            .filter(|p| p.0[0] != p.0[1] || p.0[1] != p.0[2])
            .count();
        assert!(coloured > 500, "{coloured} coloured pixels");
    }
}
