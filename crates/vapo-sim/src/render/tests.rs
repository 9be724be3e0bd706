//! Renderer tests on a small tabletop scene built from primitives, checked against parry ray
//! casts (an independent implementation of the same geometry).

use super::*;
use crate::math::{iso_from_xyz_rpy, to_pose, Iso, Point3, Translation3, UnitQuaternion, Vector3};
use crate::shape::{Part, Primitive};
use parry3d::math::Vector;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::TriMesh;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI};

const TABLE_SEG: u32 = 1;

/// One object of the test scene with the data the checks need.
struct SceneObject {
    part: Part,
    mesh: Mesh,
    seg_id: u32,
}

impl SceneObject {
    fn item(&self) -> RenderItem<'_> {
        RenderItem {
            mesh: &self.mesh,
            world_T_mesh: self.part.pose,
            color: self.part.color,
            seg_id: self.seg_id,
        }
    }

    fn is_flat_faced(&self) -> bool {
        matches!(
            self.part.shape,
            Primitive::Cuboid { .. } | Primitive::ConvexHull { .. }
        )
    }
}

fn object(
    shape: Primitive,
    xyz: [f64; 3],
    rpy: [f64; 3],
    color: [u8; 3],
    seg_id: u32,
) -> SceneObject {
    let part = Part {
        shape,
        pose: iso_from_xyz_rpy(xyz, rpy),
        color,
    };
    SceneObject {
        mesh: Mesh::from_primitive(&part.shape).unwrap(),
        part,
        seg_id,
    }
}

/// A table and seven objects of every primitive kind in the object region.
fn test_scene() -> Vec<SceneObject> {
    vec![
        object(
            Primitive::Cuboid {
                half_extents: [0.6, 0.7, 0.02],
            },
            [0.5, 0.0, -0.02],
            [0.0; 3],
            [150, 110, 70],
            TABLE_SEG,
        ),
        object(
            Primitive::Cuboid {
                half_extents: [0.02, 0.03, 0.025],
            },
            [0.45, -0.1, 0.025],
            [0.0, 0.0, 0.4],
            [200, 40, 40],
            2,
        ),
        object(
            Primitive::Cuboid {
                half_extents: [0.03, 0.02, 0.04],
            },
            [0.6, 0.15, 0.04],
            [0.0, 0.0, -0.3],
            [40, 200, 40],
            3,
        ),
        object(
            Primitive::Cylinder {
                half_height: 0.05,
                radius: 0.025,
            },
            [0.4, 0.12, 0.05],
            [0.0; 3],
            [40, 40, 220],
            4,
        ),
        object(
            Primitive::Cylinder {
                half_height: 0.06,
                radius: 0.02,
            },
            [0.55, -0.18, 0.02],
            [FRAC_PI_2, 0.0, 0.3],
            [220, 220, 40],
            5,
        ),
        object(
            Primitive::Ball { radius: 0.03 },
            [0.52, 0.0, 0.03],
            [0.0; 3],
            [220, 40, 220],
            6,
        ),
        object(
            Primitive::Capsule {
                half_height: 0.04,
                radius: 0.015,
            },
            [0.63, -0.05, 0.015],
            [0.0, FRAC_PI_2, 0.2],
            [40, 220, 220],
            7,
        ),
        object(
            Primitive::ConvexHull {
                points: vec![
                    [-0.03, -0.03, 0.0],
                    [0.03, -0.03, 0.0],
                    [0.03, 0.03, 0.0],
                    [-0.03, 0.03, 0.0],
                    [0.0, 0.0, 0.06],
                ],
            },
            [0.36, -0.2, 0.0],
            [0.0, 0.0, 0.5],
            [250, 150, 20],
            8,
        ),
    ]
}

fn items(scene: &[SceneObject]) -> Vec<RenderItem<'_>> {
    scene.iter().map(SceneObject::item).collect()
}

fn renderer() -> Renderer {
    Renderer::new(RendererConfig::default()).unwrap()
}

fn static_camera() -> Camera {
    CameraConfig::default().rig().unwrap().static_camera
}

/// A top-down TCP 9 cm above the table over the ball, yawed a little.
fn gripper_camera() -> Camera {
    let world_T_tcp = Iso::from_parts(
        Translation3::new(0.52, 0.0, 0.09),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3)
            * UnitQuaternion::from_euler_angles(PI, 0.0, 0.0),
    );
    CameraConfig::default()
        .rig()
        .unwrap()
        .gripper_camera(&world_T_tcp)
}

