//! Deterministic CPU Hough voting: from a foreground mask and a unit direction field to
//! affordance-region centres and per-pixel instance assignments.
//!
//! This follows the UOIS voting kernel that the authors' VAPO code uses and fixes
//! its quirks:
//! - voters are every `skip_pixels`-th foreground pixel in row-major order (the original
//!   subsampled a list filled by atomics, so the vote set changed from run to run);
//! - `max_centres` really caps the output, keeping the highest-scoring centres;
//! - each centre carries its own assignment statistics, so a centre with no assigned pixels
//!   cannot shift the pairing of the others;
//! - centres are local maxima of *support* (the summed cosine of the votes a pixel receives)
//!   instead of the bin score. The bin score (distinct cosine bins hit, still the reported
//!   `score` and what `percentage_threshold` tests) saturates over a plateau several pixels
//!   wide: mirror-image voters share a bin and integer offsets give only about 75 distinct
//!   cosines, so its maxima, with ties going to the larger linear index, land up to ~4 px off
//!   the true centre along the column axis. Support peaks at the true centre;
//! - the reported position is refined to the least-squares intersection of the assigned
//!   pixels' direction lines, which removes the remaining pixel-lattice bias of the peak
//!   (voters on every other pixel make support uneven by a few votes) and is sub-pixel.
//!
//! Layout: images are row-major `height * width`; directions are `[row, col]` pairs, the
//! direction channel order of the model. Reported positions are continuous pixel coordinates
//! in which pixel (r, c) has its centre at (r + 0.5, c + 0.5).

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::camera::Camera;
use crate::field::directions_from_centres;

/// Hough voting parameters; the defaults are the authors' gripper-camera configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HoughConfig {
    /// Every `skip_pixels`-th foreground pixel (row-major order) votes.
    pub skip_pixels: usize,
    /// A pixel supports a point when the cosine between its direction and the offset to that
    /// point exceeds this.
    pub inlier_threshold: f32,
    /// Number of angular bins per pixel; bins are uniform in the cosine of the angle between
    /// the voter offset and the +row axis, as in the original.
    pub angle_discretization: usize,
    /// Voters reach only points strictly closer than this, in pixels.
    pub inlier_distance: f32,
    /// A centre must have a bin score (fraction of angular bins hit) above this.
    pub percentage_threshold: f32,
    /// Half-width in pixels of the square non-maximum-suppression window.
    pub centre_kernel_radius: usize,
    /// At most this many centres are kept, the highest-scoring ones.
    pub max_centres: usize,
}

impl Default for HoughConfig {
    fn default() -> Self {
        Self::gripper_camera()
    }
}

impl HoughConfig {
    /// The authors' gripper-camera (and default) parameters.
    pub fn gripper_camera() -> Self {
        Self {
            skip_pixels: 2,
            inlier_threshold: 0.7,
            angle_discretization: 100,
            inlier_distance: 10.0,
            percentage_threshold: 0.3,
            centre_kernel_radius: 10,
            max_centres: 50,
        }
    }

    /// The authors' parameters of `camera`.
    pub fn for_camera(camera: Camera) -> Self {
        match camera {
            Camera::Static => Self::static_camera(),
            Camera::Gripper => Self::gripper_camera(),
        }
    }

    /// The authors' static-camera parameters: a wider suppression window.
    pub fn static_camera() -> Self {
        Self {
            centre_kernel_radius: 15,
            ..Self::gripper_camera()
        }
    }

    fn validate(&self) -> Result<(), HoughError> {
        let invalid = |field, problem: &str| {
            Err(HoughError::InvalidConfig {
                field,
                problem: problem.to_owned(),
            })
        };
        if self.skip_pixels == 0 {
            return invalid("skip_pixels", "must be at least 1");
        }
        if !(-1.0..=1.0).contains(&self.inlier_threshold) {
            return invalid("inlier_threshold", "must be a cosine in [-1, 1]");
        }
        if self.angle_discretization == 0 {
            return invalid("angle_discretization", "must be at least 1");
        }
        // Past 100 px the voting disk (31k offsets) dwarfs any sensible voting range.
        if !(self.inlier_distance > 0.0 && self.inlier_distance <= 100.0) {
            return invalid("inlier_distance", "must be in (0, 100] pixels");
        }
        if !(0.0..=1.0).contains(&self.percentage_threshold) {
            return invalid("percentage_threshold", "must be a fraction in [0, 1]");
        }
        if self.max_centres > usize::from(u16::MAX) {
            return invalid(
                "max_centres",
                "must fit the u16 assignment labels (<= 65535)",
            );
        }
        Ok(())
    }
}

/// Why Hough voting refused its input or configuration.
#[derive(Debug, Error, PartialEq)]
pub enum HoughError {
    #[error("Hough config `{field}` {problem}")]
    InvalidConfig {
        field: &'static str,
        problem: String,
    },
    #[error("Hough input `{field}` has {actual} elements, expected {expected} for a {height}x{width} image")]
    BufferLength {
        field: &'static str,
        expected: usize,
        actual: usize,
        height: usize,
        width: usize,
    },
    #[error("Hough input direction at pixel (row {row}, col {col}) is not finite: {value:?}")]
    NonFiniteDirection {
        row: usize,
        col: usize,
        value: [f32; 2],
    },
    #[error("Hough input foreground probability at pixel (row {row}, col {col}) is {value}, expected a value in [0, 1]")]
    InvalidProbability { row: usize, col: usize, value: f32 },
}

