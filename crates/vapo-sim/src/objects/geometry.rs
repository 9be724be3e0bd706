//! Geometry of compounds of convex parts: exact bounds, mass properties, point containment and
//! the resting pose on a flat table. Shared by the procedural generators and the mesh importer.

use std::collections::HashMap;

use crate::math::{Iso, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use crate::shape::{Part, Primitive};

/// An axis-aligned box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub mins: Point3<f64>,
    pub maxs: Point3<f64>,
}

impl Aabb {
    pub fn extents(&self) -> Vector3<f64> {
        self.maxs - self.mins
    }

    pub fn centre(&self) -> Point3<f64> {
        nalgebra::center(&self.mins, &self.maxs)
    }

    fn merged(&self, other: &Aabb) -> Aabb {
        Aabb {
            mins: self.mins.inf(&other.mins),
            maxs: self.maxs.sup(&other.maxs),
        }
    }
}

fn hull_point(p: &[f64; 3]) -> Point3<f64> {
    Point3::new(p[0], p[1], p[2])
}

/// The exact bounding box of a part in its parent frame.
pub(crate) fn part_aabb(part: &Part) -> Aabb {
    let rotation = part.pose.rotation.to_rotation_matrix();
    let r = rotation.matrix();
    let axis = r.column(2).into_owned();
    let centre = Point3::from(part.pose.translation.vector);
    let half = match &part.shape {
        Primitive::Cuboid { half_extents } => r.abs() * Vector3::from(*half_extents),
        Primitive::Cylinder {
            half_height,
            radius,
        } => Vector3::from_fn(|i, _| {
            axis[i].abs() * half_height + radius * (1.0 - axis[i] * axis[i]).max(0.0).sqrt()
        }),
        Primitive::Capsule {
            half_height,
            radius,
        } => axis.abs() * *half_height + Vector3::repeat(*radius),
        Primitive::Ball { radius } => Vector3::repeat(*radius),
        Primitive::ConvexHull { points } => {
            let first = part.pose * hull_point(&points[0]);
            return points.iter().fold(
                Aabb {
                    mins: first,
                    maxs: first,
                },
                |aabb, p| {
                    let q = part.pose * hull_point(p);
                    aabb.merged(&Aabb { mins: q, maxs: q })
                },
            );
        }
    };
    Aabb {
        mins: centre - half,
        maxs: centre + half,
    }
}

/// The bounding box of a compound; `None` when it has no parts.
pub(crate) fn parts_aabb(parts: &[Part]) -> Option<Aabb> {
    parts.iter().map(part_aabb).reduce(|a, b| a.merged(&b))
}

/// Triangles of the convex hull of `points` as outward-facing index triples into `points`, or
/// `None` when the points span no volume. The hull is found by parry (in f32); normals and
/// volumes are then computed from the original f64 points.
pub(crate) fn convex_hull_faces(points: &[Point3<f64>]) -> Option<Vec<[usize; 3]>> {
    let as_f32: Vec<parry3d::math::Vector> = points
        .iter()
        .map(|p| parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32))
        .collect();
    let (vertices, triangles) = parry3d::transformation::try_convex_hull(&as_f32).ok()?;
    let key = |v: &parry3d::math::Vector| [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()];
    let mut index_of = HashMap::new();
    for (i, v) in as_f32.iter().enumerate() {
        index_of.entry(key(v)).or_insert(i);
    }
    let original: Vec<usize> = vertices
        .iter()
        .map(|v| index_of.get(&key(v)).copied())
        .collect::<Option<_>>()?;
    let used: Vec<Point3<f64>> = original.iter().map(|&i| points[i]).collect();
    let interior = Point3::from(
        used.iter().map(|p| p.coords).sum::<Vector3<f64>>() / used.len().max(1) as f64,
    );
    let faces: Vec<[usize; 3]> = triangles
        .iter()
        .filter_map(|t| {
            let [a, b, c] = t.map(|i| original[i as usize]);
            let normal = (points[b] - points[a]).cross(&(points[c] - points[a]));
            if normal.norm() < 1e-14 {
                return None;
            }
            Some(if normal.dot(&(points[a] - interior)) >= 0.0 {
                [a, b, c]
            } else {
                [a, c, b]
            })
        })
        .collect();
    let volume: f64 = faces
        .iter()
        .map(|&[a, b, c]| tetra_volume(&interior, &points[a], &points[b], &points[c]))
        .sum();
    (faces.len() >= 4 && volume > 1e-15).then_some(faces)
}

