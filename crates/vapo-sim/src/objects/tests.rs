//! Tests of the object library, its geometry and the OBJ importer.

use std::collections::{HashMap, HashSet};
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::geometry::{self, any_contains, part_aabb, resting_rotation, solids, Solid};
use super::*;
use crate::math::{iso_from_xyz_rpy, UnitQuaternion};

const SEEN: [&str; 15] = [
    "hammer_1",
    "hammer_2",
    "hammer_3",
    "power_drill_1",
    "power_drill_2",
    "frying_pan_1",
    "frying_pan_2",
    "frying_pan_3",
    "flat_screwdriver",
    "utility_knife",
    "plaster_spatula",
    "spatula",
    "marker",
    "kitchen_knife",
    "bowl",
];
const UNSEEN: [&str; 15] = [
    "dust_pan",
    "flashlight",
    "spatula_2",
    "tennis_racket",
    "frying_pan_4",
    "frying_pan_5",
    "paint_brush",
    "can_opener",
    "plaster_spatula_2",
    "hammer_4",
    "hammer_5",
    "screwdriver_1",
    "screwdriver_2",
    "screwdriver_3",
    "screwdriver_4",
];

fn names(objects: &[ObjectSpec]) -> Vec<&str> {
    objects.iter().map(|o| o.name.as_str()).collect()
}

#[test]
fn library_holds_the_papers_thirty_objects_in_their_classes() {
    let library = library();
    assert_eq!(library.len(), 30);
    let unique: HashSet<&str> = names(&library).into_iter().collect();
    assert_eq!(unique.len(), 30, "names are not unique");
    for (set, expected) in [(ObjectSet::Seen, SEEN), (ObjectSet::Unseen, UNSEEN)] {
        let members: HashSet<&str> = library
            .iter()
            .filter(|o| o.set == Some(set))
            .map(|o| o.name.as_str())
            .collect();
        assert_eq!(members, expected.into_iter().collect(), "{set:?} set");
    }
    // Class sizes of the authors' scenes (from their object files).
    let mut classes: HashMap<(String, ObjectSet), usize> = HashMap::new();
    for o in &library {
        *classes
            .entry((o.family.clone(), o.set.unwrap()))
            .or_default() += 1;
    }
    let count = |family: &str, set| classes.get(&(family.to_string(), set)).copied();
    use ObjectSet::{Seen, Unseen};
    assert_eq!(count("hammer", Seen), Some(3));
    assert_eq!(count("power_drill", Seen), Some(2));
    assert_eq!(count("frying_pan", Seen), Some(3));
    assert_eq!(count("small_tool", Seen), Some(3));
    assert_eq!(count("misc", Seen), Some(4));
    assert_eq!(count("misc", Unseen), Some(4));
    assert_eq!(count("frying_pan", Unseen), Some(2));
    assert_eq!(count("tool", Unseen), Some(3));
    assert_eq!(count("hammer", Unseen), Some(2));
    assert_eq!(count("screwdriver", Unseen), Some(4));
}

/// Proportions that tell objects apart: bounding box relative to its largest side, grasp width
/// and height relative to it.
fn proportions(o: &ObjectSpec) -> [f64; 5] {
    let e = o.aabb().extents();
    let mut sides = [e.x, e.y, e.z];
    sides.sort_by(|a, b| b.total_cmp(a));
    let region = &o.grasp_regions[0];
    [
        sides[1] / sides[0],
        sides[2] / sides[0],
        region.width / sides[0],
        region.centre.z / sides[0],
        sides[0],
    ]
}

#[test]
fn instances_of_a_family_differ_in_proportions() {
    let library = library();
    for (i, a) in library.iter().enumerate() {
        for b in library[i + 1..].iter().filter(|b| b.family == a.family) {
            let (pa, pb) = (proportions(a), proportions(b));
            let difference = pa
                .iter()
                .zip(&pb)
                .map(|(x, y)| (x - y).abs() / x.abs().max(y.abs()))
                .fold(0.0, f64::max);
            assert!(
                difference > 0.05,
                "{} and {} have the same proportions: {pa:?} vs {pb:?}",
                a.name,
                b.name
            );
        }
    }
}