/// One image to vote on; every buffer is row-major `height * width`.
#[derive(Clone, Copy, Debug)]
pub struct HoughInput<'a> {
    pub height: usize,
    pub width: usize,
    /// Foreground (affordance) pixels; only these vote and get assigned.
    pub mask: &'a [bool],
    /// Directions as `[row, col]`, towards the region centre. All must be finite (background
    /// included, since a non-finite value means a broken model output); they need not be
    /// unit length (they are normalised here), and zero vectors neither vote nor get assigned.
    pub directions: &'a [[f32; 2]],
    /// Optional per-pixel foreground probability in [0, 1], averaged into
    /// [`Centre::robustness`]; without it every assigned pixel counts as 1.
    pub foreground_probability: Option<&'a [f32]>,
}

/// A detected region centre.
#[derive(Clone, Debug, PartialEq)]
pub struct Centre {
    /// Continuous pixel coordinates (pixel (r, c) has its centre at (r + 0.5, c + 0.5)): the
    /// least-squares point that the directions of the assigned pixels within
    /// `inlier_distance` of the peak pixel converge on, or the centre of the peak pixel when
    /// they are too few, too parallel, or converge `inlier_distance` or more away from it.
    pub row: f32,
    pub col: f32,
    /// Fraction of angular bins hit by votes, in [0, 1].
    pub score: f32,
    /// Mean foreground probability over the assigned pixels; 0 when none are assigned.
    pub robustness: f32,
    /// Number of foreground pixels assigned to this centre.
    pub n_pixels: usize,
}

/// Centres sorted by robustness, then score, descending, and the per-pixel assignment:
/// `assignment[i]` indexes `centres`, the centre whose peak pixel is the nearest that pixel
/// i points at (cosine above `inlier_threshold`); `None` for background and for pixels that
/// point at no centre.
#[derive(Clone, Debug, PartialEq)]
pub struct HoughResult {
    pub centres: Vec<Centre>,
    pub assignment: Vec<Option<u16>>,
}

/// One pixel offset a voter may reach, precomputed with everything a vote needs.
#[derive(Clone, Copy, Debug)]
struct DiskOffset {
    d_row: isize,
    d_col: isize,
    /// Angle of the offset, `atan2(d_col, d_row)`, by which the disk is sorted.
    angle: f32,
    /// The offset as a unit vector, for the cosine test against the voter's direction.
    unit: [f32; 2],
    /// Which word of a pixel's bitset the offset's bin lives in, and the bit within it.
    word: usize,
    bit: u64,
}

/// Extra half-angle (radians) of the angular pre-selection of offsets, far above rounding error.
const CONE_MARGIN: f32 = 1e-3;

/// Hough voting with a validated configuration and its precomputed voting disk; build once
/// and reuse across images.
#[derive(Clone, Debug)]
pub struct HoughVoter {
    config: HoughConfig,
    /// Every offset strictly within `inlier_distance`, sorted by angle.
    disk: Vec<DiskOffset>,
    /// Half-angle of the cone of offsets a voter can reach, with [`CONE_MARGIN`].
    cone_half_angle: f32,
    words_per_pixel: usize,
}

impl HoughVoter {
    pub fn new(config: HoughConfig) -> Result<Self, HoughError> {
        config.validate()?;
        let n_bins = config.angle_discretization;
        let reach = config.inlier_distance.ceil() as isize;
        let mut disk = Vec::new();
        for d_row in -reach..=reach {
            for d_col in -reach..=reach {
                let dist = (d_row as f32).hypot(d_col as f32);
                // The voter's own pixel has no direction to it and is skipped, as in the original.
                if dist == 0.0 || dist >= config.inlier_distance {
                    continue;
                }
                let cos_to_row_axis = d_row as f32 / dist;
                let bin =
                    ((n_bins as f32 * (cos_to_row_axis + 1.0) / 2.0) as usize).min(n_bins - 1);
                disk.push(DiskOffset {
                    d_row,
                    d_col,
                    angle: (d_col as f32).atan2(d_row as f32),
                    unit: [d_row as f32 / dist, d_col as f32 / dist],
                    word: bin / 64,
                    bit: 1 << (bin % 64),
                });
            }
        }
        disk.sort_by(|a, b| a.angle.total_cmp(&b.angle));
        Ok(Self {
            words_per_pixel: n_bins.div_ceil(64),
            cone_half_angle: config.inlier_threshold.acos() + CONE_MARGIN,
            config,
            disk,
        })
    }

    pub fn config(&self) -> &HoughConfig {
        &self.config
    }

