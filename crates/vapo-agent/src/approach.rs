//! The model-based half of VAPO: from the static camera's affordance centres to a target
//! point, and the scripted motion that brings the open gripper, top-down, above it.
//!
//! The motion is the authors': straight up to a travel height, across at that height, then
//! down to a hover point above the target; the orientation stays the one the episode started
//! with. Each leg repeats one absolute-pose command until the TCP is within a tolerance,
//! stops making progress, or a step cap is spent, so a target the arm cannot reach ends in a
//! counted failure instead of an endless loop.

use nalgebra::{Point3, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};
use vapo_affordance::inference::DetectedCentre;
use vapo_sim::control::Action;
use vapo_sim::env::{Env, EnvError, Obs};
use vapo_sim::math::{Iso, Translation3, UnitQuaternion};
use vapo_sim::tidy::BinConfig;

/// Settings of the scripted approach (metres and control steps).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ApproachConfig {
    /// The TCP crosses over the table at least this high above the table top...
    pub travel_height: f64,
    /// ...and at least this far above the target.
    pub travel_clearance: f64,
    /// The hand-over point lies this far above the target (the authors' 5 cm).
    pub hover_height: f64,
    /// A leg ends when the TCP is this close to its waypoint.
    pub tolerance: f64,
    /// A leg also ends when one step moves the TCP less than this.
    pub min_progress: f64,
    /// And at the latest after this many control steps.
    pub max_steps_per_leg: usize,
    /// The approach fails when the TCP ends farther than this from the hover point.
    pub max_final_error: f64,
}

impl Default for ApproachConfig {
    fn default() -> Self {
        Self {
            travel_height: 0.2,
            travel_clearance: 0.09,
            hover_height: 0.05,
            tolerance: 0.01,
            min_progress: 0.001,
            max_steps_per_leg: 40,
            max_final_error: 0.02,
        }
    }
}

/// The most control steps of one approach leg (bounded so that the approach's step count
/// cannot overflow).
pub const MAX_STEPS_PER_LEG: usize = 100_000;

impl ApproachConfig {
    pub fn validate(&self) -> Result<(), String> {
        use vapo_io::range::{above, closed, count};
        // Lengths in metres: within the robot's reach, so a unit mistake is caught here and
        // not as a failed approach.
        for (field, value) in [
            ("approach.travel_height", self.travel_height),
            ("approach.travel_clearance", self.travel_clearance),
            ("approach.tolerance", self.tolerance),
            ("approach.min_progress", self.min_progress),
            ("approach.max_final_error", self.max_final_error),
        ] {
            above(field, value, 0.0, 1.0)?;
        }
        closed("approach.hover_height", self.hover_height, 0.0, 1.0)?;
        count(
            "approach.max_steps_per_leg",
            self.max_steps_per_leg,
            1,
            MAX_STEPS_PER_LEG,
        )?;
        if self.max_final_error < self.tolerance {
            return Err(format!(
                "approach.max_final_error ({}) must be at least approach.tolerance ({})",
                self.max_final_error, self.tolerance
            ));
        }
        Ok(())
    }

    /// The most control steps an approach can take (three legs).
    pub fn max_steps(&self) -> usize {
        3 * self.max_steps_per_leg
    }
}

/// How a target is picked among the detected centres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TargetChoice {
    /// Uniformly at random (training: every afforded region gets tried).
    Random,
    /// The centre the model is surest of (highest robustness).
    MostRobust,
    /// The tidy-up protocol: the surest centre not over the bin (what lies in it is put away;
    /// the bin's place is part of the known layout, as a real cell's would be).
    MostRobustOutside(BinConfig),
    /// Evaluation of a named target object only: the centre nearest to this point, which the
    /// caller reads from ground truth.
    NearestTo(Point3<f64>),
}

/// A detected centre that has a world point, chosen as `choice` says; None when no centre
/// could be lifted to 3D.
pub fn choose_target(
    centres: &[DetectedCentre],
    choice: TargetChoice,
    rng: &mut impl Rng,
) -> Option<Point3<f64>> {
    let points: Vec<(Point3<f64>, f32)> = centres
        .iter()
        .filter_map(|c| c.world.map(|p| (p, c.robustness)))
        .collect();
    if points.is_empty() {
        return None;
    }
    match choice {
        TargetChoice::Random => Some(points[rng.random_range(0..points.len())].0),
        TargetChoice::MostRobust => most_robust(points.iter().copied()),
        TargetChoice::MostRobustOutside(bin) => {
            most_robust(points.iter().copied().filter(|(p, _)| !bin.covers(p)))
        }
        TargetChoice::NearestTo(reference) => points
            .iter()
            .map(|&(p, _)| (p, (p - reference).norm()))
            .fold(None::<(Point3<f64>, f64)>, |best, (p, d)| match best {
                Some((_, best_d)) if best_d <= d => best,
                _ => Some((p, d)),
            })
            .map(|(p, _)| p),
    }
}