#[test]
fn every_object_is_valid_realistic_and_at_rest_in_its_frame() {
    for o in library() {
        o.validate().unwrap();
        let aabb = o.aabb();
        assert!(
            aabb.mins.z.abs() < 1e-9,
            "{}: lowest point {}",
            o.name,
            aabb.mins.z
        );
        let centre = aabb.centre();
        assert!(
            centre.x.abs() < 1e-9 && centre.y.abs() < 1e-9,
            "{}: xy centre {centre}",
            o.name
        );
        let largest = aabb.extents().max();
        assert!(
            (0.02..=0.35).contains(&largest),
            "{}: largest side {largest} m",
            o.name
        );
        let settle = resting_rotation(&o.parts).unwrap();
        assert!(
            settle.angle() < 1e-6,
            "{}: would tip by {} rad",
            o.name,
            settle.angle()
        );
        assert!(
            (0.01..=0.6).contains(&o.mass),
            "{}: mass {} kg",
            o.name,
            o.mass
        );
        assert!(
            (0.8..=1.0).contains(&o.friction),
            "{}: friction {}",
            o.name,
            o.friction
        );
        let density = o.mass / o.volume();
        assert!(
            (300.0..=8000.0).contains(&density),
            "{}: density {density} kg/m^3",
            o.name
        );
        assert!(!o.grasp_regions.is_empty(), "{}: no grasp region", o.name);
    }
}

/// Whether material lies within `radius` of `point` (probed on a 2.5 mm grid).
fn material_near(solids: &[Solid], point: &Point3<f64>, radius: f64) -> bool {
    let steps = (radius / 0.0025).round() as i32;
    (-steps..=steps).any(|i| {
        (-steps..=steps).any(|j| {
            (-steps..=steps).any(|k| {
                let offset = Vector3::new(i as f64, j as f64, k as f64) * 0.0025;
                offset.norm() <= radius && any_contains(solids, &(point + offset))
            })
        })
    })
}

/// Span of material within ±5 cm of `centre` along `direction` (0 when there is none).
fn span_along(solids: &[Solid], centre: &Point3<f64>, direction: &Vector3<f64>) -> f64 {
    let inside: Vec<f64> = (-500..=500)
        .map(|i| i as f64 * 1e-4)
        .filter(|s| any_contains(solids, &(centre + direction * *s)))
        .collect();
    match (inside.first(), inside.last()) {
        (Some(lo), Some(hi)) => hi - lo,
        _ => 0.0,
    }
}

fn column_is_clear(solids: &[Solid], base: &Point3<f64>, from_z: f64, to_z: f64) -> bool {
    let steps = ((to_z - from_z) / 0.002).ceil() as i32;
    (0..=steps).all(|i| {
        let p = Point3::new(base.x, base.y, from_z + i as f64 * 0.002);
        !any_contains(solids, &p)
    })
}

#[test]
fn grasp_regions_lie_on_the_object_and_can_be_pinched_top_down() {
    /// Finger pads are 2 cm square.
    const PAD: f64 = 0.02;
    for o in library() {
        let solids = solids(&o.parts);
        for (i, region) in o.grasp_regions.iter().enumerate() {
            let c = region.centre;
            let what = format!("{} region {i}", o.name);
            assert!(
                material_near(&solids, &c, 0.01),
                "{what}: centre {c} is off the object"
            );
            assert!(
                (0.007..=0.08).contains(&c.z),
                "{what}: centre height {} m",
                c.z
            );
            assert!(
                region.axis.z.abs() < 0.6,
                "{what}: axis {} is too steep",
                region.axis
            );
            let across = Vector3::z().cross(&region.axis).normalize();
            let span = span_along(&solids, &c, &across);
            assert!(
                span > 0.0 && span <= region.width + 1e-3 && region.width - span <= 0.012,
                "{what}: the fingers close on {span} m of material, the region says {} m",
                region.width
            );
            // The pads descend beside the cross-section to 5 mm above the table, at most a
            // pad half-height below the centre; nothing may be in their way.
            let pad_bottom = (c.z - PAD / 2.0).max(0.005);
            for side in [-1.0, 1.0] {
                for along in [-PAD / 2.0, 0.0, PAD / 2.0] {
                    let pad = c
                        + across * (side * (region.width / 2.0 + PAD / 2.0))
                        + region.axis * along;
                    assert!(
                        column_is_clear(&solids, &pad, pad_bottom, 0.25),
                        "{what}: a finger pad at {pad} would hit the object"
                    );
                }
            }
            // Nothing overhangs the cross-section.
            let mut top = c.z;
            while any_contains(&solids, &Point3::new(c.x, c.y, top + 0.001)) {
                top += 0.001;
            }
            assert!(
                column_is_clear(&solids, &c, top + 0.004, 0.25),
                "{what}: overhang"
            );
        }
    }
}

