//! The object library: 30 procedurally generated tools and kitchen objects in the paper's seen and
//! unseen sets, plus user meshes imported from OBJ files.
//!
//! Every object is a compound of convex [`Part`]s in its object frame: the origin lies on the
//! table-contact plane (the lowest point of the object at rest is z = 0) at the centre of its xy
//! bounding box, and the object lies in its natural stable resting pose. Each object carries its
//! functional grasp regions (a pan's handle, a marker's body, a bowl's rim wall): ground truth for
//! the scripted teleoperator, oracles and evaluation only.

mod design;
mod generators;
mod geometry;
mod library;
mod mesh;
#[cfg(test)]
mod tests;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

pub use geometry::Aabb;
pub use library::library;
pub use mesh::{from_obj, GraspHint};

use crate::math::{Iso, Point3, Vector3};
use crate::shape::{Part, Primitive};

/// The widest cross-section a grasp region may have: the Panda gripper opens to 0.08 m.
pub const MAX_GRASP_WIDTH: f64 = 0.075;

/// Which of the paper's two 15-object sets an object belongs to: the affordance model is trained
/// on the seen set only.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectSet {
    Seen,
    Unseen,
}

/// Where a top-down parallel gripper should close on an object (ground truth).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraspRegion {
    /// Centre of the region in the object frame: where the TCP goes.
    pub centre: Point3<f64>,
    /// Unit long axis of the handle or body in the object frame. The fingers close across it.
    pub axis: Vector3<f64>,
    /// How far along the axis, each side of the centre, the region extends.
    pub half_length: f64,
    /// The width of the cross-section the fingers close on, below [`MAX_GRASP_WIDTH`].
    pub width: f64,
}

impl GraspRegion {
    /// The region expressed in another frame: `t` is new_T_current.
    pub fn transformed(&self, t: &Iso) -> GraspRegion {
        GraspRegion {
            centre: t * self.centre,
            axis: t * self.axis,
            ..self.clone()
        }
    }
}

/// One object: geometry, mass properties and ground-truth grasp regions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectSpec {
    /// Unique name, e.g. "hammer_1".
    pub name: String,
    /// The paper's object class (the curriculum swaps objects within a class): "hammer",
    /// "power_drill", "frying_pan", "small_tool", "misc", "tool", "screwdriver"; "mesh" for
    /// imported meshes.
    pub family: String,
    /// The paper's set; `None` for imported meshes.
    pub set: Option<ObjectSet>,
    /// Convex parts; part poses are object_T_part.
    pub parts: Vec<Part>,
    /// Total mass in kg (uniform density over the parts).
    pub mass: f64,
    /// Coulomb friction coefficient of the object's surface.
    pub friction: f64,
    /// Functional grasp regions, the preferred one first.
    pub grasp_regions: Vec<GraspRegion>,
}

impl ObjectSpec {
    /// The bounding box in the object frame.
    ///
    /// # Panics
    /// If the object has no parts ([`ObjectSpec::validate`] rejects such specs).
    pub fn aabb(&self) -> Aabb {
        geometry::parts_aabb(&self.parts)
            .unwrap_or_else(|| panic!("object {:?} has no parts", self.name))
    }

    /// The centre of mass in the object frame, assuming uniform density.
    pub fn centre_of_mass(&self) -> Point3<f64> {
        geometry::centre_of_mass(&self.parts)
    }

    /// The total volume of the parts in m³ (overlaps counted twice).
    pub fn volume(&self) -> f64 {
        self.parts
            .iter()
            .map(|p| geometry::part_volume_centroid(p).0)
            .sum()
    }