fn parry_vector(p: Point3<f64>) -> Vector {
    Vector::new(p.x as f32, p.y as f32, p.z as f32)
}

/// Camera-frame depth and seg id of the first hit along the ray through a pixel centre, cast
/// against `shapes` (one closure per object returning the hit distance).
fn cast_pixel<F>(
    camera: &Camera,
    row: usize,
    col: usize,
    scene: &[SceneObject],
    cast: F,
) -> Option<(f64, u32)>
where
    F: Fn(&SceneObject, &Ray) -> Option<f32>,
{
    let dir = camera.ray_direction(col as f64 + 0.5, row as f64 + 0.5);
    let ray = Ray::new(
        parry_vector(camera.position()),
        parry_vector(Point3::from(dir)),
    );
    let axis = camera.world_T_cam.rotation * Vector3::z();
    scene
        .iter()
        .filter_map(|o| cast(o, &ray).map(|toi| (toi as f64 * dir.dot(&axis), o.seg_id)))
        .filter(|&(z, _)| z >= camera.near && z <= camera.far)
        .min_by(|a, b| a.0.total_cmp(&b.0))
}

fn cast_primitive(o: &SceneObject, ray: &Ray) -> Option<f32> {
    let (shape, primitive_T_parry) = o.part.shape.collision_shape().unwrap();
    shape.cast_ray(
        &to_pose(&(o.part.pose * primitive_T_parry)),
        ray,
        100.0,
        true,
    )
}

/// The rendered triangles themselves, posed in the world, as a parry triangle mesh.
fn world_trimesh(o: &SceneObject) -> TriMesh {
    let vertices = o
        .mesh
        .vertices()
        .iter()
        .map(|v| parry_vector(o.part.pose * Point3::new(v[0] as f64, v[1] as f64, v[2] as f64)))
        .collect();
    TriMesh::new(vertices, o.mesh.triangles().to_vec()).unwrap()
}

struct DepthComparison {
    compared: usize,
    seg_disagreements: usize,
    max_error_flat: f64,
    max_error_all: f64,
    errors: Vec<f64>,
}

fn compare_with_rays<F>(
    camera: &Camera,
    frame: &Frame,
    scene: &[SceneObject],
    stride: usize,
    cast: F,
) -> DepthComparison
where
    F: Fn(&SceneObject, &Ray) -> Option<f32>,
{
    let mut result = DepthComparison {
        compared: 0,
        seg_disagreements: 0,
        max_error_flat: 0.0,
        max_error_all: 0.0,
        errors: Vec::new(),
    };
    for row in (0..frame.height).step_by(stride) {
        for col in (0..frame.width).step_by(stride) {
            let hit = cast_pixel(camera, row, col, scene, &cast);
            let seg = frame.seg_at(row, col).unwrap();
            match hit {
                Some((z, hit_seg)) if hit_seg == seg => {
                    let error = (frame.depth_at(row, col).unwrap() as f64 - z).abs();
                    result.compared += 1;
                    result.errors.push(error);
                    result.max_error_all = result.max_error_all.max(error);
                    if scene.iter().any(|o| o.seg_id == seg && o.is_flat_faced()) {
                        result.max_error_flat = result.max_error_flat.max(error);
                    }
                }
                None if seg == 0 => {
                    assert_eq!(
                        frame.depth_at(row, col),
                        Some(camera.far as f32),
                        "background depth is far"
                    );
                }
                _ => result.seg_disagreements += 1,
            }
        }
    }
    result.errors.sort_by(f64::total_cmp);
    result
}