#[test]
fn topdown_yaw_puts_the_fingers_across_the_region_axis() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for o in library() {
        for i in 0..o.grasp_regions.len() {
            for _ in 0..4 {
                let world_t_object = iso_from_xyz_rpy(
                    [
                        rng.random_range(0.35..0.65),
                        rng.random_range(-0.25..0.25),
                        0.0,
                    ],
                    [
                        rng.random_range(-0.3..0.3),
                        rng.random_range(-0.3..0.3),
                        rng.random_range(-PI..PI),
                    ],
                );
                let (point, yaw) = o.grasp_pose_topdown(i, &world_t_object);
                assert!(yaw > -PI / 2.0 && yaw <= PI / 2.0, "yaw {yaw}");
                let expected = world_t_object * o.grasp_regions[i].centre;
                assert!((point - expected).norm() < 1e-12);
                let tcp = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)
                    * UnitQuaternion::from_euler_angles(PI, 0.0, 0.0);
                let fingers = tcp * Vector3::y();
                let axis = world_t_object.rotation * o.grasp_regions[i].axis;
                let flat = Vector3::new(axis.x, axis.y, 0.0).normalize();
                assert!(fingers.z.abs() < 1e-12 && fingers.dot(&flat).abs() < 1e-9);
            }
        }
    }
}

#[test]
fn topdown_yaw_is_zero_for_a_vertical_axis() {
    let o = by_name("marker").unwrap();
    let upright =
        UnitQuaternion::rotation_between(&o.grasp_regions[0].axis, &Vector3::z()).unwrap();
    let standing = Iso::from_parts(Vector3::new(0.5, 0.0, 0.0).into(), upright);
    let axis = standing.rotation * o.grasp_regions[0].axis;
    assert!(axis.xy().norm() < 1e-9);
    assert_eq!(o.grasp_pose_topdown(0, &standing).1, 0.0);
}

#[test]
fn part_bounds_are_exact_for_rotated_primitives() {
    let pose = iso_from_xyz_rpy([0.1, -0.2, 0.3], [0.4, -0.7, 1.1]);
    let shapes = [
        Primitive::Cuboid {
            half_extents: [0.01, 0.02, 0.03],
        },
        Primitive::Cylinder {
            half_height: 0.05,
            radius: 0.02,
        },
        Primitive::Capsule {
            half_height: 0.05,
            radius: 0.02,
        },
    ];
    for shape in shapes {
        let part = Part {
            shape: shape.clone(),
            pose,
            color: [0; 3],
        };
        let aabb = part_aabb(&part);
        let solid = Solid::new(&part);
        // Every dense sample inside the part lies in the box, and the box is tight: some
        // sample comes within 1 mm of each face.
        let (mut lo, mut hi) = (Point3::new(1.0, 1.0, 1.0), Point3::new(-1.0, -1.0, -1.0));
        let n = 60;
        for i in 0..=n {
            for j in 0..=n {
                for k in 0..=n {
                    let p = aabb.mins
                        + aabb
                            .extents()
                            .component_mul(&Vector3::new(i as f64, j as f64, k as f64))
                            / n as f64;
                    if solid.contains(&p) {
                        lo = lo.inf(&p);
                        hi = hi.sup(&p);
                    }
                }
            }
        }
        let step = aabb.extents().max() / n as f64;
        assert!((lo - aabb.mins).abs().max() <= step + 1e-12, "{shape:?}");
        assert!((aabb.maxs - hi).abs().max() <= step + 1e-12, "{shape:?}");
    }
}

