//! Franka Panda forward and inverse kinematics.
//!
//! The arm is described by Franka's published modified (Craig) Denavit-Hartenberg parameters:
//! `link(i-1)_T_link(i) = Rx(alpha_i) * Tx(a_i) * Rz(q_i) * Tz(d_i)`. The link frames are the
//! `panda_link1..7` frames of franka_description, link 8 is the flange, the hand is mounted on the
//! flange turned by -pi/4 about z, and the TCP is Franka's default end-effector frame: the centre
//! between the fingertips, 0.1034 m along the hand's z axis. The robot base is the world origin.
//!
//! Inverse kinematics is damped least squares on the full TCP pose with error-adaptive damping,
//! joint limits enforced by clamping (a joint that would leave its range is locked at the limit and
//! the step is re-solved for the others), a rest posture pulled in through the null space, and
//! optional random restarts for cold solves.

use crate::math::{Iso, Translation3, UnitQuaternion, Vector3};
use nalgebra::{Matrix6, SMatrix, SVector, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
use std::sync::LazyLock;

/// Number of arm joints.
pub const DOF: usize = 7;

/// Modified DH `a_i` (m): offset along the previous frame's x axis, joints 1..7.
pub const DH_A: [f64; DOF] = [0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088];
/// Modified DH `d_i` (m): offset along the joint's own z axis, joints 1..7.
pub const DH_D: [f64; DOF] = [0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0];
/// Modified DH `alpha_i` (rad): twist about the previous frame's x axis, joints 1..7.
pub const DH_ALPHA: [f64; DOF] = [
    0.0, -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2,
];
/// Flange (link 8) offset along link 7's z axis (m).
pub const FLANGE_D: f64 = 0.107;

/// Lower joint position limits (rad).
pub const Q_MIN: [f64; DOF] = [
    -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
];
/// Upper joint position limits (rad).
pub const Q_MAX: [f64; DOF] = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];
/// Joint velocity limits (rad/s).
pub const DQ_MAX: [f64; DOF] = [2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100];

/// Rotation of the hand about the flange's z axis (rad), as the Franka hand is mounted.
pub const HAND_YAW: f64 = -FRAC_PI_4;
/// Distance from the flange (and hand frame origin) to the TCP along z (m).
pub const TCP_OFFSET: f64 = 0.1034;

/// The top-down home posture. Its TCP is at (0.3069, 0, 0.4867) and points straight down with
/// yaw 0 in the `Rz(yaw) * Rx(pi)` convention (see [`top_down_rotation`]): joint 7 = pi/4 cancels
/// the hand's -pi/4 mount, so the TCP x axis is world +x and the fingers open along world y.
pub const HOME_Q: [f64; DOF] = [
    0.0,
    -FRAC_PI_4,
    0.0,
    -3.0 * FRAC_PI_4,
    0.0,
    FRAC_PI_2,
    FRAC_PI_4,
];

/// `link(i-1)_T_joint(i)`: the part of each DH transform that does not depend on q, `Rx * Tx`.
static JOINT_MOUNTS: LazyLock<[Iso; DOF]> = LazyLock::new(|| {
    std::array::from_fn(|i| {
        Iso::from_parts(
            Translation3::new(DH_A[i], 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), DH_ALPHA[i]),
        )
    })
});

/// `flange_T_hand`: the hand's mounting rotation.
pub fn flange_t_hand() -> Iso {
    Iso::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), HAND_YAW),
    )
}

/// `hand_T_tcp`: the fingertip centre, straight out along the hand's z axis.
pub fn hand_t_tcp() -> Iso {
    Iso::translation(0.0, 0.0, TCP_OFFSET)
}

/// `flange_T_tcp`.
pub fn flange_t_tcp() -> Iso {
    flange_t_hand() * hand_t_tcp()
}

/// The top-down TCP rotation at a yaw: `Rz(yaw) * Rx(pi)` (TCP z points down, fingers along the
/// TCP y axis, which is world -y rotated by yaw).
pub fn top_down_rotation(yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI)
}

