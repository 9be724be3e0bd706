//! Triangle meshes tessellated from the shared convex primitives.

use super::RenderError;
use crate::math::{Iso, Point3, Vector3};
use crate::shape::{Part, Primitive};

/// Segments around a cylinder, capsule or ball: 16 keeps the inscribed polygon within 2% of the
/// radius (0.5 mm on a 2.5 cm can) at 60 triangles per cylinder.
const ROUND_SEGMENTS: u32 = 16;
/// Latitude bands of a ball (a capsule gets half of them on each cap).
const BALL_BANDS: u32 = 8;

/// A closed convex triangle mesh in its own frame, wound counter-clockwise seen from outside,
/// with unit outward face normals precomputed for shading and back-face culling.
#[derive(Clone, Debug, PartialEq)]
pub struct Mesh {
    vertices: Vec<[f32; 3]>,
    triangles: Vec<[u32; 3]>,
    normals: Vec<[f32; 3]>,
    bounding_center: [f32; 3],
    bounding_radius: f32,
}

impl Mesh {
    /// Tessellates a primitive in its own frame (cylinders and capsules along local Z).
    pub fn from_primitive(primitive: &Primitive) -> Result<Mesh, RenderError> {
        Self::tessellate(primitive, &Iso::identity())
    }

    /// Tessellates a part with its pose baked in: vertices are in the part's parent frame.
    pub fn from_part(part: &Part) -> Result<Mesh, RenderError> {
        Self::tessellate(&part.shape, &part.pose)
    }

    pub fn vertices(&self) -> &[[f32; 3]] {
        &self.vertices
    }

    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// Unit outward normal of each triangle, in the mesh frame.
    pub fn face_normals(&self) -> &[[f32; 3]] {
        &self.normals
    }

    /// Centre and radius of a sphere enclosing every vertex, used to skip meshes out of view.
    pub fn bounding_sphere(&self) -> ([f32; 3], f32) {
        (self.bounding_center, self.bounding_radius)
    }

    fn tessellate(primitive: &Primitive, frame_T_primitive: &Iso) -> Result<Mesh, RenderError> {
        let (shape, primitive_T_parry) = primitive
            .collision_shape()
            .map_err(|e| RenderError::InvalidPrimitive(e.to_string()))?;
        let (points, indices) = if let Some(s) = shape.as_cuboid() {
            s.to_trimesh()
        } else if let Some(s) = shape.as_cylinder() {
            s.to_trimesh(ROUND_SEGMENTS)
        } else if let Some(s) = shape.as_capsule() {
            s.to_trimesh(ROUND_SEGMENTS, BALL_BANDS)
        } else if let Some(s) = shape.as_ball() {
            s.to_trimesh(ROUND_SEGMENTS, BALL_BANDS)
        } else if let Some(s) = shape.as_convex_polyhedron() {
            s.to_trimesh()
        } else {
            unreachable!("collision_shape only builds the five primitive kinds")
        };
        let frame_T_parry = frame_T_primitive * primitive_T_parry;
        let vertices: Vec<Point3<f64>> = points
            .iter()
            .map(|p| frame_T_parry * Point3::new(p.x as f64, p.y as f64, p.z as f64))
            .collect();
        Ok(Self::from_convex_vertices(vertices, &indices))
    }

    /// Orients every triangle outward (the shape is convex, so its vertex centroid is inside)
    /// and drops degenerate ones, so culling and shading never depend on parry's winding.
    fn from_convex_vertices(vertices: Vec<Point3<f64>>, indices: &[[u32; 3]]) -> Mesh {
        let centroid = vertices
            .iter()
            .fold(Vector3::zeros(), |acc, p| acc + p.coords)
            / vertices.len() as f64;
        let mut triangles = Vec::with_capacity(indices.len());
        let mut normals = Vec::with_capacity(indices.len());
        for &[i, j, k] in indices {
            let (a, b, c) = (
                vertices[i as usize],
                vertices[j as usize],
                vertices[k as usize],
            );
            let cross = (b - a).cross(&(c - a));
            let norm = cross.norm();
            if norm <= 1e-14 {
                continue;
            }
            let mut normal = cross / norm;
            if normal.dot(&(a.coords - centroid)) < 0.0 {
                triangles.push([i, k, j]);
                normal = -normal;
            } else {
                triangles.push([i, j, k]);
            }
            normals.push([normal.x as f32, normal.y as f32, normal.z as f32]);
        }
        let bounding_radius = vertices
            .iter()
            .map(|p| (p.coords - centroid).norm())
            .fold(0.0, f64::max);
        Mesh {
            vertices: vertices
                .iter()
                .map(|p| [p.x as f32, p.y as f32, p.z as f32])
                .collect(),
            triangles,
            normals,
            bounding_center: [centroid.x as f32, centroid.y as f32, centroid.z as f32],
            // Pad for the f32 rounding of the vertices.
            bounding_radius: (bounding_radius * (1.0 + 1e-5) + 1e-6) as f32,
        }
    }
}
