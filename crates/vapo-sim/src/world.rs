//! The rapier world: table, Panda, objects, drawer.
//!
//! Robot design (chosen from the measurements in docs/simulator.md): the arm links and the hand
//! are kinematic bodies that follow commanded joint angles exactly; the two fingers are dynamic
//! bodies on prismatic impulse joints with a finite-gain, force-bounded position motor. This
//! runs 5-7x faster than a full multibody arm and holds friction grasps without gravity
//! compensation. The price is that the arm has no dynamics of its own and cannot be pushed back
//! by contacts, so every commanded motion is first swept against the scene
//! ([`World::limit_motion`]) and stopped at first contact of the hand or fingers.

use crate::drawer::DrawerGeometry;
use crate::math::{from_pose, to_pose, Iso, Point3, Vector3};
use crate::objects::ObjectSpec;
use crate::render::{Mesh, RenderItem};
use crate::robot::geometry::{self, Finger, FINGER_PAD_HALF_EXTENTS, MAX_OPENING_WIDTH};
use crate::robot::kinematics;
use crate::shape::{Part, Primitive};
use crate::tidy::BinConfig;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

/// Segmentation ids of the fixed scene parts; object `i` gets `OBJECT_SEG_BASE + i`.
pub mod seg {
    pub const BACKGROUND: u32 = 0;
    pub const TABLE: u32 = 1;
    pub const ROBOT: u32 = 2;
    pub const FINGERS: u32 = 3;
    pub const CABINET: u32 = 4;
    pub const DRAWER: u32 = 5;
    pub const DRAWER_HANDLE: u32 = 6;
    pub const BIN: u32 = 7;
    pub const OBJECT_SEG_BASE: u32 = 10;
}

const ROBOT_GROUP: Group = Group::GROUP_1;
const SCENE_GROUP: Group = Group::GROUP_2;

/// Physics settings. Defaults follow the authors' setup (240 Hz physics, 30 Hz control) and
/// the grasp settings measured in rapier (4 solver iterations, stiff contacts).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsConfig {
    pub physics_hz: f64,
    pub control_hz: f64,
    pub solver_iterations: usize,
    /// Contact spring frequency; rapier's default of 30 Hz lets finger pads sink 5-17 mm.
    pub contact_natural_frequency: f64,
    pub gravity: f64,
    /// Maximum grip force per finger in newtons (the real hand: 70 N continuous).
    pub grip_force: f64,
    pub table_friction: f64,
    pub finger_friction: f64,
    /// Speed of each finger while opening or closing, m/s (the real hand: up to 0.05-0.1).
    pub finger_speed: f64,
    /// rapier's merging of a compound's per-part contact manifolds into at most 4 points per
    /// contact plane. Off by default: with it, thin objects resting on several parts
    /// (screwdrivers, spatulas) jitter at up to 6 rad/s, never sleep and creep 1-5 mm in 2 s.
    pub contact_clustering: bool,
    /// The drawer's top speed along its slide, m/s: a little above the hand's (2 cm a
    /// control step at 30 Hz, 0.6 m/s), so a pull is never slowed ([`World::step_physics`]).
    pub drawer_max_speed: f64,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        Self {
            physics_hz: 240.0,
            control_hz: 30.0,
            solver_iterations: 4,
            contact_natural_frequency: 240.0,
            gravity: 9.81,
            grip_force: 70.0,
            table_friction: 0.8,
            finger_friction: 1.0,
            finger_speed: 0.1,
            contact_clustering: false,
            drawer_max_speed: 0.75,
        }
    }
}

/// The most physics steps one control step may take.
pub const MAX_SUBSTEPS: usize = 1000;

impl PhysicsConfig {
    /// Checks every setting's range (`physics.` prefixed field names).
    pub fn validate(&self) -> Result<(), String> {
        use vapo_io::range::{above, closed, count};
        // Below 1 Hz one control step is thousands of physics steps, and a run looks hung.
        closed("physics.control_hz", self.control_hz, 1.0, 1000.0)?;
        // Above 20 kHz a control step costs minutes and a run looks hung.
        above("physics.physics_hz", self.physics_hz, 0.0, 20_000.0)?;
        let substeps = self.substeps().map_err(|e| e.to_string())?;
        count(
            "physics.physics_hz / physics.control_hz",
            substeps,
            1,
            MAX_SUBSTEPS,
        )?;
        count("physics.solver_iterations", self.solver_iterations, 1, 100)?;
        above(
            "physics.drawer_max_speed",
            self.drawer_max_speed,
            0.0,
            100.0,
        )?;
        above(
            "physics.contact_natural_frequency",
            self.contact_natural_frequency,
            0.0,
            1e5,
        )?;
        // A magnitude: gravity pulls towards -z, so a negative value would lift everything.
        closed("physics.gravity", self.gravity, 0.0, 100.0)?;
        above("physics.grip_force", self.grip_force, 0.0, 10_000.0)?;
        closed("physics.table_friction", self.table_friction, 0.0, 10.0)?;
        closed("physics.finger_friction", self.finger_friction, 0.0, 10.0)?;
        above("physics.finger_speed", self.finger_speed, 0.0, 10.0)
    }