    /// The grasp point in the world and the gripper yaw for a top-down grasp of region
    /// `region_index` when the object is at `world_t_object`. With the top-down TCP rotation
    /// Rz(yaw) * Rx(π), the TCP x axis runs along the region's axis projected on the table and
    /// the fingers (TCP y) close across it. The yaw is wrapped to (-π/2, π/2] (the gripper is
    /// symmetric); it is 0 when the axis is vertical, where any yaw closes across it.
    ///
    /// # Panics
    /// If `region_index` is not the index of one of the object's grasp regions.
    pub fn grasp_pose_topdown(
        &self,
        region_index: usize,
        world_t_object: &Iso,
    ) -> (Point3<f64>, f64) {
        let region = self.grasp_regions.get(region_index).unwrap_or_else(|| {
            panic!(
                "object {:?} has {} grasp regions, not {}",
                self.name,
                self.grasp_regions.len(),
                region_index + 1
            )
        });
        let axis = world_t_object.rotation * region.axis;
        let yaw = if axis.xy().norm() > 1e-9 {
            let yaw = axis.y.atan2(axis.x);
            if yaw > std::f64::consts::FRAC_PI_2 {
                yaw - std::f64::consts::PI
            } else if yaw <= -std::f64::consts::FRAC_PI_2 {
                yaw + std::f64::consts::PI
            } else {
                yaw
            }
        } else {
            0.0
        };
        (world_t_object * region.centre, yaw)
    }

    /// Why the teleoperator and the oracles cannot grasp the object (they skip it), or `None`
    /// when it has a grasp region: an imported mesh may have none.
    pub fn ungraspable_reason(&self) -> Option<String> {
        self.grasp_regions.is_empty().then(|| {
            format!(
                "no grasp region: no part of the mesh has a horizontal cross-section narrower \
                 than the gripper closes on ({MAX_GRASP_WIDTH} m) with room for the fingers; \
                 give one with a grasp hint (PATH.obj@grasp=X:Y:Z)"
            )
        })
    }

    /// Checks that the spec describes a physical object: at least one part, finite poses,
    /// positive sizes, hulls with volume, a positive mass, a non-negative friction and
    /// well-formed grasp regions.
    pub fn validate(&self) -> Result<(), ObjectError> {
        let invalid = |problem: String| ObjectError::InvalidSpec {
            name: self.name.clone(),
            problem,
        };
        if self.name.trim().is_empty() {
            return Err(invalid("the name is empty".into()));
        }
        if self.parts.is_empty() {
            return Err(invalid("it has no parts".into()));
        }
        for (i, part) in self.parts.iter().enumerate() {
            part_problem(part).map_or(Ok(()), |p| Err(invalid(format!("part {i}: {p}"))))?;
        }
        if !(self.mass.is_finite() && self.mass > 0.0) {
            return Err(invalid(format!(
                "mass {} kg is not a positive number",
                self.mass
            )));
        }
        if !(self.friction.is_finite() && self.friction >= 0.0) {
            return Err(invalid(format!(
                "friction {} is not a number >= 0",
                self.friction
            )));
        }
        for (i, region) in self.grasp_regions.iter().enumerate() {
            region_problem(region)
                .map_or(Ok(()), |p| Err(invalid(format!("grasp region {i}: {p}"))))?;
        }
        Ok(())
    }
}

fn part_problem(part: &Part) -> Option<String> {
    let pose = &part.pose;
    if !(pose.translation.vector.iter().all(|v| v.is_finite())
        && pose.rotation.coords.iter().all(|v| v.is_finite()))
    {
        return Some("its pose is not finite".into());
    }
    let positive = |what: &str, v: f64| {
        (!(v.is_finite() && v > 0.0)).then(|| format!("{what} {v} is not positive"))
    };
    match &part.shape {
        Primitive::Cuboid { half_extents } => half_extents
            .iter()
            .find_map(|&e| positive("cuboid half extent", e)),
        Primitive::Cylinder {
            half_height,
            radius,
        }
        | Primitive::Capsule {
            half_height,
            radius,
        } => positive("half height", *half_height).or_else(|| positive("radius", *radius)),
        Primitive::Ball { radius } => positive("radius", *radius),
        Primitive::ConvexHull { points } => {
            if points.iter().flatten().any(|v| !v.is_finite()) {
                return Some("a hull point is not finite".into());
            }
            let points: Vec<Point3<f64>> = points.iter().map(|&p| p.into()).collect();
            match geometry::hull_mass_properties(&points) {
                Some(props) if props.volume > 1e-12 => None,
                _ => Some(format!("its {} hull points span no volume", points.len())),
            }
        }
    }
}

