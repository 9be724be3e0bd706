//! The scripted teleoperator: a stand-in for a person playing with a VR controller.
//!
//! It reads the simulator's ground truth to decide what to do (which object is where, where its
//! functional grasp region and the drawer handle are), then acts like a person rather than an
//! oracle: smooth minimum-jerk reaches along curved paths at varying speeds, small overshoots
//! that are corrected, hesitations, hand tremor, grasps placed anywhere along the handle with
//! position and yaw noise, occasional clear misses, objects carried and put down elsewhere or
//! dropped, the drawer pulled open or pushed shut by its handle, aimless wandering, and closing
//! the gripper in free space. It commands the robot only through what a teleoperator has:
//! one absolute TCP target and one gripper command per 30 Hz frame.

use std::collections::VecDeque;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use vapo_sim::control::{tcp_yaw, top_down, Action};
use vapo_sim::math::{Iso, Translation3, UnitQuaternion, Vector3};
use vapo_sim::oracle::closest_symmetric_yaw;
use vapo_sim::world::World;

use crate::episode::{TeleopEvent, FPS};

/// Every rate and range of the teleoperator's behaviour. Ranges are `[min, max]`, drawn
/// uniformly; lengths in metres, angles in radians, speeds in m/s, durations in frames.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeleopConfig {
    /// Chance that the next interaction is with the drawer, when the scene has one.
    pub drawer_probability: f64,
    /// Chance that the next interaction is a close and reopen of the gripper in free space.
    pub free_space_close_probability: f64,
    /// Chance that the next interaction is an aimless wander through the air.
    pub wander_probability: f64,
    /// Speed of moves through the air.
    pub transit_speed: [f64; 2],
    /// Speed of the last approach to a grasp and of placing.
    pub fine_speed: [f64; 2],
    /// Sideways bow of a move through the air, as a fraction of its length.
    pub path_bow: f64,
    /// Chance that a move through the air overshoots its goal, and by how much.
    pub overshoot_probability: f64,
    pub overshoot: [f64; 2],
    /// Chance that a move pauses part way, and for how long.
    pub hesitation_probability: f64,
    pub hesitation_frames: [usize; 2],
    /// Hand tremor: stationary standard deviations and correlation time (frames) of the
    /// Ornstein-Uhlenbeck noise added to every command.
    pub tremor_position_std: f64,
    pub tremor_yaw_std: f64,
    pub tremor_correlation_frames: f64,
    /// Height above the grasp point from which the final approach starts.
    pub approach_height: [f64; 2],
    /// How far along a grasp region (fraction of its half length) the grasp may land.
    pub grasp_along_fraction: f64,
    /// Grasp noise across the region (position) and in yaw.
    pub grasp_position_std: f64,
    pub grasp_yaw_std: f64,
    /// Chance of a clear miss, and its offset from the grasp region.
    pub miss_probability: f64,
    pub miss_offset: [f64; 2],
    /// How long the gripper is given to close, and to open.
    pub close_frames: [usize; 2],
    pub open_frames: [usize; 2],
    /// How high an object is lifted and carried.
    pub lift_height: [f64; 2],
    /// Chance of letting go of a carried object in mid-air.
    pub drop_probability: f64,
    /// Least distance between an object's pick and place positions, and the gap wanted
    /// between its footprint and the others' there (footprints as bounding circles).
    pub place_min_distance: f64,
    pub place_clearance: f64,
    /// Largest yaw turn given to a carried object.
    pub carry_turn: f64,
    /// How far the drawer is pulled open.
    pub drawer_pull: [f64; 2],
    /// Pause between interactions.
    pub idle_frames: [usize; 2],
}

impl Default for TeleopConfig {
    fn default() -> Self {
        TeleopConfig {
            drawer_probability: 0.35,
            free_space_close_probability: 0.12,
            wander_probability: 0.08,
            transit_speed: [0.2, 0.45],
            fine_speed: [0.05, 0.12],
            path_bow: 0.15,
            overshoot_probability: 0.3,
            overshoot: [0.005, 0.02],
            hesitation_probability: 0.25,
            hesitation_frames: [4, 20],
            tremor_position_std: 0.0015,
            tremor_yaw_std: 0.015,
            tremor_correlation_frames: 8.0,
            approach_height: [0.05, 0.11],
            grasp_along_fraction: 0.6,
            grasp_position_std: 0.004,
            grasp_yaw_std: 0.1,
            miss_probability: 0.07,
            miss_offset: [0.03, 0.05],
            close_frames: [10, 16],
            open_frames: [6, 12],
            lift_height: [0.08, 0.18],
            drop_probability: 0.05,
            place_min_distance: 0.08,
            place_clearance: 0.01,
            carry_turn: 0.6,
            drawer_pull: [0.08, 0.2],
            idle_frames: [2, 15],
        }
    }
}

