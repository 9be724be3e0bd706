//! Scenes: the tabletop with objects at seeded poses, and the drawer cabinet with a few
//! objects beside it; either may also hold the tidy-up bin (`scene.bin`). A scene is rebuilt
//! from scratch at every reset, so episodes are independent and the same seed gives the same
//! world.

use crate::math::{pose_xy_yaw, Iso, Point3};
use crate::objects::ObjectSpec;
use crate::robot::kinematics;
use crate::tidy::BinConfig;
use crate::world::{PhysicsConfig, World, WorldError};
use rand::seq::SliceRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SceneKind {
    Tabletop,
    Drawer,
}

vapo_io::named_by_serde!(SceneKind, "scene");

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    pub kind: SceneKind,
    /// Object selection: seen, unseen, all, a comma list of names, or OBJ paths.
    pub objects: String,
    /// Objects on the table (tabletop; the drawer scene uses up to 3).
    pub n_objects: usize,
    /// Region for object centres: [x_min, x_max, y_min, y_max].
    pub region: [f64; 4],
    /// Gap kept between object footprints, metres.
    pub clearance: f64,
    /// Physics steps allowed for objects to come to rest before the episode starts.
    pub settle_steps: usize,
    /// Where the cabinet's front-bottom-centre stands (drawer scene): x, y, yaw.
    pub cabinet: [f64; 3],
    /// The tidy-up bin ([`BinConfig`]); none unless set. Objects are placed around it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bin: Option<BinConfig>,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            kind: SceneKind::Tabletop,
            objects: "seen".into(),
            n_objects: 5,
            region: [0.33, 0.70, -0.30, 0.30],
            clearance: 0.01,
            settle_steps: 480,
            cabinet: [0.56, 0.16, 0.0],
            bin: None,
        }
    }
}

impl SceneConfig {
    /// Checks every setting's range (`scene.` prefixed field names).
    pub fn validate(&self) -> Result<(), String> {
        use vapo_io::range::{closed, count, interval, table_pose};
        count("scene.n_objects", self.n_objects, 0, 30)?;
        let [x0, x1, y0, y1] = self.region;
        interval("scene.region", &[x0, y0], &[x1, y1], 2.0)?;
        closed("scene.clearance", self.clearance, 0.0, 0.5)?;
        count("scene.settle_steps", self.settle_steps, 0, 100_000)?;
        table_pose("scene.cabinet", &self.cabinet)?;
        self.bin.as_ref().map_or(Ok(()), BinConfig::validate)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error(transparent)]
    World(#[from] WorldError),
    #[error("could not place '{0}' without overlap in {1} layouts: use fewer or smaller objects")]
    NoRoom(String, usize),
    #[error("the object selection is empty")]
    NoObjects,
}

/// The footprint of an object on the table: an oriented rectangle.
#[derive(Clone, Copy, Debug)]
struct Footprint {
    centre: [f64; 2],
    half: [f64; 2],
    yaw: f64,
}

impl Footprint {
    fn axes(&self) -> [[f64; 2]; 2] {
        let (s, c) = self.yaw.sin_cos();
        [[c, s], [-s, c]]
    }