    /// The disk offsets within the voting cone around `direction`, as up to two slices of the
    /// angle-sorted disk (the cone may wrap around the angle +-pi). The cone is slightly wider
    /// than the cosine test so that rounding never drops an offset; the test itself decides.
    fn cone(&self, direction: [f32; 2]) -> [&[DiskOffset]; 2] {
        use std::f32::consts::PI;
        if self.cone_half_angle >= PI {
            return [&self.disk, &[]];
        }
        let angle = direction[1].atan2(direction[0]);
        let start = |from: f32| self.disk.partition_point(|o| o.angle < from);
        let end = |to: f32| self.disk.partition_point(|o| o.angle <= to);
        let (low, high) = (angle - self.cone_half_angle, angle + self.cone_half_angle);
        if low < -PI {
            [&self.disk[..end(high)], &self.disk[start(low + 2.0 * PI)..]]
        } else if high > PI {
            [&self.disk[start(low)..], &self.disk[..end(high - 2.0 * PI)]]
        } else {
            [&self.disk[start(low)..end(high)], &[]]
        }
    }

    /// Finds region centres and assigns foreground pixels to them; the same input always
    /// gives the same result.
    pub fn vote(&self, input: &HoughInput) -> Result<HoughResult, HoughError> {
        let directions = validated_unit_directions(input)?;
        let (height, width) = (input.height, input.width);
        let foreground: Vec<usize> = (0..height * width).filter(|&i| input.mask[i]).collect();

        let maps = self.vote_maps(height, width, &foreground, &directions);
        let peaks = self.peaks(height, width, &maps);

        let assignment = self.assign(width, &foreground, &directions, &peaks);

        let reach = f64::from(self.config.inlier_distance);
        let mut members = vec![Members::default(); peaks.len()];
        for (pixel, rank) in assignment.iter().enumerate() {
            let Some(rank) = *rank else {
                continue;
            };
            let member = &mut members[rank];
            member.n_pixels += 1;
            member.probability_sum += input
                .foreground_probability
                .map_or(1.0, |p| f64::from(p[pixel]));
            // Refine from the pixels that could have voted for the peak: far pixels turn
            // small angular errors into large offsets and may belong to a region whose own
            // peak was dropped by the cap.
            let peak = peaks[rank];
            let d_row = (peak / width) as f64 - (pixel / width) as f64;
            let d_col = (peak % width) as f64 - (pixel % width) as f64;
            if let Some(direction) = directions[pixel].filter(|_| d_row.hypot(d_col) < reach) {
                let centre = [(pixel / width) as f64 + 0.5, (pixel % width) as f64 + 0.5];
                member.lines.add(centre, direction);
            }
        }
        let n_bins = self.config.angle_discretization as f32;
        let mut centres: Vec<(usize, Centre)> = peaks
            .iter()
            .zip(&members)
            .enumerate()
            .map(|(rank, (&peak, member))| {
                let peak_centre = [(peak / width) as f64 + 0.5, (peak % width) as f64 + 0.5];
                let [row, col] = member
                    .lines
                    .intersection()
                    .filter(|p| (p[0] - peak_centre[0]).hypot(p[1] - peak_centre[1]) < reach)
                    .unwrap_or(peak_centre);
                let robustness = if member.n_pixels == 0 {
                    0.0
                } else {
                    (member.probability_sum / member.n_pixels as f64) as f32
                };
                let centre = Centre {
                    row: row as f32,
                    col: col as f32,
                    score: maps.bin_counts[peak] as f32 / n_bins,
                    robustness,
                    n_pixels: member.n_pixels,
                };
                (rank, centre)
            })
            .collect();
        // Peaks are already ranked deterministically, so a stable sort keeps their tie order.
        centres.sort_by(|(_, a), (_, b)| {
            b.robustness
                .total_cmp(&a.robustness)
                .then(b.score.total_cmp(&a.score))
        });
        let mut final_index = vec![0u16; peaks.len()];
        for (index, (rank, _)) in centres.iter().enumerate() {
            // `max_centres <= u16::MAX` is validated, so the index fits.
            final_index[*rank] = index as u16;
        }
        Ok(HoughResult {
            centres: centres.into_iter().map(|(_, centre)| centre).collect(),
            assignment: assignment
                .into_iter()
                .map(|rank| rank.map(|r| final_index[r]))
                .collect(),
        })
    }

    /// Assigns each foreground pixel to the nearest peak it points at (cosine above
    /// `inlier_threshold`; ties go to the higher-ranked peak); a pixel that is itself a peak
    /// belongs to it. Returns peak ranks.
    fn assign(
        &self,
        width: usize,
        foreground: &[usize],
        directions: &[Option<[f32; 2]>],
        peaks: &[usize],
    ) -> Vec<Option<usize>> {
        let mut assignment = vec![None; directions.len()];
        for &pixel in foreground {
            let (row, col) = ((pixel / width) as isize, (pixel % width) as isize);
            let mut best: Option<(isize, usize)> = None;
            for (rank, &peak) in peaks.iter().enumerate() {
                let d_row = (peak / width) as isize - row;
                let d_col = (peak % width) as isize - col;
                let dist_sq = d_row * d_row + d_col * d_col;
                let supports = dist_sq == 0
                    || directions[pixel].is_some_and(|d| {
                        let cos =
                            (d[0] * d_row as f32 + d[1] * d_col as f32) / (dist_sq as f32).sqrt();
                        cos > self.config.inlier_threshold
                    });
                if supports && best.is_none_or(|(best_sq, _)| dist_sq < best_sq) {
                    best = Some((dist_sq, rank));
                }
            }
            assignment[pixel] = best.map(|(_, rank)| rank);
        }
        assignment
    }

