//! Label fields rebuilt from region centres: the foreground mask and the unit direction field
//! that the affordance model is trained to predict and that Hough voting consumes.
//!
//! Conventions (shared with the rest of the crate): images are row-major, a pixel (r, c)
//! covers [r, r+1) x [c, c+1) so its centre is (r + 0.5, c + 0.5), and directions are
//! (row, col) pairs.

use thiserror::Error;

/// Direction written at background pixels (points along +row), as in the authors' loss.
pub const BACKGROUND_DIRECTION: [f32; 2] = [1.0, 0.0];

/// Why a label field could not be built.
#[derive(Debug, Error, PartialEq)]
pub enum FieldError {
    #[error("label field radius is {0}, expected a finite value >= 0")]
    InvalidRadius(f32),
    #[error("label field centre {index} is {centre:?}, expected finite (row, col) coordinates")]
    NonFiniteCentre { index: usize, centre: [f32; 2] },
}

/// Builds the foreground mask and direction field for circular regions around `centres`
/// ((row, col) in continuous pixel coordinates).
///
/// A pixel is foreground when its centre lies within `radius` (inclusive) of a region centre;
/// it then holds the unit vector from its centre towards that region centre. Where circles
/// overlap the nearest centre wins (ties: the earlier centre), which splits touching regions
/// along their bisector. The authors instead let later circles overwrite earlier ones, which
/// makes the label depend on list order. A foreground pixel whose centre coincides exactly
/// with its region centre has no defined direction and gets [`BACKGROUND_DIRECTION`].
/// Background pixels get [`BACKGROUND_DIRECTION`]. Centres outside the image are allowed
/// (their circle is clipped).
pub fn directions_from_centres(
    height: usize,
    width: usize,
    centres: &[[f32; 2]],
    radius: f32,
) -> Result<(Vec<bool>, Vec<[f32; 2]>), FieldError> {
    if !radius.is_finite() || radius < 0.0 {
        return Err(FieldError::InvalidRadius(radius));
    }
    if let Some(index) = centres
        .iter()
        .position(|c| !c[0].is_finite() || !c[1].is_finite())
    {
        return Err(FieldError::NonFiniteCentre {
            index,
            centre: centres[index],
        });
    }

    let mut mask = vec![false; height * width];
    let mut directions = vec![BACKGROUND_DIRECTION; height * width];
    let mut nearest_sq = vec![f32::INFINITY; height * width];
    let radius_sq = radius * radius;
    for &[centre_row, centre_col] in centres {
        let rows = pixel_span(centre_row, radius, height);
        let cols = pixel_span(centre_col, radius, width);
        for row in rows {
            let d_row = centre_row - (row as f32 + 0.5);
            for col in cols.clone() {
                let d_col = centre_col - (col as f32 + 0.5);
                let dist_sq = d_row * d_row + d_col * d_col;
                let index = row * width + col;
                if dist_sq > radius_sq || dist_sq >= nearest_sq[index] {
                    continue;
                }
                nearest_sq[index] = dist_sq;
                mask[index] = true;
                directions[index] = if dist_sq > 0.0 {
                    let dist = dist_sq.sqrt();
                    [d_row / dist, d_col / dist]
                } else {
                    BACKGROUND_DIRECTION
                };
            }
        }
    }
    Ok((mask, directions))
}

/// Pixel indices along one axis whose centres may lie within `radius` of `centre`, clipped to
/// `0..len`.
fn pixel_span(centre: f32, radius: f32, len: usize) -> std::ops::Range<usize> {
    let first = (centre - radius - 0.5).floor().max(0.0);
    let last = (centre + radius - 0.5).ceil() + 1.0;
    let first = (first as usize).min(len);
    let last = (last.max(0.0) as usize).min(len);
    first..last.max(first)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pixel_count(mask: &[bool]) -> usize {
        mask.iter().filter(|&&m| m).count()
    }

    #[test]
    fn circle_pixels_point_at_their_centre() {
        let centre = [10.3, 12.8];
        let (mask, directions) = directions_from_centres(24, 30, &[centre], 5.0).unwrap();
        for row in 0..24 {
            for col in 0..30 {
                let index = row * 30 + col;
                let to_centre = [
                    centre[0] - (row as f32 + 0.5),
                    centre[1] - (col as f32 + 0.5),
                ];
                let dist = to_centre[0].hypot(to_centre[1]);
                assert_eq!(mask[index], dist <= 5.0, "pixel ({row}, {col})");
                if mask[index] {
                    let d = directions[index];
                    assert!((d[0] - to_centre[0] / dist).abs() < 1e-5);
                    assert!((d[1] - to_centre[1] / dist).abs() < 1e-5);
                } else {
                    assert_eq!(directions[index], BACKGROUND_DIRECTION);
                }
            }
        }
        // About pi * r^2 pixels.
        let area = pixel_count(&mask) as f32;
        assert!(
            (area - std::f32::consts::PI * 25.0).abs() < 8.0,
            "area {area}"
        );
    }

    #[test]
    fn overlapping_circles_split_at_the_bisector_regardless_of_order() {
        let a = [10.0, 10.0];
        let b = [10.0, 18.0];
        let forward = directions_from_centres(20, 30, &[a, b], 6.0).unwrap();
        let backward = directions_from_centres(20, 30, &[b, a], 6.0).unwrap();
        assert_eq!(forward, backward);
        let (mask, directions) = forward;
        // Column 13 (centre 13.5) is nearer to a (distance 3.5) than to b (4.5).
        assert!(mask[10 * 30 + 13]);
        assert!(directions[10 * 30 + 13][1] < 0.0);
        assert!(mask[10 * 30 + 14]);
        assert!(directions[10 * 30 + 14][1] > 0.0);
    }

    #[test]
    fn centres_outside_the_image_are_clipped() {
        let (mask, _) = directions_from_centres(16, 16, &[[-2.0, 8.0], [40.0, 40.0]], 4.0).unwrap();
        assert!(pixel_count(&mask) > 0);
        assert!(mask.iter().enumerate().all(|(i, &m)| !m || i / 16 < 2));
        let (mask, directions) = directions_from_centres(16, 16, &[], 4.0).unwrap();
        assert_eq!(pixel_count(&mask), 0);
        assert!(directions.iter().all(|&d| d == BACKGROUND_DIRECTION));
    }

    #[test]
    fn pixel_at_its_centre_gets_the_background_direction() {
        let (mask, directions) = directions_from_centres(8, 8, &[[3.5, 4.5]], 2.0).unwrap();
        assert!(mask[3 * 8 + 4]);
        assert_eq!(directions[3 * 8 + 4], BACKGROUND_DIRECTION);
    }

    #[test]
    fn bad_radius_or_centre_is_rejected() {
        assert_eq!(
            directions_from_centres(8, 8, &[[1.0, 1.0]], -1.0),
            Err(FieldError::InvalidRadius(-1.0))
        );
        assert!(matches!(
            directions_from_centres(8, 8, &[[1.0, 1.0], [f32::NAN, 2.0]], 3.0),
            Err(FieldError::NonFiniteCentre { index: 1, .. })
        ));
    }
}