/// Whether every joint lies within its position limits.
pub fn within_limits(q: &[f64; DOF]) -> bool {
    (0..DOF).all(|i| q[i] >= Q_MIN[i] && q[i] <= Q_MAX[i])
}

/// The nearest configuration within the position limits.
pub fn clamp_to_limits(q: &[f64; DOF]) -> [f64; DOF] {
    std::array::from_fn(|i| q[i].clamp(Q_MIN[i], Q_MAX[i]))
}

/// All frames of the arm at one configuration, in the base (= world) frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Kinematics {
    /// `base_T_link(i+1)` for links 1..7; each link's z axis is its joint axis.
    pub links: [Iso; DOF],
    /// `base_T_flange` (link 8).
    pub flange: Iso,
    /// `base_T_hand`.
    pub hand: Iso,
    /// `base_T_tcp`.
    pub tcp: Iso,
}

/// Forward kinematics: every link frame, the flange, the hand and the TCP.
pub fn forward(q: &[f64; DOF]) -> Kinematics {
    let mut parent = Iso::identity();
    let links = std::array::from_fn(|i| {
        let joint = Iso::from_parts(
            Translation3::new(0.0, 0.0, DH_D[i]),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[i]),
        );
        parent = parent * JOINT_MOUNTS[i] * joint;
        parent
    });
    let flange = parent * Iso::translation(0.0, 0.0, FLANGE_D);
    let hand = flange * flange_t_hand();
    let tcp = hand * hand_t_tcp();
    Kinematics {
        links,
        flange,
        hand,
        tcp,
    }
}

/// A 6x7 geometric Jacobian: rows are linear then angular velocity, in the base frame.
pub type Jacobian = SMatrix<f64, 6, DOF>;

impl Kinematics {
    /// Geometric Jacobian of the TCP: `[v; w] = J * dq`, with `v` the TCP origin's velocity.
    pub fn tcp_jacobian(&self) -> Jacobian {
        let p_tcp = self.tcp.translation.vector;
        let mut jacobian = Jacobian::zeros();
        for (i, link) in self.links.iter().enumerate() {
            let axis = link.rotation * Vector3::z();
            let linear = axis.cross(&(p_tcp - link.translation.vector));
            jacobian.fixed_view_mut::<3, 1>(0, i).copy_from(&linear);
            jacobian.fixed_view_mut::<3, 1>(3, i).copy_from(&axis);
        }
        jacobian
    }
}

/// Geometric Jacobian of the TCP at `q` (see [`Kinematics::tcp_jacobian`]).
pub fn tcp_jacobian(q: &[f64; DOF]) -> Jacobian {
    forward(q).tcp_jacobian()
}

/// Settings of the IK solver. The defaults suit warm-started tracking (no restarts, so the answer
/// stays on the seed's branch); give cold solves far from the seed a few restarts.
#[derive(Clone, Debug, PartialEq)]
pub struct IkConfig {
    /// Iterations per attempt (the first attempt from the seed, then each restart).
    pub max_iterations: usize,
    /// Converged when the TCP position error is below this (m) ...
    pub position_tolerance: f64,
    /// ... and the orientation error angle below this (rad).
    pub orientation_tolerance: f64,
    /// Base damping `lambda` of the least-squares step (keeps steps bounded near singularities).
    pub damping: f64,
    /// Weight `w` of the error-adaptive damping: the step uses `lambda^2 + w |e|^2`, so far
    /// targets take short, safe steps and near ones almost Gauss-Newton steps.
    pub error_damping: f64,
    /// Fraction of the way to the rest posture moved per iteration, projected into the null space.
    pub null_space_gain: f64,
    /// Largest rest-posture pull per iteration (rad, Euclidean norm over the joints). Its
    /// second-order leak into the TCP pose grows with its square, so it stays small.
    pub max_null_space_step: f64,
    /// Secondary-task target: the posture the redundant degree of freedom is pulled towards.
    pub rest: [f64; DOF],
    /// Attempts from random configurations after the seeded attempt fails. Keep 0 where the
    /// answer must stay near the seed (a restart may land in a different arm configuration).
    pub restarts: usize,
    /// Seed of the restart configurations (the same call always gives the same answer).
    pub restart_seed: u64,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            position_tolerance: 5e-4,
            orientation_tolerance: 5e-4,
            damping: 0.02,
            error_damping: 0.1,
            null_space_gain: 0.1,
            max_null_space_step: 0.02,
            rest: HOME_Q,
            restarts: 0,
            restart_seed: 0,
        }
    }
}

