//! User meshes: an OBJ file is convex-decomposed with parry's VHACD into convex hull parts and
//! put at rest in the object frame.

use std::path::Path;

use parry3d::transformation::vhacd::{VHACDParameters, VHACD};

use super::design::hull_part;
use super::geometry::{self, any_contains, place_at_rest, solids, Solid};
use super::{GraspRegion, ObjectError, ObjectSpec, MAX_GRASP_WIDTH};
use crate::math::{Point3, Vector3};
use crate::robot::geometry::{
    FINGER_PAD_HALF_EXTENTS, GRASP_DEPTH, LOWEST_FINGERTIP, MAX_OPENING_WIDTH,
};
use crate::shape::{Part, Primitive};

/// Density used for the default mass: an average over wooden and (partly hollow) plastic tools.
const DEFAULT_DENSITY: f64 = 500.0;
/// The default mass is clamped to this range so that an imported object stays liftable.
const DEFAULT_MASS_RANGE: (f64, f64) = (0.02, 0.5);
const DEFAULT_FRICTION: f64 = 0.9;
const MESH_COLOR: [u8; 3] = [150, 150, 160];
/// Convex hulls smaller than this (1 mm³) are decomposition noise.
const MIN_HULL_VOLUME: f64 = 1e-9;
/// The default grasp region extends at most this far along its axis each side of its centre.
const MAX_DEFAULT_HALF_LENGTH: f64 = 0.05;
/// Step of the scans that measure the default grasp region.
const SCAN_STEP: f64 = 5e-4;
/// Longest scan: no graspable object is this large.
const SCAN_REACH: f64 = 0.5;
/// Horizontal directions tried for the cross-section through a point (over half a turn).
const CROSS_SECTION_DIRECTIONS: usize = 12;
/// The grasp search's grid over the mesh's footprint: at most this many points a side, at
/// least this far apart.
const SEARCH_GRID_POINTS: usize = 60;
const SEARCH_GRID_MIN_STEP: f64 = 0.004;
/// How far the material's sides under the pads may lean from facing the fingers, radians
/// (25°: the Coulomb friction cone of the 0.9 friction is 42°).
const MAX_SIDE_LEAN: f64 = 0.436;
/// Vertical step of the check that a finger's path down is clear.
const FINGER_PATH_STEP: f64 = 0.002;

/// Where to grasp an imported mesh (ground truth for the teleoperator and the oracles).
#[derive(Clone, Debug, PartialEq)]
pub enum GraspHint {
    /// A grasp region in the object frame (the mesh at rest).
    Region(GraspRegion),
    /// A point of the part to grasp, in the OBJ file's own coordinates (before `scale`): the
    /// region spans the narrowest horizontal cross-section through it, once at rest.
    Point(Point3<f64>),
}

