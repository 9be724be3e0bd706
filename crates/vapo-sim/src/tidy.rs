//! The tidy-up bin: an open box standing on the table (the paper's real-world tidy-up
//! experiment puts the objects it lifts into one). Geometry only; the world turns it into a
//! fixed body and answers the ground-truth question of what lies inside.
//!
//! Frame: the bin frame sits at the centre of the bin's bottom face, Z up, its sides along the
//! frame's X and Y.

use crate::math::{pose_xy_yaw, Iso, Point3};
use crate::shape::{Part, Primitive};
use serde::{Deserialize, Serialize};

/// Thickness of the bin's floor and walls, metres.
pub const WALL_THICKNESS: f64 = 0.01;
const PLASTIC: [u8; 3] = [64, 104, 160];

/// Where the bin stands and how big it is (`scene.bin`; no bin when unset).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BinConfig {
    /// The bottom centre on the table: x, y (metres) and yaw (radians).
    pub pose: [f64; 3],
    /// Inner size: length along the bin's x, width along its y, wall height (metres).
    pub size: [f64; 3],
}

impl Default for BinConfig {
    /// A 30 x 30 cm box with 8 cm walls beside the object region, where the arm reaches it
    /// and the static camera sees it.
    fn default() -> Self {
        Self {
            pose: [0.50, -0.45, 0.0],
            size: [0.30, 0.30, 0.08],
        }
    }
}

impl BinConfig {
    /// Checks every setting's range (`scene.bin.` prefixed field names).
    pub fn validate(&self) -> Result<(), String> {
        use vapo_io::range::{above, table_pose};
        table_pose("scene.bin.pose", &self.pose)?;
        above("scene.bin.size[0]", self.size[0], 0.02, 1.0)?;
        above("scene.bin.size[1]", self.size[1], 0.02, 1.0)?;
        above("scene.bin.size[2]", self.size[2], 0.0, 0.5)
    }

    /// world_T_bin.
    pub fn world_t_bin(&self) -> Iso {
        pose_xy_yaw(self.pose[0], self.pose[1], 0.0, self.pose[2])
    }

    /// Half the outer footprint (walls included) along the bin's x and y.
    pub fn outer_half_extents(&self) -> [f64; 2] {
        [
            self.size[0] / 2.0 + WALL_THICKNESS,
            self.size[1] / 2.0 + WALL_THICKNESS,
        ]
    }

    /// Height of the rim above the table.
    pub fn rim_height(&self) -> f64 {
        self.size[2]
    }

    /// Whether the world point's xy lies over the bin, walls included.
    pub fn covers(&self, p: &Point3<f64>) -> bool {
        let local = self.world_t_bin().inverse_transform_point(p);
        let half = self.outer_half_extents();
        local.x.abs() <= half[0] && local.y.abs() <= half[1]
    }

    /// Whether the world point lies inside the bin: within its walls and below its rim.
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        let local = self.world_t_bin().inverse_transform_point(p);
        local.x.abs() <= self.size[0] / 2.0
            && local.y.abs() <= self.size[1] / 2.0
            && local.z <= self.rim_height()
    }

    /// The floor and the four walls, in the bin frame.
    pub fn parts(&self) -> Vec<Part> {
        let t = WALL_THICKNESS;
        let [length, width, height] = self.size;
        let [outer_x, outer_y] = self.outer_half_extents();
        let cuboid = |half: [f64; 3], centre: [f64; 3]| Part {
            shape: Primitive::Cuboid { half_extents: half },
            pose: Iso::translation(centre[0], centre[1], centre[2]),
            color: PLASTIC,
        };
        let wall_x = length / 2.0 + t / 2.0;
        let wall_y = width / 2.0 + t / 2.0;
        vec![
            cuboid([outer_x, outer_y, t / 2.0], [0.0, 0.0, t / 2.0]),
            cuboid(
                [t / 2.0, outer_y, height / 2.0],
                [wall_x, 0.0, height / 2.0],
            ),
            cuboid(
                [t / 2.0, outer_y, height / 2.0],
                [-wall_x, 0.0, height / 2.0],
            ),
            cuboid(
                [length / 2.0, t / 2.0, height / 2.0],
                [0.0, wall_y, height / 2.0],
            ),
            cuboid(
                [length / 2.0, t / 2.0, height / 2.0],
                [0.0, -wall_y, height / 2.0],
            ),
        ]
    }
}