/// A converged IK answer.
#[derive(Clone, Debug, PartialEq)]
pub struct IkSolution {
    /// Joint angles, within the limits.
    pub q: [f64; DOF],
    /// Remaining TCP position error (m).
    pub position_error: f64,
    /// Remaining TCP orientation error angle (rad).
    pub orientation_error: f64,
    /// Least-squares steps taken, over all attempts (0 if the seed was already on target).
    pub iterations: usize,
}

/// Why IK gave no solution.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum IkError {
    #[error("IK target pose is not finite: {0:?}")]
    NonFiniteTarget(Iso),
    #[error("IK seed configuration is not finite: {0:?}")]
    NonFiniteSeed([f64; DOF]),
    #[error(
        "IK target unreachable within tolerance: best position error {position_error:.4} m, \
         orientation error {orientation_error:.4} rad"
    )]
    Unreachable {
        position_error: f64,
        orientation_error: f64,
        /// The closest configuration found (within the limits).
        best: [f64; DOF],
    },
}

/// An attempt stops early when its error has not shrunk by 1% for this many iterations.
const STALL_ITERATIONS: usize = 8;

/// The outcome of one descent: the best configuration it visited and the steps it took.
struct Attempt {
    q: [f64; DOF],
    position_error: f64,
    orientation_error: f64,
    iterations: usize,
}

impl Attempt {
    /// Errors in units of their tolerances; below 1 in both means converged.
    fn score(&self, config: &IkConfig) -> f64 {
        (self.position_error / config.position_tolerance)
            .max(self.orientation_error / config.orientation_tolerance)
    }
}

/// Inverse kinematics for a TCP pose (`base_T_tcp`), starting from `seed`.
///
/// The seed is clamped into the joint limits first and every iterate stays within them. Fails with
/// [`IkError::Unreachable`] (carrying the closest configuration found) if no attempt reaches the
/// tolerances: the target is out of reach, or, for a local method, out of reach from the seed's
/// branch (e.g. a seed with the elbow stretched against joint 4's limit tends to stay stretched);
/// [`IkConfig::restarts`] covers the latter for cold solves.
pub fn inverse(target: &Iso, seed: &[f64; DOF], config: &IkConfig) -> Result<IkSolution, IkError> {
    let t = target.translation.vector;
    let r = target.rotation.coords;
    if !(t.iter().chain(r.iter()).all(|v| v.is_finite())) {
        return Err(IkError::NonFiniteTarget(*target));
    }
    if !seed.iter().all(|v| v.is_finite()) {
        return Err(IkError::NonFiniteSeed(*seed));
    }
    let mut best = descend(target, &clamp_to_limits(seed), config);
    let mut iterations = best.iterations;
    let mut rng = ChaCha8Rng::seed_from_u64(config.restart_seed);
    for _ in 0..config.restarts {
        if best.score(config) < 1.0 {
            break;
        }
        let start = std::array::from_fn(|i| rng.random_range(Q_MIN[i]..=Q_MAX[i]));
        let attempt = descend(target, &start, config);
        iterations += attempt.iterations;
        if attempt.score(config) < best.score(config) {
            best = attempt;
        }
    }
    if best.score(config) < 1.0 {
        Ok(IkSolution {
            q: best.q,
            position_error: best.position_error,
            orientation_error: best.orientation_error,
            iterations,
        })
    } else {
        Err(IkError::Unreachable {
            position_error: best.position_error,
            orientation_error: best.orientation_error,
            best: best.q,
        })
    }
}