/// Imports an OBJ mesh (Z up, in metres after multiplying by `scale`) as an object called after
/// the file's stem. The mesh is decomposed into at most 16 convex hulls (VHACD, concavity 0.05),
/// rotated onto its stable face closest to facing down and recentred to the object-frame
/// convention.
///
/// `mass` defaults to the volume times 500 kg/m³, clamped to [0.02, 0.5] kg. The grasp region
/// comes from `grasp_hint` (an error if the hint gives none the gripper can close on); without
/// one it lies over the centre of mass, along the mesh's longest horizontal principal axis,
/// spanning the cross-section there; where that cross-section is wider than the gripper or the
/// centre of mass lies outside the mesh (a C or L shape), it is the graspable part nearest the
/// centre of mass: a horizontal cross-section narrower than [`MAX_GRASP_WIDTH`] with room
/// either side for the open fingers to come down. A mesh with no such part loads with no grasp
/// region: the teleoperator and the oracles skip it
/// ([`ObjectSpec::ungraspable_reason`](super::ObjectSpec::ungraspable_reason)).
pub fn from_obj(
    path: impl AsRef<Path>,
    scale: f64,
    mass: Option<f64>,
    grasp_hint: Option<GraspHint>,
) -> Result<ObjectSpec, ObjectError> {
    let path = path.as_ref();
    let bad = |problem: String| ObjectError::BadMesh {
        path: path.to_path_buf(),
        problem,
    };
    if !(scale.is_finite() && scale > 0.0) {
        return Err(ObjectError::BadScale {
            path: path.to_path_buf(),
            scale: scale.to_string(),
        });
    }
    if !path.is_file() {
        return Err(bad("no such file".into()));
    }
    let (vertices, triangles) = read_triangles(path, scale).map_err(bad)?;
    let mut parts = decompose(&vertices, &triangles).map_err(bad)?;
    let object_t_file =
        place_at_rest(&mut parts).ok_or_else(|| bad("degenerate mesh: it has no volume".into()))?;
    let volume: f64 = parts
        .iter()
        .map(|p| geometry::part_volume_centroid(p).0)
        .sum();
    let mass = mass.unwrap_or_else(|| {
        (volume * DEFAULT_DENSITY).clamp(DEFAULT_MASS_RANGE.0, DEFAULT_MASS_RANGE.1)
    });
    let region = match grasp_hint {
        Some(GraspHint::Region(region)) => Some(region),
        Some(GraspHint::Point(point)) => {
            let at = object_t_file * (point * scale);
            let hint = || format!("grasp hint ({}, {}, {})", point.x, point.y, point.z);
            Some(
                cross_sections(&solids(&parts), &at)
                    .map_err(|problem| bad(format!("{}: {problem}", hint())))?
                    .into_iter()
                    .next()
                    .ok_or_else(|| {
                        bad(format!(
                            "{}: every horizontal cross-section through it is wider than the \
                             gripper closes on ({MAX_GRASP_WIDTH} m)",
                            hint()
                        ))
                    })?,
            )
        }
        None => default_grasp_region(&parts).or_else(|| nearest_graspable_part(&parts)),
    };
    let spec = ObjectSpec {
        name: path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        family: "mesh".into(),
        set: None,
        parts,
        mass,
        friction: DEFAULT_FRICTION,
        grasp_regions: region.into_iter().collect(),
    };
    spec.validate()?;
    Ok(spec)
}

/// Vertices and triangles (indices into the vertices).
type TriangleMesh = (Vec<Point3<f64>>, Vec<[u32; 3]>);

/// Reads all faces of all models, triangulated and scaled.
fn read_triangles(path: &Path, scale: f64) -> Result<TriangleMesh, String> {
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ..Default::default()
    };
    let (models, _materials) =
        tobj::load_obj(path, &options).map_err(|e| format!("cannot parse OBJ: {e}"))?;
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    for model in &models {
        let base = vertices.len() as u32;
        vertices.extend(
            model
                .mesh
                .positions
                .chunks_exact(3)
                .map(|p| Point3::new(p[0] as f64, p[1] as f64, p[2] as f64) * scale),
        );
        triangles.extend(
            model
                .mesh
                .indices
                .chunks_exact(3)
                .map(|t| [base + t[0], base + t[1], base + t[2]]),
        );
    }
    if triangles.is_empty() {
        return Err("the mesh has no faces".into());
    }
    if vertices.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
        return Err("a vertex coordinate is not a finite number".into());
    }
    let area: f64 = triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            0.5 * (b - a).cross(&(c - a)).norm()
        })
        .sum();
    if area < 1e-10 {
        return Err(format!(
            "degenerate mesh: its {} faces have no area",
            triangles.len()
        ));
    }
    Ok((vertices, triangles))
}

/// Convex decomposition into hull parts.
fn decompose(vertices: &[Point3<f64>], triangles: &[[u32; 3]]) -> Result<Vec<Part>, String> {
    let (lo, hi) = vertices
        .iter()
        .fold((vertices[0], vertices[0]), |(lo, hi), p| {
            (lo.inf(p), hi.sup(p))
        });
    let extents = hi - lo;
    if extents.min() < 1e-4 {
        return Err(format!(
            "degenerate mesh: it is flat ({:.4} x {:.4} x {:.4} m)",
            extents.x, extents.y, extents.z
        ));
    }
    // Decompose around the mesh's centre so that f32 keeps sub-micrometre precision.
    let centre = nalgebra::center(&lo, &hi);
    let points: Vec<parry3d::math::Vector> = vertices
        .iter()
        .map(|p| {
            let q = p - centre;
            parry3d::math::Vector::new(q.x as f32, q.y as f32, q.z as f32)
        })
        .collect();
    // A concavity tolerance of 5 % of the mesh's volume per part splits tool-like shapes into a
    // few hulls (a T-shaped hammer into 4) instead of the default 1 %'s dozen.
    let params = VHACDParameters {
        max_convex_hulls: 16,
        concavity: 0.05,
        ..VHACDParameters::default()
    };
    let decomposition = VHACD::decompose(&params, &points, triangles, true);
    let parts: Vec<Part> = decomposition
        .compute_exact_convex_hulls(&points, triangles)
        .into_iter()
        .filter_map(|(hull, _)| {
            let hull: Vec<Point3<f64>> = hull
                .iter()
                .map(|v| centre + Vector3::new(v.x as f64, v.y as f64, v.z as f64))
                .collect();
            let volume = geometry::hull_mass_properties(&hull)?.volume;
            (volume >= MIN_HULL_VOLUME).then(|| hull_part(&hull, MESH_COLOR))
        })
        .collect();
    if parts.is_empty() {
        return Err(
            "degenerate mesh: the convex decomposition found no solid part (is it closed?)".into(),
        );
    }
    Ok(parts)
}