#[test]
fn depth_matches_ray_casts_against_the_rendered_triangles() {
    let scene = test_scene();
    for (camera, stride) in [(static_camera(), 2), (gripper_camera(), 1)] {
        let frame = renderer().render(&camera, &items(&scene));
        let meshes: Vec<TriMesh> = scene.iter().map(world_trimesh).collect();
        let cmp = compare_with_rays(&camera, &frame, &scene, stride, |o, ray| {
            let index = scene.iter().position(|s| s.seg_id == o.seg_id).unwrap();
            meshes[index].cast_ray(&Default::default(), ray, 100.0, true)
        });
        let pixels = (frame.width / stride) * (frame.height / stride);
        assert!(
            cmp.compared > pixels / 2,
            "only {} of {pixels} pixels hit",
            cmp.compared
        );
        // Only pixel centres within float rounding of a silhouette edge may disagree.
        assert!(
            cmp.seg_disagreements * 500 < pixels,
            "{} seg disagreements",
            cmp.seg_disagreements
        );
        assert!(
            cmp.max_error_all < 1e-3,
            "max depth error {} m",
            cmp.max_error_all
        );
        println!(
            "{}x{}: max depth error vs triangle ray casts {:.2e} m",
            frame.width, frame.height, cmp.max_error_all
        );
    }
}

#[test]
fn depth_matches_ray_casts_against_the_exact_primitives() {
    let scene = test_scene();
    for (camera, stride) in [(static_camera(), 2), (gripper_camera(), 1)] {
        let frame = renderer().render(&camera, &items(&scene));
        let cmp = compare_with_rays(&camera, &frame, &scene, stride, cast_primitive);
        let pixels = (frame.width / stride) * (frame.height / stride);
        assert!(cmp.compared > pixels / 2);
        // Tessellated round shapes lie inside the true ones: their silhouettes shrink slightly.
        assert!(
            cmp.seg_disagreements * 50 < pixels,
            "{} seg disagreements",
            cmp.seg_disagreements
        );
        assert!(
            cmp.max_error_flat < 1e-3,
            "flat faces: max depth error {} m",
            cmp.max_error_flat
        );
        let p95 = cmp.errors[cmp.errors.len() * 95 / 100];
        assert!(
            p95 < 1e-3,
            "95th percentile depth error {p95} m (max {})",
            cmp.max_error_all
        );
        println!(
            "{}x{} vs primitives: flat max {:.2e} m, p95 {p95:.2e} m, max {:.2e} m, {} of {} pixels disagree",
            frame.width, frame.height, cmp.max_error_flat, cmp.max_error_all, cmp.seg_disagreements, pixels
        );
    }
}