/// TCP pose error as a twist-like 6-vector: position difference, then the rotation vector taking
/// the current orientation to the target, both in the base frame.
fn pose_error(target: &Iso, current: &Iso) -> Vector6<f64> {
    let position = target.translation.vector - current.translation.vector;
    let rotation = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(
        position.x, position.y, position.z, rotation.x, rotation.y, rotation.z,
    )
}

/// One damped-least-squares descent from `start` (within the limits).
fn descend(target: &Iso, start: &[f64; DOF], config: &IkConfig) -> Attempt {
    let mut q = *start;
    let mut best: Option<Attempt> = None;
    let mut since_improvement = 0;
    let mut steps = 0;
    loop {
        let kinematics = forward(&q);
        let error = pose_error(target, &kinematics.tcp);
        let current = Attempt {
            q,
            position_error: error.fixed_rows::<3>(0).norm(),
            orientation_error: error.fixed_rows::<3>(3).norm(),
            iterations: steps,
        };
        let score = current.score(config);
        let best_score = best.as_ref().map_or(f64::INFINITY, |b| b.score(config));
        since_improvement = if score < 0.99 * best_score {
            0
        } else {
            since_improvement + 1
        };
        if score < best_score {
            best = Some(current);
        }
        if score < 1.0 || steps == config.max_iterations || since_improvement >= STALL_ITERATIONS {
            break;
        }
        let damping_sq = config.damping.powi(2) + config.error_damping * error.norm_squared();
        let step = limited_step(&q, &kinematics.tcp_jacobian(), &error, damping_sq, config);
        for i in 0..DOF {
            q[i] = (q[i] + step[i]).clamp(Q_MIN[i], Q_MAX[i]);
        }
        steps += 1;
    }
    Attempt {
        iterations: steps,
        ..best.expect("the first iterate is always the best so far")
    }
}

/// Damping of the null-space projector `N = I - J^T (J J^T + eps^2 I)^-1 J`. It is far smaller than
/// the step damping so that the rest-posture pull barely leaks into the TCP motion; `N` stays a
/// contraction however singular `J` is.
const PROJECTOR_DAMPING_SQ: f64 = 1e-9;

/// `J^T (J J^T + damping_sq I)^-1 v`, the damped pseudo-inverse applied to a task vector.
fn damped_pseudo_inverse(
    jacobian: &Jacobian,
    damping_sq: f64,
    v: &Vector6<f64>,
) -> SVector<f64, DOF> {
    let gram = jacobian * jacobian.transpose() + Matrix6::identity() * damping_sq;
    match gram.cholesky() {
        Some(cholesky) => jacobian.transpose() * cholesky.solve(v),
        // Only when every joint is locked and damping_sq is zero: no free joint can move.
        None => SVector::zeros(),
    }
}