    /// Separating-axis test between two oriented rectangles, grown by `gap`.
    fn overlaps(&self, other: &Footprint, gap: f64) -> bool {
        let d = [
            other.centre[0] - self.centre[0],
            other.centre[1] - self.centre[1],
        ];
        let (a, b) = (self.axes(), other.axes());
        a.iter().chain(b.iter()).all(|axis| {
            let project = |f: &Footprint, axes: &[[f64; 2]; 2]| {
                f.half[0] * (axes[0][0] * axis[0] + axes[0][1] * axis[1]).abs()
                    + f.half[1] * (axes[1][0] * axis[0] + axes[1][1] * axis[1]).abs()
            };
            let dist = (d[0] * axis[0] + d[1] * axis[1]).abs();
            dist < project(self, &a) + project(other, &b) + gap
        })
    }
}

const PLACEMENT_TRIES: usize = 200;
const LAYOUT_TRIES: usize = 30;

/// Seeded non-overlapping poses for `objects` (largest footprint placed first, the whole
/// layout redrawn when one object finds no room), returned in the order of `objects`.
fn place_objects(
    objects: &[ObjectSpec],
    region: [f64; 4],
    fixed: &[Footprint],
    clearance: f64,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Iso>, SceneError> {
    let shapes: Vec<([f64; 2], [f64; 2])> = objects
        .iter()
        .map(|spec| {
            let aabb = spec.aabb();
            let (extents, middle) = (aabb.extents(), aabb.centre());
            ([extents.x / 2.0, extents.y / 2.0], [middle.x, middle.y])
        })
        .collect();
    let mut order: Vec<usize> = (0..objects.len()).collect();
    order.sort_by(|&a, &b| {
        let area = |i: usize| shapes[i].0[0] * shapes[i].0[1];
        area(b).total_cmp(&area(a))
    });
    let mut stuck = String::new();
    for _ in 0..LAYOUT_TRIES {
        let mut placed = fixed.to_vec();
        let mut poses = vec![Iso::identity(); objects.len()];
        let mut complete = true;
        for &i in &order {
            let (half, offset) = shapes[i];
            let found = (0..PLACEMENT_TRIES).find_map(|_| {
                let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
                let x = rng.random_range(region[0]..region[1]);
                let y = rng.random_range(region[2]..region[3]);
                let (s, c) = yaw.sin_cos();
                let centre = [
                    x + c * offset[0] - s * offset[1],
                    y + s * offset[0] + c * offset[1],
                ];
                let footprint = Footprint { centre, half, yaw };
                (!placed.iter().any(|p| p.overlaps(&footprint, clearance)))
                    .then_some((footprint, pose_xy_yaw(x, y, 0.001, yaw)))
            });
            match found {
                Some((footprint, pose)) => {
                    placed.push(footprint);
                    poses[i] = pose;
                }
                None => {
                    stuck = objects[i].name.clone();
                    complete = false;
                    break;
                }
            }
        }
        if complete {
            return Ok(poses);
        }
    }
    Err(SceneError::NoRoom(stuck, LAYOUT_TRIES))
}

/// Draws the objects of one scene from a pool: `n_objects` of them (3 at most beside the
/// drawer), without replacement, in random order.
pub fn draw_objects(
    cfg: &SceneConfig,
    pool: &[ObjectSpec],
    rng: &mut ChaCha8Rng,
) -> Vec<ObjectSpec> {
    let count = match cfg.kind {
        SceneKind::Tabletop => cfg.n_objects,
        SceneKind::Drawer => cfg.n_objects.min(3),
    };
    let mut chosen: Vec<ObjectSpec> = pool.to_vec();
    chosen.shuffle(rng);
    chosen.truncate(count);
    chosen
}

/// Builds the scene's world: table, robot at home, `objects` (object `i` of the world is
/// `objects[i]`) at seeded poses, and the drawer; settled.
pub fn build(
    cfg: &SceneConfig,
    physics: &PhysicsConfig,
    objects: &[ObjectSpec],
    rng: &mut ChaCha8Rng,
) -> Result<World, SceneError> {
    if objects.is_empty() && cfg.kind == SceneKind::Tabletop {
        return Err(SceneError::NoObjects);
    }
    let mut world = World::new(physics.clone(), kinematics::HOME_Q)?;
    let mut placed: Vec<Footprint> = Vec::new();
    let region = match cfg.kind {
        SceneKind::Tabletop => cfg.region,
        SceneKind::Drawer => {
            let [x, y, yaw] = cfg.cabinet;
            world.add_drawer(&pose_xy_yaw(x, y, 0.0, yaw))?;
            let d = crate::drawer::DrawerGeometry::default();
            placed.push(Footprint {
                centre: [x + d.depth / 2.0 - 0.12, y],
                half: [d.depth / 2.0 + 0.12, d.width / 2.0],
                yaw,
            });
            [cfg.region[0], cfg.region[1], cfg.region[2], y - 0.2]
        }
    };
    if let Some(bin) = &cfg.bin {
        world.add_bin(bin)?;
        placed.push(Footprint {
            centre: [bin.pose[0], bin.pose[1]],
            half: bin.outer_half_extents(),
            yaw: bin.pose[2],
        });
    }
    let poses = place_objects(objects, region, &placed, cfg.clearance, rng)?;
    for (spec, pose) in objects.iter().zip(&poses) {
        world.add_object(spec.clone(), pose)?;
    }
    world.settle(cfg.settle_steps);
    Ok(world)
}

/// A ground-truth description of a scene, for recordings and evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneDescription {
    pub kind: SceneKind,
    pub objects: Vec<ObjectPlacement>,
    pub drawer_opening: Option<f64>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectPlacement {
    pub name: String,
    pub position: [f64; 3],
    pub quat_xyzw: [f64; 4],
}

/// Ground truth: where everything is now.
pub fn describe(world: &World, kind: SceneKind) -> SceneDescription {
    let objects = (0..world.objects().len())
        .map(|i| {
            let pose: Iso = world.object_pose(i);
            let p: Point3<f64> = pose.translation.vector.into();
            ObjectPlacement {
                name: world.objects()[i].spec.name.clone(),
                position: [p.x, p.y, p.z],
                quat_xyzw: crate::math::quat_xyzw(&pose.rotation),
            }
        })
        .collect();
    SceneDescription {
        kind,
        objects,
        drawer_opening: world.drawer().map(|_| world.drawer_opening()),
    }
}