#[test]
fn hull_mass_properties_match_a_box() {
    let corners: Vec<Point3<f64>> = (0..8)
        .map(|i| {
            Point3::new(
                if i & 1 == 0 { 0.0 } else { 0.2 },
                if i & 2 == 0 { 0.0 } else { 0.1 },
                if i & 4 == 0 { 0.0 } else { 0.04 },
            )
        })
        .collect();
    let props = geometry::hull_mass_properties(&corners).unwrap();
    assert!((props.volume - 0.2 * 0.1 * 0.04).abs() < 1e-12);
    assert!((props.centroid - Point3::new(0.1, 0.05, 0.02)).norm() < 1e-12);
    // ∫ x² dV over [0, a] = a³/3 times the other two sides.
    let expected_xx = 0.2f64.powi(3) / 3.0 * 0.1 * 0.04;
    assert!((props.second_moment[(0, 0)] - expected_xx).abs() < 1e-12);
    let flat: Vec<Point3<f64>> = corners.iter().map(|p| Point3::new(p.x, p.y, 0.0)).collect();
    assert!(geometry::hull_mass_properties(&flat).is_none());
}

#[test]
fn an_object_designed_off_its_rest_pose_settles_onto_its_flattest_stable_face() {
    // A 10 x 4 x 2 cm brick tilted by 0.3 rad about x comes to rest on its 10 x 4 face.
    let brick = Part {
        shape: Primitive::Cuboid {
            half_extents: [0.05, 0.02, 0.01],
        },
        pose: iso_from_xyz_rpy([0.3, 0.1, 0.2], [0.3, 0.0, 0.0]),
        color: [0; 3],
    };
    let mut parts = vec![brick];
    geometry::place_at_rest(&mut parts).unwrap();
    let aabb = geometry::parts_aabb(&parts).unwrap();
    assert!((aabb.extents() - Vector3::new(0.1, 0.04, 0.02)).norm() < 1e-9);
    assert!(aabb.mins.z.abs() < 1e-12 && aabb.centre().xy().coords.norm() < 1e-12);
}

#[test]
fn spec_round_trips_through_json() {
    let o = by_name("frying_pan_3").unwrap();
    let json = serde_json::to_string(&o).unwrap();
    let back: ObjectSpec = serde_json::from_str(&json).unwrap();
    // JSON floats may come back one ulp off.
    assert_eq!(
        (&back.name, &back.family, back.set),
        (&o.name, &o.family, o.set)
    );
    assert_eq!((back.mass, back.friction), (o.mass, o.friction));
    assert_eq!(back.parts.len(), o.parts.len());
    for (a, b) in back.parts.iter().zip(&o.parts) {
        let (ba, bb) = (part_aabb(a), part_aabb(b));
        assert!((ba.mins - bb.mins).norm() + (ba.maxs - bb.maxs).norm() < 1e-12);
        assert_eq!(a.color, b.color);
    }
    for (a, b) in back.grasp_regions.iter().zip(&o.grasp_regions) {
        assert!((a.centre - b.centre).norm() + (a.axis - b.axis).norm() < 1e-12);
        assert!((a.width - b.width).abs() + (a.half_length - b.half_length).abs() < 1e-12);
    }
    assert!(json.contains("\"set\":\"seen\""));
}

#[test]
fn validate_rejects_broken_specs() {
    let good = by_name("marker").unwrap();
    let mut no_parts = good.clone();
    no_parts.parts.clear();
    let mut negative_mass = good.clone();
    negative_mass.mass = -0.1;
    let mut wide = good.clone();
    wide.grasp_regions[0].width = 0.09;
    let mut flat_hull = good.clone();
    flat_hull.parts[0].shape = Primitive::ConvexHull {
        points: vec![
            [0.0; 3],
            [0.01, 0.0, 0.0],
            [0.0, 0.01, 0.0],
            [0.01, 0.01, 0.0],
        ],
    };
    let mut nan_radius = good.clone();
    nan_radius.parts[0].shape = Primitive::Ball { radius: f64::NAN };
    for (broken, needle) in [
        (no_parts, "no parts"),
        (negative_mass, "mass"),
        (wide, "width"),
        (flat_hull, "span no volume"),
        (nan_radius, "radius"),
    ] {
        let message = broken.validate().unwrap_err().to_string();
        assert!(
            message.contains("marker") && message.contains(needle),
            "{message}"
        );
    }
}