/// Points on the rendered surfaces facing a camera go world -> pixel -> depth buffer -> world.
#[test]
fn surface_points_round_trip_through_the_depth_buffer() {
    let scene = test_scene();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for camera in [static_camera(), gripper_camera()] {
        let frame = renderer().render(&camera, &items(&scene));
        let (mut checked, mut worst) = (0, 0.0f64);
        for o in &scene {
            for (tri, n) in o.mesh.triangles().iter().zip(o.mesh.face_normals()) {
                let corner = |i: u32| {
                    let v = o.mesh.vertices()[i as usize];
                    o.part.pose * Point3::new(v[0] as f64, v[1] as f64, v[2] as f64)
                };
                let (a, b, c) = (corner(tri[0]), corner(tri[1]), corner(tri[2]));
                let normal =
                    o.part.pose.rotation * Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64);
                for _ in 0..3 {
                    // Stay away from the triangle's edges, where a neighbouring face may own the pixel.
                    let (s, t) = (rng.random_range(0.2..0.6), rng.random_range(0.2..0.6) * 0.5);
                    let p = a + (b - a) * s + (c - a) * t;
                    let view = (p - camera.position()).normalize();
                    if normal.dot(&view) > -0.9 {
                        continue;
                    }
                    let Projection::InImage { u, v, .. } = camera.project(&p) else {
                        continue;
                    };
                    let (row, col) = camera.pixel_of(u, v).unwrap();
                    if frame.seg_at(row, col) != Some(o.seg_id) {
                        continue; // occluded
                    }
                    let back = camera.deproject(u, v, frame.depth_at(row, col).unwrap() as f64);
                    let error = (back - p).norm();
                    worst = worst.max(error);
                    assert!(
                        error < 2e-3,
                        "seg {} point {p:?}: round trip off by {error} m",
                        o.seg_id
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked >= 30, "only {checked} surface points checked");
        assert!(worst > 0.0);
    }
}

#[test]
fn every_object_in_view_shows_up_in_segmentation_and_colour() {
    let scene = test_scene();
    let camera = static_camera();
    let frame = renderer().render(&camera, &items(&scene));
    for o in &scene {
        let centre = Point3::from(o.part.pose.translation.vector);
        assert!(
            matches!(camera.project(&centre), Projection::InImage { .. }),
            "seg {} not in view",
            o.seg_id
        );
        let pixels = frame.seg.iter().filter(|&&s| s == o.seg_id).count();
        assert!(pixels >= 20, "seg {} covers only {pixels} pixels", o.seg_id);
    }
    let background = renderer().config().background;
    let non_background = frame.rgb.chunks(3).filter(|p| *p != background).count();
    assert!(non_background > frame.width * frame.height / 2);
    assert!(
        frame
            .rgb
            .chunks(3)
            .any(|p| p[0] > 100 && p[1] < 80 && p[2] < 80),
        "red box has no red pixel"
    );
    // Lambert shading: the lit top of the green box is brighter than its sides.
    let greens: Vec<u8> = frame
        .seg
        .iter()
        .zip(frame.rgb.chunks(3))
        .filter(|(s, _)| **s == 3)
        .map(|(_, p)| p[1])
        .collect();
    assert!(greens.iter().max() > greens.iter().min());
}

/// A convex object projects to a convex region: every row and column it covers is one run.
#[test]
fn convex_objects_render_without_cracks() {
    let camera = Camera::look_at(
        Point3::new(0.5, 0.3, 0.35),
        Point3::new(0.5, 0.0, 0.03),
        Vector3::z(),
        60.0,
        120,
        100,
    )
    .unwrap();
    for o in test_scene().iter().skip(1) {
        let alone = SceneObject {
            part: Part {
                pose: iso_from_xyz_rpy([0.5, 0.0, 0.03], [0.3, 0.2, 0.1]) * o.part.pose.rotation,
                ..o.part.clone()
            },
            mesh: o.mesh.clone(),
            seg_id: o.seg_id,
        };
        let frame = renderer().render(&camera, &[alone.item()]);
        let covered = |r: usize, c: usize| frame.seg_at(r, c) == Some(o.seg_id);
        let runs = |cells: &mut dyn Iterator<Item = bool>| {
            let v: Vec<bool> = cells.collect();
            v.windows(2).filter(|w| !w[0] && w[1]).count() + usize::from(v.first() == Some(&true))
        };
        let mut area = 0;
        for r in 0..frame.height {
            assert!(
                runs(&mut (0..frame.width).map(|c| covered(r, c))) <= 1,
                "seg {} row {r} has a crack",
                o.seg_id
            );
            area += (0..frame.width).filter(|&c| covered(r, c)).count();
        }
        for c in 0..frame.width {
            assert!(
                runs(&mut (0..frame.height).map(|r| covered(r, c))) <= 1,
                "seg {} col {c} has a crack",
                o.seg_id
            );
        }
        assert!(area > 100, "seg {} covers {area} pixels", o.seg_id);
    }
}

/// A big flat surface split into two triangles and a 16-triangle fan cover every pixel.
#[test]
fn adjacent_triangles_cover_every_pixel() {
    let slab = object(
        Primitive::Cylinder {
            half_height: 0.02,
            radius: 1.0,
        },
        [0.0, 0.0, -0.02],
        [0.0; 3],
        [90, 90, 90],
        TABLE_SEG,
    );
    let table = &test_scene()[0];
    for o in [&slab, table] {
        for (eye_height, up) in [(0.3, Vector3::x()), (0.2, Vector3::new(0.3, 1.0, 0.0))] {
            let camera = Camera::look_at(
                Point3::new(0.3, 0.01, eye_height),
                Point3::new(0.3, 0.0, 0.0),
                up,
                60.0,
                97,
                83,
            )
            .unwrap();
            let frame = renderer().render(&camera, &[o.item()]);
            assert!(
                frame.seg.iter().all(|&s| s == TABLE_SEG),
                "a pixel was missed"
            );
        }
    }
}

#[test]
fn triangles_crossing_the_near_plane_are_clipped_not_dropped() {
    // The table's top is two huge triangles reaching behind a low camera looking over it; with
    // the larger near plane the first 5 cm of the table are cut away.
    let scene = vec![test_scene().remove(0)];
    let table = &scene[0];
    for near in [0.01, 0.05] {
        let camera = Camera {
            near,
            ..Camera::look_at(
                Point3::new(0.2, 0.0, 0.03),
                Point3::new(0.6, 0.05, 0.0),
                Vector3::z(),
                80.0,
                80,
                60,
            )
            .unwrap()
        };
        let behind = table
            .mesh
            .vertices()
            .iter()
            .map(|v| table.part.pose * Point3::new(v[0] as f64, v[1] as f64, v[2] as f64))
            .filter(|p| matches!(camera.project(p), Projection::BehindCamera))
            .count();
        assert!(behind > 0, "the test needs vertices behind the camera");
        let frame = renderer().render(&camera, &[table.item()]);
        let cmp = compare_with_rays(&camera, &frame, &scene, 1, cast_primitive);
        assert!(
            cmp.compared > 80 * 60 / 3,
            "table covers only {} pixels",
            cmp.compared
        );
        assert!(
            cmp.seg_disagreements * 200 < 80 * 60,
            "{} disagreements",
            cmp.seg_disagreements
        );
        assert!(
            cmp.max_error_flat < 1e-3,
            "max depth error {}",
            cmp.max_error_flat
        );
        assert!(frame.depth.iter().all(|&z| z >= near as f32 * (1.0 - 1e-5)));
    }
}

#[test]
fn project_and_deproject_are_inverse() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for camera in [static_camera(), gripper_camera()] {
        for _ in 0..200 {
            let (u, v, depth) = (
                rng.random_range(-50.0..250.0),
                rng.random_range(-50.0..250.0),
                rng.random_range(0.05..3.0),
            );
            let p = camera.deproject(u, v, depth);
            let (pu, pv, pd) = match camera.project(&p) {
                Projection::InImage { u, v, depth } | Projection::OutsideImage { u, v, depth } => {
                    (u, v, depth)
                }
                Projection::BehindCamera => panic!("point at depth {depth} is in front"),
            };
            assert!((pu - u).abs() < 1e-9 && (pv - v).abs() < 1e-9 && (pd - depth).abs() < 1e-12);
            let inside = (0.0..camera.width() as f64).contains(&u)
                && (0.0..camera.height() as f64).contains(&v);
            assert_eq!(
                matches!(camera.project(&p), Projection::InImage { .. }),
                inside
            );
            let behind = camera.deproject(u, v, -depth);
            assert_eq!(camera.project(&behind), Projection::BehindCamera);
        }
        assert_eq!(camera.project(&camera.position()), Projection::BehindCamera);
    }
    let camera = static_camera();
    assert_eq!(camera.pixel_of(0.0, 0.0), Some((0, 0)));
    assert_eq!(camera.pixel_of(199.999, 12.5), Some((12, 199)));
    assert_eq!(camera.pixel_of(200.0, 5.0), None);
    assert_eq!(camera.pixel_of(-1e-9, 5.0), None);
}

#[test]
fn look_at_centres_the_target_with_up_at_the_top() {
    let (eye, target) = (Point3::new(0.1, -0.4, 0.8), Point3::new(0.5, 0.1, 0.0));
    let camera = Camera::look_at(eye, target, Vector3::z(), 50.0, 160, 120).unwrap();
    let Projection::InImage { u, v, depth } = camera.project(&target) else {
        panic!("target not in view")
    };
    assert!((u - 80.0).abs() < 1e-9 && (v - 60.0).abs() < 1e-9);
    assert!((depth - (target - eye).norm()).abs() < 1e-9);
    let Projection::InImage { v: v_above, .. } =
        camera.project(&(target + Vector3::new(0.0, 0.0, 0.05)))
    else {
        panic!()
    };
    assert!(v_above < v, "up must point to smaller rows");
    assert!(Camera::look_at(eye, eye, Vector3::z(), 50.0, 10, 10).is_err());
    assert!(Camera::look_at(eye, eye + Vector3::z(), Vector3::z(), 50.0, 10, 10).is_err());
    assert!(Camera::look_at(eye, target, Vector3::z(), 180.0, 10, 10).is_err());
    assert!(Camera::look_at(eye, target, Vector3::z(), 50.0, 0, 10).is_err());
}

#[test]
fn default_static_camera_sees_the_object_region_with_margin() {
    let camera = static_camera();
    let (mut rows, mut cols) = ((f64::MAX, f64::MIN), (f64::MAX, f64::MIN));
    for x in [0.35, 0.65] {
        for y in [-0.25, 0.25] {
            for z in [0.0, 0.1] {
                let Projection::InImage { u, v, .. } = camera.project(&Point3::new(x, y, z)) else {
                    panic!("corner ({x}, {y}, {z}) out of view")
                };
                rows = (rows.0.min(v), rows.1.max(v));
                cols = (cols.0.min(u), cols.1.max(u));
            }
        }
    }
    println!("object region: rows {rows:?}, cols {cols:?}");
    let margin = 10.0;
    assert!(rows.0 > margin && rows.1 < 200.0 - margin, "rows {rows:?}");
    assert!(cols.0 > margin && cols.1 < 200.0 - margin, "cols {cols:?}");
}

#[test]
fn default_gripper_camera_sees_the_tcp_and_both_fingertips() {
    let mount = CameraConfig::default().rig().unwrap().gripper;
    let tcp_camera = mount.camera(&Iso::identity());
    let Projection::InImage { u, v, depth } = tcp_camera.project(&Point3::origin()) else {
        panic!("TCP not in view")
    };
    // The TCP sits centred left-right, in the upper half (the view reaches below the tips).
    assert!(
        (u - 32.0).abs() < 6.0 && (16.0..32.0).contains(&v),
        "TCP at ({u}, {v})"
    );
    assert!((0.06..0.12).contains(&depth), "TCP depth {depth}");
    for side in [-1.0, 1.0] {
        // Open fingertips, 4 cm either side of the TCP along y.
        let Projection::InImage { u: tip_u, .. } =
            tcp_camera.project(&Point3::new(0.0, 0.04 * side, 0.0))
        else {
            panic!("fingertip {side} not in view")
        };
        assert!(
            (tip_u - u).abs() > 8.0,
            "fingertips must spread across the image"
        );
    }
    let position = mount.tcp_T_cam.translation.vector;
    assert!((-0.07..=-0.05).contains(&position.z) && (0.06..=0.08).contains(&position.x.abs()));
    // Composition: the camera rides along with the TCP.
    let world_T_tcp = iso_from_xyz_rpy([0.5, 0.1, 0.2], [PI, 0.0, 0.7]);
    let moved = mount.camera(&world_T_tcp);
    assert!((moved.position() - world_T_tcp * Point3::from(position)).norm() < 1e-12);
}

#[test]
fn calibration_round_trips_through_json_and_rejects_bad_matrices() {
    let camera = gripper_camera();
    let json = serde_json::to_string(&camera.calibration()).unwrap();
    assert!(json.contains("\"K\"") && json.contains("\"world_T_cam\""));
    let back = Camera::from_calibration(&serde_json::from_str(&json).unwrap()).unwrap();
    assert_eq!(back.intrinsics, camera.intrinsics);
    assert!(
        (back.world_T_cam.to_homogeneous() - camera.world_T_cam.to_homogeneous())
            .abs()
            .max()
            < 1e-12
    );
    let mut skewed = camera.calibration();
    skewed.k[0][1] = 0.5;
    assert!(Camera::from_calibration(&skewed)
        .unwrap_err()
        .to_string()
        .contains("K"));
    let mut scaled = camera.calibration();
    scaled.world_T_cam[0][0] *= 2.0;
    assert!(Camera::from_calibration(&scaled)
        .unwrap_err()
        .to_string()
        .contains("world_T_cam"));
    assert!(
        serde_json::from_str::<CameraCalibration>(&json.replace("\"near\"", "\"nearr\"")).is_err()
    );
}

#[test]
fn camera_config_is_validated_and_rejects_unknown_keys() {
    let config: CameraConfig =
        serde_json::from_str(r#"{"gripper_camera": {"width": 32, "height": 48}}"#).unwrap();
    let rig = config.rig().unwrap();
    assert_eq!(
        (rig.gripper.intrinsics.width, rig.gripper.intrinsics.height),
        (32, 48)
    );
    assert_eq!(rig.static_camera, static_camera());
    assert!(serde_json::from_str::<CameraConfig>(r#"{"static_camera": {"fov": 40}}"#).is_err());
    let bad: CameraConfig =
        serde_json::from_str(r#"{"gripper_camera": {"fov_y_deg": 190}}"#).unwrap();
    let message = bad.rig().unwrap_err().to_string();
    assert!(message.contains("gripper_camera.fov_y_deg"), "{message}");
    let bad: CameraConfig =
        serde_json::from_str(r#"{"static_camera": {"near": 1.0, "far": 0.5}}"#).unwrap();
    assert!(bad
        .rig()
        .unwrap_err()
        .to_string()
        .contains("static_camera.near/far"));
}

#[test]
fn renderer_config_is_validated_and_outputs_can_be_skipped() {
    assert!(Renderer::new(RendererConfig {
        light_dir: [0.0; 3],
        ..Default::default()
    })
    .is_err());
    assert!(Renderer::new(RendererConfig {
        ambient: 1.5,
        ..Default::default()
    })
    .is_err());
    let scene = test_scene();
    let camera = gripper_camera();
    let full = renderer().render(&camera, &items(&scene));
    let rgb_only = Renderer::new(RendererConfig {
        outputs: RenderOutputs {
            rgb: true,
            depth: false,
            seg: false,
        },
        ..Default::default()
    })
    .unwrap();
    let mut frame = Frame::default();
    rgb_only.render_into(&camera, &items(&scene), &mut frame);
    assert_eq!(frame.rgb, full.rgb);
    assert!(frame.depth.is_empty() && frame.seg.is_empty());
}

#[test]
fn mesh_from_part_bakes_the_pose_and_bad_primitives_are_rejected() {
    for o in test_scene() {
        let baked = Mesh::from_part(&o.part).unwrap();
        assert_eq!(baked.triangles(), o.mesh.triangles());
        for (b, v) in baked.vertices().iter().zip(o.mesh.vertices()) {
            let expected = o.part.pose * Point3::new(v[0] as f64, v[1] as f64, v[2] as f64);
            assert!((Point3::new(b[0] as f64, b[1] as f64, b[2] as f64) - expected).norm() < 1e-6);
        }
        let (centre, radius) = o.mesh.bounding_sphere();
        for v in o.mesh.vertices() {
            let d: f32 = (0..3)
                .map(|k| (v[k] - centre[k]).powi(2))
                .sum::<f32>()
                .sqrt();
            assert!(d <= radius);
        }
    }
    // Cylinders run along local Z.
    let can = Mesh::from_primitive(&Primitive::Cylinder {
        half_height: 0.1,
        radius: 0.02,
    })
    .unwrap();
    let z_extent = can
        .vertices()
        .iter()
        .map(|v| v[2].abs())
        .fold(0.0, f32::max);
    assert!((z_extent - 0.1).abs() < 1e-6);
    assert!(can.triangles().len() <= 64);
    assert!(Mesh::from_primitive(&Primitive::Ball { radius: -1.0 }).is_err());
    assert!(Mesh::from_primitive(&Primitive::Cuboid {
        half_extents: [0.1, f64::NAN, 0.1]
    })
    .is_err());
    let flat = Primitive::ConvexHull {
        points: vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 1.0, 0.0],
        ],
    };
    assert!(Mesh::from_primitive(&flat)
        .unwrap_err()
        .to_string()
        .contains("degenerate"));
}

#[test]
fn rendering_and_randomisation_are_deterministic() {
    let scene = test_scene();
    let camera = static_camera();
    let a = renderer().render(&camera, &items(&scene));
    let mut b = Frame::default();
    renderer().render_into(&camera, &items(&scene), &mut b);
    renderer().render_into(&camera, &items(&scene), &mut b);
    assert_eq!(a, b);

    let randomization = Randomization {
        object_color_jitter: 30.0,
        table_color_jitter: 20.0,
        light_dir_jitter_deg: 15.0,
        camera_translation_jitter_mm: 10.0,
        camera_rotation_jitter_deg: 2.0,
    };
    let rig = CameraConfig::default().rig().unwrap();
    let render_with = |seed: u64| {
        let p = randomization.sample(seed).unwrap();
        let renderer = Renderer::new(p.renderer_config(&RendererConfig::default())).unwrap();
        let colored: Vec<RenderItem> = scene
            .iter()
            .map(|o| RenderItem {
                color: if o.seg_id == TABLE_SEG {
                    p.table_color(o.part.color)
                } else {
                    p.object_color(o.part.color, o.seg_id)
                },
                ..o.item()
            })
            .collect();
        renderer.render(&p.camera_rig(&rig).static_camera, &colored)
    };
    assert_eq!(render_with(11), render_with(11));
    assert_ne!(render_with(11).rgb, render_with(12).rgb);
    let p = randomization.sample(11).unwrap();
    let moved = p.camera_rig(&rig);
    let shift = (moved.static_camera.position() - rig.static_camera.position()).norm();
    assert!(shift > 0.0 && shift <= 0.01 * 3f64.sqrt() + 1e-12);
    assert!(p.light_rotation.angle() <= 15f64.to_radians() + 1e-12);
    let jittered = p.object_color([100, 100, 100], 2);
    assert!(jittered.iter().all(|&c| (70..=130).contains(&c)));
    assert_ne!(jittered, p.object_color([100, 100, 100], 3));

    let none = Randomization::default().sample(5).unwrap();
    assert_eq!(none.camera_rig(&rig), rig);
    assert_eq!(none.object_color([1, 2, 3], 4), [1, 2, 3]);
    assert!(Randomization {
        light_dir_jitter_deg: f64::NAN,
        ..Default::default()
    }
    .sample(0)
    .is_err());
}

fn scratch_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("vapo-render-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn png_and_gif_are_written_atomically_and_read_back() {
    let dir = scratch_dir("images");
    let scene = test_scene();
    let static_frame = renderer().render(&static_camera(), &items(&scene));
    let gripper_frame = renderer().render(&gripper_camera(), &items(&scene));

    let png = dir.join("static.png");
    save_png(&png, &static_frame.rgb, 200, 200).unwrap();
    let read = image::open(&png).unwrap().into_rgb8();
    assert_eq!(read.as_raw(), &static_frame.rgb);
    assert!(matches!(
        save_png(&png, &static_frame.rgb, 200, 199),
        Err(RenderError::BufferSize { .. })
    ));

    let gif_path = dir.join("episode.gif");
    let mut gif = GifWriter::new(&gif_path, 15.0).unwrap();
    let panels = [
        RgbView::new(&static_frame.rgb, 200, 200).unwrap(),
        RgbView::new(&gripper_frame.rgb, 64, 64).unwrap(),
    ];
    for _ in 0..3 {
        gif.push_side_by_side(&panels, 200).unwrap();
    }
    assert!(
        gif.push(panels[1]).is_err(),
        "a frame of another size must be refused"
    );
    assert!(!gif_path.exists(), "nothing is written before finish");
    gif.finish().unwrap();
    let decoder = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(
        std::fs::File::open(&gif_path).unwrap(),
    ))
    .unwrap();
    let frames = image::AnimationDecoder::into_frames(decoder)
        .collect_frames()
        .unwrap();
    assert_eq!(frames.len(), 3);
    assert_eq!(frames[0].buffer().dimensions(), (400, 200));
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .filter(|n| n.to_string_lossy().contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    assert!(GifWriter::new(&dir.join("empty.gif"), 10.0)
        .unwrap()
        .finish()
        .is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn side_by_side_scales_panels_to_one_height() {
    let red = [255u8, 0, 0].repeat(4 * 4);
    let blue = [0u8, 0, 255].repeat(2 * 2);
    let image = side_by_side(
        &[
            RgbView::new(&red, 4, 4).unwrap(),
            RgbView::new(&blue, 2, 2).unwrap(),
        ],
        4,
    )
    .unwrap();
    assert_eq!(image.dimensions(), (8, 4));
    assert_eq!(image.get_pixel(3, 3).0, [255, 0, 0]);
    assert_eq!(image.get_pixel(4, 0).0, [0, 0, 255]);
    assert!(RgbView::new(&red, 4, 3).is_err());
}

#[test]
fn colormaps_distinguish_near_far_and_ids() {
    let depth = [0.6f32, 1.0, 1.4, f32::NAN];
    let rgb = depth_to_colormap(&depth, 2, 2, 0.5, 1.5).unwrap();
    let (near, far) = (&rgb[0..3], &rgb[6..9]);
    assert!(
        near[2] > near[0] && far[0] > far[2],
        "near {near:?} far {far:?}"
    );
    assert_eq!(&rgb[9..12], &[0, 0, 0]);
    assert!(depth_to_colormap(&depth, 3, 2, 0.5, 1.5).is_err());
    assert!(depth_to_colormap(&depth, 2, 2, 1.0, 1.0).is_err());
    let colors = seg_to_colors(&[0, 1, 2, 3]);
    assert_eq!(&colors[0..3], &[0, 0, 0]);
    assert!(colors[3..6] != colors[6..9] && colors[6..9] != colors[9..12]);
}