    /// Casts the votes of every `skip_pixels`-th foreground pixel (row-major order).
    fn vote_maps(
        &self,
        height: usize,
        width: usize,
        foreground: &[usize],
        directions: &[Option<[f32; 2]>],
    ) -> VoteMaps {
        let words = self.words_per_pixel;
        let mut bins = vec![0u64; height * width * words];
        let mut support = vec![0.0f32; height * width];
        let threshold = self.config.inlier_threshold;
        for &voter in foreground.iter().step_by(self.config.skip_pixels) {
            let Some(direction) = directions[voter] else {
                continue;
            };
            let (row, col) = ((voter / width) as isize, (voter % width) as isize);
            for offset in self.cone(direction).into_iter().flatten() {
                let cos = direction[0] * offset.unit[0] + direction[1] * offset.unit[1];
                if cos <= threshold {
                    continue;
                }
                let (target_row, target_col) = (row + offset.d_row, col + offset.d_col);
                if target_row < 0
                    || target_col < 0
                    || target_row >= height as isize
                    || target_col >= width as isize
                {
                    continue;
                }
                let target = target_row as usize * width + target_col as usize;
                bins[target * words + offset.word] |= offset.bit;
                support[target] += cos;
            }
        }
        let bin_counts = bins
            .chunks_exact(words)
            .map(|pixel_bins| pixel_bins.iter().map(|w| w.count_ones()).sum())
            .collect();
        VoteMaps {
            bin_counts,
            support,
        }
    }

    /// Pixels whose bin score passes the threshold and that are local maxima of support in
    /// their window (a neighbour with higher support, or equal support and a larger linear
    /// index, disqualifies), ranked by bin score, then support, then linear index, all
    /// descending, and capped at `max_centres`.
    fn peaks(&self, height: usize, width: usize, maps: &VoteMaps) -> Vec<usize> {
        let n_bins = self.config.angle_discretization as f32;
        let radius = self.config.centre_kernel_radius;
        let outranks = |other: usize, pixel: usize| {
            maps.support[other]
                .total_cmp(&maps.support[pixel])
                .then(other.cmp(&pixel))
                .is_gt()
        };
        let mut peaks: Vec<usize> = (0..height * width)
            .filter(|&pixel| {
                maps.bin_counts[pixel] as f32 / n_bins > self.config.percentage_threshold
            })
            .filter(|&pixel| {
                let (row, col) = (pixel / width, pixel % width);
                let outranked_within = |radius: usize| {
                    let mut rows = row.saturating_sub(radius)..(row + radius + 1).min(height);
                    rows.any(|r| {
                        let mut cols = col.saturating_sub(radius)..(col + radius + 1).min(width);
                        cols.any(|c| outranks(r * width + c, pixel))
                    })
                };
                // Most candidates sit on a slope: their direct neighbours reject them cheaply.
                !outranked_within(radius.min(1)) && !outranked_within(radius)
            })
            .collect();
        peaks.sort_by(|&a, &b| {
            maps.bin_counts[b]
                .cmp(&maps.bin_counts[a])
                .then(maps.support[b].total_cmp(&maps.support[a]))
                .then(b.cmp(&a))
        });
        peaks.truncate(self.config.max_centres);
        peaks
    }
}

/// The pixels assigned to one peak.
#[derive(Clone, Debug, Default)]
struct Members {
    n_pixels: usize,
    probability_sum: f64,
    lines: LineIntersection,
}

/// Least-squares intersection of lines, each through a pixel centre along its direction:
/// the point x minimising the summed squared perpendicular distances, solving
/// (sum of P) x = sum of P p with P = I - d d^T the projection across each line.
#[derive(Clone, Debug, Default)]
struct LineIntersection {
    /// Upper triangle of the sum of P, and the sum of P p.
    a: [f64; 3],
    b: [f64; 2],
    n_lines: usize,
}

impl LineIntersection {
    fn add(&mut self, point: [f64; 2], direction: [f32; 2]) {
        let [d0, d1] = direction.map(f64::from);
        let (p00, p01, p11) = (1.0 - d0 * d0, -d0 * d1, 1.0 - d1 * d1);
        self.a[0] += p00;
        self.a[1] += p01;
        self.a[2] += p11;
        self.b[0] += p00 * point[0] + p01 * point[1];
        self.b[1] += p01 * point[0] + p11 * point[1];
        self.n_lines += 1;
    }

    /// The intersection, or `None` when the directions are too close to parallel to fix a
    /// point (the smaller eigenvalue of the sum of P is under 5% of the line count; evenly
    /// spread directions give 50%).
    fn intersection(&self) -> Option<[f64; 2]> {
        let [a00, a01, a11] = self.a;
        let half_trace = (a00 + a11) / 2.0;
        let min_eigenvalue = half_trace - (((a00 - a11) / 2.0).powi(2) + a01 * a01).sqrt();
        if self.n_lines < 2 || min_eigenvalue < 0.05 * self.n_lines as f64 {
            return None;
        }
        let determinant = a00 * a11 - a01 * a01;
        Some([
            (a11 * self.b[0] - a01 * self.b[1]) / determinant,
            (a00 * self.b[1] - a01 * self.b[0]) / determinant,
        ])
    }
}