/// The point of highest robustness of (point, robustness) pairs; ties go to the earlier
/// centre, which the detector sorts by robustness then score.
pub(crate) fn most_robust(
    points: impl IntoIterator<Item = (Point3<f64>, f32)>,
) -> Option<Point3<f64>> {
    points
        .into_iter()
        .fold(None::<(Point3<f64>, f32)>, |best, (p, r)| match best {
            Some((_, best_r)) if best_r >= r => best,
            _ => Some((p, r)),
        })
        .map(|(p, _)| p)
}

/// Why an approach ended without reaching its hover point.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum ApproachFailure {
    /// The static affordance model found no centre with a surface under it.
    NoCentre,
    /// The arm stopped this far (metres) from the hover point.
    Unreachable { error: f64 },
    /// The episode ended during the approach (the env's own step limit).
    EpisodeEnded,
}

impl std::fmt::Display for ApproachFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NoCentre => write!(f, "no affordance centre with a depth under it"),
            Self::Unreachable { error } => {
                write!(
                    f,
                    "the arm stopped {:.1} cm from the hover point",
                    error * 100.0
                )
            }
            Self::EpisodeEnded => write!(f, "the episode ended during the approach"),
        }
    }
}

/// The outcome of a finished approach.
#[derive(Clone, Debug, PartialEq)]
pub struct Approached {
    /// The observation at the hover point, where the local policy takes over.
    pub obs: Obs,
    /// Control steps the approach took.
    pub steps: usize,
}

/// The three waypoints of the approach from `start` to `target` (up, across, down).
pub fn waypoints(
    start: &Point3<f64>,
    target: &Point3<f64>,
    config: &ApproachConfig,
) -> [Point3<f64>; 3] {
    let travel_z = (target.z + config.travel_clearance)
        .max(config.travel_height)
        .max(start.z);
    [
        Point3::new(start.x, start.y, travel_z),
        Point3::new(target.x, target.y, travel_z),
        target + Vector3::new(0.0, 0.0, config.hover_height),
    ]
}

/// Where a scripted motion ended.
#[derive(Clone, Debug, PartialEq)]
pub struct Moved {
    /// The last observation.
    pub obs: Obs,
    /// Control steps taken.
    pub steps: usize,
    /// The episode ended on the way (the env's step limit, or a lift the gripper set off).
    pub episode_ended: bool,
}

/// Drives the TCP through `waypoints` in turn, keeping `orientation` and holding the gripper
/// closed or open; each leg repeats its absolute-pose command until the TCP is within
/// `config.tolerance`, stops making progress, or `config.max_steps_per_leg` steps are spent.
pub fn move_through(
    env: &mut Env,
    obs: Obs,
    waypoints: &[Point3<f64>],
    orientation: UnitQuaternion<f64>,
    close_gripper: bool,
    config: &ApproachConfig,
) -> Result<Moved, EnvError> {
    let mut obs = obs;
    let mut steps = 0;
    for waypoint in waypoints {
        let command = Action::Absolute {
            tcp: Iso::from_parts(Translation3::from(waypoint.coords), orientation),
            close_gripper,
        };
        let mut position = tcp_position(&obs);
        for _ in 0..config.max_steps_per_leg {
            if (position - waypoint).norm() < config.tolerance {
                break;
            }
            let step = env.step_scripted(&command)?;
            steps += 1;
            let next = tcp_position(&step.obs);
            obs = step.obs;
            if step.terminated || step.truncated {
                return Ok(Moved {
                    obs,
                    steps,
                    episode_ended: true,
                });
            }
            let progress = (next - position).norm();
            position = next;
            if progress < config.min_progress {
                break;
            }
        }
    }
    Ok(Moved {
        obs,
        steps,
        episode_ended: false,
    })
}

/// Drives the TCP from where it is to `hover_height` above `target` with the gripper open,
/// keeping `orientation`. `obs` is the current observation.
pub fn approach(
    env: &mut Env,
    obs: Obs,
    target: &Point3<f64>,
    orientation: UnitQuaternion<f64>,
    config: &ApproachConfig,
) -> Result<Result<Approached, ApproachFailure>, EnvError> {
    let start = Point3::from(obs.robot.tcp_pose().translation.vector);
    let legs = waypoints(&start, target, config);
    let Moved {
        obs,
        steps,
        episode_ended,
    } = move_through(env, obs, &legs, orientation, false, config)?;
    if episode_ended {
        return Ok(Err(ApproachFailure::EpisodeEnded));
    }
    let hover = target + Vector3::new(0.0, 0.0, config.hover_height);
    let error = (tcp_position(&obs) - hover).norm();
    if error > config.max_final_error {
        return Ok(Err(ApproachFailure::Unreachable { error }));
    }
    Ok(Ok(Approached { obs, steps }))
}