    /// Physics steps per control step (8 at 240/30 Hz).
    pub fn substeps(&self) -> Result<usize, WorldError> {
        let ratio = self.physics_hz / self.control_hz;
        let n = ratio.round();
        if !(ratio.is_finite() && n >= 1.0 && (ratio - n).abs() < 1e-9) {
            return Err(WorldError::Config(format!(
                "physics_hz ({}) must be a whole multiple of control_hz ({})",
                self.physics_hz, self.control_hz
            )));
        }
        Ok(n as usize)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("invalid physics config: {0}")]
    Config(String),
    #[error("object '{0}': {1}")]
    BadObject(String, String),
    #[error("{0}")]
    Shape(String),
    #[error("cannot mesh a part for rendering: {0}")]
    Mesh(String),
}

/// A visual: a render mesh (part pose baked in) rigidly attached to a body, or to the world
/// when `body` is None. Built once, when the part enters the world.
#[derive(Clone, Debug)]
pub struct Visual {
    pub body: Option<RigidBodyHandle>,
    pub mesh: Mesh,
    pub color: [u8; 3],
    pub seg_id: u32,
}

impl Visual {
    fn new(body: Option<RigidBodyHandle>, part: &Part, seg_id: u32) -> Result<Self, WorldError> {
        let mesh = Mesh::from_part(part).map_err(|e| WorldError::Mesh(e.to_string()))?;
        Ok(Self {
            body,
            mesh,
            color: part.color,
            seg_id,
        })
    }
}

/// An object in the world. `spec` holds ground truth (grasp regions): only the scripted
/// teleoperator, oracles and evaluation read it.
#[derive(Clone, Debug)]
pub struct PlacedObject {
    pub spec: ObjectSpec,
    pub body: RigidBodyHandle,
    pub collider: ColliderHandle,
    pub seg_id: u32,
}

/// The drawer's bodies. Opening is the drawer's travel out of the cabinet in metres.
#[derive(Clone, Debug)]
pub struct Drawer {
    pub cabinet: RigidBodyHandle,
    pub drawer: RigidBodyHandle,
    pub handle_collider: ColliderHandle,
    pub joint: ImpulseJointHandle,
    /// world_T_drawer when closed; the drawer slides along -X of the world (towards the robot).
    pub closed_pose: Iso,
    pub max_travel: f64,
    /// The handle bar's centre in the drawer frame and its axis (ground truth).
    pub handle_centre: Point3<f64>,
}

struct Arm {
    links: Vec<RigidBodyHandle>,
    hand: RigidBodyHandle,
    fingers: [RigidBodyHandle; 2],
    finger_colliders: [ColliderHandle; 2],
    finger_joints: [ImpulseJointHandle; 2],
    sweep_colliders: Vec<ColliderHandle>,
    q: [f64; 7],
    gripper_closed: bool,
    /// Each finger's motor target (travel from closed); it moves towards the commanded
    /// position at `finger_speed`, like the real hand, so fast pads never tunnel into objects.
    finger_target: f64,
}

/// The simulated world. Build it with [`World::new`], then add objects or a drawer.
pub struct World {
    physics: PhysicsWorld,
    config: PhysicsConfig,
    substeps: usize,
    arm: Arm,
    objects: Vec<PlacedObject>,
    drawer: Option<Drawer>,
    bin: Option<BinConfig>,
    visuals: Vec<Visual>,
    steps: u64,
}

/// Mass of one finger, kg (Franka's finger links weigh about 15 g; heavier pads are steadier).
const FINGER_MASS: f64 = 0.05;

/// Table top half extents (x, y) and thickness; the top surface is z = 0.
pub const TABLE_HALF_EXTENTS: [f64; 3] = [0.7, 0.75, 0.03];
/// Table centre in x: the robot base stands near its back edge.
pub const TABLE_CENTRE_X: f64 = 0.45;