/// A configuration value outside its meaningful range, by key.
#[derive(Debug, thiserror::Error)]
#[error("teleop.{key}: {reason}")]
pub struct TeleopConfigError {
    pub key: &'static str,
    pub reason: String,
}

/// The longest pause, hold or idle a teleoperator phase may last (an hour of frames at 30 Hz):
/// each is laid out frame by frame in memory.
const MAX_PHASE_FRAMES: usize = 108_000;

impl TeleopConfig {
    /// Checks probabilities in [0, 1], ranges ordered, lengths and speeds positive.
    pub fn validate(&self) -> Result<(), TeleopConfigError> {
        let fail = |key, reason: String| Err(TeleopConfigError { key, reason });
        for (key, p) in [
            ("drawer_probability", self.drawer_probability),
            (
                "free_space_close_probability",
                self.free_space_close_probability,
            ),
            ("wander_probability", self.wander_probability),
            ("overshoot_probability", self.overshoot_probability),
            ("hesitation_probability", self.hesitation_probability),
            ("miss_probability", self.miss_probability),
            ("drop_probability", self.drop_probability),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return fail(key, format!("is a probability, got {p}"));
            }
        }
        if self.free_space_close_probability + self.wander_probability > 1.0 {
            return fail(
                "free_space_close_probability",
                "plus wander_probability exceeds 1".into(),
            );
        }
        for (key, [lo, hi], positive) in [
            ("transit_speed", self.transit_speed, true),
            ("fine_speed", self.fine_speed, true),
            ("overshoot", self.overshoot, false),
            ("approach_height", self.approach_height, true),
            ("miss_offset", self.miss_offset, false),
            ("lift_height", self.lift_height, true),
            ("drawer_pull", self.drawer_pull, true),
        ] {
            if !(lo.is_finite()
                && hi.is_finite()
                && lo <= hi
                && lo >= 0.0
                && (!positive || lo > 0.0))
            {
                return fail(
                    key,
                    format!(
                        "needs 0 {} min <= max, got [{lo}, {hi}]",
                        if positive { "<" } else { "<=" }
                    ),
                );
            }
        }
        for (key, [lo, hi], least) in [
            ("hesitation_frames", self.hesitation_frames, 0),
            ("close_frames", self.close_frames, 1),
            ("open_frames", self.open_frames, 1),
            ("idle_frames", self.idle_frames, 1),
        ] {
            if lo > hi || lo < least || hi > MAX_PHASE_FRAMES {
                return fail(
                    key,
                    format!("needs {least} <= min <= max <= {MAX_PHASE_FRAMES}, got [{lo}, {hi}]"),
                );
            }
        }
        for (key, v) in [
            ("path_bow", self.path_bow),
            ("tremor_position_std", self.tremor_position_std),
            ("tremor_yaw_std", self.tremor_yaw_std),
            ("grasp_along_fraction", self.grasp_along_fraction),
            ("grasp_position_std", self.grasp_position_std),
            ("grasp_yaw_std", self.grasp_yaw_std),
            ("place_min_distance", self.place_min_distance),
            ("place_clearance", self.place_clearance),
            ("carry_turn", self.carry_turn),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return fail(key, format!("must be a finite number >= 0, got {v}"));
            }
        }
        if !(self.tremor_correlation_frames.is_finite() && self.tremor_correlation_frames >= 1.0) {
            return fail(
                "tremor_correlation_frames",
                format!("must be >= 1, got {}", self.tremor_correlation_frames),
            );
        }
        Ok(())
    }
}

/// Where the teleoperator may put things and wander.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlayArea {
    /// Table region for put-down positions: [x_min, x_max, y_min, y_max].
    pub region: [f64; 4],
}