/// What the votes leave at each pixel of the image.
struct VoteMaps {
    /// Number of distinct angular bins hit: how much of the surrounding range points here.
    bin_counts: Vec<u32>,
    /// Sum of the cosines of all votes: how many pixels point here, and how exactly.
    support: Vec<f32>,
}

/// Checks the input buffers and returns each pixel's unit direction (`None` for zero vectors).
fn validated_unit_directions(input: &HoughInput) -> Result<Vec<Option<[f32; 2]>>, HoughError> {
    let expected = input.height * input.width;
    let check_length = |field, actual| {
        if actual == expected {
            Ok(())
        } else {
            Err(HoughError::BufferLength {
                field,
                expected,
                actual,
                height: input.height,
                width: input.width,
            })
        }
    };
    check_length("mask", input.mask.len())?;
    check_length("directions", input.directions.len())?;
    if let Some(probability) = input.foreground_probability {
        check_length("foreground_probability", probability.len())?;
        if let Some(pixel) = probability.iter().position(|p| !(0.0..=1.0).contains(p)) {
            return Err(HoughError::InvalidProbability {
                row: pixel / input.width,
                col: pixel % input.width,
                value: probability[pixel],
            });
        }
    }
    input
        .directions
        .iter()
        .enumerate()
        .map(|(pixel, &value)| {
            if !value[0].is_finite() || !value[1].is_finite() {
                return Err(HoughError::NonFiniteDirection {
                    row: pixel / input.width,
                    col: pixel % input.width,
                    value,
                });
            }
            let norm = (value[0] * value[0] + value[1] * value[1]).sqrt();
            Ok((norm > f32::MIN_POSITIVE).then(|| [value[0] / norm, value[1] / norm]))
        })
        .collect()
}

/// Mean milliseconds per [`HoughVoter::vote`] call on a realistic synthetic image: `n_regions`
/// circles of `radius` px at seeded random positions, with directions perturbed by up to
/// ±0.2 rad and a foreground probability map, voted with `config`. The VAPO cases are the
/// static camera, `bench_hough(&HoughConfig::static_camera(), 200, 200, 5, 14.0, reps)`,
/// and the gripper camera, `bench_hough(&HoughConfig::gripper_camera(), 64, 64, 2, 10.0, reps)`
/// (label radii from the authors' training config).
///
/// Panics if `height` or `width` is 0, or `radius` is negative or not finite.
pub fn bench_hough(
    config: &HoughConfig,
    height: usize,
    width: usize,
    n_regions: usize,
    radius: f32,
    reps: usize,
) -> Result<f64, HoughError> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let centres: Vec<[f32; 2]> = (0..n_regions)
        .map(|_| {
            [
                rng.random_range(0.0..height as f32),
                rng.random_range(0.0..width as f32),
            ]
        })
        .collect();
    let (mask, mut directions) = directions_from_centres(height, width, &centres, radius)
        .expect("bench radius must be finite and >= 0");
    rotate_randomly(&mut directions, 0.2, &mut rng);
    let probability: Vec<f32> = mask
        .iter()
        .map(|&m| if m { rng.random_range(0.6..1.0) } else { 0.1 })
        .collect();
    let voter = HoughVoter::new(config.clone())?;
    let input = HoughInput {
        height,
        width,
        mask: &mask,
        directions: &directions,
        foreground_probability: Some(&probability),
    };
    voter.vote(&input)?;
    let start = Instant::now();
    for _ in 0..reps.max(1) {
        std::hint::black_box(voter.vote(std::hint::black_box(&input))?);
    }
    Ok(start.elapsed().as_secs_f64() * 1e3 / reps.max(1) as f64)
}

/// Rotates every direction by an independent uniform angle in ±`max_angle` radians: the
/// kind of angular error a trained direction head makes.
fn rotate_randomly(directions: &mut [[f32; 2]], max_angle: f32, rng: &mut ChaCha8Rng) {
    for direction in directions {
        let (sin, cos) = rng.random_range(-max_angle..=max_angle).sin_cos();
        *direction = [
            cos * direction[0] - sin * direction[1],
            sin * direction[0] + cos * direction[1],
        ];
    }
}

#[cfg(test)]
mod tests {
    use std::collections::HashSet;

    use super::*;

    fn vote(config: HoughConfig, input: &HoughInput) -> HoughResult {
        HoughVoter::new(config).unwrap().vote(input).unwrap()
    }

    fn vote_on_field(
        config: HoughConfig,
        height: usize,
        width: usize,
        mask: &[bool],
        directions: &[[f32; 2]],
    ) -> HoughResult {
        let input = HoughInput {
            height,
            width,
            mask,
            directions,
            foreground_probability: None,
        };
        vote(config, &input)
    }

    fn distance(centre: &Centre, truth: [f32; 2]) -> f32 {
        (centre.row - truth[0]).hypot(centre.col - truth[1])
    }

    /// Asserts a one-to-one match between found centres and `truths` within `tolerance` px.
    fn assert_recovered(result: &HoughResult, truths: &[[f32; 2]], tolerance: f32) {
        assert_eq!(
            result.centres.len(),
            truths.len(),
            "centres {:?}",
            result.centres
        );
        for &truth in truths {
            let near = result
                .centres
                .iter()
                .filter(|c| distance(c, truth) <= tolerance)
                .count();
            assert_eq!(near, 1, "truth {truth:?}, centres {:?}", result.centres);
        }
    }

