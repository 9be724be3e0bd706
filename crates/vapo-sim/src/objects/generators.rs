//! Procedural generators, one per object family. Each takes real-world proportions (metres) and
//! builds a [`Design`] with its functional grasp regions; the library instantiates them.
//!
//! Straight tools are laid out along +x with their centre line at z = 0 and lying on their side;
//! [`Design::finish`] then lets them settle (a screwdriver tilts onto its shaft tip, a knife
//! onto its blade tip) and moves them onto the table.

use std::f64::consts::PI;

use super::design::{Design, Ring, RingLevel, Section};
use crate::math::{Point3, UnitQuaternion, Vector3};

pub(crate) type Rgb = [u8; 3];

pub(crate) const STEEL: Rgb = [172, 175, 182];
pub(crate) const DARK_STEEL: Rgb = [92, 94, 100];
pub(crate) const BLACK: Rgb = [32, 32, 34];

/// Fraction of the smaller side cut off the corners of handle cross-sections.
const HANDLE_CHAMFER: f64 = 0.15;

/// One piece of a straight tool (handle, ferrule, shaft, blade), lofted along +x.
struct Piece {
    length: f64,
    start: Section,
    end: Section,
    color: Rgb,
}

impl Piece {
    fn new(length: f64, start: Section, end: Section, color: Rgb) -> Piece {
        Piece {
            length,
            start,
            end,
            color,
        }
    }

    fn uniform(length: f64, section: Section, color: Rgb) -> Piece {
        Piece::new(length, section, section, color)
    }
}

/// Lofts `pieces` end to end along +x from `x0`; returns the x where each piece starts.
fn lay_out(design: &mut Design, x0: f64, pieces: &[Piece]) -> Vec<f64> {
    let mut x = x0;
    pieces
        .iter()
        .map(|piece| {
            let start = x;
            x += piece.length;
            design.loft(
                Point3::new(start, 0.0, 0.0),
                Point3::new(x, 0.0, 0.0),
                &piece.start,
                &piece.end,
                piece.color,
            );
            start
        })
        .collect()
}

/// Marks the middle of a straight piece along x as a grasp region covering 80 % of it.
fn grasp_piece(design: &mut Design, piece: &Piece, start_x: f64) {
    design.region(
        Point3::new(start_x + piece.length / 2.0, 0.0, 0.0),
        Vector3::x(),
        0.4 * piece.length,
        0.5 * (piece.start.width() + piece.end.width()),
    );
}