/// The joint step `dq = J+ e + N z`: the damped least-squares correction plus the rest-posture
/// pull `z` projected into the null space. A joint whose step would cross a limit is locked there:
/// its move to the limit is taken out of `e`, its column leaves `J`, and the step is solved again
/// for the remaining joints.
fn limited_step(
    q: &[f64; DOF],
    jacobian: &Jacobian,
    error: &Vector6<f64>,
    damping_sq: f64,
    config: &IkConfig,
) -> [f64; DOF] {
    // Some(step to the limit) for locked joints.
    let mut locked: [Option<f64>; DOF] = [None; DOF];
    loop {
        let mut free_jacobian = *jacobian;
        let mut pull = SVector::<f64, DOF>::zeros();
        let mut task = *error;
        for i in 0..DOF {
            match locked[i] {
                Some(to_limit) => {
                    task -= jacobian.column(i) * to_limit;
                    free_jacobian.column_mut(i).fill(0.0);
                }
                None => pull[i] = config.null_space_gain * (config.rest[i] - q[i]),
            }
        }
        let pull_norm = pull.norm();
        if pull_norm > config.max_null_space_step {
            pull *= config.max_null_space_step / pull_norm;
        }
        let step = damped_pseudo_inverse(&free_jacobian, damping_sq, &task) + pull
            - damped_pseudo_inverse(
                &free_jacobian,
                PROJECTOR_DAMPING_SQ,
                &(free_jacobian * pull),
            );
        let mut newly_locked = false;
        for i in 0..DOF {
            if locked[i].is_none() {
                let next = q[i] + step[i];
                if next > Q_MAX[i] || next < Q_MIN[i] {
                    locked[i] = Some(next.clamp(Q_MIN[i], Q_MAX[i]) - q[i]);
                    newly_locked = true;
                }
            }
        }
        if !newly_locked {
            return std::array::from_fn(|i| locked[i].unwrap_or(step[i]));
        }
    }
}

/// Timings of [`inverse`] on the env's typical targets: top-down TCP poses over the object region.
#[derive(Clone, Debug, PartialEq)]
pub struct IkBenchmark {
    /// Mean time of a cold solve from [`HOME_Q`] (microseconds).
    pub cold_micros: f64,
    pub cold_mean_iterations: f64,
    pub cold_success_rate: f64,
    /// Mean time of a warm-started solve for a 2 cm, 0.05 rad step from a solved pose (microseconds).
    pub warm_step_micros: f64,
    pub warm_mean_iterations: f64,
    pub warm_success_rate: f64,
}