fn tetra_volume(a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>, d: &Point3<f64>) -> f64 {
    (b - a).cross(&(c - a)).dot(&(d - a)) / 6.0
}

/// Volume, centroid and second moment of volume `∫ p pᵀ dV` (about the frame origin) of a solid.
#[derive(Clone, Copy, Debug)]
pub(crate) struct MassProperties {
    pub volume: f64,
    pub centroid: Point3<f64>,
    pub second_moment: Matrix3<f64>,
}

/// Mass properties of the convex hull of `points`; `None` when it has no volume.
pub(crate) fn hull_mass_properties(points: &[Point3<f64>]) -> Option<MassProperties> {
    let faces = convex_hull_faces(points)?;
    let apex = points[faces[0][0]];
    let mut volume = 0.0;
    let mut first_moment = Vector3::zeros();
    let mut second_moment = Matrix3::zeros();
    for &[a, b, c] in &faces {
        let corners = [
            apex.coords,
            points[a].coords,
            points[b].coords,
            points[c].coords,
        ];
        let v = tetra_volume(&apex, &points[a], &points[b], &points[c]);
        let sum: Vector3<f64> = corners.iter().sum();
        volume += v;
        first_moment += sum * (v / 4.0);
        // ∫ p pᵀ over a tetrahedron = V/20 (Σ vᵢvᵢᵀ + (Σ vᵢ)(Σ vᵢ)ᵀ).
        let outer: Matrix3<f64> = corners.iter().map(|q| q * q.transpose()).sum();
        second_moment += (outer + sum * sum.transpose()) * (v / 20.0);
    }
    (volume > 0.0).then(|| MassProperties {
        volume,
        centroid: Point3::from(first_moment / volume),
        second_moment,
    })
}

/// Volume and centroid (in the parent frame) of a part; the volume is 0 for a degenerate hull.
pub(crate) fn part_volume_centroid(part: &Part) -> (f64, Point3<f64>) {
    let centre = Point3::from(part.pose.translation.vector);
    let pi = std::f64::consts::PI;
    let volume = match &part.shape {
        Primitive::Cuboid { half_extents: e } => 8.0 * e[0] * e[1] * e[2],
        Primitive::Cylinder {
            half_height,
            radius,
        } => 2.0 * pi * radius * radius * half_height,
        Primitive::Capsule {
            half_height,
            radius,
        } => pi * radius * radius * (2.0 * half_height + 4.0 / 3.0 * radius),
        Primitive::Ball { radius } => 4.0 / 3.0 * pi * radius.powi(3),
        Primitive::ConvexHull { points } => {
            let local: Vec<Point3<f64>> = points.iter().map(hull_point).collect();
            return match hull_mass_properties(&local) {
                Some(props) => (props.volume, part.pose * props.centroid),
                None => (0.0, centre),
            };
        }
    };
    (volume, centre)
}

/// The volume-weighted centroid of a compound (uniform density); the origin when it has no
/// volume.
pub(crate) fn centre_of_mass(parts: &[Part]) -> Point3<f64> {
    let (volume, moment) = parts.iter().map(part_volume_centroid).fold(
        (0.0, Vector3::zeros()),
        |(v, m), (part_volume, centroid)| (v + part_volume, m + centroid.coords * part_volume),
    );
    if volume > 0.0 {
        Point3::from(moment / volume)
    } else {
        Point3::origin()
    }
}