fn region_problem(region: &GraspRegion) -> Option<String> {
    if !region.centre.iter().all(|v| v.is_finite()) {
        return Some("the centre is not finite".into());
    }
    let norm = region.axis.norm();
    if !norm.is_finite() || (norm - 1.0).abs() >= 1e-6 {
        return Some(format!(
            "the axis {:?} is not a unit vector",
            region.axis.as_slice()
        ));
    }
    if !(region.half_length.is_finite() && region.half_length >= 0.0) {
        return Some(format!(
            "half length {} is not a number >= 0",
            region.half_length
        ));
    }
    if !(region.width.is_finite() && region.width > 0.0 && region.width < MAX_GRASP_WIDTH) {
        return Some(format!(
            "width {} m is outside (0, {MAX_GRASP_WIDTH}) m, the gripper's reach",
            region.width
        ));
    }
    None
}

/// Errors of the object library: selection, import and validation.
#[derive(Debug, thiserror::Error)]
pub enum ObjectError {
    #[error("unknown object {name:?}{}", near_match_hint(.near_matches))]
    UnknownObject {
        name: String,
        near_matches: Vec<String>,
    },
    #[error("object {name:?} is selected twice")]
    Duplicate { name: String },
    #[error(
        "bad object selection {spec:?}: {problem} (expected \"seen\", \"unseen\", \"all\", or \
         comma-separated object names and OBJ paths such as meshes/a.obj@0.5)"
    )]
    BadSelection { spec: String, problem: String },
    #[error("{}: bad scale {scale}: expected a finite number > 0", .path.display())]
    BadScale { path: PathBuf, scale: String },
    #[error(
        "{}: bad option {option:?}: {problem} (expected a scale such as @0.5 or a grasp hint \
         such as @grasp=0.1:0:0.02, a point of the part to grasp in the file's coordinates)",
        .path.display()
    )]
    BadMeshOption {
        path: PathBuf,
        option: String,
        problem: String,
    },
    #[error("{}: {problem}", .path.display())]
    BadMesh { path: PathBuf, problem: String },
    #[error("object {name:?}: {problem}")]
    InvalidSpec { name: String, problem: String },
}

fn near_match_hint(near: &[String]) -> String {
    if near.is_empty() {
        "; run with \"all\" to list the library".into()
    } else {
        format!("; did you mean {}?", near.join(", "))
    }
}

/// Library names close to `name` (edit distance, or one containing the other), best first.
fn near_matches(name: &str) -> Vec<String> {
    let mut scored: Vec<(usize, String)> = library()
        .into_iter()
        .filter_map(|o| {
            let distance = strsim::levenshtein(name, &o.name);
            let contains = !name.is_empty() && (o.name.contains(name) || name.contains(&o.name));
            (distance <= 3 || contains).then_some((distance, o.name))
        })
        .collect();
    scored.sort();
    scored.into_iter().take(5).map(|(_, n)| n).collect()
}

/// The library object called `name`.
pub fn by_name(name: &str) -> Result<ObjectSpec, ObjectError> {
    library()
        .into_iter()
        .find(|o| o.name == name)
        .ok_or_else(|| ObjectError::UnknownObject {
            name: name.to_string(),
            near_matches: near_matches(name),
        })
}

