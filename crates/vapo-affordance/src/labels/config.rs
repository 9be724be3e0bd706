//! Labelling parameters, with the paper's and the authors' values as defaults.

use super::error::LabelError;
use serde::{Deserialize, Serialize};

/// All knobs of the self-supervised labeller. Frame counts are at the recording rate (30 Hz,
/// as in the authors' play data).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LabelConfig {
    /// The paper's delta-t check that tells grasps from free-space closes.
    pub grasp_check: GraspCheck,
    /// Static frames labelled with an upcoming grasp point, as `[nearest, farthest]` frames
    /// before the close (inclusive). The authors' `back_frames` [5, 50] labels 4..=48 frames
    /// before; the nearest frames are skipped because the arm hides the object.
    pub static_frames_before_grasp: [usize; 2],
    /// The paper's "positions from where a grasp will occur": an upcoming grasp point is
    /// labelled in every static frame since its object was put there (the episode start or
    /// its release), up to the nearest frame of `static_frames_before_grasp`, as long as the
    /// recorded depth shows the surface seen just before the grasp. Off: only within
    /// `static_frames_before_grasp`, as the authors' code.
    pub static_grasp_since_placed: bool,
    /// Drops points the camera cannot see, judged by the recorded depth.
    pub depth_check: DepthCheck,
    /// Static frames right after a release in which the released point is not yet labelled:
    /// the hand is still over the object, as in the frames skipped before a grasp.
    pub static_frames_skipped_after_release: usize,
    /// A release point the static camera sees past (the object was let go above the table
    /// and fell) is moved straight down onto the first surface the recorded depth shows
    /// below it. Off: such a point is dropped in every frame as in free space.
    pub land_dropped_objects: bool,
    /// Frames after a release before the way down is looked at: time for a dropped object to
    /// fall and come to rest (a drop from 0.2 m takes 6 frames at 30 Hz, bounces more).
    pub dropped_object_settle_frames: usize,
    /// A release point stops being labelled once an object is grasped within this distance of
    /// it (metres; the authors' `fixed_pt_del_radius`).
    pub release_point_removal_radius_m: f64,
    /// Label circle radius in static-camera pixels (paper: 10 px at 200x200).
    pub static_radius_px: f32,
    /// Label circle radius in gripper-camera pixels (paper: 25 px at 200x200, so 8 px at the
    /// recorded 64x64).
    pub gripper_radius_px: f32,
    /// Fraction of episodes held out for validation (at least one episode).
    pub validation_fraction: f64,
    /// Seed of the choice of validation episodes.
    pub split_seed: u64,
}

impl Default for LabelConfig {
    fn default() -> Self {
        LabelConfig {
            grasp_check: GraspCheck::default(),
            depth_check: DepthCheck::default(),
            static_frames_before_grasp: [5, 50],
            static_grasp_since_placed: true,
            static_frames_skipped_after_release: 5,
            land_dropped_objects: true,
            dropped_object_settle_frames: 15,
            release_point_removal_radius_m: 0.09,
            static_radius_px: 10.0,
            gripper_radius_px: 8.0,
            validation_fraction: 0.25,
            split_seed: 0,
        }
    }
}

/// A close counts as a grasp only if, after `settle_frames` for the fingers to travel, the
/// gripper stays commanded closed for `hold_frames` (the paper's delta-t) with its width
/// strictly between `closed_width_m` (fingers met: nothing in between) and `open_width_m`
/// (fingers never closed).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraspCheck {
    /// Off: every close is a grasp, as in the authors' code.
    pub enabled: bool,
    pub settle_frames: usize,
    pub hold_frames: usize,
    pub closed_width_m: f64,
    pub open_width_m: f64,
}

impl Default for GraspCheck {
    /// The fingers close at 0.1 m/s each (the real hand and the simulator), so an empty
    /// gripper meets at width 0 about 12 frames after the close, inside the window of frames
    /// 5 to 19; the Panda opens to 0.08 m.
    fn default() -> Self {
        GraspCheck {
            enabled: true,
            settle_frames: 5,
            hold_frames: 15,
            closed_width_m: 0.004,
            open_width_m: 0.078,
        }
    }
}