/// Measures [`inverse`] with the default config on `samples` random top-down targets over the
/// object region (x 0.35..0.65, y -0.25..0.25, z 0.01..0.4, yaw -pi/2..pi/2): a cold solve from
/// the home posture, then a warm-started 2 cm step in a random direction with a 0.05 rad yaw change.
pub fn benchmark_inverse(samples: usize, seed: u64) -> IkBenchmark {
    let config = IkConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut cold = (std::time::Duration::ZERO, 0usize, 0usize);
    let mut warm = (std::time::Duration::ZERO, 0usize, 0usize);
    for _ in 0..samples {
        let yaw = rng.random_range(-FRAC_PI_2..=FRAC_PI_2);
        let target = Iso::from_parts(
            Translation3::new(
                rng.random_range(0.35..=0.65),
                rng.random_range(-0.25..=0.25),
                rng.random_range(0.01..=0.4),
            ),
            top_down_rotation(yaw),
        );
        let started = std::time::Instant::now();
        let solved = inverse(&target, &HOME_Q, &config);
        cold.0 += started.elapsed();
        let Ok(solution) = solved else { continue };
        cold.1 += solution.iterations;
        cold.2 += 1;

        let direction = Vector3::from_fn(|_, _| rng.random_range(-1.0..=1.0)).normalize();
        let yaw_step = if rng.random_bool(0.5) { 0.05 } else { -0.05 };
        let step = Iso::from_parts(
            Translation3::from(target.translation.vector + 0.02 * direction),
            top_down_rotation(yaw + yaw_step),
        );
        let started = std::time::Instant::now();
        let solved = inverse(&step, &solution.q, &config);
        warm.0 += started.elapsed();
        if let Ok(solution) = solved {
            warm.1 += solution.iterations;
            warm.2 += 1;
        }
    }
    let per_sample = |d: std::time::Duration| d.as_secs_f64() * 1e6 / samples.max(1) as f64;
    let mean = |total: usize, count: usize| total as f64 / count.max(1) as f64;
    IkBenchmark {
        cold_micros: per_sample(cold.0),
        cold_mean_iterations: mean(cold.1, cold.2),
        cold_success_rate: mean(cold.2, samples),
        warm_step_micros: per_sample(warm.0),
        warm_mean_iterations: mean(warm.1, warm.2),
        warm_success_rate: mean(warm.2, cold.2),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::iso_from_xyz_rpy;

    /// Tolerance for two derivations of the same exact chain.
    const EXACT: f64 = 1e-9;

    fn random_q(rng: &mut ChaCha8Rng) -> [f64; DOF] {
        std::array::from_fn(|i| rng.random_range(Q_MIN[i]..=Q_MAX[i]))
    }

    fn rotation_distance(a: &Iso, b: &Iso) -> f64 {
        a.rotation.angle_to(&b.rotation)
    }

    fn position_distance(a: &Iso, b: &Iso) -> f64 {
        (a.translation.vector - b.translation.vector).norm()
    }

    /// Checks an IK answer against FK independently of the errors the solver reports.
    fn assert_solves(target: &Iso, q: &[f64; DOF], config: &IkConfig) {
        assert!(within_limits(q), "solution {q:?} outside the joint limits");
        let tcp = forward(q).tcp;
        assert!(position_distance(&tcp, target) <= config.position_tolerance);
        assert!(rotation_distance(&tcp, target) <= config.orientation_tolerance);
    }

    /// franka_description's panda.urdf, written as its joint origins (xyz, rpy) and a rotation
    /// about each joint's local z axis; the hand and TCP joints of the Franka hand follow.
    fn urdf_chain(q: &[f64; DOF]) -> ([Iso; DOF], Iso, Iso, Iso) {
        use std::f64::consts::FRAC_PI_2 as H;
        let origins: [([f64; 3], [f64; 3]); DOF] = [
            ([0.0, 0.0, 0.333], [0.0, 0.0, 0.0]),
            ([0.0, 0.0, 0.0], [-H, 0.0, 0.0]),
            ([0.0, -0.316, 0.0], [H, 0.0, 0.0]),
            ([0.0825, 0.0, 0.0], [H, 0.0, 0.0]),
            ([-0.0825, 0.384, 0.0], [-H, 0.0, 0.0]),
            ([0.0, 0.0, 0.0], [H, 0.0, 0.0]),
            ([0.088, 0.0, 0.0], [H, 0.0, 0.0]),
        ];
        let mut frame = Iso::identity();
        let links = std::array::from_fn(|i| {
            frame *= iso_from_xyz_rpy(origins[i].0, origins[i].1);
            frame *= iso_from_xyz_rpy([0.0; 3], [0.0, 0.0, q[i]]);
            frame
        });
        let link8 = frame * iso_from_xyz_rpy([0.0, 0.0, 0.107], [0.0; 3]);
        let hand = link8 * iso_from_xyz_rpy([0.0; 3], [0.0, 0.0, -std::f64::consts::FRAC_PI_4]);
        let tcp = hand * iso_from_xyz_rpy([0.0, 0.0, 0.1034], [0.0; 3]);
        (links, link8, hand, tcp)
    }

    #[test]
    fn kinematics_forward_matches_urdf_chain() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..300 {
            let q = random_q(&mut rng);
            let dh = forward(&q);
            let (links, flange, hand, tcp) = urdf_chain(&q);
            let pairs = dh.links.iter().zip(&links).chain([
                (&dh.flange, &flange),
                (&dh.hand, &hand),
                (&dh.tcp, &tcp),
            ]);
            for (a, b) in pairs {
                assert!(position_distance(a, b) < EXACT, "q {q:?}: {a} vs {b}");
                assert!(rotation_distance(a, b) < EXACT, "q {q:?}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn kinematics_forward_hand_computed_poses() {
        let zero = forward(&[0.0; DOF]);
        let flange = Vector3::new(0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107);
        assert!((zero.flange.translation.vector - flange).norm() < EXACT);
        assert!((flange.z - 0.926).abs() < EXACT);
        let tcp = flange - Vector3::new(0.0, 0.0, TCP_OFFSET);
        assert!((zero.tcp.translation.vector - tcp).norm() < EXACT);
        assert!((zero.tcp.rotation * Vector3::z() + Vector3::z()).norm() < EXACT);
        // At q = 0 only the hand mount turns the TCP about the downward flange axis: yaw +pi/4.
        assert!(zero.tcp.rotation.angle_to(&top_down_rotation(FRAC_PI_4)) < EXACT);

        let home = forward(&HOME_Q).tcp;
        assert!(home.rotation.angle_to(&top_down_rotation(0.0)) < EXACT);
        // Home is a planar arm in the x-z plane: shoulder at 0.333, upper arm pitched forward by
        // pi/4, forearm and hand folded by joints 4 and 6 so that the flange points down.
        assert!(home.translation.y.abs() < EXACT);
        assert!((home.translation.x - 0.3069).abs() < 1e-4, "{home}");
        assert!((home.translation.z - 0.4869).abs() < 1e-4, "{home}");
    }

    #[test]
    fn kinematics_jacobian_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let h = 1e-6;
        for _ in 0..50 {
            let q = random_q(&mut rng);
            let jacobian = tcp_jacobian(&q);
            for j in 0..DOF {
                let mut plus = q;
                let mut minus = q;
                plus[j] += h;
                minus[j] -= h;
                let (a, b) = (forward(&plus).tcp, forward(&minus).tcp);
                let linear = (a.translation.vector - b.translation.vector) / (2.0 * h);
                let angular = (a.rotation * b.rotation.inverse()).scaled_axis() / (2.0 * h);
                let column = jacobian.column(j);
                assert!(
                    (column.fixed_rows::<3>(0) - linear).norm() < 1e-6,
                    "q {q:?} joint {j}"
                );
                assert!(
                    (column.fixed_rows::<3>(3) - angular).norm() < 1e-6,
                    "q {q:?} joint {j}"
                );
            }
        }
    }

    #[test]
    fn kinematics_ik_solves_random_reachable_targets() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let nearby = IkConfig::default();
        let cold = IkConfig {
            restarts: 16,
            ..IkConfig::default()
        };
        for _ in 0..100 {
            let q_true = random_q(&mut rng);
            let target = forward(&q_true).tcp;
            let seed: [f64; DOF] =
                std::array::from_fn(|i| q_true[i] + rng.random_range(-0.2..=0.2));
            let solution = inverse(&target, &seed, &nearby).expect("solves from a nearby seed");
            assert_solves(&target, &solution.q, &nearby);
            let solution = inverse(&target, &HOME_Q, &cold).expect("solves from home");
            assert_solves(&target, &solution.q, &cold);
        }
    }

    #[test]
    fn kinematics_ik_solves_top_down_targets_over_the_object_region() {
        let config = IkConfig::default();
        let steps = |lo: f64, hi: f64, n: usize| {
            (0..n).map(move |i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
        };
        let mut count = 0;
        for x in steps(0.35, 0.65, 4) {
            for y in steps(-0.25, 0.25, 5) {
                for z in steps(0.01, 0.4, 4) {
                    for yaw in steps(-FRAC_PI_2, FRAC_PI_2, 5) {
                        let target =
                            Iso::from_parts(Translation3::new(x, y, z), top_down_rotation(yaw));
                        let solution = inverse(&target, &HOME_Q, &config)
                            .unwrap_or_else(|e| panic!("({x}, {y}, {z}) yaw {yaw}: {e}"));
                        assert_solves(&target, &solution.q, &config);
                        count += 1;
                    }
                }
            }
        }
        assert_eq!(count, 400);
    }

    #[test]
    fn kinematics_ik_warm_started_small_steps_take_few_iterations() {
        let benchmark = benchmark_inverse(200, 4);
        println!("{benchmark:?}");
        assert_eq!(benchmark.cold_success_rate, 1.0);
        assert_eq!(benchmark.warm_success_rate, 1.0);
        assert!(benchmark.warm_mean_iterations <= 4.0, "{benchmark:?}");
    }

    #[test]
    fn kinematics_ik_null_space_pulls_towards_rest() {
        // Track a 20 cm line in 2 mm steps starting from a solution with an odd elbow. With the
        // rest pull the posture ends as close to home as a solve seeded at home; without it, it
        // stays far. The TCP is on target throughout either way.
        let line = |k: usize| {
            let y = 0.002 * k as f64;
            Iso::from_parts(Translation3::new(0.5, y, 0.2), top_down_rotation(0.0))
        };
        let distance_to_rest = |q: &[f64; DOF]| {
            (0..DOF)
                .map(|i| (q[i] - HOME_Q[i]).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let odd_seed = [0.8, 0.3, -0.9, -2.0, 0.4, 2.0, 0.3];
        let track = |null_space_gain: f64| {
            let config = IkConfig {
                null_space_gain,
                ..IkConfig::default()
            };
            let mut q = inverse(&line(0), &odd_seed, &config)
                .expect("start solves")
                .q;
            for k in 1..=100 {
                q = inverse(&line(k), &q, &config).expect("line solves").q;
                assert_solves(&line(k), &q, &config);
            }
            distance_to_rest(&q)
        };
        let (with_pull, without_pull) = (track(0.1), track(0.0));
        let home_seeded = inverse(&line(100), &HOME_Q, &IkConfig::default()).expect("solves");
        let reference = distance_to_rest(&home_seeded.q);
        assert!(
            with_pull < reference + 0.05,
            "{with_pull} vs home-seeded {reference}"
        );
        assert!(
            without_pull > with_pull + 0.5,
            "{without_pull} vs {with_pull}"
        );
    }

    #[test]
    fn kinematics_ik_out_of_reach_is_unreachable() {
        let target = Iso::from_parts(Translation3::new(2.0, 0.0, 0.3), top_down_rotation(0.0));
        match inverse(&target, &HOME_Q, &IkConfig::default()) {
            Err(IkError::Unreachable {
                position_error,
                best,
                ..
            }) => {
                assert!(within_limits(&best));
                assert!(position_error > 1.0, "{position_error}");
                let reached = forward(&best).tcp;
                assert!((position_distance(&reached, &target) - position_error).abs() < EXACT);
            }
            other => panic!("expected Unreachable, got {other:?}"),
        }
    }

    #[test]
    fn kinematics_ik_rejects_non_finite_input() {
        let config = IkConfig::default();
        let good = forward(&HOME_Q).tcp;
        let mut nan_position = good;
        nan_position.translation.x = f64::NAN;
        let mut infinite_position = good;
        infinite_position.translation.z = f64::INFINITY;
        let nan_rotation = Iso::from_parts(
            good.translation,
            UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(f64::NAN, 0.0, 0.0, 0.0)),
        );
        for target in [nan_position, infinite_position, nan_rotation] {
            assert!(matches!(
                inverse(&target, &HOME_Q, &config),
                Err(IkError::NonFiniteTarget(_))
            ));
        }
        let mut nan_seed = HOME_Q;
        nan_seed[3] = f64::NAN;
        assert!(matches!(
            inverse(&good, &nan_seed, &config),
            Err(IkError::NonFiniteSeed(_))
        ));
    }

    #[test]
    fn kinematics_ik_keeps_solutions_within_limits_from_outside_seeds() {
        // A seed past the limits of joints 4 and 7 is clamped, not trusted.
        let seed = [0.1, -0.785, 0.0, -3.2, 0.0, 1.571, 3.2];
        let target = Iso::from_parts(Translation3::new(0.45, -0.1, 0.1), top_down_rotation(-0.7));
        let config = IkConfig::default();
        let solution = inverse(&target, &seed, &config).expect("solves");
        assert_solves(&target, &solution.q, &config);
    }
}
