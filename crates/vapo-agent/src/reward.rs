//! The local policy's reward and the target it is measured against.
//!
//! r = lambda1 R_succ + lambda2 R_aff + lambda3 R_out (the paper's equation): R_succ on the
//! simulator's success test, R_aff rising from 0 at the neighbourhood's edge to 1 at the
//! detected affordance centre, R_out when the TCP leaves the neighbourhood (which also ends
//! the episode). The config holds each sparse term as the one number it pays (lambda1 R_succ,
//! lambda3 R_out) and R_aff's weight. local-SAC keeps R_succ and R_out.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use vapo_affordance::inference::DetectedCentre;

use crate::approach::most_robust;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// lambda1 R_succ, paid on success (the paper's 1 x 200).
    pub success: f64,
    /// lambda3 R_out, paid when the TCP leaves the neighbourhood (the paper's 1 x -1; the
    /// authors' code pays nothing there).
    pub outside: f64,
    /// lambda2, the weight of R_aff.
    pub lambda_affordance: f64,
    /// Pays R_aff as the change of its potential, gamma Phi(s') - Phi(s) with Phi = R_aff,
    /// gamma the learner's discount and Phi = 0 after a terminal step (Ng, Harada and Russell,
    /// 1999): nearing the centre pays, staying near it does not, and the optimal policy is that
    /// of R_succ and R_out alone. Not the paper's (false): an option.
    pub potential: bool,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            success: 200.0,
            outside: -1.0,
            lambda_affordance: 1.0,
            potential: false,
        }
    }
}

/// What R_aff is measured from on one step (VAPO only): the TCP's distance from the target
/// before the step and after it (to the target as each observation refined it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shaping {
    pub before: f64,
    pub after: f64,
    pub radius: f64,
    /// The episode ended on this step (success, a failed lift, leaving); not a time-out.
    pub terminal: bool,
    /// The learner's discount, which a potential-based R_aff needs.
    pub gamma: f64,
}

impl RewardConfig {
    pub fn validate(&self) -> Result<(), String> {
        for (field, value) in [
            ("success", self.success),
            ("outside", self.outside),
            ("lambda_affordance", self.lambda_affordance),
        ] {
            if !value.is_finite() {
                return Err(format!("reward.{field} must be finite, got {value}"));
            }
        }
        Ok(())
    }

    /// R_aff at distance `distance` from the centre in a neighbourhood of `radius`: 1 - d / r,
    /// the paper's normalised distance.
    pub fn affordance(&self, distance: f64, radius: f64) -> f64 {
        1.0 - (distance / radius).clamp(0.0, 1.0)
    }

    /// The step reward. `shaping` is None for local-SAC, whose reward is the paper's without
    /// R_aff: R_succ and R_out.
    pub fn step(&self, success: bool, left: bool, shaping: Option<Shaping>) -> f64 {
        let succ = if success { self.success } else { 0.0 };
        let out = if left { self.outside } else { 0.0 };
        let sparse = succ + out;
        let Some(shaping) = shaping else {
            return sparse;
        };
        let after = self.affordance(shaping.after, shaping.radius);
        let affordance = if self.potential {
            let next = if shaping.terminal { 0.0 } else { after };
            shaping.gamma * next - self.affordance(shaping.before, shaping.radius)
        } else {
            after
        };
        sparse + self.lambda_affordance * affordance
    }
}

/// The gripper camera's refinement of the target: the most robust detected centre within
/// `max_shift` of the current target replaces it; otherwise the target stays.
pub fn refine_target(
    target: Point3<f64>,
    detections: &[DetectedCentre],
    max_shift: f64,
) -> Point3<f64> {
    let near = detections
        .iter()
        .filter_map(|c| c.world.map(|p| (p, c.robustness)))
        .filter(|(p, _)| (p - target).norm() <= max_shift);
    most_robust(near).unwrap_or(target)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn centre(world: [f64; 3], robustness: f32) -> DetectedCentre {
        DetectedCentre {
            pixel: [0.0, 0.0],
            score: 0.5,
            robustness,
            n_pixels: 10,
            world: Some(Point3::new(world[0], world[1], world[2])),
        }
    }

    #[test]
    fn the_affordance_reward_rises_from_the_edge_to_the_centre() {
        let config = RewardConfig::default();
        assert_eq!(config.affordance(0.1, 0.1), 0.0);
        assert_eq!(config.affordance(0.2, 0.1), 0.0);
        assert_eq!(config.affordance(0.0, 0.1), 1.0);
        assert!((config.affordance(0.05, 0.1) - 0.5).abs() < 1e-12);
    }

    fn shaping(before: f64, after: f64, terminal: bool) -> Option<Shaping> {
        Some(Shaping {
            before,
            after,
            radius: 0.1,
            terminal,
            gamma: 0.99,
        })
    }

    #[test]
    fn vapo_pays_success_shaping_and_leaving_while_local_sac_pays_success_and_leaving() {
        let config = RewardConfig::default();
        assert!((config.step(false, false, shaping(0.08, 0.05, false)) - 0.5).abs() < 1e-12);
        assert!((config.step(true, false, shaping(0.01, 0.0, true)) - 201.0).abs() < 1e-12);
        assert!((config.step(false, true, shaping(0.09, 0.12, true)) + 1.0).abs() < 1e-12);
        assert_eq!(config.step(false, true, None), -1.0);
        assert_eq!(config.step(false, false, None), 0.0);
        assert_eq!(config.step(true, false, None), 200.0);
    }

    #[test]
    fn a_potential_based_affordance_reward_pays_for_nearing_the_centre_not_for_staying() {
        let config = RewardConfig {
            potential: true,
            ..RewardConfig::default()
        };
        let step =
            |before, after, terminal| config.step(false, false, shaping(before, after, terminal));
        // 5 cm to 2 cm: 0.99 * 0.8 - 0.5.
        assert!((step(0.05, 0.02, false) - 0.292).abs() < 1e-12);
        // Hovering at 1 cm pays less than nothing, where the level reward pays 0.9 a step.
        assert!((step(0.01, 0.01, false) + 0.009).abs() < 1e-12);
        // Ending the episode gives the potential back.
        assert!((step(0.01, 0.0, true) + 0.9).abs() < 1e-12);
        // A whole episode's shaping is bounded by the potential at the hand-over, however
        // long it hovers.
        let mut total = step(0.1, 0.01, false);
        for _ in 0..98 {
            total += step(0.01, 0.01, false);
        }
        total += step(0.01, 0.01, true);
        assert!(total < 0.0 && total > -1.0, "{total}");
    }

    #[test]
    fn a_detection_near_the_target_replaces_it_and_the_most_robust_wins() {
        let target = Point3::new(0.5, 0.0, 0.02);
        let detections = [
            centre([0.52, 0.0, 0.02], 0.6),
            centre([0.49, 0.01, 0.02], 0.9),
            centre([0.7, 0.0, 0.02], 1.0),
        ];
        assert_eq!(
            refine_target(target, &detections, 0.05),
            Point3::new(0.49, 0.01, 0.02)
        );
        assert_eq!(refine_target(target, &detections[2..], 0.05), target);
        assert_eq!(refine_target(target, &[], 0.05), target);
    }
}