/// Lowest TCP height the teleoperator aims at (the workspace floor is 5 mm).
const MIN_GRASP_HEIGHT: f64 = 0.006;
/// The grasp point is aimed this far below the region centre, as the oracle does.
const GRASP_DEPTH: f64 = 0.01;
/// Moves through the air stay at least this high above the table.
const MIN_TRANSIT_HEIGHT: f64 = 0.12;
/// A carried object missing from the grip this many frames in a row has been dropped.
const DROP_FRAMES: usize = 3;
/// A free-space point keeps this distance from every object centre.
const FREE_SPACE_CLEARANCE: f64 = 0.12;
/// Wandering and free-space closes stay in this TCP height band.
const AIR_HEIGHT: [f64; 2] = [0.12, 0.3];

/// A point on the hand's intended path: TCP position and top-down yaw.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Waypoint {
    pos: Vector3<f64>,
    yaw: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum MoveStyle {
    /// Through the air: bowed path, may overshoot and hesitate.
    Transit,
    /// The last centimetres to a grasp or a put-down: straight and slow.
    Fine,
    /// Lifting and backing off: straight, at transit speed.
    Direct,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Target {
    Object(usize),
    Drawer,
}

/// One step of an interaction plan.
#[derive(Clone, Debug, PartialEq)]
enum Phase {
    Move {
        goal: Waypoint,
        style: MoveStyle,
    },
    Hold {
        frames: usize,
    },
    Gripper {
        close: bool,
    },
    /// After lifting (objects) or pulling (drawer): log the attempt and, if nothing is held,
    /// give up the rest of the plan.
    CheckGrasp {
        target: Target,
    },
    /// After closing in the air: log a free-space close if nothing is between the fingers.
    CheckFreeSpace,
    /// Open the hand over the table in mid-air, dropping what it carries.
    LetGo,
}

/// Ornstein-Uhlenbeck noise with a given stationary standard deviation.
#[derive(Clone, Debug)]
struct Tremor {
    position: Vector3<f64>,
    yaw: f64,
    decay: f64,
    position_step_std: f64,
    yaw_step_std: f64,
}

impl Tremor {
    fn new(cfg: &TeleopConfig) -> Tremor {
        let decay = 1.0 / cfg.tremor_correlation_frames;
        let step = (1.0 - (1.0 - decay) * (1.0 - decay)).sqrt();
        Tremor {
            position: Vector3::zeros(),
            yaw: 0.0,
            decay,
            position_step_std: cfg.tremor_position_std * step,
            yaw_step_std: cfg.tremor_yaw_std * step,
        }
    }

    fn next(&mut self, rng: &mut ChaCha8Rng) -> (Vector3<f64>, f64) {
        let keep = 1.0 - self.decay;
        let n = Vector3::from_fn(|_, _| normal(rng));
        self.position = self.position * keep + n * self.position_step_std;
        self.yaw = self.yaw * keep + normal(rng) * self.yaw_step_std;
        (self.position, self.yaw)
    }
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

fn uniform(rng: &mut ChaCha8Rng, [lo, hi]: [f64; 2]) -> f64 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

fn uniform_frames(rng: &mut ChaCha8Rng, [lo, hi]: [usize; 2]) -> usize {
    rng.random_range(lo..=hi)
}

/// The point `height` above `point`, at least at transit height.
fn above(point: Vector3<f64>, height: f64, yaw: f64) -> Waypoint {
    Waypoint {
        pos: Vector3::new(point.x, point.y, (point.z + height).max(MIN_TRANSIT_HEIGHT)),
        yaw,
    }
}

/// Minimum-jerk time scaling: position fraction at time fraction `tau`.
/// Reach above the grasp, descend to it, close and hold `close_frames`, move what is held
/// along `moved`, then check that it is still held.
fn grasp_and_move(
    approach: Waypoint,
    grasp: Waypoint,
    close_frames: usize,
    (goal, style): (Waypoint, MoveStyle),
    target: Target,
) -> [Phase; 6] {
    [
        Phase::Move {
            goal: approach,
            style: MoveStyle::Transit,
        },
        Phase::Move {
            goal: grasp,
            style: MoveStyle::Fine,
        },
        Phase::Gripper { close: true },
        Phase::Hold {
            frames: close_frames,
        },
        Phase::Move { goal, style },
        Phase::CheckGrasp { target },
    ]
}

fn minimum_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

/// Carried-object bookkeeping.
#[derive(Clone, Copy, Debug)]
struct Carry {
    object: usize,
    frames_missing: usize,
}

/// The scripted teleoperator of one episode.
pub struct Teleop {
    cfg: TeleopConfig,
    area: PlayArea,
    rng: ChaCha8Rng,
    /// The nominal hand pose (without tremor), continued from one frame to the next.
    reference: Waypoint,
    /// Frames of the move in progress.
    path: VecDeque<Waypoint>,
    plan: VecDeque<Phase>,
    tremor: Tremor,
    close_gripper: bool,
    /// The frame the gripper was last commanded to close.
    close_frame: usize,
    carry: Option<Carry>,
    /// Interactions started per object in this episode (steers towards untouched objects).
    touched: Vec<usize>,
    /// Yaw the grasps are chosen near (the home yaw), to keep joint 7 inside its range.
    neutral_yaw: f64,
    events: Vec<TeleopEvent>,
}

impl Teleop {
    /// A teleoperator for the episode that starts in `world`; all its randomness comes
    /// from `rng`.
    pub fn new(cfg: TeleopConfig, area: PlayArea, world: &World, rng: ChaCha8Rng) -> Teleop {
        let tcp = world.tcp_pose();
        let yaw = tcp_yaw(&tcp.rotation);
        let tremor = Tremor::new(&cfg);
        Teleop {
            cfg,
            area,
            rng,
            reference: Waypoint {
                pos: tcp.translation.vector,
                yaw,
            },
            path: VecDeque::new(),
            plan: VecDeque::new(),
            tremor,
            close_gripper: false,
            close_frame: 0,
            carry: None,
            touched: vec![0; world.objects().len()],
            neutral_yaw: yaw,
            events: Vec::new(),
        }
    }

    /// The command for frame `frame`, given the world as it is now.
    pub fn act(&mut self, world: &World, frame: usize) -> Action {
        self.watch_carry(world, frame);
        while self.path.is_empty() {
            match self.plan.pop_front() {
                None => self.plan_interaction(world),
                Some(phase) => self.start(phase, world, frame),
            }
        }
        self.reference = self.path.pop_front().expect("path is not empty");
        let (shake, shake_yaw) = self.tremor.next(&mut self.rng);
        let tcp = Iso::from_parts(
            Translation3::from(self.reference.pos + shake),
            top_down(self.reference.yaw + shake_yaw),
        );
        Action::Absolute {
            tcp,
            close_gripper: self.close_gripper,
        }
    }

    /// What happened, in frame order.
    pub fn into_events(self) -> Vec<TeleopEvent> {
        self.events
    }

    fn start(&mut self, phase: Phase, world: &World, frame: usize) {
        match phase {
            Phase::Move { goal, style } => self.expand_move(goal, style),
            Phase::Hold { frames } => self
                .path
                .extend(std::iter::repeat_n(self.reference, frames)),
            Phase::Gripper { close } => {
                if close && !self.close_gripper {
                    self.close_frame = frame;
                }
                if !close {
                    self.carry = None;
                }
                self.close_gripper = close;
            }
            Phase::CheckGrasp { target } => {
                let held = match target {
                    Target::Object(i) => world.object_in_grip(i),
                    Target::Drawer => world.handle_in_grip(),
                };
                self.events.push(TeleopEvent::GraspAttempt {
                    frame: self.close_frame,
                    target: target_name(world, target),
                    held,
                });
                match (held, target) {
                    (true, Target::Object(object)) => {
                        self.carry = Some(Carry {
                            object,
                            frames_missing: 0,
                        })
                    }
                    (true, Target::Drawer) => {}
                    (false, _) => self.give_up(),
                }
            }
            Phase::LetGo => {
                if let Some(carry) = self.carry.take() {
                    self.events.push(TeleopEvent::Drop {
                        frame,
                        target: world.objects()[carry.object].spec.name.clone(),
                        slipped: false,
                    });
                }
                self.close_gripper = false;
            }
            Phase::CheckFreeSpace => {
                let touching = (0..world.objects().len()).any(|i| world.object_in_grip(i))
                    || world.handle_in_grip();
                if !touching {
                    self.events.push(TeleopEvent::FreeSpaceClose {
                        frame: self.close_frame,
                    });
                }
            }
        }
    }

    /// Logs a drop when a carried object has left the fingers, then gives up the carry.
    fn watch_carry(&mut self, world: &World, frame: usize) {
        let Some(carry) = &mut self.carry else {
            return;
        };
        if world.object_in_grip(carry.object) {
            carry.frames_missing = 0;
            return;
        }
        carry.frames_missing += 1;
        if carry.frames_missing >= DROP_FRAMES {
            let target = world.objects()[carry.object].spec.name.clone();
            self.events.push(TeleopEvent::Drop {
                frame: (frame + 1).saturating_sub(DROP_FRAMES),
                target,
                slipped: true,
            });
            self.carry = None;
            self.path.clear();
            self.give_up();
        }
    }

    /// Abandons the plan: opens the hand and backs off upwards.
    fn give_up(&mut self) {
        self.plan.clear();
        let open = uniform_frames(&mut self.rng, self.cfg.open_frames);
        let mut up = self.reference;
        up.pos.z = up.pos.z.max(MIN_TRANSIT_HEIGHT) + uniform(&mut self.rng, [0.02, 0.06]);
        self.plan.extend([
            Phase::Gripper { close: false },
            Phase::Hold { frames: open },
            Phase::Move {
                goal: up,
                style: MoveStyle::Direct,
            },
        ]);
    }

    /// Fills `path` with one frame per reference pose from the current one to `goal`.
    fn expand_move(&mut self, goal: Waypoint, style: MoveStyle) {
        let start = self.reference;
        let speed = match style {
            MoveStyle::Transit | MoveStyle::Direct => {
                uniform(&mut self.rng, self.cfg.transit_speed)
            }
            MoveStyle::Fine => uniform(&mut self.rng, self.cfg.fine_speed),
        };
        let mut end = goal;
        let overshoot =
            style == MoveStyle::Transit && self.rng.random_bool(self.cfg.overshoot_probability);
        let delta = goal.pos - start.pos;
        if overshoot && delta.norm() > 1e-6 {
            end.pos += delta.normalize() * uniform(&mut self.rng, self.cfg.overshoot);
        }
        // A bow sideways (and upwards through the air), as a hand's reach curves.
        let distance = delta.norm();
        let bow = match style {
            MoveStyle::Transit if distance > 1e-6 => {
                let side = delta.cross(&Vector3::z());
                let side = if side.norm() > 1e-9 {
                    side.normalize()
                } else {
                    Vector3::x()
                };
                side * (self.rng.random_range(-1.0..1.0) * self.cfg.path_bow * distance)
                    + Vector3::z()
                        * (self.rng.random_range(0.0..0.5) * self.cfg.path_bow * distance)
            }
            _ => Vector3::zeros(),
        };
        let control = (start.pos + end.pos) / 2.0 + bow;
        let turn = end.yaw - start.yaw;
        // The wrist turns at 1.5 rad/s on average, which keeps the minimum-jerk peak under the
        // controller's 0.1 rad per step.
        let seconds = (distance / speed).max(turn.abs() / 1.5).max(0.1);
        let frames = (seconds * FPS).ceil() as usize;
        let pause = (style == MoveStyle::Transit
            && self.rng.random_bool(self.cfg.hesitation_probability))
        .then(|| {
            (
                self.rng.random_range(frames / 4..=frames * 3 / 4),
                uniform_frames(&mut self.rng, self.cfg.hesitation_frames),
            )
        });
        for k in 1..=frames {
            let s = minimum_jerk(k as f64 / frames as f64);
            let pos =
                start.pos * (1.0 - s) * (1.0 - s) + control * 2.0 * (1.0 - s) * s + end.pos * s * s;
            let waypoint = Waypoint {
                pos,
                yaw: start.yaw + turn * s,
            };
            self.path.push_back(waypoint);
            if let Some((at, hold)) = pause {
                if k == at {
                    self.path.extend(std::iter::repeat_n(waypoint, hold));
                }
            }
        }
        if overshoot {
            let back = (((end.pos - goal.pos).norm() / 0.05) * FPS).ceil() as usize + 4;
            let from = end;
            for k in 1..=back {
                let s = minimum_jerk(k as f64 / back as f64);
                self.path.push_back(Waypoint {
                    pos: from.pos + (goal.pos - from.pos) * s,
                    yaw: goal.yaw,
                });
            }
        }
    }

    /// Chooses and plans the next interaction.
    fn plan_interaction(&mut self, world: &World) {
        let idle = uniform_frames(&mut self.rng, self.cfg.idle_frames);
        self.plan.push_back(Phase::Hold { frames: idle });
        let roll: f64 = self.rng.random();
        let free = self.cfg.free_space_close_probability;
        let wander = free + self.cfg.wander_probability;
        if roll < free {
            self.plan_free_space_close(world);
        } else if roll < wander {
            self.plan_wander(world);
        } else if world.drawer().is_some() && self.rng.random_bool(self.cfg.drawer_probability) {
            self.plan_drawer(world);
        } else if let Some(object) = self.choose_object(world) {
            self.plan_pick_and_place(world, object);
        } else {
            self.plan_wander(world);
        }
    }

    /// An object on the table, strongly favouring those not touched yet in this episode (an
    /// object never touched gets no static labels: docs/data-format.md).
    fn choose_object(&mut self, world: &World) -> Option<usize> {
        let candidates: Vec<usize> = (0..world.objects().len())
            .filter(|&i| {
                let p = world.object_pose(i).translation.vector;
                !world.objects()[i].spec.grasp_regions.is_empty()
                    && p.z > -0.02
                    && p.z < 0.1
                    && (0.25..0.8).contains(&p.x)
                    && (-0.38..0.45).contains(&p.y)
            })
            .collect();
        let weights: Vec<f64> = candidates
            .iter()
            .map(|&i| 1.0 / (1.0 + 8.0 * self.touched[i] as f64))
            .collect();
        let total: f64 = weights.iter().sum();
        if candidates.is_empty() {
            return None;
        }
        let mut pick = self.rng.random_range(0.0..total);
        for (&i, w) in candidates.iter().zip(&weights) {
            if pick < *w {
                return Some(i);
            }
            pick -= w;
        }
        candidates.last().copied()
    }

    fn grasp_yaw(&self, yaw: f64) -> f64 {
        closest_symmetric_yaw(yaw, self.neutral_yaw)
    }

    fn plan_pick_and_place(&mut self, world: &World, object: usize) {
        self.touched[object] += 1;
        let cfg = self.cfg.clone();
        let rng = &mut self.rng;
        let spec = &world.objects()[object].spec;
        let pose = world.object_pose(object);
        let region_index = if spec.grasp_regions.len() > 1 && rng.random_bool(0.3) {
            rng.random_range(1..spec.grasp_regions.len())
        } else {
            0
        };
        let region = spec.grasp_regions[region_index].transformed(&pose);
        let (centre, yaw) = spec.grasp_pose_topdown(region_index, &pose);
        // Anywhere along the handle, a little off across it, the hand turned a little.
        let along = region.axis
            * (rng.random_range(-1.0..1.0) * cfg.grasp_along_fraction * region.half_length);
        let across_dir = Vector3::new(-yaw.sin(), yaw.cos(), 0.0);
        let mut across = normal(rng) * cfg.grasp_position_std;
        if rng.random_bool(cfg.miss_probability) {
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            across += uniform(rng, cfg.miss_offset) * side;
        }
        let yaw_noise = normal(rng) * cfg.grasp_yaw_std;
        let mut grasp = centre.coords + along + across_dir * across;
        grasp.z = (grasp.z - GRASP_DEPTH).max(MIN_GRASP_HEIGHT);
        let grasp_yaw = self.grasp_yaw(yaw + yaw_noise);
        let approach = above(
            grasp,
            uniform(&mut self.rng, cfg.approach_height),
            grasp_yaw,
        );
        let at_grasp = Waypoint {
            pos: grasp,
            yaw: grasp_yaw,
        };
        let lift = uniform(&mut self.rng, cfg.lift_height);
        let lifted = Waypoint {
            pos: Vector3::new(grasp.x, grasp.y, grasp.z + lift),
            yaw: grasp_yaw,
        };
        let close = uniform_frames(&mut self.rng, cfg.close_frames);
        self.plan.extend(grasp_and_move(
            approach,
            at_grasp,
            close,
            (lifted, MoveStyle::Direct),
            Target::Object(object),
        ));
        let turn = self.rng.random_range(-1.0..1.0) * cfg.carry_turn;
        let place = self.place_position(world, object, grasp, turn);
        let place_yaw = self.grasp_yaw(grasp_yaw + turn);
        let carry_height = (grasp.z + lift).max(MIN_TRANSIT_HEIGHT);
        if self.rng.random_bool(cfg.drop_probability) {
            // Let go in mid-air on the way.
            let midway = (grasp + place) / 2.0;
            self.plan.extend([
                Phase::Move {
                    goal: Waypoint {
                        pos: Vector3::new(midway.x, midway.y, carry_height),
                        yaw: place_yaw,
                    },
                    style: MoveStyle::Transit,
                },
                Phase::LetGo,
            ]);
        } else {
            let put_down = Waypoint {
                pos: Vector3::new(
                    place.x,
                    place.y,
                    grasp.z + self.rng.random_range(0.005..0.015),
                ),
                yaw: place_yaw,
            };
            self.plan.extend([
                Phase::Move {
                    goal: Waypoint {
                        pos: Vector3::new(place.x, place.y, carry_height),
                        yaw: place_yaw,
                    },
                    style: MoveStyle::Transit,
                },
                Phase::Move {
                    goal: put_down,
                    style: MoveStyle::Fine,
                },
                Phase::Gripper { close: false },
            ]);
        }
        let open = uniform_frames(&mut self.rng, cfg.open_frames);
        let retreat_height = uniform(&mut self.rng, cfg.approach_height);
        self.plan.extend([
            Phase::Hold { frames: open },
            Phase::Move {
                goal: above(
                    Vector3::new(place.x, place.y, grasp.z),
                    retreat_height,
                    place_yaw,
                ),
                style: MoveStyle::Direct,
            },
        ]);
    }

    /// A put-down TCP position on the table, away from the pick point, where the carried
    /// object (turned by `turn` about the TCP) keeps the most room from the other objects.
    /// Footprints are bounding circles; the first candidate with `place_clearance` between
    /// circles is taken, else the roomiest of a few tries.
    fn place_position(
        &mut self,
        world: &World,
        object: usize,
        pick: Vector3<f64>,
        turn: f64,
    ) -> Vector3<f64> {
        let [x0, x1, y0, y1] = self.area.region;
        let (carried_centre, carried_radius) = footprint(world, object);
        let offset = UnitQuaternion::from_euler_angles(0.0, 0.0, turn)
            * Vector3::new(carried_centre.x - pick.x, carried_centre.y - pick.y, 0.0);
        let others: Vec<(Vector3<f64>, f64)> = (0..world.objects().len())
            .filter(|&i| i != object)
            .map(|i| footprint(world, i))
            .collect();
        let mut best = pick;
        let mut best_gap = f64::NEG_INFINITY;
        for _ in 0..40 {
            let candidate = Vector3::new(
                self.rng.random_range(x0..x1),
                self.rng.random_range(y0..y1),
                pick.z,
            );
            if (candidate.xy() - pick.xy()).norm() < self.cfg.place_min_distance {
                continue;
            }
            let centre = candidate + offset;
            let gap = others
                .iter()
                .map(|(c, r)| (c.xy() - centre.xy()).norm() - r - carried_radius)
                .fold(f64::INFINITY, f64::min);
            if gap >= self.cfg.place_clearance {
                return candidate;
            }
            if gap > best_gap {
                best = candidate;
                best_gap = gap;
            }
        }
        best
    }

    fn plan_drawer(&mut self, world: &World) {
        let drawer = world.drawer().expect("the scene has a drawer");
        let drawer_pose = world.drawer_pose().expect("the scene has a drawer");
        let cfg = self.cfg.clone();
        let handle = drawer_pose * drawer.handle_centre;
        let pull_dir = drawer_pose.rotation * -Vector3::x();
        // The fingers close across the vertical bar: TCP x along the pull direction.
        let yaw_noise = normal(&mut self.rng) * cfg.grasp_yaw_std / 2.0;
        let yaw = self.grasp_yaw(pull_dir.y.atan2(pull_dir.x) + yaw_noise);
        let side = Vector3::new(-pull_dir.y, pull_dir.x, 0.0);
        let mut grasp = handle.coords - Vector3::z() * GRASP_DEPTH
            + side * (normal(&mut self.rng) * cfg.grasp_position_std)
            + pull_dir * (normal(&mut self.rng) * cfg.grasp_position_std / 2.0);
        if self.rng.random_bool(cfg.miss_probability) {
            grasp += side * uniform(&mut self.rng, cfg.miss_offset);
        }
        let opening = world.drawer_opening();
        // Pull when mostly closed, push when mostly open.
        let travel = if opening < drawer.max_travel / 2.0 {
            uniform(&mut self.rng, cfg.drawer_pull).min(drawer.max_travel - opening)
        } else {
            -(opening - self.rng.random_range(0.0..0.03)).max(0.0)
        };
        let at_handle = Waypoint { pos: grasp, yaw };
        let moved = Waypoint {
            pos: grasp + pull_dir * travel,
            yaw,
        };
        let approach_height = uniform(&mut self.rng, cfg.approach_height);
        let close = uniform_frames(&mut self.rng, cfg.close_frames);
        let open = uniform_frames(&mut self.rng, cfg.open_frames);
        self.plan.extend(grasp_and_move(
            above(grasp, approach_height, yaw),
            at_handle,
            close,
            (moved, MoveStyle::Fine),
            Target::Drawer,
        ));
        self.plan.extend([
            Phase::Gripper { close: false },
            Phase::Hold { frames: open },
            Phase::Move {
                goal: above(moved.pos, approach_height, yaw),
                style: MoveStyle::Direct,
            },
        ]);
    }

    /// A point in the air, away from every object.
    fn air_point(&mut self, world: &World) -> Vector3<f64> {
        let [x0, x1, y0, y1] = self.area.region;
        let objects: Vec<Vector3<f64>> = (0..world.objects().len())
            .map(|i| world.object_pose(i).translation.vector)
            .collect();
        let mut point = Vector3::zeros();
        for _ in 0..40 {
            point = Vector3::new(
                self.rng.random_range(x0..x1),
                self.rng.random_range(y0..y1),
                uniform(&mut self.rng, AIR_HEIGHT),
            );
            if objects
                .iter()
                .all(|o| (o.xy() - point.xy()).norm() >= FREE_SPACE_CLEARANCE)
            {
                break;
            }
        }
        point
    }

    fn plan_free_space_close(&mut self, world: &World) {
        let point = self.air_point(world);
        let turn = normal(&mut self.rng) * 0.3;
        let yaw = self.grasp_yaw(self.reference.yaw + turn);
        let close = uniform_frames(&mut self.rng, self.cfg.close_frames);
        let open = uniform_frames(&mut self.rng, self.cfg.open_frames);
        self.plan.extend([
            Phase::Move {
                goal: Waypoint { pos: point, yaw },
                style: MoveStyle::Transit,
            },
            Phase::Gripper { close: true },
            Phase::Hold { frames: close },
            Phase::CheckFreeSpace,
            Phase::Gripper { close: false },
            Phase::Hold { frames: open },
        ]);
    }

    fn plan_wander(&mut self, world: &World) {
        for _ in 0..self.rng.random_range(1..=3) {
            let point = self.air_point(world);
            let turn = normal(&mut self.rng) * 0.4;
            let yaw = self.grasp_yaw(self.reference.yaw + turn);
            let pause = uniform_frames(&mut self.rng, self.cfg.hesitation_frames);
            self.plan.extend([
                Phase::Move {
                    goal: Waypoint { pos: point, yaw },
                    style: MoveStyle::Transit,
                },
                Phase::Hold {
                    frames: pause.max(1),
                },
            ]);
        }
    }
}

/// An object's footprint on the table as a bounding circle: world centre and radius.
fn footprint(world: &World, object: usize) -> (Vector3<f64>, f64) {
    let aabb = world.objects()[object].spec.aabb();
    let extents = aabb.extents();
    let centre = world.object_pose(object) * aabb.centre();
    (centre.coords, extents.xy().norm() / 2.0)
}

fn target_name(world: &World, target: Target) -> String {
    match target {
        Target::Object(i) => world.objects()[i].spec.name.clone(),
        Target::Drawer => DRAWER_TARGET.to_string(),
    }
}

/// The interaction target name of the drawer in logs and summaries.
pub const DRAWER_TARGET: &str = "drawer";
