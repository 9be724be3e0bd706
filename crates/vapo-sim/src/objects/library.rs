//! The 30 named objects of the paper's seen and unseen sets, as instances of the generators.
//! Sizes are real-world sizes scaled by about 0.8 (the authors load their meshes with
//! global_scaling 0.8) so that the largest objects stay within 35 cm; masses are realistic but
//! capped at 0.6 kg so that every object can be lifted by its grasp region with the Panda
//! gripper's 70 N; handles are at least 1.5 cm tall so that 2 cm finger pads can pinch them.

use std::sync::OnceLock;

use super::generators::*;
use super::{ObjectSet, ObjectSpec};

const WOOD: Rgb = [176, 124, 72];
const LIGHT_WOOD: Rgb = [204, 160, 108];
const RED: Rgb = [196, 36, 36];
const YELLOW: Rgb = [236, 190, 24];
const BLUE: Rgb = [40, 84, 184];
const CAST_IRON: Rgb = [48, 45, 43];

/// All 30 objects: the seen set, then the unseen set.
pub fn library() -> Vec<ObjectSpec> {
    static LIBRARY: OnceLock<Vec<ObjectSpec>> = OnceLock::new();
    LIBRARY.get_or_init(build).clone()
}

fn build() -> Vec<ObjectSpec> {
    use ObjectSet::{Seen, Unseen};
    let claw = |face_radius, face_length, claw_length| HammerHead::Claw {
        face_radius,
        face_length,
        claw_length,
    };
    vec![
        // Seen: hammers.
        hammer(&HammerParams {
            handle_length: 0.27,
            handle_width: 0.028,
            handle_thickness: 0.02,
            grip: None,
            head: claw(0.013, 0.045, 0.055),
            handle_color: WOOD,
            head_color: DARK_STEEL,
        })
        .finish("hammer_1", "hammer", Seen, 0.45, 0.9),
        hammer(&HammerParams {
            handle_length: 0.25,
            handle_width: 0.026,
            handle_thickness: 0.019,
            grip: Some(GripParams {
                length: 0.1,
                width: 0.032,
                thickness: 0.025,
                color: BLACK,
            }),
            head: claw(0.014, 0.04, 0.06),
            handle_color: YELLOW,
            head_color: STEEL,
        })
        .finish("hammer_2", "hammer", Seen, 0.5, 1.0),
        hammer(&HammerParams {
            handle_length: 0.28,
            handle_width: 0.03,
            handle_thickness: 0.021,
            grip: None,
            head: HammerHead::BallPeen {
                face_radius: 0.014,
                face_length: 0.04,
                peen_radius: 0.013,
                neck_length: 0.035,
            },
            handle_color: LIGHT_WOOD,
            head_color: DARK_STEEL,
        })
        .finish("hammer_3", "hammer", Seen, 0.45, 0.9),
        // Seen: power drills.
        power_drill(&DrillParams {
            barrel_length: 0.15,
            barrel_radius: 0.026,
            chuck_length: 0.035,
            chuck_radius: 0.017,
            bit: Some((0.04, 0.003)),
            grip_length: 0.075,
            grip_width: 0.036,
            grip_thickness: 0.03,
            grip_rake: 0.25,
            battery: [0.085, 0.04, 0.062],
            body_color: YELLOW,
            grip_color: BLACK,
            battery_color: BLACK,
        })
        .finish("power_drill_1", "power_drill", Seen, 0.6, 0.9),
        power_drill(&DrillParams {
            barrel_length: 0.13,
            barrel_radius: 0.03,
            chuck_length: 0.04,
            chuck_radius: 0.02,
            bit: None,
            grip_length: 0.08,
            grip_width: 0.04,
            grip_thickness: 0.034,
            grip_rake: 0.3,
            battery: [0.07, 0.035, 0.055],
            body_color: [30, 110, 160],
            grip_color: BLACK,
            battery_color: [30, 110, 160],
        })
        .finish("power_drill_2", "power_drill", Seen, 0.6, 0.9),
        // Seen: frying pans.
        frying_pan(&PanParams {
            base_radius: 0.07,
            rim_radius: 0.095,
            wall_height: 0.035,
            wall_thickness: 0.004,
            base_thickness: 0.005,
            handle_length: 0.14,
            handle_width: 0.026,
            handle_thickness: 0.017,
            handle_pitch: 0.26,
            helper_handle_length: None,
            body_color: [38, 38, 42],
            handle_color: BLACK,
        })
        .finish("frying_pan_1", "frying_pan", Seen, 0.45, 0.9),
        frying_pan(&PanParams {
            base_radius: 0.075,
            rim_radius: 0.1,
            wall_height: 0.04,
            wall_thickness: 0.004,
            base_thickness: 0.005,
            handle_length: 0.13,
            handle_width: 0.028,
            handle_thickness: 0.019,
            handle_pitch: 0.2,
            helper_handle_length: None,
            body_color: [62, 64, 72],
            handle_color: WOOD,
        })
        .finish("frying_pan_2", "frying_pan", Seen, 0.5, 0.9),
        frying_pan(&PanParams {
            base_radius: 0.07,
            rim_radius: 0.085,
            wall_height: 0.035,
            wall_thickness: 0.006,
            base_thickness: 0.007,
            handle_length: 0.11,
            handle_width: 0.03,
            handle_thickness: 0.022,
            handle_pitch: 0.08,
            helper_handle_length: Some(0.035),
            body_color: CAST_IRON,
            handle_color: CAST_IRON,
        })
        .finish("frying_pan_3", "frying_pan", Seen, 0.6, 0.8),
        // Seen: small tools.
        screwdriver(&ScrewdriverParams {
            handle_length: 0.09,
            handle_radius: 0.015,
            handle_sides: 6,
            shaft_length: 0.1,
            shaft_radius: 0.003,
            tip: ScrewdriverTip::Flat { width: 0.007 },
            handle_color: RED,
        })
        .finish("flat_screwdriver", "small_tool", Seen, 0.08, 0.9),
        bladed_tool(&BladedToolParams {
            handle_length: 0.12,
            handle_width: 0.028,
            handle_height: 0.018,
            butt_scale: 1.0,
            collar_length: 0.025,
            collar_width: 0.016,
            collar_height: 0.01,
            blade_length: 0.018,
            blade_root_width: 0.012,
            blade_tip_width: 0.003,
            blade_root_thickness: 0.0015,
            blade_tip_thickness: 0.0015,
            spine_aligned: true,
            handle_color: YELLOW,
            collar_color: BLACK,
            blade_color: STEEL,
        })
        .finish("utility_knife", "small_tool", Seen, 0.1, 0.9),
        bladed_tool(&BladedToolParams {
            handle_length: 0.1,
            handle_width: 0.026,
            handle_height: 0.02,
            butt_scale: 1.1,
            collar_length: 0.015,
            collar_width: 0.03,
            collar_height: 0.012,
            blade_length: 0.075,
            blade_root_width: 0.04,
            blade_tip_width: 0.08,
            blade_root_thickness: 0.002,
            blade_tip_thickness: 0.0015,
            spine_aligned: false,
            handle_color: BLUE,
            collar_color: STEEL,
            blade_color: STEEL,
        })
        .finish("plaster_spatula", "small_tool", Seen, 0.1, 0.9),
        // Seen: miscellaneous.
        bladed_tool(&BladedToolParams {
            handle_length: 0.12,
            handle_width: 0.026,
            handle_height: 0.017,
            butt_scale: 0.9,
            collar_length: 0.05,
            collar_width: 0.012,
            collar_height: 0.005,
            blade_length: 0.085,
            blade_root_width: 0.05,
            blade_tip_width: 0.07,
            blade_root_thickness: 0.003,
            blade_tip_thickness: 0.0025,
            spine_aligned: false,
            handle_color: BLACK,
            collar_color: STEEL,
            blade_color: STEEL,
        })
        .finish("spatula", "misc", Seen, 0.08, 0.9),
        marker(&MarkerParams {
            body_length: 0.095,
            body_radius: 0.0095,
            cap_length: 0.035,
            cap_radius: 0.0088,
            body_color: [236, 236, 236],
            cap_color: [30, 60, 200],
        })
        .finish("marker", "misc", Seen, 0.02, 0.9),
        bladed_tool(&BladedToolParams {
            handle_length: 0.11,
            handle_width: 0.024,
            handle_height: 0.017,
            butt_scale: 1.05,
            collar_length: 0.012,
            collar_width: 0.026,
            collar_height: 0.013,
            blade_length: 0.16,
            blade_root_width: 0.042,
            blade_tip_width: 0.004,
            blade_root_thickness: 0.0025,
            blade_tip_thickness: 0.0015,
            spine_aligned: true,
            handle_color: [26, 26, 26],
            collar_color: STEEL,
            blade_color: STEEL,
        })
        .finish("kitchen_knife", "misc", Seen, 0.15, 0.9),
        bowl(&BowlParams {
            base_radius: 0.035,
            rim_radius: 0.064,
            height: 0.044,
            wall_thickness: 0.005,
            base_thickness: 0.005,
            color: [200, 60, 50],
        })
        .finish("bowl", "misc", Seen, 0.15, 0.8),
        // Unseen: miscellaneous.
        dust_pan(&DustPanParams {
            width: 0.2,
            depth: 0.17,
            wall_height: 0.045,
            lip_height: 0.005,
            floor_thickness: 0.003,
            wall_thickness: 0.004,
            handle_length: 0.1,
            handle_width: 0.03,
            handle_thickness: 0.02,
            handle_pitch: 0.15,
            body_color: [40, 120, 200],
            handle_color: [40, 120, 200],
        })
        .finish("dust_pan", "misc", Unseen, 0.18, 0.9),
        flashlight(&FlashlightParams {
            tail_length: 0.012,
            body_length: 0.1,
            body_radius: 0.0125,
            head_length: 0.05,
            head_radius: 0.02,
            head_sides: 8,
            body_color: [30, 30, 32],
            head_color: [120, 124, 130],
        })
        .finish("flashlight", "misc", Unseen, 0.15, 0.9),
        bladed_tool(&BladedToolParams {
            handle_length: 0.13,
            handle_width: 0.024,
            handle_height: 0.016,
            butt_scale: 1.0,
            collar_length: 0.04,
            collar_width: 0.014,
            collar_height: 0.005,
            blade_length: 0.1,
            blade_root_width: 0.06,
            blade_tip_width: 0.085,
            blade_root_thickness: 0.004,
            blade_tip_thickness: 0.004,
            spine_aligned: false,
            handle_color: WOOD,
            collar_color: RED,
            blade_color: RED,
        })
        .finish("spatula_2", "misc", Unseen, 0.09, 1.0),
        tennis_racket(&RacketParams {
            head_length: 0.17,
            head_width: 0.14,
            frame_width: 0.011,
            frame_height: 0.018,
            throat_length: 0.055,
            handle_length: 0.11,
            handle_width: 0.027,
            handle_height: 0.024,
            frame_color: [200, 30, 40],
            string_color: [230, 230, 200],
            grip_color: BLACK,
        })
        .finish("tennis_racket", "misc", Unseen, 0.25, 1.0),
        // Unseen: frying pans.
        frying_pan(&PanParams {
            base_radius: 0.055,
            rim_radius: 0.075,
            wall_height: 0.03,
            wall_thickness: 0.004,
            base_thickness: 0.005,
            handle_length: 0.12,
            handle_width: 0.024,
            handle_thickness: 0.016,
            handle_pitch: 0.3,
            helper_handle_length: None,
            body_color: [170, 40, 35],
            handle_color: BLACK,
        })
        .finish("frying_pan_4", "frying_pan", Unseen, 0.4, 0.9),
        frying_pan(&PanParams {
            base_radius: 0.08,
            rim_radius: 0.09,
            wall_height: 0.05,
            wall_thickness: 0.004,
            base_thickness: 0.005,
            handle_length: 0.13,
            handle_width: 0.027,
            handle_thickness: 0.018,
            handle_pitch: 0.12,
            helper_handle_length: None,
            body_color: STEEL,
            handle_color: STEEL,
        })
        .finish("frying_pan_5", "frying_pan", Unseen, 0.55, 0.8),
        // Unseen: tools.
        bladed_tool(&BladedToolParams {
            handle_length: 0.13,
            handle_width: 0.02,
            handle_height: 0.016,
            butt_scale: 0.8,
            collar_length: 0.025,
            collar_width: 0.045,
            collar_height: 0.013,
            blade_length: 0.05,
            blade_root_width: 0.044,
            blade_tip_width: 0.042,
            blade_root_thickness: 0.012,
            blade_tip_thickness: 0.005,
            spine_aligned: false,
            handle_color: LIGHT_WOOD,
            collar_color: STEEL,
            blade_color: [110, 80, 50],
        })
        .finish("paint_brush", "tool", Unseen, 0.06, 0.9),
        can_opener(&CanOpenerParams {
            arm_length: 0.12,
            arm_width: 0.013,
            arm_height: 0.016,
            arm_gap: 0.008,
            head: [0.05, 0.04, 0.026],
            key_radius: 0.006,
            key_height: 0.014,
            wing_span: 0.04,
            arm_color: RED,
            head_color: STEEL,
        })
        .finish("can_opener", "tool", Unseen, 0.18, 0.9),
        bladed_tool(&BladedToolParams {
            handle_length: 0.11,
            handle_width: 0.028,
            handle_height: 0.022,
            butt_scale: 1.1,
            collar_length: 0.015,
            collar_width: 0.034,
            collar_height: 0.012,
            blade_length: 0.08,
            blade_root_width: 0.05,
            blade_tip_width: 0.11,
            blade_root_thickness: 0.002,
            blade_tip_thickness: 0.0015,
            spine_aligned: false,
            handle_color: YELLOW,
            collar_color: BLACK,
            blade_color: STEEL,
        })
        .finish("plaster_spatula_2", "tool", Unseen, 0.14, 0.9),
        // Unseen: hammers.
        hammer(&HammerParams {
            handle_length: 0.24,
            handle_width: 0.03,
            handle_thickness: 0.022,
            grip: None,
            head: HammerHead::Mallet {
                radius: 0.03,
                length: 0.1,
            },
            handle_color: LIGHT_WOOD,
            head_color: [25, 25, 28],
        })
        .finish("hammer_4", "hammer", Unseen, 0.4, 1.0),
        hammer(&HammerParams {
            handle_length: 0.2,
            handle_width: 0.034,
            handle_thickness: 0.026,
            grip: Some(GripParams {
                length: 0.09,
                width: 0.038,
                thickness: 0.03,
                color: RED,
            }),
            head: HammerHead::Club {
                radius: 0.022,
                length: 0.11,
            },
            handle_color: BLACK,
            head_color: DARK_STEEL,
        })
        .finish("hammer_5", "hammer", Unseen, 0.55, 1.0),
        // Unseen: screwdrivers.
        screwdriver(&ScrewdriverParams {
            handle_length: 0.1,
            handle_radius: 0.016,
            handle_sides: 6,
            shaft_length: 0.12,
            shaft_radius: 0.0032,
            tip: ScrewdriverTip::Phillips,
            handle_color: YELLOW,
        })
        .finish("screwdriver_1", "screwdriver", Unseen, 0.09, 0.9),
        screwdriver(&ScrewdriverParams {
            handle_length: 0.065,
            handle_radius: 0.018,
            handle_sides: 8,
            shaft_length: 0.035,
            shaft_radius: 0.003,
            tip: ScrewdriverTip::Flat { width: 0.006 },
            handle_color: BLUE,
        })
        .finish("screwdriver_2", "screwdriver", Unseen, 0.07, 0.9),
        screwdriver(&ScrewdriverParams {
            handle_length: 0.1,
            handle_radius: 0.014,
            handle_sides: 6,
            shaft_length: 0.18,
            shaft_radius: 0.0035,
            tip: ScrewdriverTip::Phillips,
            handle_color: [40, 150, 60],
        })
        .finish("screwdriver_3", "screwdriver", Unseen, 0.1, 0.9),
        screwdriver(&ScrewdriverParams {
            handle_length: 0.11,
            handle_radius: 0.02,
            handle_sides: 8,
            shaft_length: 0.1,
            shaft_radius: 0.004,
            tip: ScrewdriverTip::Flat { width: 0.009 },
            handle_color: [230, 120, 20],
        })
        .finish("screwdriver_4", "screwdriver", Unseen, 0.12, 0.9),
    ]
}