#[test]
fn select_accepts_sets_names_and_lists() {
    assert_eq!(names(&select("seen").unwrap()), SEEN);
    assert_eq!(names(&select("unseen").unwrap()), UNSEEN);
    assert_eq!(select("all").unwrap().len(), 30);
    assert_eq!(
        names(&select(" marker, bowl ").unwrap()),
        ["marker", "bowl"]
    );
    assert_eq!(select("seen,flashlight").unwrap().len(), 16);
}

#[test]
fn select_rejects_unknown_duplicate_and_empty_entries() {
    match select("marker,hamer_1") {
        Err(ObjectError::UnknownObject { name, near_matches }) => {
            assert_eq!(name, "hamer_1");
            assert_eq!(near_matches[0], "hammer_1");
        }
        other => panic!("{other:?}"),
    }
    let message = by_name("screwdriver").unwrap_err().to_string();
    assert!(
        message.contains("screwdriver_1") && message.contains("flat_screwdriver"),
        "{message}"
    );
    assert!(matches!(
        select("marker,marker"),
        Err(ObjectError::Duplicate { .. })
    ));
    assert!(matches!(
        select("seen,bowl"),
        Err(ObjectError::Duplicate { .. })
    ));
    assert!(matches!(select(""), Err(ObjectError::BadSelection { .. })));
    assert!(matches!(
        select("marker,"),
        Err(ObjectError::BadSelection { .. })
    ));
}

/// A T-shaped (hammer-like) prism: a 20 x 3 cm handle along +x ending in a 3 x 10 cm head, 2.5 cm
/// tall, written as a closed OBJ with every coordinate multiplied by `unit`.
fn write_hammer_obj(dir: &Path, unit: f64) -> PathBuf {
    let outline = [
        [0.0, -0.015],
        [0.2, -0.015],
        [0.2, -0.05],
        [0.23, -0.05],
        [0.23, 0.05],
        [0.2, 0.05],
        [0.2, 0.015],
        [0.0, 0.015],
    ];
    let mut text = String::from("# hammer-shaped test mesh\n");
    for z in [0.0, 0.025] {
        for [x, y] in outline {
            text += &format!("v {} {} {}\n", x * unit, y * unit, z * unit);
        }
    }
    // Caps: the handle rectangle and the head, fanned from a head corner (1-based indices).
    let cap = [
        [1, 2, 7],
        [1, 7, 8],
        [4, 5, 6],
        [4, 6, 7],
        [4, 7, 2],
        [4, 2, 3],
    ];
    for [a, b, c] in cap {
        text += &format!("f {c} {b} {a}\nf {} {} {}\n", a + 8, b + 8, c + 8);
    }
    for i in 1..=8 {
        let j = i % 8 + 1;
        text += &format!("f {i} {j} {} {}\n", j + 8, i + 8);
    }
    let path = dir.join("hammer_mesh.obj");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn obj_round_trip_decomposes_a_hammer_shaped_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_hammer_obj(dir.path(), 2.0);
    let spec = format!("{}@0.5", path.display());
    let objects = select(&spec).unwrap();
    let o = &objects[0];
    assert_eq!(o.name, "hammer_mesh");
    assert_eq!((o.family.as_str(), o.set), ("mesh", None));
    assert!(o.parts.len() >= 2, "{} hulls", o.parts.len());
    assert!(o
        .parts
        .iter()
        .all(|p| matches!(p.shape, Primitive::ConvexHull { .. })));
    let true_volume = (0.2 * 0.03 + 0.03 * 0.1) * 0.025;
    assert!(
        (o.volume() / true_volume - 1.0).abs() < 0.1,
        "volume {} vs {true_volume}",
        o.volume()
    );
    let aabb = o.aabb();
    assert!(aabb.mins.z.abs() < 1e-9 && aabb.centre().xy().coords.norm() < 1e-9);
    assert!(
        (aabb.extents() - Vector3::new(0.23, 0.1, 0.025))
            .abs()
            .max()
            < 0.003
    );
    assert!((o.mass - o.volume() * 500.0).abs() < 1e-9);
    // The default region sits on the handle over the centre of mass, across the handle.
    let region = &o.grasp_regions[0];
    assert!(region.axis.x.abs() > 0.99, "axis {}", region.axis);
    assert!(
        (region.width - 0.03).abs() < 0.003,
        "width {}",
        region.width
    );
    assert!(region.centre.y.abs() < 0.002 && (region.centre.z - 0.0125).abs() < 0.002);
    let com = o.centre_of_mass();
    assert!((region.centre - com).dot(&region.axis).abs() < 1e-9);
    assert!(
        region.centre.x < aabb.maxs.x - 0.03,
        "the centre is not on the handle"
    );
}