    #[test]
    fn single_region_is_recovered_to_sub_pixel_accuracy() {
        let truth = [30.3, 25.8];
        let (mask, directions) = directions_from_centres(64, 64, &[truth], 10.0).unwrap();
        let result = vote_on_field(HoughConfig::gripper_camera(), 64, 64, &mask, &directions);
        // Exact directions meet at the true centre, so the refinement is far below a pixel.
        assert_recovered(&result, &[truth], 0.05);
        assert!(result.centres[0].score > 0.3 && result.centres[0].score <= 1.0);
    }

    #[test]
    fn separated_regions_are_each_recovered_within_a_pixel() {
        let truths = [[40.2, 40.7], [45.0, 150.0], [150.6, 60.1], [160.3, 170.9]];
        let (mask, directions) = directions_from_centres(200, 200, &truths, 14.0).unwrap();
        let result = vote_on_field(HoughConfig::static_camera(), 200, 200, &mask, &directions);
        assert_recovered(&result, &truths, 1.0);
    }

    #[test]
    fn close_regions_are_disambiguated() {
        for separation in [16.0, 18.0, 20.0] {
            let truths = [[32.2, 20.4], [32.2, 20.4 + separation]];
            let (mask, directions) = directions_from_centres(64, 64, &truths, 10.0).unwrap();
            let result = vote_on_field(HoughConfig::gripper_camera(), 64, 64, &mask, &directions);
            assert_recovered(&result, &truths, 1.0);
        }
    }

    #[test]
    fn empty_mask_gives_no_centres() {
        let mask = vec![false; 40 * 50];
        let directions = vec![[1.0, 0.0]; 40 * 50];
        let result = vote_on_field(HoughConfig::gripper_camera(), 40, 50, &mask, &directions);
        assert!(result.centres.is_empty());
        assert!(result.assignment.iter().all(Option::is_none));
    }

    #[test]
    fn noisy_directions_are_still_recovered() {
        let truths = [[50.4, 60.2], [130.7, 140.1], [60.0, 150.3]];
        let (mask, mut directions) = directions_from_centres(200, 200, &truths, 14.0).unwrap();
        rotate_randomly(&mut directions, 0.3, &mut ChaCha8Rng::seed_from_u64(11));
        let result = vote_on_field(HoughConfig::static_camera(), 200, 200, &mask, &directions);
        assert_recovered(&result, &truths, 1.0);
    }

    #[test]
    fn repeated_runs_are_identical() {
        let truths = [[20.0, 20.0], [22.0, 44.0], [48.5, 30.5]];
        let (mask, mut directions) = directions_from_centres(64, 64, &truths, 10.0).unwrap();
        rotate_randomly(&mut directions, 0.4, &mut ChaCha8Rng::seed_from_u64(3));
        let voter = HoughVoter::new(HoughConfig::gripper_camera()).unwrap();
        let input = HoughInput {
            height: 64,
            width: 64,
            mask: &mask,
            directions: &directions,
            foreground_probability: None,
        };
        let first = voter.vote(&input).unwrap();
        assert!(!first.centres.is_empty());
        for _ in 0..3 {
            assert_eq!(voter.vote(&input).unwrap(), first);
        }
        assert_eq!(vote(HoughConfig::gripper_camera(), &input), first);
    }

    #[test]
    fn max_centres_keeps_the_highest_scoring() {
        let truths: Vec<[f32; 2]> = (0..6)
            .map(|i| [30.3 + 60.0 * (i / 3) as f32, 30.6 + 60.0 * (i % 3) as f32])
            .collect();
        let (mask, mut directions) = directions_from_centres(150, 180, &truths, 12.0).unwrap();
        rotate_randomly(&mut directions, 0.5, &mut ChaCha8Rng::seed_from_u64(5));
        let all = vote_on_field(HoughConfig::static_camera(), 150, 180, &mask, &directions);
        assert_eq!(all.centres.len(), 6);
        let capped_config = HoughConfig {
            max_centres: 3,
            ..HoughConfig::static_camera()
        };
        let capped = vote_on_field(capped_config, 150, 180, &mask, &directions);
        assert_eq!(capped.centres.len(), 3);
        assert!(capped.assignment.iter().flatten().all(|&i| i < 3));

        // The kept centres are centres of the uncapped run, none scoring below a dropped one.
        let kept: Vec<&Centre> = all
            .centres
            .iter()
            .filter(|a| {
                capped
                    .centres
                    .iter()
                    .any(|c| distance(a, [c.row, c.col]) < 1.0)
            })
            .collect();
        assert_eq!(kept.len(), 3, "capped {:?}", capped.centres);
        let lowest_kept = kept.iter().map(|c| c.score).fold(f32::INFINITY, f32::min);
        let dropped = all.centres.iter().filter(|c| !kept.contains(c));
        assert!(dropped.into_iter().all(|c| c.score <= lowest_kept));
    }