/// Unit directions on a sphere, 8 latitudes by 16 longitudes plus the poles.
fn sphere_directions() -> Vec<Vector3<f64>> {
    let pi = std::f64::consts::PI;
    let mut dirs = vec![Vector3::z(), -Vector3::z()];
    for lat in 1..8 {
        let theta = pi * lat as f64 / 8.0;
        for lon in 0..16 {
            let phi = 2.0 * pi * lon as f64 / 16.0;
            dirs.push(Vector3::new(
                theta.sin() * phi.cos(),
                theta.sin() * phi.sin(),
                theta.cos(),
            ));
        }
    }
    dirs
}

/// Points on a part's surface (in the parent frame) whose convex hull approximates the part:
/// exact for boxes and hulls, 32-gon rims for cylinders, sampled spheres for capsules and balls.
fn support_points(part: &Part) -> Vec<Point3<f64>> {
    let local: Vec<Point3<f64>> = match &part.shape {
        Primitive::Cuboid { half_extents: e } => (0..8)
            .map(|i| {
                let sign = |bit: usize| if i & bit == 0 { -1.0 } else { 1.0 };
                Point3::new(sign(1) * e[0], sign(2) * e[1], sign(4) * e[2])
            })
            .collect(),
        Primitive::Cylinder {
            half_height,
            radius,
        } => (0..64)
            .map(|i| {
                let phi = std::f64::consts::TAU * (i % 32) as f64 / 32.0;
                let z = if i < 32 { -half_height } else { *half_height };
                Point3::new(radius * phi.cos(), radius * phi.sin(), z)
            })
            .collect(),
        Primitive::Capsule {
            half_height,
            radius,
        } => sphere_directions()
            .iter()
            .flat_map(|d| {
                [-half_height, *half_height]
                    .map(|z| Point3::new(0.0, 0.0, z) + d * *radius)
                    .into_iter()
            })
            .collect(),
        Primitive::Ball { radius } => sphere_directions()
            .iter()
            .map(|d| Point3::from(d * *radius))
            .collect(),
        Primitive::ConvexHull { points } => points.iter().map(hull_point).collect(),
    };
    local.into_iter().map(|p| part.pose * p).collect()
}

/// The rotation that puts a compound at rest on a table: the face of its convex hull that is
/// closest to facing down (-Z in the current frame) among the faces the centre of mass projects
/// into (so the object cannot tip over from it) is turned to face straight down. The minimal
/// rotation is used, so a design that is already nearly at rest keeps its heading. `None` when the
/// parts span no volume.
pub(crate) fn resting_rotation(parts: &[Part]) -> Option<UnitQuaternion<f64>> {
    let points: Vec<Point3<f64>> = parts.iter().flat_map(support_points).collect();
    let faces = convex_hull_faces(&points)?;
    let com = centre_of_mass(parts);
    let down = -Vector3::z();
    let supporting = faces
        .iter()
        .filter_map(|&[a, b, c]| {
            let (pa, pb, pc) = (points[a], points[b], points[c]);
            let normal = (pb - pa).cross(&(pc - pa)).normalize();
            let projected = com - normal * normal.dot(&(com - pa));
            projects_into_triangle(&projected, &pa, &pb, &pc).then_some(normal)
        })
        .max_by(|n, m| n.dot(&down).total_cmp(&m.dot(&down)))?;
    Some(
        UnitQuaternion::rotation_between(&supporting, &down).unwrap_or_else(|| {
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
        }),
    )
}