fn tcp_position(obs: &Obs) -> Point3<f64> {
    let p = obs.robot.tcp_pos;
    Point3::new(p[0], p[1], p[2])
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use vapo_sim::env::EnvConfig;

    fn centre(world: Option<[f64; 3]>, robustness: f32) -> DetectedCentre {
        DetectedCentre {
            pixel: [0.0, 0.0],
            score: 0.5,
            robustness,
            n_pixels: 10,
            world: world.map(|[x, y, z]| Point3::new(x, y, z)),
        }
    }

    #[test]
    fn centres_without_a_world_point_are_never_chosen() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let centres = [centre(None, 0.9), centre(Some([0.5, 0.0, 0.02]), 0.4)];
        for choice in [
            TargetChoice::Random,
            TargetChoice::MostRobust,
            TargetChoice::NearestTo(Point3::origin()),
        ] {
            assert_eq!(
                choose_target(&centres, choice, &mut rng),
                Some(Point3::new(0.5, 0.0, 0.02))
            );
        }
        assert_eq!(
            choose_target(&[centre(None, 0.9)], TargetChoice::Random, &mut rng),
            None
        );
    }

    #[test]
    fn the_most_robust_and_the_nearest_centre_are_chosen_as_asked() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let centres = [
            centre(Some([0.4, 0.1, 0.0]), 0.6),
            centre(Some([0.5, -0.1, 0.0]), 0.8),
            centre(Some([0.6, 0.2, 0.0]), 0.7),
        ];
        assert_eq!(
            choose_target(&centres, TargetChoice::MostRobust, &mut rng),
            Some(Point3::new(0.5, -0.1, 0.0))
        );
        assert_eq!(
            choose_target(
                &centres,
                TargetChoice::NearestTo(Point3::new(0.61, 0.19, 0.0)),
                &mut rng
            ),
            Some(Point3::new(0.6, 0.2, 0.0))
        );
        // Over the bin, the surest centre is skipped.
        let bin = BinConfig {
            pose: [0.5, -0.1, 0.0],
            ..BinConfig::default()
        };
        assert_eq!(
            choose_target(&centres, TargetChoice::MostRobustOutside(bin), &mut rng),
            Some(Point3::new(0.6, 0.2, 0.0))
        );
    }

    #[test]
    fn random_choice_visits_every_centre_and_follows_the_seed() {
        let centres: Vec<_> = (0..3)
            .map(|i| centre(Some([0.4 + 0.1 * i as f64, 0.0, 0.0]), 0.5))
            .collect();
        let draw = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            (0..30)
                .map(|_| choose_target(&centres, TargetChoice::Random, &mut rng).unwrap())
                .collect::<Vec<_>>()
        };
        let drawn = draw(3);
        assert_eq!(drawn, draw(3));
        for c in &centres {
            assert!(drawn.contains(&c.world.unwrap()));
        }
    }

    #[test]
    fn waypoints_rise_cross_and_descend_to_the_hover_point() {
        let config = ApproachConfig::default();
        let start = Point3::new(0.3, 0.0, 0.25);
        let target = Point3::new(0.5, 0.1, 0.03);
        let [up, across, down] = waypoints(&start, &target, &config);
        assert_eq!(up, Point3::new(0.3, 0.0, 0.25));
        assert_eq!(across, Point3::new(0.5, 0.1, 0.25));
        assert!((down - Point3::new(0.5, 0.1, 0.08)).norm() < 1e-12);
        // A tall target raises the travel height above it.
        let tall = Point3::new(0.5, 0.1, 0.2);
        assert!((waypoints(&start, &tall, &config)[1].z - 0.29).abs() < 1e-12);
    }

    #[test]
    fn the_approach_reaches_a_point_on_the_table_and_fails_on_one_out_of_reach() {
        let mut env = Env::new(EnvConfig {
            max_steps: 1000,
            ..EnvConfig::default()
        })
        .unwrap();
        let config = ApproachConfig::default();
        let obs = env.reset(0).unwrap();
        let orientation = obs.robot.tcp_pose().rotation;
        let target = Point3::new(0.5, 0.1, 0.02);
        let reached = approach(&mut env, obs, &target, orientation, &config)
            .unwrap()
            .expect("a point on the table in front of the robot is reachable");
        let p = reached.obs.robot.tcp_pos;
        let hover = target + Vector3::new(0.0, 0.0, config.hover_height);
        assert!((Point3::new(p[0], p[1], p[2]) - hover).norm() <= config.max_final_error);
        assert!(reached.steps <= config.max_steps());
        assert!(!reached.obs.robot.gripper_closed);

        let obs = env.reset(0).unwrap();
        let far = Point3::new(2.0, 0.0, 0.02);
        let failure = approach(&mut env, obs, &far, orientation, &config)
            .unwrap()
            .unwrap_err();
        assert!(
            matches!(failure, ApproachFailure::Unreachable { .. }),
            "{failure}"
        );
        assert!(env.steps() <= config.max_steps());
    }
}