/// Objects named by a selection string: "seen", "unseen", "all", or a comma-separated list of
/// library names and OBJ file paths. A path ends in `.obj`, followed by optional `@` options: a
/// scale (`meshes/a.obj@0.5`) and a grasp hint, a point of the part to grasp in the file's own
/// coordinates (`meshes/a.obj@grasp=0.1:0:0.02`, see [`GraspHint::Point`]); it is imported with
/// a default mass, and without a hint the default grasp region ([`from_obj`]). Keywords may
/// appear in a list too; an object may be selected once.
pub fn select(spec: &str) -> Result<Vec<ObjectSpec>, ObjectError> {
    let bad = |problem: &str| ObjectError::BadSelection {
        spec: spec.to_string(),
        problem: problem.to_string(),
    };
    if spec.trim().is_empty() {
        return Err(bad("it is empty"));
    }
    let mut chosen: Vec<ObjectSpec> = Vec::new();
    for item in spec.split(',').map(str::trim) {
        if item.is_empty() {
            return Err(bad("it has an empty entry"));
        }
        let objects = match item.to_ascii_lowercase().as_str() {
            "all" => library(),
            "seen" => objects_in(ObjectSet::Seen),
            "unseen" => objects_in(ObjectSet::Unseen),
            _ => match obj_entry(item)? {
                Some(entry) => vec![from_obj(&entry.path, entry.scale, None, entry.grasp_hint)?],
                None => vec![by_name(item)?],
            },
        };
        for object in objects {
            if chosen.iter().any(|c| c.name == object.name) {
                return Err(ObjectError::Duplicate { name: object.name });
            }
            chosen.push(object);
        }
    }
    Ok(chosen)
}

fn objects_in(set: ObjectSet) -> Vec<ObjectSpec> {
    library()
        .into_iter()
        .filter(|o| o.set == Some(set))
        .collect()
}

/// An OBJ entry of a selection.
#[derive(Debug, PartialEq)]
struct ObjEntry {
    path: PathBuf,
    scale: f64,
    grasp_hint: Option<GraspHint>,
}

/// Parses `path.obj` followed by `@` options (`@0.5`, `@grasp=x:y:z`); `None` when the entry is
/// not an OBJ path.
fn obj_entry(item: &str) -> Result<Option<ObjEntry>, ObjectError> {
    // The path ends at its last ".obj" followed by the end or an option.
    let lower = item.to_ascii_lowercase();
    let Some(end) = lower
        .match_indices(".obj")
        .map(|(i, _)| i + 4)
        .filter(|&end| end == item.len() || item[end..].starts_with('@'))
        .last()
    else {
        return Ok(None);
    };
    let path = PathBuf::from(&item[..end]);
    let mut entry = ObjEntry {
        path: path.clone(),
        scale: 1.0,
        grasp_hint: None,
    };
    if end == item.len() {
        return Ok(Some(entry));
    }
    let mut scale_given = false;
    for option in item[end + 1..].split('@') {
        let bad = |problem: &str| ObjectError::BadMeshOption {
            path: path.clone(),
            option: option.to_string(),
            problem: problem.to_string(),
        };
        match option.split_once('=') {
            None => {
                if std::mem::replace(&mut scale_given, true) {
                    return Err(bad("the scale is given twice"));
                }
                entry.scale = option
                    .trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|s| s.is_finite() && *s > 0.0)
                    .ok_or_else(|| ObjectError::BadScale {
                        path: path.clone(),
                        scale: option.to_string(),
                    })?;
            }
            Some(("grasp", point)) => {
                if entry.grasp_hint.is_some() {
                    return Err(bad("the grasp hint is given twice"));
                }
                let coordinates: Vec<f64> = point
                    .split(':')
                    .map(|v| v.trim().parse::<f64>().ok().filter(|v| v.is_finite()))
                    .collect::<Option<_>>()
                    .ok_or_else(|| bad("a coordinate is not a finite number"))?;
                let [x, y, z] = coordinates[..] else {
                    return Err(bad("a grasp hint has three coordinates x:y:z"));
                };
                entry.grasp_hint = Some(GraspHint::Point(Point3::new(x, y, z)));
            }
            Some((key, _)) => return Err(bad(&format!("unknown option {key:?}"))),
        }
    }
    Ok(Some(entry))
}