/// The tip of a screwdriver.
#[derive(Clone, Copy, Debug)]
pub(crate) enum ScrewdriverTip {
    /// A flat blade of this width.
    Flat { width: f64 },
    /// A cross (Phillips) point.
    Phillips,
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct ScrewdriverParams {
    pub handle_length: f64,
    /// Circumradius of the anti-roll polygonal handle.
    pub handle_radius: f64,
    pub handle_sides: usize,
    pub shaft_length: f64,
    pub shaft_radius: f64,
    pub tip: ScrewdriverTip,
    pub handle_color: Rgb,
}

/// A screwdriver: polygonal handle (grasped), tapered neck, round steel shaft and tip.
pub(crate) fn screwdriver(p: &ScrewdriverParams) -> Design {
    let handle = Section::polygon(p.handle_sides, p.handle_radius);
    let shaft = Section::round(p.shaft_radius);
    let tip = match p.tip {
        ScrewdriverTip::Flat { width } => {
            Piece::new(0.012, shaft, Section::rect(width, 0.0015, 0.0), STEEL)
        }
        ScrewdriverTip::Phillips => Piece::new(
            0.009,
            shaft,
            Section::polygon(4, 0.25 * p.shaft_radius),
            STEEL,
        ),
    };
    let pieces = [
        Piece::new(
            0.1 * p.handle_length,
            Section::polygon(p.handle_sides, 0.85 * p.handle_radius),
            handle,
            p.handle_color,
        ),
        Piece::uniform(0.75 * p.handle_length, handle, p.handle_color),
        Piece::new(
            0.15 * p.handle_length,
            handle,
            Section::round(0.45 * p.handle_radius),
            p.handle_color,
        ),
        Piece::uniform(p.shaft_length, shaft, STEEL),
        tip,
    ];
    let mut design = Design::default();
    let starts = lay_out(&mut design, 0.0, &pieces);
    grasp_piece(&mut design, &pieces[1], starts[1]);
    design
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct MarkerParams {
    pub body_length: f64,
    /// Circumradius of the hexagonal barrel.
    pub body_radius: f64,
    pub cap_length: f64,
    pub cap_radius: f64,
    pub body_color: Rgb,
    pub cap_color: Rgb,
}

/// A capped marker: hexagonal barrel (grasped) and a round cap.
pub(crate) fn marker(p: &MarkerParams) -> Design {
    let barrel = Section::polygon(6, p.body_radius);
    let cap = Section::round(p.cap_radius);
    let pieces = [
        Piece::new(
            0.004,
            Section::polygon(6, 0.85 * p.body_radius),
            barrel,
            p.body_color,
        ),
        Piece::uniform(p.body_length, barrel, p.body_color),
        Piece::uniform(0.85 * p.cap_length, cap, p.cap_color),
        Piece::new(
            0.15 * p.cap_length,
            cap,
            Section::round(0.7 * p.cap_radius),
            p.cap_color,
        ),
    ];
    let mut design = Design::default();
    let starts = lay_out(&mut design, 0.0, &pieces);
    grasp_piece(&mut design, &pieces[1], starts[1]);
    design
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct FlashlightParams {
    pub tail_length: f64,
    pub body_length: f64,
    pub body_radius: f64,
    pub head_length: f64,
    /// Circumradius of the polygonal (anti-roll) bezel.
    pub head_radius: f64,
    pub head_sides: usize,
    pub body_color: Rgb,
    pub head_color: Rgb,
}

/// A flashlight: tail cap, round body (grasped), flared head with a polygonal bezel.
pub(crate) fn flashlight(p: &FlashlightParams) -> Design {
    let body = Section::round(p.body_radius);
    let bezel = Section::polygon(p.head_sides, p.head_radius);
    let pieces = [
        Piece::uniform(
            p.tail_length,
            Section::round(1.08 * p.body_radius),
            p.body_color,
        ),
        Piece::uniform(p.body_length, body, p.body_color),
        Piece::new(0.5 * p.head_length, body, bezel, p.head_color),
        Piece::uniform(0.5 * p.head_length, bezel, p.head_color),
    ];
    let mut design = Design::default();
    let starts = lay_out(&mut design, 0.0, &pieces);
    grasp_piece(&mut design, &pieces[1], starts[1]);
    design
}

/// A flat tool: handle, collar (bolster, ferrule, neck or nose) and a blade lying flat.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BladedToolParams {
    pub handle_length: f64,
    /// In the blade's plane: what the fingers close on.
    pub handle_width: f64,
    /// Perpendicular to the blade's plane: vertical when the tool lies flat.
    pub handle_height: f64,
    /// Size of the butt relative to the handle's front end.
    pub butt_scale: f64,
    pub collar_length: f64,
    pub collar_width: f64,
    pub collar_height: f64,
    pub blade_length: f64,
    pub blade_root_width: f64,
    pub blade_tip_width: f64,
    pub blade_root_thickness: f64,
    pub blade_tip_thickness: f64,
    /// The blade's back edge continues the handle's edge (a knife) instead of the blade being
    /// centred on the handle (a spatula, a brush).
    pub spine_aligned: bool,
    pub handle_color: Rgb,
    pub collar_color: Rgb,
    pub blade_color: Rgb,
}

/// Knives, spatulas, putty knives, paint brushes and box cutters: the handle is grasped.
pub(crate) fn bladed_tool(p: &BladedToolParams) -> Design {
    let handle = Section::rect(p.handle_width, p.handle_height, HANDLE_CHAMFER);
    let blade_offset = |width: f64| {
        if p.spine_aligned {
            0.5 * (p.handle_width - width)
        } else {
            0.0
        }
    };
    let pieces = [
        Piece::new(
            p.handle_length,
            Section::rect(
                p.butt_scale * p.handle_width,
                p.butt_scale * p.handle_height,
                HANDLE_CHAMFER,
            ),
            handle,
            p.handle_color,
        ),
        Piece::new(
            p.collar_length,
            handle,
            Section::rect(p.collar_width, p.collar_height, 0.2),
            p.collar_color,
        ),
        Piece::new(
            p.blade_length,
            Section::rect(p.blade_root_width, p.blade_root_thickness, 0.0)
                .shifted(blade_offset(p.blade_root_width), 0.0),
            Section::rect(p.blade_tip_width, p.blade_tip_thickness, 0.0)
                .shifted(blade_offset(p.blade_tip_width), 0.0),
            p.blade_color,
        ),
    ];
    let mut design = Design::default();
    lay_out(&mut design, 0.0, &pieces);
    // The butt is larger or smaller than the front: grasp the handle's average section.
    design.region(
        Point3::new(p.handle_length / 2.0, 0.0, 0.0),
        Vector3::x(),
        0.4 * p.handle_length,
        0.5 * (1.0 + p.butt_scale) * pieces[0].end.width(),
    );
    design
}

/// A rubber or plastic sleeve over the end of a hammer handle.
#[derive(Clone, Copy, Debug)]
pub(crate) struct GripParams {
    pub length: f64,
    pub width: f64,
    pub thickness: f64,
    pub color: Rgb,
}

/// Hammer heads; each lies with its long axis along y, perpendicular to the handle.
#[derive(Clone, Copy, Debug)]
pub(crate) enum HammerHead {
    Claw {
        face_radius: f64,
        face_length: f64,
        claw_length: f64,
    },
    BallPeen {
        face_radius: f64,
        face_length: f64,
        peen_radius: f64,
        neck_length: f64,
    },
    /// A cylindrical rubber mallet head.
    Mallet { radius: f64, length: f64 },
    /// An octagonal club (lump) hammer head.
    Club { radius: f64, length: f64 },
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct HammerParams {
    /// From the head's centre to the handle's end.
    pub handle_length: f64,
    /// In the swing plane (horizontal when the hammer lies on its side): the grasp width.
    pub handle_width: f64,
    /// Perpendicular to the swing plane (vertical when lying).
    pub handle_thickness: f64,
    pub grip: Option<GripParams>,
    pub head: HammerHead,
    pub handle_color: Rgb,
    pub head_color: Rgb,
}

/// Builds a hammer head centred on the origin; returns how far it reaches along +x (where the
/// handle emerges).
fn hammer_head(design: &mut Design, head: &HammerHead, color: Rgb) -> f64 {
    let along_y = |y: f64| Point3::new(0.0, y, 0.0);
    match *head {
        HammerHead::Claw {
            face_radius: r,
            face_length,
            claw_length,
        } => {
            design.cuboid(
                Point3::origin(),
                [0.9 * r, r, r],
                UnitQuaternion::identity(),
                color,
            );
            design.cylinder(along_y(0.0), along_y(face_length), r, color);
            design.cylinder(
                along_y(face_length),
                along_y(face_length + 0.006),
                1.08 * r,
                color,
            );
            design.loft(
                along_y(-0.5 * r),
                Point3::new(0.35 * claw_length, -claw_length, 0.0),
                &Section::rect(1.8 * r, 2.0 * r, 0.2),
                &Section::rect(0.5 * r, 1.6 * r, 0.2),
                color,
            );
            0.9 * r
        }
        HammerHead::BallPeen {
            face_radius: r,
            face_length,
            peen_radius,
            neck_length,
        } => {
            design.cuboid(
                Point3::origin(),
                [0.9 * r, r, r],
                UnitQuaternion::identity(),
                color,
            );
            design.cylinder(along_y(0.0), along_y(face_length), r, color);
            design.cylinder(along_y(0.0), along_y(-neck_length), 0.65 * r, color);
            design.ball(along_y(-neck_length), peen_radius, color);
            0.9 * r
        }
        HammerHead::Mallet { radius, length } => {
            design.cylinder(along_y(-length / 2.0), along_y(length / 2.0), radius, color);
            radius
        }
        HammerHead::Club { radius, length } => {
            let section = Section::polygon(8, radius);
            design.loft(
                along_y(-length / 2.0),
                along_y(length / 2.0),
                &section,
                &section,
                color,
            );
            radius * (PI / 8.0).cos()
        }
    }
}

/// A hammer lying on its side: head along y, handle along +x; the bare handle between the head
/// and the grip is grasped.
pub(crate) fn hammer(p: &HammerParams) -> Design {
    let mut design = Design::default();
    let head_reach = hammer_head(&mut design, &p.head, p.head_color);
    let handle = Section::rect(p.handle_width, p.handle_thickness, HANDLE_CHAMFER);
    let (grip_length, end_piece) = match p.grip {
        Some(grip) => (
            grip.length,
            Piece::new(
                grip.length,
                Section::rect(grip.width, grip.thickness, 0.35),
                Section::rect(1.05 * grip.width, 1.05 * grip.thickness, 0.35),
                grip.color,
            ),
        ),
        None => {
            let flare = 0.1 * p.handle_length;
            (
                flare,
                Piece::new(
                    flare,
                    handle,
                    Section::rect(
                        1.1 * p.handle_width,
                        1.1 * p.handle_thickness,
                        HANDLE_CHAMFER,
                    ),
                    p.handle_color,
                ),
            )
        }
    };
    let bare = Piece::uniform(p.handle_length - grip_length, handle, p.handle_color);
    lay_out(&mut design, 0.0, &[bare, end_piece]);
    let exposed = p.handle_length - grip_length - head_reach;
    design.region(
        Point3::new(head_reach + exposed / 2.0, 0.0, 0.0),
        Vector3::x(),
        0.4 * exposed,
        p.handle_width,
    );
    design
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct DrillParams {
    pub barrel_length: f64,
    pub barrel_radius: f64,
    pub chuck_length: f64,
    pub chuck_radius: f64,
    /// Drill bit (length, radius), if one is fitted.
    pub bit: Option<(f64, f64)>,
    /// Exposed length of the pistol grip between the barrel and the battery.
    pub grip_length: f64,
    /// Front to back: what the fingers close on when the drill lies on its side.
    pub grip_width: f64,
    /// Side to side: vertical when lying.
    pub grip_thickness: f64,
    /// Backward lean of the grip from the vertical (rad).
    pub grip_rake: f64,
    /// Battery pack size (front-back, up-down, side-side).
    pub battery: [f64; 3],
    pub body_color: Rgb,
    pub grip_color: Rgb,
    pub battery_color: Rgb,
}

/// A cordless pistol drill lying on its side (its side-to-side axis vertical): the barrel runs
/// along +x, the grip hangs towards -y. Grasp regions: the grip, then the barrel.
pub(crate) fn power_drill(p: &DrillParams) -> Design {
    let mut design = Design::default();
    let r = p.barrel_radius;
    let front = 0.5 * p.barrel_length;
    design.cylinder(
        Point3::new(-front, 0.0, 0.0),
        Point3::new(front, 0.0, 0.0),
        r,
        p.body_color,
    );
    design.ball(Point3::new(-front, 0.0, 0.0), 0.95 * r, p.body_color);
    let chuck_end = front + p.chuck_length;
    design.loft(
        Point3::new(front, 0.0, 0.0),
        Point3::new(chuck_end, 0.0, 0.0),
        &Section::round(p.chuck_radius),
        &Section::round(0.8 * p.chuck_radius),
        BLACK,
    );
    if let Some((length, radius)) = p.bit {
        design.cylinder(
            Point3::new(chuck_end, 0.0, 0.0),
            Point3::new(chuck_end + length, 0.0, 0.0),
            radius,
            STEEL,
        );
    }
    // The grip starts inside the barrel and sinks 1 cm into the battery.
    let grip_top = Point3::new(-0.15 * p.barrel_length, -0.5 * r, 0.0);
    let down = Vector3::new(-p.grip_rake.sin(), -p.grip_rake.cos(), 0.0);
    let sink = 0.01;
    let exposed_from = 0.5 * r / p.grip_rake.cos();
    let exposed_to = exposed_from + p.grip_length;
    let grip_bottom = grip_top + down * (exposed_to + sink);
    let grip = Section::rect(p.grip_width, p.grip_thickness, HANDLE_CHAMFER);
    design.loft(grip_top, grip_bottom, &grip, &grip, p.grip_color);
    let trigger_from = grip_top + down * exposed_from;
    design.loft(
        trigger_from,
        trigger_from + down * 0.022,
        &Section::rect(0.012, 0.5 * p.grip_thickness, 0.2).shifted(0.5 * p.grip_width + 0.005, 0.0),
        &Section::rect(0.012, 0.5 * p.grip_thickness, 0.2).shifted(0.5 * p.grip_width + 0.003, 0.0),
        BLACK,
    );
    let [bx, by, bz] = p.battery;
    design.cuboid(
        Point3::new(
            grip_bottom.x + 0.15 * bx,
            grip_bottom.y + sink * p.grip_rake.cos() - 0.5 * by,
            0.0,
        ),
        [0.5 * bx, 0.5 * by, 0.5 * bz],
        UnitQuaternion::identity(),
        p.battery_color,
    );
    let exposed_mid = 0.5 * (exposed_from + exposed_to);
    design.region(
        grip_top + down * exposed_mid,
        down,
        0.35 * p.grip_length,
        p.grip_width,
    );
    design.region(
        Point3::new(0.25 * p.barrel_length, 0.0, 0.0),
        Vector3::x(),
        0.2 * p.barrel_length,
        2.0 * r,
    );
    design
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct PanParams {
    pub base_radius: f64,
    pub rim_radius: f64,
    pub wall_height: f64,
    pub wall_thickness: f64,
    pub base_thickness: f64,
    pub handle_length: f64,
    pub handle_width: f64,
    pub handle_thickness: f64,
    /// Upward tilt of the handle (rad): the handle leaves the rim and rises, so it is clear of
    /// the table.
    pub handle_pitch: f64,
    /// A cast-iron skillet's short helper handle opposite the main one.
    pub helper_handle_length: Option<f64>,
    pub body_color: Rgb,
    pub handle_color: Rgb,
}

/// Wall segments of pans and bowls.
const VESSEL_SEGMENTS: usize = 16;

/// A frying pan standing on its base, handle along +x; the handle near the pan is grasped.
pub(crate) fn frying_pan(p: &PanParams) -> Design {
    let mut design = Design::default();
    design.cylinder(
        Point3::origin(),
        Point3::new(0.0, 0.0, p.base_thickness),
        p.base_radius - 0.5 * p.wall_thickness,
        p.body_color,
    );
    design.ring(
        &Ring {
            centre: Point3::origin(),
            segments: VESSEL_SEGMENTS,
            phase: 0.0,
            bottom: RingLevel {
                z: 0.0,
                inner: [p.base_radius - p.wall_thickness; 2],
                outer: [p.base_radius; 2],
            },
            top: RingLevel {
                z: p.wall_height,
                inner: [p.rim_radius - p.wall_thickness; 2],
                outer: [p.rim_radius; 2],
            },
        },
        p.body_color,
    );
    let overlap = 0.01;
    let start = Point3::new(
        p.rim_radius - overlap,
        0.0,
        p.wall_height - 0.5 * p.handle_thickness - 0.004,
    );
    let along = Vector3::new(p.handle_pitch.cos(), 0.0, p.handle_pitch.sin());
    design.loft(
        start,
        start + along * p.handle_length,
        &Section::rect(p.handle_width, p.handle_thickness, HANDLE_CHAMFER),
        &Section::rect(p.handle_width, 0.85 * p.handle_thickness, HANDLE_CHAMFER),
        p.handle_color,
    );
    if let Some(length) = p.helper_handle_length {
        let z = p.wall_height - 0.012;
        design.loft(
            Point3::new(-(p.rim_radius - overlap), 0.0, z),
            Point3::new(-(p.rim_radius + length), 0.0, z),
            &Section::rect(0.04, 0.01, 0.3),
            &Section::rect(0.03, 0.01, 0.3),
            p.handle_color,
        );
    }
    design.region(
        start + along * (overlap + 0.3 * (p.handle_length - overlap)),
        along,
        0.2 * p.handle_length,
        p.handle_width,
    );
    design
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct BowlParams {
    pub base_radius: f64,
    pub rim_radius: f64,
    pub height: f64,
    pub wall_thickness: f64,
    pub base_thickness: f64,
    pub color: Rgb,
}

/// How far below the rim a bowl is pinched.
const BOWL_GRASP_DEPTH: f64 = 0.012;
/// Extra width over the wall's thickness so that one finger passes inside, one outside.
const BOWL_GRASP_MARGIN: f64 = 0.01;

/// A bowl with a flared wall; four grasp regions on the rim wall, 90° apart.
pub(crate) fn bowl(p: &BowlParams) -> Design {
    let mut design = Design::default();
    design.cylinder(
        Point3::origin(),
        Point3::new(0.0, 0.0, p.base_thickness),
        p.base_radius - 0.5 * p.wall_thickness,
        p.color,
    );
    let wall = Ring {
        centre: Point3::origin(),
        segments: VESSEL_SEGMENTS,
        phase: 0.0,
        bottom: RingLevel {
            z: 0.0,
            inner: [p.base_radius - p.wall_thickness; 2],
            outer: [p.base_radius; 2],
        },
        top: RingLevel {
            z: p.height,
            inner: [p.rim_radius - p.wall_thickness; 2],
            outer: [p.rim_radius; 2],
        },
    };
    design.ring(&wall, p.color);
    for quarter in 0..4 {
        let segment = quarter * VESSEL_SEGMENTS / 4;
        let (centre, thickness) = wall.wall_midpoint(segment, p.height - BOWL_GRASP_DEPTH);
        let tangent = Vector3::new(-centre.y, centre.x, 0.0);
        design.region(centre, tangent, 0.01, thickness + BOWL_GRASP_MARGIN);
    }
    design
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct DustPanParams {
    /// Side to side (y).
    pub width: f64,
    /// Front lip to back wall (x).
    pub depth: f64,
    pub wall_height: f64,
    /// Height of the side walls at the front lip.
    pub lip_height: f64,
    pub floor_thickness: f64,
    pub wall_thickness: f64,
    pub handle_length: f64,
    pub handle_width: f64,
    pub handle_thickness: f64,
    pub handle_pitch: f64,
    pub body_color: Rgb,
    pub handle_color: Rgb,
}

/// A hand dust pan: floor, back wall, sloping side walls and a handle rising from the back wall
/// towards -x; the handle is grasped.
pub(crate) fn dust_pan(p: &DustPanParams) -> Design {
    let mut design = Design::default();
    let (half_depth, half_width) = (0.5 * p.depth, 0.5 * p.width);
    design.cuboid(
        Point3::new(0.0, 0.0, 0.5 * p.floor_thickness),
        [half_depth, half_width, 0.5 * p.floor_thickness],
        UnitQuaternion::identity(),
        p.body_color,
    );
    design.cuboid(
        Point3::new(
            -half_depth + 0.5 * p.wall_thickness,
            0.0,
            0.5 * p.wall_height,
        ),
        [0.5 * p.wall_thickness, half_width, 0.5 * p.wall_height],
        UnitQuaternion::identity(),
        p.body_color,
    );
    for side in [-1.0, 1.0] {
        let points: Vec<Point3<f64>> = [half_width, half_width - p.wall_thickness]
            .iter()
            .flat_map(|&y| {
                let y = side * y;
                [
                    Point3::new(-half_depth, y, 0.0),
                    Point3::new(-half_depth, y, p.wall_height),
                    Point3::new(half_depth, y, 0.0),
                    Point3::new(half_depth, y, p.lip_height),
                ]
            })
            .collect();
        design.hull(&points, p.body_color);
    }
    let start = Point3::new(
        -half_depth + 0.5 * p.wall_thickness,
        0.0,
        p.wall_height - 0.5 * p.handle_thickness - 0.003,
    );
    let along = Vector3::new(-p.handle_pitch.cos(), 0.0, p.handle_pitch.sin());
    design.loft(
        start,
        start + along * p.handle_length,
        &Section::rect(p.handle_width, p.handle_thickness, HANDLE_CHAMFER),
        &Section::rect(p.handle_width, 0.9 * p.handle_thickness, HANDLE_CHAMFER),
        p.handle_color,
    );
    design.region(
        start + along * (0.5 * p.handle_length),
        along,
        0.3 * p.handle_length,
        p.handle_width,
    );
    design
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct RacketParams {
    pub head_length: f64,
    pub head_width: f64,
    /// Frame cross-section in the string plane.
    pub frame_width: f64,
    /// Frame cross-section perpendicular to the string plane (vertical when lying).
    pub frame_height: f64,
    pub throat_length: f64,
    pub handle_length: f64,
    pub handle_width: f64,
    pub handle_height: f64,
    pub frame_color: Rgb,
    pub string_color: Rgb,
    pub grip_color: Rgb,
}

/// A racket lying flat: octagonal handle along +x (grasped), a two-armed throat and an
/// elliptical head with a string bed.
pub(crate) fn tennis_racket(p: &RacketParams) -> Design {
    let mut design = Design::default();
    let butt = 0.008;
    let handle = Section::rect(p.handle_width, p.handle_height, HANDLE_CHAMFER);
    let pieces = [
        Piece::uniform(
            butt,
            Section::rect(1.1 * p.handle_width, 1.1 * p.handle_height, HANDLE_CHAMFER),
            p.grip_color,
        ),
        Piece::uniform(p.handle_length - butt, handle, p.grip_color),
    ];
    let starts = lay_out(&mut design, 0.0, &pieces);
    grasp_piece(&mut design, &pieces[1], starts[1]);
    let (a, b) = (0.5 * p.head_length, 0.5 * p.head_width);
    let head_centre = Point3::new(p.handle_length + p.throat_length + a, 0.0, 0.0);
    let frame = Ring {
        centre: head_centre,
        segments: 16,
        phase: 0.0,
        bottom: RingLevel {
            z: -0.5 * p.frame_height,
            inner: [a - p.frame_width, b - p.frame_width],
            outer: [a, b],
        },
        top: RingLevel {
            z: 0.5 * p.frame_height,
            inner: [a - p.frame_width, b - p.frame_width],
            outer: [a, b],
        },
    };
    design.ring(&frame, p.frame_color);
    let strings: Vec<Point3<f64>> = frame
        .inner_outline(-0.001)
        .into_iter()
        .chain(frame.inner_outline(0.001))
        .collect();
    design.hull(&strings, p.string_color);
    let frame_section = Section::rect(p.frame_width, p.frame_height, 0.2);
    for side in [-1.0, 1.0] {
        let angle = PI - side * 0.55;
        let on_frame = head_centre
            + Vector3::new(
                (a - 0.5 * p.frame_width) * angle.cos(),
                (b - 0.5 * p.frame_width) * angle.sin(),
                0.0,
            );
        design.loft(
            Point3::new(p.handle_length - 0.005, side * 0.3 * p.handle_width, 0.0),
            on_frame,
            &frame_section,
            &frame_section,
            p.frame_color,
        );
    }
    design
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct CanOpenerParams {
    pub arm_length: f64,
    pub arm_width: f64,
    pub arm_height: f64,
    /// Gap between the two arms at their ends (they touch at the head).
    pub arm_gap: f64,
    /// Head block size (x, y, z).
    pub head: [f64; 3],
    pub key_radius: f64,
    pub key_height: f64,
    pub wing_span: f64,
    pub arm_color: Rgb,
    pub head_color: Rgb,
}

/// A manual can opener lying flat: head block with the turning key on top, two arms along +x
/// that are grasped together.
pub(crate) fn can_opener(p: &CanOpenerParams) -> Design {
    let mut design = Design::default();
    let [hx, hy, hz] = p.head;
    design.cuboid(
        Point3::origin(),
        [0.5 * hx, 0.5 * hy, 0.5 * hz],
        UnitQuaternion::identity(),
        p.head_color,
    );
    let stem_top = 0.5 * hz + p.key_height;
    design.cylinder(
        Point3::new(0.0, 0.0, 0.5 * hz),
        Point3::new(0.0, 0.0, stem_top),
        p.key_radius,
        p.head_color,
    );
    design.cuboid(
        Point3::new(0.0, 0.0, stem_top + 0.009),
        [0.004, 0.5 * p.wing_span, 0.009],
        UnitQuaternion::identity(),
        p.head_color,
    );
    let arm = Section::rect(p.arm_width, p.arm_height, HANDLE_CHAMFER);
    let root_gap = 0.001;
    let centre_offset = |gap: f64| 0.5 * (p.arm_width + gap);
    for side in [-1.0, 1.0] {
        design.loft(
            Point3::new(0.5 * hx - 0.005, side * centre_offset(root_gap), 0.0),
            Point3::new(
                0.5 * hx + p.arm_length,
                side * centre_offset(p.arm_gap),
                0.0,
            ),
            &arm,
            &arm,
            p.arm_color,
        );
    }
    let mid_gap = 0.5 * (root_gap + p.arm_gap);
    design.region(
        Point3::new(0.5 * hx + 0.5 * p.arm_length, 0.0, 0.0),
        Vector3::x(),
        0.3 * p.arm_length,
        2.0 * p.arm_width + mid_gap,
    );
    design
}
