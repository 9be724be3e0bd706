//! User meshes: an OBJ file is convex-decomposed with parry's VHACD into convex hull parts and
//! put at rest in the object frame.

use std::path::Path;

use parry3d::transformation::vhacd::{VHACDParameters, VHACD};

use super::design::hull_part;
use super::geometry::{self, any_contains, place_at_rest, solids, Solid};
use super::{GraspRegion, ObjectError, ObjectSpec, MAX_GRASP_WIDTH};
use crate::math::{Point3, Vector3};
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

/// Imports an OBJ mesh (Z up, in metres after multiplying by `scale`) as an object called after
/// the file's stem. The mesh is decomposed into at most 16 convex hulls (VHACD, concavity 0.05),
/// rotated onto its stable face closest to facing down and recentred to the object-frame
/// convention.
///
/// `mass` defaults to the volume times 500 kg/m³, clamped to [0.02, 0.5] kg. `grasp_hint` is a
/// grasp region in the resulting object frame; without one the region lies over the centre of
/// mass, along the mesh's longest horizontal principal axis, and spans the cross-section there
/// (an error if that is wider than the gripper).
pub fn from_obj(
    path: impl AsRef<Path>,
    scale: f64,
    mass: Option<f64>,
    grasp_hint: Option<GraspRegion>,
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
    place_at_rest(&mut parts).ok_or_else(|| bad("degenerate mesh: it has no volume".into()))?;
    let volume: f64 = parts
        .iter()
        .map(|p| geometry::part_volume_centroid(p).0)
        .sum();
    let mass = mass.unwrap_or_else(|| {
        (volume * DEFAULT_DENSITY).clamp(DEFAULT_MASS_RANGE.0, DEFAULT_MASS_RANGE.1)
    });
    let region = match grasp_hint {
        Some(hint) => hint,
        None => default_grasp_region(&parts).map_err(bad)?,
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
        grasp_regions: vec![region],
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
/// to where the solids end, or `None` when `from` is not inside them.
fn material_extent(
    solids: &[Solid],
    from: &Point3<f64>,
    direction: &Vector3<f64>,
) -> Option<(f64, f64)> {
    if !any_contains(solids, from) {
        return None;
    }
    let reach = |sign: f64| {
        let mut distance = 0.0;
        while distance < SCAN_REACH
            && any_contains(
                solids,
                &(from + direction * (sign * (distance + SCAN_STEP))),
            )
        {
            distance += SCAN_STEP;
        }
        distance
    };
    Some((reach(-1.0), reach(1.0)))
}

/// A grasp region over the centre of mass: centred on the cross-section there (across the
/// longest horizontal axis and vertically), spanning that cross-section's width.
fn default_grasp_region(parts: &[Part]) -> Result<GraspRegion, String> {
    let solids = solids(parts);
    let com = geometry::centre_of_mass(parts);
    let axis = longest_horizontal_axis(parts);
    let across = Vector3::z().cross(&axis);
    let off_material = || {
        "the centre of mass is not inside the mesh, so there is no default grasp region; pass a \
         grasp hint"
            .to_string()
    };
    let (left, right) = material_extent(&solids, &com, &across).ok_or_else(off_material)?;
    let width = left + right;
    if width >= MAX_GRASP_WIDTH {
        return Err(format!(
            "the cross-section under the centre of mass is {width:.3} m wide, more than the \
             gripper closes on ({MAX_GRASP_WIDTH} m); pass a grasp hint"
        ));
    }
    let mut centre = com + across * (0.5 * (right - left));
    let (below, above) =
        material_extent(&solids, &centre, &Vector3::z()).ok_or_else(off_material)?;
    centre.z += 0.5 * (above - below);
    let (back, forward) = material_extent(&solids, &centre, &axis).ok_or_else(off_material)?;
    Ok(GraspRegion {
        centre,
        axis,
        half_length: back.min(forward).min(MAX_DEFAULT_HALF_LENGTH),
        width: width.max(SCAN_STEP),
    })
}