    #[test]
    fn assignment_covers_each_region_and_nothing_else() {
        let truths = [[20.3, 18.6], [40.8, 44.2]];
        let (height, width) = (64, 64);
        let (mask, directions) = directions_from_centres(height, width, &truths, 10.0).unwrap();
        let result = vote_on_field(
            HoughConfig::gripper_camera(),
            height,
            width,
            &mask,
            &directions,
        );
        assert_recovered(&result, &truths, 1.0);
        for (pixel, assigned) in result.assignment.iter().enumerate() {
            if !mask[pixel] {
                assert_eq!(*assigned, None, "background pixel {pixel} assigned");
                continue;
            }
            let centre = [(pixel / width) as f32 + 0.5, (pixel % width) as f32 + 0.5];
            let (own, dist) = truths
                .iter()
                .map(|&t| (t, (t[0] - centre[0]).hypot(t[1] - centre[1])))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            // Pixels right next to the true centre may point past the detected pixel.
            if dist >= 2.0 {
                let index = usize::from(assigned.expect("region pixel unassigned"));
                assert!(distance(&result.centres[index], own) <= 1.0);
            }
        }
        for (index, centre) in result.centres.iter().enumerate() {
            let count = result
                .assignment
                .iter()
                .filter(|&&a| a == Some(index as u16))
                .count();
            assert_eq!(centre.n_pixels, count);
            assert_eq!(centre.robustness, 1.0);
        }
    }

    #[test]
    fn centres_are_ordered_by_mean_foreground_probability() {
        let truths = [[20.3, 18.6], [44.2, 45.1]];
        let (height, width) = (64, 64);
        let (mask, directions) = directions_from_centres(height, width, &truths, 10.0).unwrap();
        // The first region is less certain than the second.
        let probability: Vec<f32> = (0..height * width)
            .map(|pixel| match (mask[pixel], pixel / width < 32) {
                (false, _) => 0.0,
                (true, true) => 0.55 + 0.01 * (pixel % 7) as f32,
                (true, false) => 0.9,
            })
            .collect();
        let input = HoughInput {
            height,
            width,
            mask: &mask,
            directions: &directions,
            foreground_probability: Some(&probability),
        };
        let result = vote(HoughConfig::gripper_camera(), &input);
        assert_recovered(&result, &truths, 1.0);
        assert!(distance(&result.centres[0], truths[1]) <= 1.0);
        for (index, centre) in result.centres.iter().enumerate() {
            let assigned: Vec<f32> = (0..height * width)
                .filter(|&p| result.assignment[p] == Some(index as u16))
                .map(|p| probability[p])
                .collect();
            let mean = assigned.iter().sum::<f32>() / assigned.len() as f32;
            assert!((centre.robustness - mean).abs() < 1e-5);
        }
        assert!(result.centres[0].robustness > result.centres[1].robustness);
    }

    /// Peaks and their bin counts straight from the definitions, target pixel by target pixel.
    fn brute_force_peaks(config: &HoughConfig, input: &HoughInput) -> HashSet<(usize, u32)> {
        let (height, width) = (input.height, input.width);
        let n_bins = config.angle_discretization;
        let voters: Vec<usize> = (0..height * width)
            .filter(|&p| input.mask[p])
            .step_by(config.skip_pixels)
            .collect();
        let (counts, support): (Vec<u32>, Vec<f32>) = (0..height * width)
            .map(|target| {
                let mut bins = HashSet::new();
                let mut support = 0.0f32;
                for &voter in &voters {
                    let d_row = (target / width) as f32 - (voter / width) as f32;
                    let d_col = (target % width) as f32 - (voter % width) as f32;
                    let dist = d_row.hypot(d_col);
                    let [dir_row, dir_col] = input.directions[voter];
                    let norm = dir_row.hypot(dir_col);
                    let cos = dir_row / norm * (d_row / dist) + dir_col / norm * (d_col / dist);
                    if dist > 0.0 && dist < config.inlier_distance && cos > config.inlier_threshold
                    {
                        let bin = (n_bins as f32 * (d_row / dist + 1.0) / 2.0) as usize;
                        bins.insert(bin.min(n_bins - 1));
                        support += cos;
                    }
                }
                (bins.len() as u32, support)
            })
            .unzip();
        let r = config.centre_kernel_radius as isize;
        (0..height * width)
            .filter(|&p| counts[p] as f32 / n_bins as f32 > config.percentage_threshold)
            .filter(|&p| {
                let (row, col) = ((p / width) as isize, (p % width) as isize);
                (-r..=r).all(|dr| {
                    (-r..=r).all(|dc| {
                        let (qr, qc) = (row + dr, col + dc);
                        if qr < 0 || qc < 0 || qr >= height as isize || qc >= width as isize {
                            return true;
                        }
                        let q = qr as usize * width + qc as usize;
                        support[q] < support[p] || (support[q] == support[p] && q <= p)
                    })
                })
            })
            .map(|p| (p, counts[p]))
            .collect()
    }