#[test]
fn obj_import_uses_the_given_mass_and_grasp_hint() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_hammer_obj(dir.path(), 1.0);
    let hint = GraspRegion {
        centre: Point3::new(0.1, 0.0, 0.0125),
        axis: Vector3::y(),
        half_length: 0.01,
        width: 0.03,
    };
    let o = from_obj(&path, 1.0, Some(0.3), Some(GraspHint::Region(hint.clone()))).unwrap();
    assert_eq!(o.mass, 0.3);
    assert_eq!(o.grasp_regions, vec![hint.clone()]);
    let bad_hint = GraspRegion { width: 0.2, ..hint };
    let message = from_obj(&path, 1.0, None, Some(GraspHint::Region(bad_hint)))
        .unwrap_err()
        .to_string();
    assert!(
        message.contains("hammer_mesh") && message.contains("width"),
        "{message}"
    );
}

#[test]
fn bad_obj_files_give_errors_naming_the_file_and_problem() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        path
    };
    let cases = [
        (
            write("points.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n"),
            "no faces",
        ),
        (
            write(
                "flat.obj",
                "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n",
            ),
            "flat",
        ),
        (
            write("broken.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 x\n"),
            "cannot parse",
        ),
        (
            write("nan.obj", "v 0 0 nan\nv 1 0 0\nv 1 1 1\nf 1 2 3\n"),
            "not a finite",
        ),
        (dir.path().join("missing.obj"), "no such file"),
    ];
    for (path, needle) in cases {
        let message = from_obj(&path, 1.0, None, None).unwrap_err().to_string();
        assert!(
            message.contains(&path.display().to_string()) && message.contains(needle),
            "{message}"
        );
    }
    let cube = write_hammer_obj(dir.path(), 1.0);
    for scale in [0.0, -1.0, f64::NAN] {
        assert!(matches!(
            from_obj(&cube, scale, None, None),
            Err(ObjectError::BadScale { .. })
        ));
    }
    for entry in ["a.obj@", "a.obj@zero", "a.obj@-2", "a.obj@inf"] {
        let error = select(entry).unwrap_err();
        assert!(
            matches!(error, ObjectError::BadScale { .. }),
            "{entry}: {error}"
        );
        assert!(error.to_string().contains("a.obj"));
    }
}

/// Writes closed axis-aligned boxes (min and max corners, metres) as one OBJ mesh.
fn write_boxes_obj(dir: &Path, name: &str, boxes: &[([f64; 3], [f64; 3])]) -> PathBuf {
    let mut text = format!("# {name}: {} boxes\n", boxes.len());
    // The corners of a box, bit k of the index choosing the max along axis k.
    let faces = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    for (b, (lo, hi)) in boxes.iter().enumerate() {
        for corner in 0..8 {
            let c = |k: usize| if corner >> k & 1 == 1 { hi[k] } else { lo[k] };
            text += &format!("v {} {} {}\n", c(0), c(1), c(2));
        }
        for [p, q, r, t] in faces.map(|f| f.map(|i| 8 * b + i + 1)) {
            text += &format!("f {p} {q} {r}\nf {p} {r} {t}\n");
        }
    }
    let path = dir.join(format!("{name}.obj"));
    std::fs::write(&path, text).unwrap();
    path
}