/// Whether `p` (on the triangle's plane) lies inside triangle abc, edges included.
fn projects_into_triangle(
    p: &Point3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> bool {
    let normal = (b - a).cross(&(c - a));
    let tolerance = -1e-9 * normal.norm_squared();
    [(a, b), (b, c), (c, a)]
        .iter()
        .all(|(u, v)| (*v - *u).cross(&(p - *u)).dot(&normal) >= tolerance)
}

/// Rotates the parts to rest on a table and translates them so that their lowest point is at
/// z = 0 and their xy bounding box is centred on the origin. Returns the applied transform
/// (object_T_design), or `None` when the parts span no volume.
pub(crate) fn place_at_rest(parts: &mut [Part]) -> Option<Iso> {
    let rotation = Iso::from_parts(Translation3::identity(), resting_rotation(parts)?);
    for part in parts.iter_mut() {
        part.pose = rotation * part.pose;
    }
    let aabb = parts_aabb(parts)?;
    let centre = aabb.centre();
    let shift = Iso::translation(-centre.x, -centre.y, -aabb.mins.z);
    for part in parts.iter_mut() {
        part.pose = shift * part.pose;
    }
    Some(shift * rotation)
}

/// A part prepared for fast point-containment queries.
pub(crate) struct Solid {
    part_t_parent: Iso,
    kind: SolidKind,
}

enum SolidKind {
    Cuboid(Vector3<f64>),
    Cylinder {
        half_height: f64,
        radius: f64,
    },
    Capsule {
        half_height: f64,
        radius: f64,
    },
    Ball(f64),
    /// Outward unit normals and offsets: inside when n·p <= d for every face.
    Planes(Vec<(Vector3<f64>, f64)>),
}

impl Solid {
    pub(crate) fn new(part: &Part) -> Solid {
        let kind = match &part.shape {
            Primitive::Cuboid { half_extents } => SolidKind::Cuboid(Vector3::from(*half_extents)),
            Primitive::Cylinder {
                half_height,
                radius,
            } => SolidKind::Cylinder {
                half_height: *half_height,
                radius: *radius,
            },
            Primitive::Capsule {
                half_height,
                radius,
            } => SolidKind::Capsule {
                half_height: *half_height,
                radius: *radius,
            },
            Primitive::Ball { radius } => SolidKind::Ball(*radius),
            Primitive::ConvexHull { points } => {
                let local: Vec<Point3<f64>> = points.iter().map(hull_point).collect();
                let faces = convex_hull_faces(&local).unwrap_or_default();
                SolidKind::Planes(
                    faces
                        .iter()
                        .map(|&[a, b, c]| {
                            let n = (local[b] - local[a])
                                .cross(&(local[c] - local[a]))
                                .normalize();
                            (n, n.dot(&local[a].coords))
                        })
                        .collect(),
                )
            }
        };
        Solid {
            part_t_parent: part.pose.inverse(),
            kind,
        }
    }

    /// Whether a point (in the parent frame) lies inside the part or on its surface.
    pub(crate) fn contains(&self, point: &Point3<f64>) -> bool {
        let p = self.part_t_parent * point;
        let tol = 1e-9;
        match &self.kind {
            SolidKind::Cuboid(e) => (0..3).all(|i| p[i].abs() <= e[i] + tol),
            SolidKind::Cylinder {
                half_height,
                radius,
            } => p.z.abs() <= half_height + tol && p.xy().coords.norm() <= radius + tol,
            SolidKind::Capsule {
                half_height,
                radius,
            } => {
                let on_axis = Point3::new(0.0, 0.0, p.z.clamp(-half_height, *half_height));
                (p - on_axis).norm() <= radius + tol
            }
            SolidKind::Ball(radius) => p.coords.norm() <= radius + tol,
            SolidKind::Planes(planes) => {
                !planes.is_empty() && planes.iter().all(|(n, d)| n.dot(&p.coords) <= d + tol)
            }
        }
    }
}

/// Solids for every part of a compound.
pub(crate) fn solids(parts: &[Part]) -> Vec<Solid> {
    parts.iter().map(Solid::new).collect()
}

/// Whether any of the solids contains the point.
pub(crate) fn any_contains(solids: &[Solid], point: &Point3<f64>) -> bool {
    solids.iter().any(|s| s.contains(point))
}