/// The longest horizontal principal axis of the parts' volume (unit, in the xy plane).
fn longest_horizontal_axis(parts: &[Part]) -> Vector3<f64> {
    let mut volume = 0.0;
    let mut first = Vector3::zeros();
    let mut second = nalgebra::Matrix3::zeros();
    for part in parts {
        if let Primitive::ConvexHull { points } = &part.shape {
            let placed: Vec<Point3<f64>> = points
                .iter()
                .map(|&p| part.pose * Point3::from(p))
                .collect();
            if let Some(props) = geometry::hull_mass_properties(&placed) {
                volume += props.volume;
                first += props.centroid.coords * props.volume;
                second += props.second_moment;
            }
        }
    }
    let mean = first / volume;
    let covariance = second / volume - mean * mean.transpose();
    let angle = 0.5 * (2.0 * covariance[(0, 1)]).atan2(covariance[(0, 0)] - covariance[(1, 1)]);
    Vector3::new(angle.cos(), angle.sin(), 0.0)
}

/// The extent of material along `direction` through `from`: (distance back, distance forward)
/// to where the solids end, together at most `reach`, or `None` when `from` is not inside them.
fn material_extent(
    solids: &[Solid],
    from: &Point3<f64>,
    direction: &Vector3<f64>,
    reach: f64,
) -> Option<(f64, f64)> {
    if !any_contains(solids, from) {
        return None;
    }
    let scan = |sign: f64, reach: f64| {
        let mut distance = 0.0;
        while distance < reach
            && any_contains(
                solids,
                &(from + direction * (sign * (distance + SCAN_STEP))),
            )
        {
            distance += SCAN_STEP;
        }
        distance
    };
    let back = scan(-1.0, reach);
    Some((back, scan(1.0, reach - back)))
}

/// A grasp region over the centre of mass: centred on the cross-section there (across the
/// longest horizontal axis and vertically), spanning that cross-section's width; `None` when the
/// centre of mass is outside the mesh or that cross-section is wider than the gripper closes on.
fn default_grasp_region(parts: &[Part]) -> Option<GraspRegion> {
    let solids = solids(parts);
    let com = geometry::centre_of_mass(parts);
    let axis = longest_horizontal_axis(parts);
    let across = Vector3::z().cross(&axis);
    let (left, right) = material_extent(&solids, &com, &across, SCAN_REACH)?;
    if left + right >= MAX_GRASP_WIDTH {
        return None;
    }
    region_across(&solids, &com, &axis, left, right)
}

/// The region whose cross-section runs `left` and `right` of `at` across `axis`: centred on the
/// cross-section and on the material's height there.
fn region_across(
    solids: &[Solid],
    at: &Point3<f64>,
    axis: &Vector3<f64>,
    left: f64,
    right: f64,
) -> Option<GraspRegion> {
    let across = Vector3::z().cross(axis);
    let mut centre = at + across * (0.5 * (right - left));
    let (below, above) = material_extent(solids, &centre, &Vector3::z(), SCAN_REACH)?;
    centre.z += 0.5 * (above - below);
    let (back, forward) = material_extent(solids, &centre, axis, SCAN_REACH)?;
    Some(GraspRegion {
        centre,
        axis: *axis,
        half_length: back.min(forward).min(MAX_DEFAULT_HALF_LENGTH),
        width: (left + right).max(SCAN_STEP),
    })
}