/// The collision shape of a part and its pose in the part's parent frame.
fn part_shape(part: &Part) -> Result<(Pose, SharedShape), WorldError> {
    let (shape, primitive_t_shape) = part
        .shape
        .collision_shape()
        .map_err(|e| WorldError::Shape(e.to_string()))?;
    Ok((to_pose(&(part.pose * primitive_t_shape)), shape))
}

/// A collider builder for one part, posed in its parent body's frame.
fn part_collider(part: &Part) -> Result<ColliderBuilder, WorldError> {
    let (pose, shape) = part_shape(part)?;
    Ok(ColliderBuilder::new(shape).position(pose))
}

fn vec3(v: Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

impl World {
    /// A world with the table and the Panda at joint configuration `q`, gripper open.
    pub fn new(config: PhysicsConfig, q: [f64; 7]) -> Result<Self, WorldError> {
        let substeps = config.substeps()?;
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::new(0.0, 0.0, -config.gravity as f32);
        let params = &mut physics.integration_parameters;
        params.dt = (1.0 / config.physics_hz) as f32;
        params.num_solver_iterations = config.solver_iterations;
        params.contact_softness.natural_frequency = config.contact_natural_frequency as f32;
        params.contact_clustering = config.contact_clustering;

        let mut visuals = Vec::new();
        let table_pose = Iso::translation(TABLE_CENTRE_X, 0.0, -TABLE_HALF_EXTENTS[2]);
        let table_part = Part {
            shape: Primitive::Cuboid {
                half_extents: TABLE_HALF_EXTENTS,
            },
            pose: table_pose,
            color: [176, 142, 104],
        };
        let table_collider = part_collider(&table_part)?
            .friction(config.table_friction as f32)
            .collision_groups(InteractionGroups::new(
                SCENE_GROUP,
                Group::ALL,
                InteractionTestMode::And,
            ))
            .build();
        physics.colliders.insert(table_collider);
        visuals.push(Visual::new(None, &table_part, seg::TABLE)?);

        let arm = Self::build_arm(&mut physics, &mut visuals, &config, q)?;
        Ok(Self {
            physics,
            config,
            substeps,
            arm,
            objects: Vec::new(),
            drawer: None,
            bin: None,
            visuals,
            steps: 0,
        })
    }

    fn robot_groups() -> InteractionGroups {
        InteractionGroups::new(ROBOT_GROUP, SCENE_GROUP, InteractionTestMode::And)
    }

    fn scene_groups() -> InteractionGroups {
        InteractionGroups::new(SCENE_GROUP, Group::ALL, InteractionTestMode::And)
    }

    fn build_arm(
        physics: &mut PhysicsWorld,
        visuals: &mut Vec<Visual>,
        config: &PhysicsConfig,
        q: [f64; 7],
    ) -> Result<Arm, WorldError> {
        let kin = kinematics::forward(&q);
        let mut sweep_colliders = Vec::new();
        let mut add_kinematic = |physics: &mut PhysicsWorld,
                                 visuals: &mut Vec<Visual>,
                                 pose: &Iso,
                                 parts: Vec<Part>,
                                 sweep: bool|
         -> Result<RigidBodyHandle, WorldError> {
            let body = physics.bodies.insert(
                RigidBodyBuilder::kinematic_position_based()
                    .pose(to_pose(pose))
                    .build(),
            );
            for part in parts {
                let collider = part_collider(&part)?
                    .collision_groups(Self::robot_groups())
                    .build();
                let handle =
                    physics
                        .colliders
                        .insert_with_parent(collider, body, &mut physics.bodies);
                if sweep {
                    sweep_colliders.push(handle);
                }
                visuals.push(Visual::new(Some(body), &part, seg::ROBOT)?);
            }
            Ok(body)
        };
        add_kinematic(
            physics,
            visuals,
            &Iso::identity(),
            geometry::base_parts(),
            false,
        )?;
        let links = geometry::link_parts()
            .into_iter()
            .zip(kin.links.iter())
            .map(|(parts, pose)| add_kinematic(physics, visuals, pose, parts, false))
            .collect::<Result<_, _>>()?;
        let hand = add_kinematic(physics, visuals, &kin.hand, geometry::hand_parts(), true)?;

        // Fingers: dynamic pads on prismatic joints along the hand's y axis.
        let grip = config.grip_force as f32;
        let mut fingers = Vec::new();
        let mut finger_colliders = Vec::new();
        let mut finger_joints = Vec::new();
        for finger in Finger::BOTH {
            let world_t_finger = kin.hand * geometry::hand_t_finger_pad(finger, MAX_OPENING_WIDTH);
            let body = physics.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .pose(to_pose(&world_t_finger))
                    .gravity_scale(0.0)
                    .can_sleep(false)
                    .build(),
            );
            let shape = Primitive::Cuboid {
                half_extents: FINGER_PAD_HALF_EXTENTS,
            };
            let part = Part {
                shape,
                pose: Iso::identity(),
                color: geometry::FINGER_COLOR,
            };
            let collider = part_collider(&part)?
                .mass(FINGER_MASS as f32)
                .friction(config.finger_friction as f32)
                .collision_groups(Self::robot_groups())
                .build();
            let collider =
                physics
                    .colliders
                    .insert_with_parent(collider, body, &mut physics.bodies);
            visuals.push(Visual::new(Some(body), &part, seg::FINGERS)?);
            // Joint coordinate = the finger's travel from the closed position.
            let closed = geometry::hand_t_finger_pad(finger, 0.0);
            let joint = PrismaticJointBuilder::new(vec3(finger.opening_direction()))
                .local_anchor1(vec3(closed.translation.vector))
                .local_anchor2(Vector::ZERO)
                .limits([0.0, (MAX_OPENING_WIDTH / 2.0) as f32])
                .motor_model(MotorModel::ForceBased)
                .motor_position((MAX_OPENING_WIDTH / 2.0) as f32, grip / 0.02, 5.0)
                .motor_max_force(grip)
                .contacts_enabled(false)
                .build();
            finger_joints.push(physics.impulse_joints.insert(hand, body, joint, true));
            fingers.push(body);
            finger_colliders.push(collider);
            sweep_colliders.push(collider);
        }
        Ok(Arm {
            links,
            hand,
            fingers: [fingers[0], fingers[1]],
            finger_colliders: [finger_colliders[0], finger_colliders[1]],
            finger_joints: [finger_joints[0], finger_joints[1]],
            sweep_colliders,
            q,
            gripper_closed: false,
            finger_target: MAX_OPENING_WIDTH / 2.0,
        })
    }

    /// Adds a dynamic object at `world_T_object` (object frame: bottom at z = 0).
    pub fn add_object(&mut self, spec: ObjectSpec, pose: &Iso) -> Result<usize, WorldError> {
        let index = self.objects.len();
        let seg_id = seg::OBJECT_SEG_BASE + index as u32;
        let shapes = spec
            .parts
            .iter()
            .map(part_shape)
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| WorldError::BadObject(spec.name.clone(), e.to_string()))?;
        let body = self.physics.bodies.insert(
            RigidBodyBuilder::dynamic()
                .pose(to_pose(pose))
                .linear_damping(0.1)
                .angular_damping(0.1)
                .build(),
        );
        for part in &spec.parts {
            self.visuals.push(Visual::new(Some(body), part, seg_id)?);
        }
        let collider = ColliderBuilder::new(SharedShape::compound(shapes))
            .mass(spec.mass as f32)
            .friction(spec.friction as f32)
            .collision_groups(Self::scene_groups())
            .build();
        let collider =
            self.physics
                .colliders
                .insert_with_parent(collider, body, &mut self.physics.bodies);
        self.objects.push(PlacedObject {
            spec,
            body,
            collider,
            seg_id,
        });
        Ok(index)
    }

    /// Adds the cabinet with its prismatic drawer. `world_T_cabinet` places the cabinet's
    /// front-bottom-centre; the drawer opens along the cabinet's -X (towards the robot).
    pub fn add_drawer(&mut self, world_t_cabinet: &Iso) -> Result<(), WorldError> {
        let d = DrawerGeometry::default();
        let cabinet = self.physics.bodies.insert(
            RigidBodyBuilder::fixed()
                .pose(to_pose(world_t_cabinet))
                .build(),
        );
        for part in d.cabinet_parts() {
            let collider = part_collider(&part)?
                .collision_groups(Self::scene_groups())
                .build();
            self.physics
                .colliders
                .insert_with_parent(collider, cabinet, &mut self.physics.bodies);
            self.visuals
                .push(Visual::new(Some(cabinet), &part, seg::CABINET)?);
        }
        let closed_pose = world_t_cabinet * d.cabinet_t_drawer_closed();
        let drawer = self.physics.bodies.insert(
            RigidBodyBuilder::dynamic()
                .pose(to_pose(&closed_pose))
                .linear_damping(2.0)
                .angular_damping(5.0)
                .can_sleep(true)
                .build(),
        );
        let mut handle_collider = None;
        for (part, is_handle) in d.drawer_parts() {
            let collider = part_collider(&part)?
                .mass((d.drawer_mass / 6.0) as f32)
                .friction(0.9)
                .collision_groups(Self::scene_groups())
                .build();
            let handle = self.physics.colliders.insert_with_parent(
                collider,
                drawer,
                &mut self.physics.bodies,
            );
            let seg_id = if is_handle {
                handle_collider = Some(handle);
                seg::DRAWER_HANDLE
            } else {
                seg::DRAWER
            };
            self.visuals.push(Visual::new(Some(drawer), &part, seg_id)?);
        }
        let joint = PrismaticJointBuilder::new(Vector::new(-1.0, 0.0, 0.0))
            .local_anchor1(vec3(d.cabinet_t_drawer_closed().translation.vector))
            .local_anchor2(Vector::ZERO)
            .limits([0.0, d.max_travel as f32])
            .motor_velocity(0.0, d.friction_damping as f32)
            .motor_max_force(d.static_friction_force as f32)
            .contacts_enabled(false)
            .build();
        let joint = self
            .physics
            .impulse_joints
            .insert(cabinet, drawer, joint, true);
        self.drawer = Some(Drawer {
            cabinet,
            drawer,
            handle_collider: handle_collider.expect("drawer has a handle"),
            joint,
            closed_pose,
            max_travel: d.max_travel,
            handle_centre: d.handle_centre(),
        });
        Ok(())
    }

    /// Adds the tidy-up bin, a fixed open box (one per world).
    pub fn add_bin(&mut self, bin: &BinConfig) -> Result<(), WorldError> {
        if self.bin.is_some() {
            return Err(WorldError::Shape("the world has a bin already".into()));
        }
        let body = self.physics.bodies.insert(
            RigidBodyBuilder::fixed()
                .pose(to_pose(&bin.world_t_bin()))
                .build(),
        );
        for part in bin.parts() {
            let collider = part_collider(&part)?
                .friction(self.config.table_friction as f32)
                .collision_groups(Self::scene_groups())
                .build();
            self.physics
                .colliders
                .insert_with_parent(collider, body, &mut self.physics.bodies);
            self.visuals.push(Visual::new(Some(body), &part, seg::BIN)?);
        }
        self.bin = Some(*bin);
        Ok(())
    }

    pub fn bin(&self) -> Option<&BinConfig> {
        self.bin.as_ref()
    }

    /// Ground truth, for evaluation: whether object `index`'s centre of mass lies inside the
    /// bin (within its walls, below its rim). False without a bin.
    pub fn object_in_bin(&self, index: usize) -> bool {
        self.bin.as_ref().is_some_and(|bin| {
            let object = &self.objects[index];
            bin.contains(&(self.object_pose(index) * object.spec.centre_of_mass()))
        })
    }

    /// Ground truth, for evaluation: the objects still to be put away, i.e. neither in the bin
    /// nor fallen off the table (their centre of mass below the table top).
    pub fn objects_on_table(&self) -> Vec<usize> {
        (0..self.objects.len())
            .filter(|&i| {
                let com = self.object_pose(i) * self.objects[i].spec.centre_of_mass();
                !self.object_in_bin(i) && com.z > 0.0
            })
            .collect()
    }

    pub fn config(&self) -> &PhysicsConfig {
        &self.config
    }

    /// Physics steps per control step.
    pub fn substeps(&self) -> usize {
        self.substeps
    }

    /// Physics steps taken since construction.
    pub fn physics_steps(&self) -> u64 {
        self.steps
    }

    pub fn time(&self) -> f64 {
        self.steps as f64 / self.config.physics_hz
    }

    pub fn joints(&self) -> [f64; 7] {
        self.arm.q
    }

    /// world_T_tcp from the commanded (and, the arm being kinematic, actual) joints.
    pub fn tcp_pose(&self) -> Iso {
        kinematics::forward(&self.arm.q).tcp
    }

    pub fn gripper_closed(&self) -> bool {
        self.arm.gripper_closed
    }

    /// Distance between the finger pads' inner faces, 0 to 0.08 m.
    pub fn gripper_width(&self) -> f64 {
        self.arm
            .finger_joints
            .iter()
            .map(|&j| self.finger_travel(j))
            .sum::<f64>()
    }

    fn finger_travel(&self, joint: ImpulseJointHandle) -> f64 {
        let j = &self
            .physics
            .impulse_joints
            .get(joint)
            .expect("finger joint")
            .data;
        let b1 = &self.physics.bodies[self.arm.hand];
        let joint_index = self
            .arm
            .finger_joints
            .iter()
            .position(|&h| h == joint)
            .unwrap();
        let b2 = &self.physics.bodies[self.arm.fingers[joint_index]];
        let anchor1 = from_pose(b1.position()) * from_pose(&j.local_frame1);
        let anchor2 = from_pose(b2.position()) * from_pose(&j.local_frame2);
        let axis = anchor1.rotation * Vector3::x();
        (anchor2.translation.vector - anchor1.translation.vector)
            .dot(&axis)
            .max(0.0)
    }

    pub fn objects(&self) -> &[PlacedObject] {
        &self.objects
    }

    /// Ground truth: world_T_object.
    pub fn object_pose(&self, index: usize) -> Iso {
        from_pose(self.physics.bodies[self.objects[index].body].position())
    }

    pub fn drawer(&self) -> Option<&Drawer> {
        self.drawer.as_ref()
    }

    /// How far the drawer is open, in metres (0 when closed or absent).
    pub fn drawer_opening(&self) -> f64 {
        self.drawer.as_ref().map_or(0.0, |d| {
            let pose = from_pose(self.physics.bodies[d.drawer].position());
            (d.closed_pose.translation.vector - pose.translation.vector)
                .dot(&(d.closed_pose.rotation * Vector3::x()))
                .clamp(0.0, d.max_travel)
        })
    }

    /// Ground truth: world_T_drawer.
    pub fn drawer_pose(&self) -> Option<Iso> {
        self.drawer
            .as_ref()
            .map(|d| from_pose(self.physics.bodies[d.drawer].position()))
    }

    /// Every visual with its current world pose, ready for the renderer.
    pub fn render_items(&self) -> Vec<RenderItem<'_>> {
        self.visuals
            .iter()
            .map(|v| RenderItem {
                mesh: &v.mesh,
                world_T_mesh: v.body.map_or(Iso::identity(), |b| {
                    from_pose(self.physics.bodies[b].position())
                }),
                color: v.color,
                seg_id: v.seg_id,
            })
            .collect()
    }

    /// True when the object touches both finger pads: it is held (or pinched).
    pub fn object_in_grip(&self, index: usize) -> bool {
        let obj = self.objects[index].collider;
        self.arm.finger_colliders.iter().all(|&f| {
            self.physics
                .contact_pair(f, obj)
                .is_some_and(|pair| pair.has_any_active_contact())
        })
    }

    /// True when the drawer handle touches both finger pads.
    pub fn handle_in_grip(&self) -> bool {
        self.drawer.as_ref().is_some_and(|d| {
            self.arm.finger_colliders.iter().all(|&f| {
                self.physics
                    .contact_pair(f, d.handle_collider)
                    .is_some_and(|pair| pair.has_any_active_contact())
            })
        })
    }

    /// Whether the sweep lets the hand move into `collider`: an object the fingers touch (it
    /// is carried or pushed along), but of the cabinet and the drawer only the handle held in
    /// both fingers. A kinematic hand driven into the drawer box squeezes it against the
    /// cabinet, and the solver shoots it out along its slide.
    fn may_move_into(&self, handle: ColliderHandle, collider: &Collider) -> bool {
        match &self.drawer {
            Some(d)
                if collider
                    .parent()
                    .is_some_and(|b| b == d.cabinet || b == d.drawer) =>
            {
                handle == d.handle_collider && self.handle_in_grip()
            }
            _ => self.touching_fingers(handle),
        }
    }

    fn touching_fingers(&self, collider: ColliderHandle) -> bool {
        self.arm.finger_colliders.iter().any(|&f| {
            self.physics
                .contact_pair(f, collider)
                .is_some_and(|pair| pair.has_any_active_contact())
        })
    }

    /// Shortens a joint-space motion `q_from -> q_to` so that the hand and the finger pads stop
    /// at their first contact with the table, the cabinet, the drawer (but a handle they hold)
    /// or an object they do not already touch. With `slide`, a collider the hand starts in
    /// contact with stops only a motion into it, not one along it or away from it. Returns the
    /// allowed fraction of the motion in [0, 1].
    pub fn limit_motion(&self, q_from: &[f64; 7], q_to: &[f64; 7], slide: bool) -> f64 {
        let hand_from = kinematics::forward(q_from).hand;
        let hand_to = kinematics::forward(q_to).hand;
        let hand_now = from_pose(self.physics.bodies[self.arm.hand].position());
        let options = rapier3d::parry::query::ShapeCastOptions {
            max_time_of_impact: 1.0,
            target_distance: 0.0,
            stop_at_penetration: false,
            compute_impact_geometry_on_penetration: slide,
        };
        let mut fraction: f64 = 1.0;
        for &handle in &self.arm.sweep_colliders {
            let collider = &self.physics.colliders[handle];
            // The collider's pose relative to the hand now, carried along the hand's motion.
            let hand_t_collider = hand_now.inverse() * from_pose(collider.position());
            let start = hand_from * hand_t_collider;
            let end = hand_to * hand_t_collider;
            let motion = end.translation.vector - start.translation.vector;
            // Colliders the hand starts against and moves along or away from (`slide`).
            let mut passed = Vec::new();
            loop {
                let blocks = |other: ColliderHandle, c: &Collider| {
                    c.collision_groups().memberships.contains(SCENE_GROUP)
                        && !self.may_move_into(other, c)
                        && !passed.contains(&other)
                };
                let Some((other, hit)) = self.physics.cast_shape(
                    &to_pose(&start),
                    vec3(motion),
                    collider.shape(),
                    options,
                    QueryFilter::default().predicate(&blocks),
                ) else {
                    break;
                };
                let in_contact = hit.status
                    == rapier3d::parry::query::ShapeCastStatus::PenetratingOrWithinTargetDist;
                let towards = Vector3::new(
                    f64::from(hit.normal1.x),
                    f64::from(hit.normal1.y),
                    f64::from(hit.normal1.z),
                );
                if slide
                    && in_contact
                    && motion.dot(&towards) <= 0.0
                    && !self.deepens(collider.shape(), &start, &end, other)
                {
                    passed.push(other);
                    continue;
                }
                fraction = fraction.min(hit.time_of_impact as f64);
                break;
            }
        }
        // Back off a little so the next sweep does not start in contact.
        if fraction < 1.0 {
            fraction = (fraction - 0.05).max(0.0);
        }
        fraction
    }

    /// Whether `shape` moved from `start` to `end` ends deeper in the collider `other` than it
    /// began (by more than a tenth of a millimetre): a slide along a surface may leave a contact
    /// as it is, never press further in, a turn of the hand included.
    fn deepens(&self, shape: &dyn Shape, start: &Iso, end: &Iso, other: ColliderHandle) -> bool {
        let other = &self.physics.colliders[other];
        let depth = |pose: &Iso| {
            rapier3d::parry::query::contact(
                &to_pose(pose),
                shape,
                other.position(),
                other.shape(),
                0.0,
            )
            .ok()
            .flatten()
            .map_or(0.0, |c| f64::from(-c.dist).max(0.0))
        };
        depth(end) > depth(start) + 1e-4
    }

    /// One control step: moves the arm from its joints to `q_target` (linearly in joint space,
    /// over the substeps) and drives the fingers open or closed. The caller is responsible for
    /// limits and sweeping ([`crate::control`] does both).
    pub fn step_control(&mut self, q_target: &[f64; 7], close_gripper: bool) {
        self.arm.gripper_closed = close_gripper;
        let q_from = self.arm.q;
        for s in 1..=self.substeps {
            let t = s as f64 / self.substeps as f64;
            let q: [f64; 7] = std::array::from_fn(|i| q_from[i] + t * (q_target[i] - q_from[i]));
            self.set_arm_kinematic_target(&q);
            self.step_physics();
        }
        self.arm.q = *q_target;
    }

    fn set_arm_kinematic_target(&mut self, q: &[f64; 7]) {
        let kin = kinematics::forward(q);
        for (i, &link) in self.arm.links.iter().enumerate() {
            self.physics.bodies[link].set_next_kinematic_position(to_pose(&kin.links[i]));
        }
        self.physics.bodies[self.arm.hand].set_next_kinematic_position(to_pose(&kin.hand));
    }

    /// Moves the finger motors' target one physics step towards open or closed.
    fn drive_fingers(&mut self) {
        let goal = if self.arm.gripper_closed {
            0.0
        } else {
            MAX_OPENING_WIDTH / 2.0
        };
        let max_step = self.config.finger_speed / self.config.physics_hz;
        let delta = (goal - self.arm.finger_target).clamp(-max_step, max_step);
        if delta == 0.0 {
            return;
        }
        self.arm.finger_target += delta;
        let grip = self.config.grip_force as f32;
        for &j in &self.arm.finger_joints {
            let joint = self
                .physics
                .impulse_joints
                .get_mut(j, true)
                .expect("finger joint");
            joint.data.set_motor_position(
                JointAxis::LinX,
                self.arm.finger_target as f32,
                grip / 0.02,
                5.0,
            );
        }
    }

    /// One physics step; the arm holds its last kinematic target.
    pub fn step_physics(&mut self) {
        self.drive_fingers();
        let drawer_before = self
            .drawer
            .as_ref()
            .map(|d| (d.drawer, self.physics.bodies[d.drawer].translation()));
        self.physics.step();
        if let Some((drawer, before)) = drawer_before {
            self.cap_drawer_speed(drawer, before);
        }
        self.steps += 1;
    }

    /// Caps the motion of the drawer's body along its slide over the last physics step (from
    /// `before`), and its speed, at `physics.drawer_max_speed`. The sweep casts the hand's
    /// translation only, so a turning hand or a finger can still end inside the drawer, and
    /// the solver would push the drawer out along its one free axis at any speed (random
    /// actions at full scale opened it 7 cm in one control step).
    fn cap_drawer_speed(&mut self, drawer: RigidBodyHandle, before: Vector) {
        let max = self.config.drawer_max_speed as f32;
        let step = max / self.config.physics_hz as f32;
        let body = &mut self.physics.bodies[drawer];
        let axis = body.rotation() * Vector::X;
        let moved = (body.translation() - before).dot(axis);
        if moved.abs() > step {
            let excess = axis * (moved - moved.signum() * step);
            body.set_translation(body.translation() - excess, true);
        }
        let velocity = body.linvel();
        let along = velocity.dot(axis);
        if along.abs() > max {
            body.set_linvel(velocity - axis * (along - along.signum() * max), true);
        }
    }

    /// Steps physics (arm still) until every object sleeps or `max_steps` pass; returns the
    /// number of steps taken.
    pub fn settle(&mut self, max_steps: usize) -> usize {
        let q = self.arm.q;
        for n in 0..max_steps {
            if n > 10
                && self
                    .objects
                    .iter()
                    .all(|o| self.physics.bodies[o.body].is_sleeping())
            {
                return n;
            }
            self.set_arm_kinematic_target(&q);
            self.step_physics();
        }
        max_steps
    }

    /// A rigid body's pose (for tests and tools).
    pub fn body_pose(&self, body: RigidBodyHandle) -> Iso {
        from_pose(self.physics.bodies[body].position())
    }

    /// Ground truth used by evaluation: the lowest point of an object in world z (exact
    /// per convex part; the compound's own bounding box is loose once rotated).
    pub fn object_min_z(&self, index: usize) -> f64 {
        let object = &self.objects[index];
        let body = self.physics.bodies[object.body].position();
        object
            .spec
            .parts
            .iter()
            .filter_map(|part| part_shape(part).ok())
            .map(|(pose, shape)| shape.compute_aabb(&(*body * pose)).mins.z as f64)
            .fold(f64::INFINITY, f64::min)
    }

    /// Changes the colour of every visual (domain randomisation); physics is untouched.
    pub fn recolor(&mut self, mut color_of: impl FnMut([u8; 3], u32) -> [u8; 3]) {
        for visual in &mut self.visuals {
            visual.color = color_of(visual.color, visual.seg_id);
        }
    }

    /// Wakes up every body (after a teleport, for example).
    pub fn wake_all(&mut self) {
        for (_, body) in self.physics.bodies.iter_mut() {
            body.wake_up(true);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_control_rate_below_one_hertz_or_too_many_substeps_is_refused_by_name() {
        for (control_hz, physics_hz, named) in [
            (0.001, 240.0, "physics.control_hz"),
            (f64::NAN, 240.0, "physics.control_hz"),
            (1.0, 20_000.0, "physics.physics_hz / physics.control_hz"),
        ] {
            let config = PhysicsConfig {
                control_hz,
                physics_hz,
                ..PhysicsConfig::default()
            };
            let message = config.validate().unwrap_err();
            assert!(message.starts_with(named), "{message}");
        }
        let fine = PhysicsConfig {
            control_hz: 20.0,
            physics_hz: 20_000.0,
            ..PhysicsConfig::default()
        };
        assert!(fine.validate().is_ok());
    }
}