/// A point is labelled only where the camera sees something at its depth: the recorded
/// depth at its pixel must lie within `tolerance_m` of the point's own camera depth. Nearer
/// means something hides it (the arm over the object); farther means nothing is there (a
/// point in mid-air, such as an object let go above the table, which falls elsewhere). The
/// tolerance allows for the object's own surface around a grasp point inside the object.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DepthCheck {
    pub enabled: bool,
    pub tolerance_m: f64,
    /// Static camera: a release point ends for good once the depth at its pixel recedes
    /// this far behind the depth first seen there (the object was taken or pushed away), and
    /// an upcoming grasp point's labels, going back in time, end where the depth recedes this
    /// far behind the surface seen just before the grasp (the object was not there yet).
    pub release_surface_recede_m: f64,
}

impl Default for DepthCheck {
    fn default() -> Self {
        DepthCheck {
            enabled: true,
            tolerance_m: 0.04,
            release_surface_recede_m: 0.01,
        }
    }
}

/// What the recorded depth says about a projected point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Visibility {
    Visible,
    /// Something nearer is in front of it.
    Occluded,
    /// The camera sees past it: nothing is there.
    InFreeSpace,
}

impl DepthCheck {
    /// Whether a recorded depth lies `release_surface_recede_m` behind a reference surface.
    pub fn receded(&self, recorded: f32, reference: f32) -> bool {
        recorded as f64 > reference as f64 + self.release_surface_recede_m
    }

    /// Judges a point at camera depth `point_depth` against the `recorded_depth` at its pixel;
    /// a recorded 0 (no return, or data imported without depth) says nothing.
    pub fn judge(&self, recorded_depth: f32, point_depth: f64) -> Visibility {
        let recorded = recorded_depth as f64;
        if !self.enabled || recorded <= 0.0 {
            Visibility::Visible
        } else if recorded < point_depth - self.tolerance_m {
            Visibility::Occluded
        } else if recorded > point_depth + self.tolerance_m {
            Visibility::InFreeSpace
        } else {
            Visibility::Visible
        }
    }
}

impl LabelConfig {
    /// Rejects values that would silently produce empty or meaningless labels.
    pub fn validate(&self) -> Result<(), LabelError> {
        let invalid = |field: &str, reason: String| {
            Err(LabelError::InvalidConfig {
                field: field.to_string(),
                reason,
            })
        };
        let [nearest, farthest] = self.static_frames_before_grasp;
        if nearest > farthest {
            return invalid(
                "static_frames_before_grasp",
                format!("nearest {nearest} is after farthest {farthest}"),
            );
        }
        let radius = self.release_point_removal_radius_m;
        if !(radius.is_finite() && radius >= 0.0) {
            return invalid(
                "release_point_removal_radius_m",
                format!("must be finite and >= 0, got {radius}"),
            );
        }
        for (field, r) in [
            ("static_radius_px", self.static_radius_px),
            ("gripper_radius_px", self.gripper_radius_px),
        ] {
            if !(r.is_finite() && r > 0.0) {
                return invalid(field, format!("must be finite and > 0, got {r}"));
            }
        }
        for (field, value) in [
            ("depth_check.tolerance_m", self.depth_check.tolerance_m),
            (
                "depth_check.release_surface_recede_m",
                self.depth_check.release_surface_recede_m,
            ),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return invalid(field, format!("must be finite and >= 0, got {value}"));
            }
        }
        let fraction = self.validation_fraction;
        if !(fraction > 0.0 && fraction < 1.0) {
            return invalid(
                "validation_fraction",
                format!("must be in (0, 1), got {fraction}"),
            );
        }
        let check = &self.grasp_check;
        if check.hold_frames == 0 {
            return invalid("grasp_check.hold_frames", "must be >= 1".into());
        }
        let (closed, open) = (check.closed_width_m, check.open_width_m);
        if !(closed.is_finite() && open.is_finite() && 0.0 <= closed && closed < open) {
            return invalid(
                "grasp_check.closed_width_m/open_width_m",
                format!("need 0 <= closed < open, both finite; got {closed} and {open}"),
            );
        }
        Ok(())
    }
}