/// A C (a bar with two arms) and an L, 12 cm across, 2.5 cm bars, 3 cm high: their centres
/// of mass lie outside the material. And a 20 cm cube, wider than the gripper everywhere.
fn write_concave_and_block_objs(dir: &Path) -> [PathBuf; 3] {
    let h = 0.03;
    [
        write_boxes_obj(
            dir,
            "c_shape",
            &[
                ([0.0, 0.0, 0.0], [0.025, 0.12, h]),
                ([0.025, 0.0, 0.0], [0.12, 0.025, h]),
                ([0.025, 0.095, 0.0], [0.12, 0.12, h]),
            ],
        ),
        write_boxes_obj(
            dir,
            "l_shape",
            &[
                ([0.0, 0.0, 0.0], [0.12, 0.025, h]),
                ([0.0, 0.025, 0.0], [0.025, 0.12, h]),
            ],
        ),
        write_boxes_obj(dir, "block", &[([0.0; 3], [0.2, 0.2, 0.2])]),
    ]
}

#[test]
fn meshes_with_the_centre_of_mass_outside_get_the_nearest_graspable_part() {
    let dir = tempfile::tempdir().unwrap();
    let [c, l, _] = write_concave_and_block_objs(dir.path());
    for path in [c, l] {
        let o = from_obj(&path, 1.0, None, None).unwrap();
        let solids = solids(&o.parts);
        let com = o.centre_of_mass();
        assert!(
            !any_contains(&solids, &com),
            "{}: the centre of mass",
            o.name
        );
        assert_eq!(o.grasp_regions.len(), 1, "{}", o.name);
        assert!(o.ungraspable_reason().is_none());
        let region = &o.grasp_regions[0];
        // Across a 2.5 cm bar, at mid height, on the material, near the centre of mass.
        assert!(
            (0.024..0.03).contains(&region.width),
            "{}: {region:?}",
            o.name,
        );
        assert!((region.centre.z - 0.015).abs() < 0.002, "{}", o.name);
        assert!(any_contains(&solids, &region.centre), "{}", o.name);
        let off = (region.centre - com).xy().norm();
        assert!(off < 0.05, "{}: {off} m from the centre of mass", o.name);
        assert!(region.axis.z.abs() < 1e-9 && region.half_length > 0.0);
    }
}

#[test]
fn a_mesh_wider_than_the_gripper_everywhere_loads_without_a_grasp_region() {
    let dir = tempfile::tempdir().unwrap();
    let [_, _, block] = write_concave_and_block_objs(dir.path());
    let wide_hammer = write_hammer_obj(dir.path(), 4.0);
    for path in [block, wide_hammer] {
        let o = from_obj(&path, 1.0, None, None).unwrap();
        assert!(
            o.grasp_regions.is_empty(),
            "{}: {:?}",
            o.name,
            o.grasp_regions
        );
        let reason = o.ungraspable_reason().unwrap();
        assert!(reason.contains("grasp hint"), "{reason}");
    }
}

#[test]
fn the_oracle_lifts_concave_meshes_and_skips_an_ungraspable_one_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let paths = write_concave_and_block_objs(dir.path());
    let selection: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    let cfg = crate::env::EnvConfig::default();
    let report =
        crate::oracle::lift_every_object(&cfg, &selection.join(","), 0, &mut |_, _| {}).unwrap();
    assert_eq!(report.objects, 2);
    assert_eq!(
        report.skipped.keys().collect::<Vec<_>>(),
        ["block"],
        "{report:?}"
    );
    assert!(report.per_object.contains_key("c_shape") && report.per_object.contains_key("l_shape"));
    assert!(report.successes >= 1, "{report:?}");
}

#[test]
fn a_grasp_hint_in_the_selection_places_the_region_on_the_hinted_part() {
    let dir = tempfile::tempdir().unwrap();
    let [_, l, block] = write_concave_and_block_objs(dir.path());
    // A point on the L's long arm, 9 cm from the corner (the search would take the corner's).
    let hinted = select(&format!("{}@grasp=0.09:0.0125:0.015", l.display())).unwrap();
    let searched = from_obj(&l, 1.0, None, None).unwrap();
    let region = &hinted[0].grasp_regions[0];
    assert_ne!(region, &searched.grasp_regions[0]);
    assert!(
        (region.width - 0.025).abs() < 0.002,
        "width {}",
        region.width
    );
    // The same arm point after the mesh is put at rest: 9 cm from the corner's outer face.
    let aabb = hinted[0].aabb();
    let from_corner = [region.centre.x - aabb.mins.x, aabb.maxs.x - region.centre.x]
        .into_iter()
        .chain([region.centre.y - aabb.mins.y, aabb.maxs.y - region.centre.y])
        .any(|d| (d - 0.09).abs() < 0.003);
    assert!(from_corner, "{region:?} in {aabb:?}");
    // A scale applies to the hint too.
    let scaled = select(&format!("{}@2@grasp=0.09:0.0125:0.015", l.display())).unwrap();
    assert!((scaled[0].grasp_regions[0].width - 0.05).abs() < 0.003);
    // A hint on the block finds no cross-section the gripper closes on.
    let message = select(&format!("{}@grasp=0.1:0.1:0.1", block.display()))
        .unwrap_err()
        .to_string();
    assert!(
        message.contains(&block.display().to_string()) && message.contains("wider"),
        "{message}"
    );
}