/// The regions through `at` whose horizontal cross-section is narrower than the gripper closes
/// on, narrowest first; an error when `at` is not inside the solids.
fn cross_sections(solids: &[Solid], at: &Point3<f64>) -> Result<Vec<GraspRegion>, String> {
    if !any_contains(solids, at) {
        return Err("the point is not inside the mesh".into());
    }
    let mut sections: Vec<(f64, GraspRegion)> = (0..CROSS_SECTION_DIRECTIONS)
        .filter_map(|k| {
            let angle = std::f64::consts::PI * k as f64 / CROSS_SECTION_DIRECTIONS as f64;
            let axis = Vector3::new(angle.cos(), angle.sin(), 0.0);
            let across = Vector3::z().cross(&axis);
            let (left, right) = material_extent(solids, at, &across, MAX_GRASP_WIDTH)?;
            let width = left + right;
            if width >= MAX_GRASP_WIDTH {
                return None;
            }
            Some((width, region_across(solids, at, &axis, left, right)?))
        })
        .collect();
    sections.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(sections.into_iter().map(|(_, region)| region).collect())
}

/// Whether the gripper can pinch `region`: the material's sides under the pads face the
/// fingers (the cross-section a pad's length along the axis either way is about as wide, which
/// rules out a corner, where the pads would squeeze the object out), and the open fingers can
/// come down on either side without meeting the object (each pad's path, from the top of the
/// object down to its final height, is clear of material).
fn pinchable(solids: &[Solid], region: &GraspRegion, top: f64) -> bool {
    let across = Vector3::z().cross(&region.axis);
    let [pad_along, pad_half_thickness, _] = FINGER_PAD_HALF_EXTENTS;
    let lean = 2.0 * pad_along * MAX_SIDE_LEAN.tan();
    let sides_face_the_pads = [-pad_along, pad_along].iter().all(|s| {
        let at = region.centre + region.axis * *s;
        material_extent(solids, &at, &across, MAX_GRASP_WIDTH + lean)
            .is_none_or(|(left, right)| (left + right - region.width).abs() <= lean)
    });
    let inner = 0.5 * MAX_OPENING_WIDTH;
    let lowest = (region.centre.z - GRASP_DEPTH).max(LOWEST_FINGERTIP);
    let heights = ((top - lowest) / FINGER_PATH_STEP).ceil().max(0.0) as usize;
    let offsets = [-1.0, -0.5, 0.0, 0.5, 1.0];
    let depths = [0.0, 1.0, 2.0].map(|k| inner + k * pad_half_thickness);
    sides_face_the_pads
        && [-1.0, 1.0].iter().all(|side| {
            offsets.iter().all(|s| {
                depths.iter().all(|t| {
                    (0..=heights).all(|h| {
                        let mut p =
                            region.centre + region.axis * (s * pad_along) + across * (side * t);
                        p.z = (lowest + h as f64 * FINGER_PATH_STEP).min(top);
                        !any_contains(solids, &p)
                    })
                })
            })
        })
}

/// The graspable part nearest the centre of mass: over a grid on the footprint, nearest the
/// centre of mass first, the first point of the top surface with a cross-section the gripper
/// closes on and room for the fingers; `None` when the mesh has none.
fn nearest_graspable_part(parts: &[Part]) -> Option<GraspRegion> {
    let solids = solids(parts);
    let com = geometry::centre_of_mass(parts);
    let aabb = geometry::parts_aabb(parts)?;
    let extents = aabb.extents();
    let step = (extents.x.max(extents.y) / SEARCH_GRID_POINTS as f64).max(SEARCH_GRID_MIN_STEP);
    let cells = |extent: f64| (extent / step).floor() as usize;
    let mut grid: Vec<(f64, f64)> = (0..=cells(extents.x))
        .flat_map(|i| {
            (0..=cells(extents.y))
                .map(move |j| (aabb.mins.x + i as f64 * step, aabb.mins.y + j as f64 * step))
        })
        .collect();
    let distance = |&(x, y): &(f64, f64)| (x - com.x).hypot(y - com.y);
    grid.sort_by(|a, b| distance(a).total_cmp(&distance(b)));
    let top = aabb.maxs.z;
    grid.into_iter().find_map(|(x, y)| {
        // The first material a top-down gripper meets.
        let depth = (1..=(extents.z / SCAN_STEP) as usize)
            .map(|k| top - k as f64 * SCAN_STEP)
            .find(|&z| any_contains(&solids, &Point3::new(x, y, z)))?;
        cross_sections(&solids, &Point3::new(x, y, depth))
            .ok()?
            .into_iter()
            .find(|region| pinchable(&solids, region, top))
    })
}
