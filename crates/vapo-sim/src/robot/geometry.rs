//! Collision and render geometry of the Franka Panda, as convex primitives in each link's frame.
//!
//! The shapes approximate the real arm's visual meshes (link radius about 0.06 m on the upper arm,
//! tapering to the wrist) with capsules along each link body, dark grey cylinders at the joints,
//! a box for the hand and one box per finger. Frames are those of [`super::kinematics`]: link 0 is
//! the base (the world frame), links 1..7 are the DH link frames, the hand frame has its z axis
//! pointing out of the flange towards the fingertips and the fingers open along its y axis.
//!
//! Each finger is a single box (called its pad here) spanning the whole finger, from its root under
//! the hand body to the fingertip, whose end face lies in the TCP plane.

use super::kinematics::{DOF, TCP_OFFSET};
use crate::math::{Iso, Translation3, UnitQuaternion, Vector3};
use crate::shape::{Part, Primitive};

/// Panda white, for link bodies.
pub const LINK_COLOR: [u8; 3] = [236, 236, 232];
/// Dark grey, for joint housings and the flange.
pub const JOINT_COLOR: [u8; 3] = [72, 74, 78];
/// Dark grey, for the hand body.
pub const HAND_COLOR: [u8; 3] = [88, 90, 94];
/// Near black, for the fingers.
pub const FINGER_COLOR: [u8; 3] = [46, 46, 50];

/// Largest distance between the two fingers' contact faces (m).
pub const MAX_OPENING_WIDTH: f64 = 0.08;
/// Height in the hand frame where the fingers leave the hand body (Franka's finger joint origin).
pub const FINGER_ROOT_Z: f64 = 0.0584;
/// Half extents of one finger box (x across the finger, y its thickness along the opening
/// direction, z along its length from root to tip).
pub const FINGER_PAD_HALF_EXTENTS: [f64; 3] = [0.0105, 0.008, 0.5 * (TCP_OFFSET - FINGER_ROOT_Z)];
/// How far below a grasp region's centre the TCP (the fingertips) goes, so the pads close
/// over most of the region's height; clipped to [`LOWEST_FINGERTIP`].
pub(crate) const GRASP_DEPTH: f64 = 0.02;
/// The lowest the fingertips go above the table.
pub(crate) const LOWEST_FINGERTIP: f64 = 0.006;

/// One of the two fingers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Finger {
    /// On the hand's +y side (franka_description's `panda_leftfinger`).
    Left,
    /// On the hand's -y side.
    Right,
}

impl Finger {
    pub const BOTH: [Finger; 2] = [Finger::Left, Finger::Right];

    /// Unit direction, in the hand frame, in which this finger moves as the gripper opens: the
    /// axis of its prismatic joint.
    pub fn opening_direction(self) -> Vector3<f64> {
        match self {
            Finger::Left => Vector3::y(),
            Finger::Right => -Vector3::y(),
        }
    }
}

/// `hand_T_pad`: the centre of a finger box when the contact faces are `opening_width` apart.
/// The width is clamped to `[0, MAX_OPENING_WIDTH]` (a NaN width gives a NaN pose); each finger
/// moves half of it.
pub fn hand_t_finger_pad(finger: Finger, opening_width: f64) -> Iso {
    let half_gap = 0.5 * opening_width.clamp(0.0, MAX_OPENING_WIDTH);
    let offset = finger.opening_direction() * (half_gap + FINGER_PAD_HALF_EXTENTS[1]);
    let centre_z = FINGER_ROOT_Z + FINGER_PAD_HALF_EXTENTS[2];
    Iso::translation(offset.x, offset.y, centre_z)
}

/// A finger box placed in the hand frame at the given opening width (see [`hand_t_finger_pad`]).
pub fn finger_pad_part(finger: Finger, opening_width: f64) -> Part {
    Part {
        shape: Primitive::Cuboid {
            half_extents: FINGER_PAD_HALF_EXTENTS,
        },
        pose: hand_t_finger_pad(finger, opening_width),
        color: FINGER_COLOR,
    }
}

