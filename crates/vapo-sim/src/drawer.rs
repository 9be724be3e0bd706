//! The cabinet and its drawer: geometry only (the world turns it into bodies and a joint).
//!
//! Frames: the cabinet frame sits at the cabinet's front-bottom-centre, +X into the cabinet,
//! Z up. The drawer frame is at the centre of the drawer's front panel (its outer face), and the
//! drawer slides along the cabinet's -X. The handle is a vertical bar standing off the front
//! panel, so a top-down gripper pinches it across Y without its hand meeting the cabinet.

use crate::math::{Iso, Point3};
use crate::shape::{Part, Primitive};

/// Sizes in metres, mass in kg; the defaults make a small bedside-table drawer.
#[derive(Clone, Debug, PartialEq)]
pub struct DrawerGeometry {
    pub depth: f64,
    pub width: f64,
    pub height: f64,
    /// Height of the drawer frame (front panel centre) above the cabinet bottom.
    pub drawer_height: f64,
    pub max_travel: f64,
    pub drawer_mass: f64,
    /// Viscous damping of the slide (motor damping with zero target velocity).
    pub friction_damping: f64,
    /// The slide's friction force bound in newtons.
    pub static_friction_force: f64,
    /// Handle bar: cross-section side, height, standoff from the front panel.
    pub handle_side: f64,
    pub handle_height: f64,
    pub handle_standoff: f64,
}

impl Default for DrawerGeometry {
    fn default() -> Self {
        Self {
            depth: 0.30,
            width: 0.36,
            height: 0.17,
            drawer_height: 0.08,
            max_travel: 0.23,
            drawer_mass: 1.0,
            friction_damping: 4.0,
            static_friction_force: 6.0,
            handle_side: 0.02,
            handle_height: 0.06,
            handle_standoff: 0.045,
        }
    }
}

const WOOD: [u8; 3] = [150, 104, 70];
const FRONT: [u8; 3] = [196, 160, 112];
const METAL: [u8; 3] = [200, 200, 210];

fn cuboid(half: [f64; 3], centre: [f64; 3], color: [u8; 3]) -> Part {
    Part {
        shape: Primitive::Cuboid { half_extents: half },
        pose: Iso::translation(centre[0], centre[1], centre[2]),
        color,
    }
}

impl DrawerGeometry {
    /// Cabinet walls (cabinet frame): top, sides, back and bottom, open at the front.
    pub fn cabinet_parts(&self) -> Vec<Part> {
        let (d, w, h, t) = (self.depth, self.width, self.height, 0.01);
        vec![
            cuboid([d / 2.0, w / 2.0, t], [d / 2.0, 0.0, h - t], WOOD),
            cuboid([d / 2.0, t, h / 2.0], [d / 2.0, w / 2.0 - t, h / 2.0], WOOD),
            cuboid(
                [d / 2.0, t, h / 2.0],
                [d / 2.0, -(w / 2.0 - t), h / 2.0],
                WOOD,
            ),
            cuboid([t, w / 2.0, h / 2.0], [d - t, 0.0, h / 2.0], WOOD),
            cuboid(
                [d / 2.0, w / 2.0 - 2.0 * t, t / 2.0],
                [d / 2.0, 0.0, t / 2.0],
                WOOD,
            ),
        ]
    }

    /// cabinet_T_drawer when the drawer is closed.
    pub fn cabinet_t_drawer_closed(&self) -> Iso {
        Iso::translation(0.0, 0.0, self.drawer_height)
    }

    /// Drawer parts (drawer frame) with a flag marking the handle bar.
    pub fn drawer_parts(&self) -> Vec<(Part, bool)> {
        let inner_w = self.width / 2.0 - 0.025;
        let box_d = self.depth / 2.0 - 0.02;
        let panel_h = self.drawer_height - 0.015;
        let s = self.handle_side / 2.0;
        let bar_x = -(self.handle_standoff + s);
        let post_len = self.handle_standoff / 2.0;
        let post_z = self.handle_height / 2.0 - 0.006;
        vec![
            (
                cuboid(
                    [0.01, self.width / 2.0 - 0.015, panel_h],
                    [0.01, 0.0, 0.0],
                    FRONT,
                ),
                false,
            ),
            (
                cuboid([box_d, inner_w, 0.005], [box_d, 0.0, -panel_h + 0.01], WOOD),
                false,
            ),
            (
                cuboid(
                    [box_d, 0.005, 0.03],
                    [box_d, inner_w, -panel_h + 0.04],
                    WOOD,
                ),
                false,
            ),
            (
                cuboid(
                    [box_d, 0.005, 0.03],
                    [box_d, -inner_w, -panel_h + 0.04],
                    WOOD,
                ),
                false,
            ),
            (
                cuboid(
                    [0.005, inner_w, 0.03],
                    [2.0 * box_d, 0.0, -panel_h + 0.04],
                    WOOD,
                ),
                false,
            ),
            (
                cuboid([s, s, self.handle_height / 2.0], [bar_x, 0.0, 0.0], METAL),
                true,
            ),
            (
                cuboid([post_len, 0.006, 0.006], [-post_len, 0.0, post_z], METAL),
                false,
            ),
            (
                cuboid([post_len, 0.006, 0.006], [-post_len, 0.0, -post_z], METAL),
                false,
            ),
        ]
    }

    /// The handle bar's centre in the drawer frame (ground truth for oracles and labels).
    pub fn handle_centre(&self) -> Point3<f64> {
        Point3::new(-(self.handle_standoff + self.handle_side / 2.0), 0.0, 0.0)
    }
}