#[test]
fn bad_grasp_hints_get_errors_naming_the_object() {
    let dir = tempfile::tempdir().unwrap();
    let [_, l, _] = write_concave_and_block_objs(dir.path());
    let l = l.display().to_string();
    let cases = [
        ("@grasp=0.1:0", "three coordinates"),
        ("@grasp=0.1:0:zero", "not a finite number"),
        ("@grasp=0.1:0:nan", "not a finite number"),
        ("@grasp=", "not a finite number"),
        ("@grip=0.1:0:0", "unknown option \"grip\""),
        ("@grasp=0.1:0:0@grasp=0.1:0:0", "twice"),
        ("@2@3", "twice"),
        // Off the material: in the L's empty corner.
        ("@grasp=0.08:0.08:0.015", "not inside the mesh"),
    ];
    for (suffix, needle) in cases {
        let message = select(&format!("{l}{suffix}")).unwrap_err().to_string();
        assert!(
            message.contains(&l) && message.contains(needle),
            "{suffix}: {message}"
        );
    }
}
fn docs_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/objects.md")
}

const TABLE_START: &str = "<!-- objects table: generated by the objects tests -->";
const TABLE_END: &str = "<!-- end of objects table -->";

fn cm(v: f64) -> String {
    format!("{:.1}", 100.0 * v)
}

/// The library as a markdown table.
fn library_table() -> String {
    let mut table = String::from(
        "| name | family | set | size x × y × z (cm) | mass (kg) | friction | grasp regions: \
         centre x, y, z (cm); axis; width (cm) |\n|---|---|---|---|---|---|---|\n",
    );
    for o in library() {
        let e = o.aabb().extents();
        let regions: Vec<String> = o
            .grasp_regions
            .iter()
            .map(|r| {
                format!(
                    "({}, {}, {}); ({:.2}, {:.2}, {:.2}); {}",
                    cm(r.centre.x),
                    cm(r.centre.y),
                    cm(r.centre.z),
                    r.axis.x,
                    r.axis.y,
                    r.axis.z,
                    cm(r.width)
                )
            })
            .collect();
        table += &format!(
            "| {} | {} | {:?} | {} × {} × {} | {:.2} | {:.1} | {} |\n",
            o.name,
            o.family,
            o.set.unwrap(),
            cm(e.x),
            cm(e.y),
            cm(e.z),
            o.mass,
            o.friction,
            regions.join("<br>")
        );
    }
    table
}

/// docs/objects.md carries the generated table; `VAPO_UPDATE_DOCS=1` rewrites it.
#[test]
fn docs_list_every_object() {
    let path = docs_path();
    let doc = std::fs::read_to_string(&path).unwrap_or_default();
    let (before, rest) = doc.split_once(TABLE_START).unwrap_or((&doc, ""));
    let after = rest.split_once(TABLE_END).map_or("", |(_, after)| after);
    let expected = format!(
        "{before}{TABLE_START}\n{}{TABLE_END}{after}",
        library_table()
    );
    if std::env::var_os("VAPO_UPDATE_DOCS").is_some() {
        let temporary = path.with_extension("md.tmp");
        std::fs::write(&temporary, &expected).unwrap();
        std::fs::rename(&temporary, &path).unwrap();
        return;
    }
    assert!(
        doc == expected,
        "{} is out of date with the library; rerun with VAPO_UPDATE_DOCS=1",
        path.display()
    );
}