/// The pose of a primitive whose local z axis runs from `from` to `to`, centred between them.
fn along(from: [f64; 3], to: [f64; 3]) -> (Iso, f64) {
    let (from, to) = (Vector3::from(from), Vector3::from(to));
    let axis = to - from;
    let rotation = UnitQuaternion::rotation_between(&Vector3::z(), &axis).unwrap_or_else(|| {
        // Antiparallel to z: any half turn about a horizontal axis maps z onto -z.
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    let centre = 0.5 * (from + to);
    (
        Iso::from_parts(Translation3::from(centre), rotation),
        0.5 * axis.norm(),
    )
}

/// A capsule whose segment runs from `from` to `to` (the caps reach `radius` beyond both ends).
fn capsule(from: [f64; 3], to: [f64; 3], radius: f64, color: [u8; 3]) -> Part {
    let (pose, half_height) = along(from, to);
    Part {
        shape: Primitive::Capsule {
            half_height,
            radius,
        },
        pose,
        color,
    }
}

/// A cylinder with flat ends at `from` and `to`.
fn cylinder(from: [f64; 3], to: [f64; 3], radius: f64, color: [u8; 3]) -> Part {
    let (pose, half_height) = along(from, to);
    Part {
        shape: Primitive::Cylinder {
            half_height,
            radius,
        },
        pose,
        color,
    }
}

/// A dark grey joint housing around a joint axis (the link frame's z axis) between two heights.
fn housing(z_from: f64, z_to: f64, radius: f64) -> Part {
    cylinder([0.0, 0.0, z_from], [0.0, 0.0, z_to], radius, JOINT_COLOR)
}

/// The base (link 0), in the world frame: a column up to joint 1 and the cable housing behind it.
pub fn base_parts() -> Vec<Part> {
    vec![
        cylinder([0.0, 0.0, 0.0], [0.0, 0.0, 0.14], 0.08, LINK_COLOR),
        Part {
            shape: Primitive::Cuboid {
                half_extents: [0.06, 0.07, 0.05],
            },
            pose: Iso::translation(-0.09, 0.0, 0.05),
            color: LINK_COLOR,
        },
    ]
}

/// Parts of links 1..7 (index 0 = link 1), each in its own DH frame.
///
/// With q = 0 the arm stands straight up: the shoulder (joint 2) at z 0.333, the elbow (joint 4)
/// 0.0825 in front of the upper arm at z 0.649, the wrist (joints 5 and 6) at z 1.033 and link 7
/// hanging 0.088 in front of it, pointing down to the flange.
pub fn link_parts() -> [Vec<Part>; DOF] {
    [
        // Link 1: the column from the joint-1 ring above the base up to the shoulder.
        vec![
            housing(-0.20, -0.17, 0.062),
            capsule([0.0, 0.0, -0.17], [0.0, 0.0, -0.05], 0.06, LINK_COLOR),
        ],
        // Link 2: the shoulder housing (joint 2 axis = z) and the upper arm's lower part along -y.
        vec![
            housing(-0.06, 0.06, 0.06),
            capsule([0.0, -0.03, 0.0], [0.0, -0.16, 0.0], 0.06, LINK_COLOR),
        ],
        // Link 3: the joint-3 ring mid upper arm, the upper arm's top and the elbow bridge out to
        // joint 4 at x = 0.0825.
        vec![
            housing(-0.17, -0.14, 0.062),
            capsule([0.0, 0.0, -0.14], [0.0, 0.0, 0.0], 0.06, LINK_COLOR),
            capsule([0.0, 0.0, 0.0], [0.0825, 0.0, 0.0], 0.055, LINK_COLOR),
        ],
        // Link 4: the elbow housing (joint 4 axis = z), the bridge back onto the forearm axis at
        // x = -0.0825 and the forearm's start along +y.
        vec![
            housing(-0.06, 0.06, 0.06),
            capsule([0.0, 0.0, 0.0], [-0.0825, 0.0, 0.0], 0.055, LINK_COLOR),
            capsule([-0.0825, 0.0, 0.0], [-0.0825, 0.08, 0.0], 0.06, LINK_COLOR),
        ],
        // Link 5: the forearm along z up to the wrist at the origin: the joint-5 ring, the thick
        // part near the elbow and the narrower part towards the wrist.
        vec![
            housing(-0.31, -0.28, 0.062),
            capsule([0.0, 0.0, -0.28], [0.0, 0.0, -0.16], 0.06, LINK_COLOR),
            capsule([0.0, 0.0, -0.16], [0.0, 0.0, -0.05], 0.045, LINK_COLOR),
        ],
        // Link 6: the wrist housing (joint 6 axis = z) and the bridge to link 7 at x = 0.088.
        vec![
            housing(-0.08, 0.04, 0.055),
            capsule([0.0, 0.0, 0.0], [0.088, 0.0, 0.0], 0.045, LINK_COLOR),
        ],
        // Link 7: the joint-7 body along z and the dark flange it ends in at z = 0.107.
        vec![
            capsule([0.0, 0.0, -0.04], [0.0, 0.0, 0.06], 0.045, LINK_COLOR),
            housing(0.06, 0.107, 0.045),
        ],
    ]
}

/// The hand body in the hand frame, without the fingers: the round mount on the flange and the
/// body the fingers slide out of at [`FINGER_ROOT_Z`].
pub fn hand_parts() -> Vec<Part> {
    const MOUNT_HEIGHT: f64 = 0.0104;
    let body_half_height = 0.5 * (FINGER_ROOT_Z - MOUNT_HEIGHT);
    vec![
        cylinder([0.0; 3], [0.0, 0.0, MOUNT_HEIGHT], 0.045, JOINT_COLOR),
        Part {
            shape: Primitive::Cuboid {
                half_extents: [0.0315, 0.1025, body_half_height],
            },
            pose: Iso::translation(0.0, 0.0, MOUNT_HEIGHT + body_half_height),
            color: HAND_COLOR,
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Point3;
    use crate::robot::kinematics::{forward, inverse, top_down_rotation, IkConfig, HOME_Q};
    use crate::robot::kinematics::{Q_MAX, Q_MIN};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Whether a point given in the part's parent frame lies inside the part.
    fn contains(part: &Part, point: &Point3<f64>) -> bool {
        let p = part.pose.inverse_transform_point(point);
        match &part.shape {
            Primitive::Cuboid { half_extents } => (0..3).all(|i| p[i].abs() <= half_extents[i]),
            Primitive::Cylinder {
                half_height,
                radius,
            } => p.z.abs() <= *half_height && p.x.hypot(p.y) <= *radius,
            Primitive::Capsule {
                half_height,
                radius,
            } => {
                let on_axis = Point3::new(0.0, 0.0, p.z.clamp(-half_height, *half_height));
                (p - on_axis).norm() <= *radius
            }
            Primitive::Ball { radius } => p.coords.norm() <= *radius,
            Primitive::ConvexHull { .. } => unreachable!("the Panda uses no hulls"),
        }
    }

    /// The lowest world z of a part whose parent frame is `world_t_parent`.
    fn lowest_z(part: &Part, world_t_parent: &Iso) -> f64 {
        let pose = world_t_parent * part.pose;
        let axis = pose.rotation * Vector3::z();
        let ends = |half_height: f64| {
            [-half_height, half_height].map(|h| (pose * Point3::new(0.0, 0.0, h)).z)
        };
        match &part.shape {
            Primitive::Cuboid { half_extents: e } => (0..8)
                .map(|c| {
                    let corner = Point3::new(
                        if c & 1 == 0 { -e[0] } else { e[0] },
                        if c & 2 == 0 { -e[1] } else { e[1] },
                        if c & 4 == 0 { -e[2] } else { e[2] },
                    );
                    (pose * corner).z
                })
                .fold(f64::INFINITY, f64::min),
            Primitive::Cylinder {
                half_height,
                radius,
            } => {
                let [a, b] = ends(*half_height);
                a.min(b) - radius * (1.0 - axis.z * axis.z).max(0.0).sqrt()
            }
            Primitive::Capsule {
                half_height,
                radius,
            } => {
                let [a, b] = ends(*half_height);
                a.min(b) - radius
            }
            Primitive::Ball { radius } => pose.translation.z - radius,
            Primitive::ConvexHull { .. } => unreachable!("the Panda uses no hulls"),
        }
    }

    /// The moving parts (links 1..7 and the hand, no fingers) with their world frames at `q`.
    fn posed_parts(q: &[f64; DOF]) -> Vec<(Part, Iso)> {
        let kinematics = forward(q);
        let mut posed = Vec::new();
        for (parts, frame) in link_parts().into_iter().zip(kinematics.links) {
            posed.extend(parts.into_iter().map(|p| (p, frame)));
        }
        posed.extend(hand_parts().into_iter().map(|p| (p, kinematics.hand)));
        posed
    }

    #[test]
    fn geometry_covers_the_kinematic_chain() {
        // The arm's skeleton: the polyline through the joint origins and DH offsets, from the base
        // to the bottom of the hand body. Every point on it must lie inside some part.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..20 {
            let q: [f64; DOF] = std::array::from_fn(|i| rng.random_range(Q_MIN[i]..=Q_MAX[i]));
            let k = forward(&q);
            let at = |frame: &Iso, x: f64, y: f64, z: f64| frame * Point3::new(x, y, z);
            let skeleton = [
                Point3::new(0.0, 0.0, 0.0),
                at(&k.links[0], 0.0, 0.0, 0.0),
                at(&k.links[2], 0.0, 0.0, 0.0),
                at(&k.links[3], 0.0, 0.0, 0.0),
                at(&k.links[3], -0.0825, 0.0, 0.0),
                at(&k.links[4], 0.0, 0.0, 0.0),
                at(&k.links[6], 0.0, 0.0, 0.0),
                at(&k.flange, 0.0, 0.0, 0.0),
                at(&k.hand, 0.0, 0.0, FINGER_ROOT_Z - 1e-3),
            ];
            let mut posed = posed_parts(&q);
            posed.extend(base_parts().into_iter().map(|p| (p, Iso::identity())));
            for (index, segment) in skeleton.windows(2).enumerate() {
                for s in 0..=20 {
                    let point = segment[0] + (segment[1] - segment[0]) * (s as f64 / 20.0);
                    assert!(
                        posed.iter().any(|(part, frame)| contains(
                            part,
                            &frame.inverse_transform_point(&point)
                        )),
                        "q {q:?}: skeleton point {point} (segment {index}, {s}/20) outside the geometry"
                    );
                }
            }
        }
    }

    #[test]
    fn geometry_fingertips_are_lowest_in_top_down_grasps() {
        // Top-down grasps low over the object region: the fingertips end at the TCP height and the
        // hand and arm stay well above them (the hand body ends 4.5 cm above the TCP).
        let config = IkConfig::default();
        for x in [0.35, 0.5, 0.65] {
            for y in [-0.25, 0.0, 0.25] {
                for yaw in [-1.5, 0.0, 1.5] {
                    let tcp_z = 0.01;
                    let target =
                        Iso::from_parts(Translation3::new(x, y, tcp_z), top_down_rotation(yaw));
                    let q = inverse(&target, &HOME_Q, &config).expect("reachable").q;
                    let hand = forward(&q).hand;
                    for finger in Finger::BOTH {
                        let tip = lowest_z(&finger_pad_part(finger, 0.04), &hand);
                        assert!((tip - tcp_z).abs() < 1e-3, "fingertip at {tip}");
                    }
                    for (part, frame) in posed_parts(&q) {
                        let lowest = lowest_z(&part, &frame);
                        assert!(
                            lowest > tcp_z + 0.04,
                            "({x}, {y}) yaw {yaw}: {part:?} reaches z {lowest}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn geometry_finger_pads_follow_the_opening_width() {
        let inner_face = |finger: Finger, width: f64| {
            let y = hand_t_finger_pad(finger, width).translation.y;
            y - finger.opening_direction().y * FINGER_PAD_HALF_EXTENTS[1]
        };
        for width in [0.0, 0.013, 0.05, MAX_OPENING_WIDTH] {
            let (left, right) = (
                inner_face(Finger::Left, width),
                inner_face(Finger::Right, width),
            );
            assert!(
                (left - right - width).abs() < 1e-12,
                "width {width}: faces at {left}, {right}"
            );
            assert!(
                (left + right).abs() < 1e-12,
                "fingers centred on the TCP axis"
            );
        }
        // Out-of-range widths clamp to the gripper's travel.
        assert_eq!(
            hand_t_finger_pad(Finger::Left, 0.2),
            hand_t_finger_pad(Finger::Left, MAX_OPENING_WIDTH)
        );
        assert_eq!(
            hand_t_finger_pad(Finger::Right, -0.01),
            hand_t_finger_pad(Finger::Right, 0.0)
        );
        // Fully open fingers stay under the hand body, and the boxes run from root to TCP plane.
        let hand_half_width = match hand_parts()[1].shape {
            Primitive::Cuboid { half_extents } => half_extents[1],
            _ => unreachable!(),
        };
        let pad = hand_t_finger_pad(Finger::Left, MAX_OPENING_WIDTH);
        assert!(pad.translation.y + FINGER_PAD_HALF_EXTENTS[1] < hand_half_width);
        assert!((pad.translation.z - FINGER_PAD_HALF_EXTENTS[2] - FINGER_ROOT_Z).abs() < 1e-12);
        assert!((pad.translation.z + FINGER_PAD_HALF_EXTENTS[2] - TCP_OFFSET).abs() < 1e-12);
    }

    #[test]
    fn geometry_parts_are_well_formed() {
        let mut all: Vec<Part> = base_parts();
        all.extend(link_parts().into_iter().flatten());
        all.extend(hand_parts());
        all.extend(Finger::BOTH.map(|f| finger_pad_part(f, 0.04)));
        for part in &all {
            let dims: Vec<f64> = match &part.shape {
                Primitive::Cuboid { half_extents } => half_extents.to_vec(),
                Primitive::Cylinder {
                    half_height,
                    radius,
                }
                | Primitive::Capsule {
                    half_height,
                    radius,
                } => {
                    vec![*half_height, *radius]
                }
                Primitive::Ball { radius } => vec![*radius],
                Primitive::ConvexHull { .. } => panic!("unexpected hull"),
            };
            assert!(dims.iter().all(|d| d.is_finite() && *d > 0.0), "{part:?}");
            assert!(
                part.pose.translation.vector.iter().all(|v| v.is_finite()),
                "{part:?}"
            );
        }
        // Capsules built from endpoints really span them (the antiparallel case included).
        let down = capsule([0.0, 0.0, 0.3], [0.0, 0.0, 0.1], 0.01, LINK_COLOR);
        for end in [0.1, 0.3] {
            assert!(contains(&down, &Point3::new(0.0, 0.0, end)));
            assert!(!contains(
                &down,
                &Point3::new(0.0, 0.0, end + (end - 0.2) * 0.2)
            ));
        }
    }
}