    #[test]
    fn votes_and_peaks_follow_the_definition() {
        let (height, width) = (37, 41);
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let mask: Vec<bool> = (0..height * width).map(|_| rng.random_bool(0.3)).collect();
        let directions: Vec<[f32; 2]> = (0..height * width)
            .map(|_| {
                let angle: f32 = rng.random_range(-3.2..3.2);
                let length: f32 = rng.random_range(0.5..2.0);
                [length * angle.cos(), length * angle.sin()]
            })
            .collect();
        let input = HoughInput {
            height,
            width,
            mask: &mask,
            directions: &directions,
            foreground_probability: None,
        };
        // (bins, skip, inlier cosine, suppression radius, bin-score threshold); a negative
        // cosine makes the voting cone wrap around both ends of the angle-sorted disk.
        for (n_bins, skip, cosine, radius, threshold) in [
            (100, 2, 0.7, 0, 0.0),
            (100, 2, 0.7, 3, 0.05),
            (150, 3, -0.2, 2, 0.02),
        ] {
            let config = HoughConfig {
                angle_discretization: n_bins,
                skip_pixels: skip,
                inlier_threshold: cosine,
                centre_kernel_radius: radius,
                percentage_threshold: threshold,
                max_centres: usize::from(u16::MAX),
                ..HoughConfig::gripper_camera()
            };
            let expected = brute_force_peaks(&config, &input);
            assert!(
                expected.len() > 3,
                "degenerate test case: {}",
                expected.len()
            );
            let voter = HoughVoter::new(config).unwrap();
            let directions = validated_unit_directions(&input).unwrap();
            let foreground: Vec<usize> = (0..height * width).filter(|&p| mask[p]).collect();
            let maps = voter.vote_maps(height, width, &foreground, &directions);
            let found: HashSet<(usize, u32)> = voter
                .peaks(height, width, &maps)
                .into_iter()
                .map(|peak| (peak, maps.bin_counts[peak]))
                .collect();
            assert_eq!(
                found, expected,
                "bins {n_bins}, cosine {cosine}, radius {radius}"
            );
        }
    }

    #[test]
    fn bad_input_is_rejected() {
        let mask = vec![true; 12];
        let directions = vec![[0.0, 1.0]; 12];
        let voter = HoughVoter::new(HoughConfig::default()).unwrap();
        let input = HoughInput {
            height: 3,
            width: 4,
            mask: &mask,
            directions: &directions,
            foreground_probability: None,
        };
        assert!(voter.vote(&input).is_ok());

        let short = HoughInput {
            mask: &mask[..11],
            ..input
        };
        assert!(matches!(
            voter.vote(&short),
            Err(HoughError::BufferLength {
                field: "mask",
                expected: 12,
                actual: 11,
                ..
            })
        ));
        let probability = vec![0.5; 13];
        let long = HoughInput {
            foreground_probability: Some(&probability),
            ..input
        };
        assert!(matches!(
            voter.vote(&long),
            Err(HoughError::BufferLength {
                field: "foreground_probability",
                ..
            })
        ));

        let mut bad_directions = directions.clone();
        bad_directions[6] = [f32::NAN, 1.0];
        let nan = HoughInput {
            directions: &bad_directions,
            ..input
        };
        assert!(matches!(
            voter.vote(&nan),
            Err(HoughError::NonFiniteDirection { row: 1, col: 2, .. })
        ));

        let mut bad_probability = vec![0.5; 12];
        bad_probability[11] = 1.5;
        let out_of_range = HoughInput {
            foreground_probability: Some(&bad_probability),
            ..input
        };
        assert_eq!(
            voter.vote(&out_of_range),
            Err(HoughError::InvalidProbability {
                row: 2,
                col: 3,
                value: 1.5
            })
        );
    }

    #[test]
    fn zero_directions_neither_vote_nor_get_assigned() {
        let truth = [30.3, 25.8];
        let (mut mask, directions) = directions_from_centres(64, 64, &[truth], 10.0).unwrap();
        // A blob of foreground pixels without directions far from the region.
        let mut with_zeros = directions.clone();
        for row in 5..10 {
            for col in 50..60 {
                mask[row * 64 + col] = true;
                with_zeros[row * 64 + col] = [0.0, 0.0];
            }
        }
        let result = vote_on_field(HoughConfig::gripper_camera(), 64, 64, &mask, &with_zeros);
        assert_recovered(&result, &[truth], 1.0);
        assert!((5..10).all(|row| (50..60).all(|col| result.assignment[row * 64 + col].is_none())));
    }

    #[test]
    fn config_deserialises_with_defaults_and_rejects_unknown_keys() {
        let parsed: HoughConfig = serde_json::from_str(r#"{"centre_kernel_radius": 15}"#).unwrap();
        assert_eq!(parsed, HoughConfig::static_camera());
        assert!(serde_json::from_str::<HoughConfig>(r#"{"kernel_radius": 15}"#).is_err());

        for bad in [
            HoughConfig {
                skip_pixels: 0,
                ..HoughConfig::default()
            },
            HoughConfig {
                angle_discretization: 0,
                ..HoughConfig::default()
            },
            HoughConfig {
                inlier_distance: f32::NAN,
                ..HoughConfig::default()
            },
            HoughConfig {
                inlier_threshold: 1.5,
                ..HoughConfig::default()
            },
            HoughConfig {
                max_centres: 70_000,
                ..HoughConfig::default()
            },
        ] {
            assert!(matches!(
                HoughVoter::new(bad),
                Err(HoughError::InvalidConfig { .. })
            ));
        }
    }
}
