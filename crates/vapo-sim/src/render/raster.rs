//! The z-buffer rasterizer: near-plane clipping in camera space, fixed-point edge functions
//! with the top-left fill rule (adjacent triangles share every pixel exactly once), pixel-centre
//! sampling, and depth interpolated as 1/z (perspective correct).

use super::camera::Camera;
use super::mesh::Mesh;
use super::RenderError;
use crate::math::{Iso, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Sub-pixel precision of snapped vertices: 1/256 pixel.
const SUBPIXEL_BITS: u32 = 8;
const ONE: i64 = 1 << SUBPIXEL_BITS;
const HALF: i64 = ONE / 2;
/// Vertices projecting further than this many pixels outside the image are clipped in camera
/// space first, which bounds the fixed-point coordinates (and their products) well within i64.
const GUARD_BAND_PX: f32 = 2048.0;
/// A triangle clipped by 5 planes has at most 3 + 5 vertices.
const MAX_CLIPPED_VERTICES: usize = 8;

/// One mesh placed in the world for a render. `seg_id` is written to the segmentation map
/// (0 is reserved for the background; the caller chooses the ids).
#[derive(Clone, Copy, Debug)]
pub struct RenderItem<'a> {
    pub mesh: &'a Mesh,
    pub world_T_mesh: Iso,
    pub color: [u8; 3],
    pub seg_id: u32,
}

/// Which images a render fills. The depth test always runs; outputs not asked for come back
/// as empty vectors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderOutputs {
    pub rgb: bool,
    pub depth: bool,
    pub seg: bool,
}

impl Default for RenderOutputs {
    fn default() -> Self {
        RenderOutputs {
            rgb: true,
            depth: true,
            seg: true,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RendererConfig {
    /// Direction towards a distant light, world frame (normalised when the renderer is built).
    pub light_dir: [f64; 3],
    /// Brightness of faces turned away from the light, in [0, 1]; a face lit head-on is at 1.
    pub ambient: f64,
    /// RGB where nothing is hit.
    pub background: [u8; 3],
    pub outputs: RenderOutputs,
}

impl Default for RendererConfig {
    /// Light from above, slightly in front of and left of the robot.
    fn default() -> Self {
        RendererConfig {
            light_dir: [0.3, 0.2, 1.0],
            ambient: 0.35,
            background: [178, 190, 204],
            outputs: RenderOutputs::default(),
        }
    }
}

/// A rendered image: row-major, `rgb` HxWx3, `depth` HxW camera z in metres (background =
/// the camera's `far`), `seg` HxW ids (background = 0).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
    pub depth: Vec<f32>,
    pub seg: Vec<u32>,
}

impl Frame {
    pub fn rgb_at(&self, row: usize, col: usize) -> Option<[u8; 3]> {
        let i = self.index(row, col)? * 3;
        self.rgb.get(i..i + 3).map(|p| [p[0], p[1], p[2]])
    }

    pub fn depth_at(&self, row: usize, col: usize) -> Option<f32> {
        self.depth.get(self.index(row, col)?).copied()
    }

    pub fn seg_at(&self, row: usize, col: usize) -> Option<u32> {
        self.seg.get(self.index(row, col)?).copied()
    }

    fn index(&self, row: usize, col: usize) -> Option<usize> {
        (row < self.height && col < self.width).then_some(row * self.width + col)
    }
}

/// Flat-shaded Lambert + ambient rasterizer. Meshes are closed (they come from convex
/// primitives), so back faces are culled.
#[derive(Clone, Debug)]
pub struct Renderer {
    config: RendererConfig,
    light_dir: Vector3<f64>,
}

impl Renderer {
    pub fn new(config: RendererConfig) -> Result<Renderer, RenderError> {
        let light = Vector3::from(config.light_dir);
        if !light.iter().all(|x| x.is_finite()) || light.norm() < 1e-9 {
            return Err(RenderError::config(
                "renderer.light_dir",
                format!(
                    "must be a finite non-zero vector, got {:?}",
                    config.light_dir
                ),
            ));
        }
        if !(0.0..=1.0).contains(&config.ambient) {
            return Err(RenderError::config(
                "renderer.ambient",
                format!("must be in [0, 1], got {}", config.ambient),
            ));
        }
        Ok(Renderer {
            light_dir: light.normalize(),
            config,
        })
    }

    pub fn config(&self) -> &RendererConfig {
        &self.config
    }

    pub fn render(&self, camera: &Camera, items: &[RenderItem]) -> Frame {
        let mut frame = Frame::default();
        self.render_into(camera, items, &mut frame);
        frame
    }

    /// Renders into `frame`, reusing its image buffers.
    pub fn render_into(&self, camera: &Camera, items: &[RenderItem], frame: &mut Frame) {
        let (width, height) = (camera.width(), camera.height());
        let pixels = width * height;
        let outputs = self.config.outputs;
        frame.width = width;
        frame.height = height;
        reset(&mut frame.depth, pixels, camera.far as f32);
        frame.rgb.clear();
        if outputs.rgb {
            let bg = self.config.background;
            frame.rgb.extend((0..pixels).flat_map(|_| bg));
        }
        reset(&mut frame.seg, if outputs.seg { pixels } else { 0 }, 0);

        let mut canvas = Canvas {
            width,
            height,
            depth: &mut frame.depth,
            rgb: &mut frame.rgb,
            seg: &mut frame.seg,
        };
        let view = View::new(camera);
        let cam_T_world = camera.world_T_cam.inverse();
        let mut scratch = Scratch::default();
        for item in items {
            self.draw_item(
                &view,
                &(cam_T_world * item.world_T_mesh),
                item,
                &mut canvas,
                &mut scratch,
            );
        }
        if !outputs.depth {
            frame.depth.clear();
        }
    }

    fn draw_item(
        &self,
        view: &View,
        cam_T_mesh: &Iso,
        item: &RenderItem,
        canvas: &mut Canvas,
        scratch: &mut Scratch,
    ) {
        let mesh = item.mesh;
        let (center, radius) = mesh.bounding_sphere();
        let center_cam =
            cam_T_mesh * Point3::new(center[0] as f64, center[1] as f64, center[2] as f64);
        if !view.sphere_visible(&center_cam, radius as f64) {
            return;
        }
        let m = cam_T_mesh.to_homogeneous().cast::<f32>();
        scratch.cam.clear();
        scratch.screen.clear();
        for v in mesh.vertices() {
            let p = [
                m[(0, 0)] * v[0] + m[(0, 1)] * v[1] + m[(0, 2)] * v[2] + m[(0, 3)],
                m[(1, 0)] * v[0] + m[(1, 1)] * v[1] + m[(1, 2)] * v[2] + m[(1, 3)],
                m[(2, 0)] * v[0] + m[(2, 1)] * v[1] + m[(2, 2)] * v[2] + m[(2, 3)],
            ];
            scratch.cam.push(p);
            scratch.screen.push(view.project_unclipped(p));
        }
        // Culling and shading happen in the mesh frame: no per-face normal transform.
        let eye = cam_T_mesh
            .inverse_transform_point(&Point3::origin())
            .cast::<f32>();
        let light = (item.world_T_mesh.rotation.inverse() * self.light_dir).cast::<f32>();
        let ambient = self.config.ambient as f32;
        for (tri, n) in mesh.triangles().iter().zip(mesh.face_normals()) {
            let [i0, i1, i2] = tri.map(|i| i as usize);
            let a = mesh.vertices()[i0];
            let to_face = [a[0] - eye.x, a[1] - eye.y, a[2] - eye.z];
            if n[0] * to_face[0] + n[1] * to_face[1] + n[2] * to_face[2] >= 0.0 {
                continue;
            }
            let lambert = (n[0] * light.x + n[1] * light.y + n[2] * light.z).max(0.0);
            let intensity = ambient + (1.0 - ambient) * lambert;
            let color = item
                .color
                .map(|c| (c as f32 * intensity).round().min(255.0) as u8);
            let shade = Shade {
                color,
                seg_id: item.seg_id,
            };
            match (scratch.screen[i0], scratch.screen[i1], scratch.screen[i2]) {
                (Some(s0), Some(s1), Some(s2)) => canvas.fill_triangle(s0, s1, s2, shade),
                _ => {
                    let corners = [scratch.cam[i0], scratch.cam[i1], scratch.cam[i2]];
                    draw_clipped(view, corners, shade, canvas)
                }
            }
        }
    }
}

/// Clips a camera-space triangle against the near plane (and the guard band) and fills the
/// resulting convex polygon as a fan.
fn draw_clipped(view: &View, corners: [[f32; 3]; 3], shade: Shade, canvas: &mut Canvas) {
    let mut polygon = Polygon::triangle(corners);
    for plane in &view.clip_planes {
        if !polygon.clip(plane) {
            return;
        }
    }
    let vertices = polygon.vertices();
    let first = view.project(vertices[0]);
    let mut previous = view.project(vertices[1]);
    for &p in &vertices[2..] {
        let next = view.project(p);
        canvas.fill_triangle(first, previous, next, shade);
        previous = next;
    }
}

fn reset<T: Copy>(buffer: &mut Vec<T>, len: usize, value: T) {
    buffer.clear();
    buffer.resize(len, value);
}

/// Per-render vertex buffers, reused across meshes.
#[derive(Default)]
struct Scratch {
    cam: Vec<[f32; 3]>,
    screen: Vec<Option<ScreenVertex>>,
}

/// A plane `n . p + d >= 0` (inside) in camera space.
#[derive(Clone, Copy, Debug)]
struct Plane {
    n: [f32; 3],
    d: f32,
}

impl Plane {
    fn distance(&self, p: [f32; 3]) -> f32 {
        self.n[0] * p[0] + self.n[1] * p[1] + self.n[2] * p[2] + self.d
    }
}

/// The camera's projection in f32, its clip planes and its view frustum.
struct View {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    near: f32,
    guard: [f32; 4],
    /// Near plane, then the four guard-band planes.
    clip_planes: [Plane; 5],
    /// Unit normals of the planes through the optical centre bounding the image, and the
    /// near and far depths, for culling whole meshes by their bounding sphere.
    side_normals: [Vector3<f64>; 4],
    far: f64,
}

impl View {
    fn new(camera: &Camera) -> View {
        let k = &camera.intrinsics;
        let (fx, fy, cx, cy) = (k.fx as f32, k.fy as f32, k.cx as f32, k.cy as f32);
        let (w, h) = (k.width as f32, k.height as f32);
        let g = GUARD_BAND_PX;
        // u >= -g  <=>  fx x + (cx + g) z >= 0, and likewise for the other sides.
        let side = |nx: f32, ny: f32, nz: f32| Plane {
            n: [nx, ny, nz],
            d: 0.0,
        };
        let clip_planes = [
            Plane {
                n: [0.0, 0.0, 1.0],
                d: -(camera.near as f32),
            },
            side(fx, 0.0, cx + g),
            side(-fx, 0.0, w + g - cx),
            side(0.0, fy, cy + g),
            side(0.0, -fy, h + g - cy),
        ];
        let (w, h) = (k.width as f64, k.height as f64);
        let side_normals = [
            Vector3::new(k.fx, 0.0, k.cx),
            Vector3::new(-k.fx, 0.0, w - k.cx),
            Vector3::new(0.0, k.fy, k.cy),
            Vector3::new(0.0, -k.fy, h - k.cy),
        ]
        .map(|n| n.normalize());
        View {
            fx,
            fy,
            cx,
            cy,
            near: camera.near as f32,
            guard: [-g, w as f32 + g, -g, h as f32 + g],
            clip_planes,
            side_normals,
            far: camera.far,
        }
    }

    fn sphere_visible(&self, center: &Point3<f64>, radius: f64) -> bool {
        center.z + radius >= self.near as f64
            && center.z - radius <= self.far
            && self
                .side_normals
                .iter()
                .all(|n| n.dot(&center.coords) >= -radius)
    }

    /// Projects a vertex that needs no clipping; None if it is nearer than the near plane or
    /// outside the guard band.
    fn project_unclipped(&self, p: [f32; 3]) -> Option<ScreenVertex> {
        if p[2] < self.near {
            return None;
        }
        let u = self.fx * p[0] / p[2] + self.cx;
        let v = self.fy * p[1] / p[2] + self.cy;
        let [u_min, u_max, v_min, v_max] = self.guard;
        if (u_min..=u_max).contains(&u) && (v_min..=v_max).contains(&v) {
            Some(self.snap(u, v, p[2]))
        } else {
            None
        }
    }

    /// Projects a clipped vertex (z > 0 and inside the guard band, up to rounding).
    fn project(&self, p: [f32; 3]) -> ScreenVertex {
        self.snap(
            self.fx * p[0] / p[2] + self.cx,
            self.fy * p[1] / p[2] + self.cy,
            p[2],
        )
    }

    fn snap(&self, u: f32, v: f32, z: f32) -> ScreenVertex {
        ScreenVertex {
            x: (u * ONE as f32).round() as i64,
            y: (v * ONE as f32).round() as i64,
            inv_z: 1.0 / z,
        }
    }
}

/// A convex polygon being clipped, stored inline.
struct Polygon {
    vertices: [[f32; 3]; MAX_CLIPPED_VERTICES],
    len: usize,
}

impl Polygon {
    fn triangle(corners: [[f32; 3]; 3]) -> Polygon {
        let mut vertices = [[0.0; 3]; MAX_CLIPPED_VERTICES];
        vertices[..3].copy_from_slice(&corners);
        Polygon { vertices, len: 3 }
    }

    fn vertices(&self) -> &[[f32; 3]] {
        &self.vertices[..self.len]
    }

    /// Keeps the part inside `plane`; false when nothing is left. New vertices are always
    /// interpolated from the inside end of an edge to the outside end, so two triangles sharing
    /// a clipped edge get bit-identical vertices (no crack along the near plane).
    fn clip(&mut self, plane: &Plane) -> bool {
        let distances: [f32; MAX_CLIPPED_VERTICES] = std::array::from_fn(|i| {
            if i < self.len {
                plane.distance(self.vertices[i])
            } else {
                0.0
            }
        });
        let d = &distances[..self.len];
        if d.iter().all(|&x| x >= 0.0) {
            return true;
        }
        if d.iter().all(|&x| x < 0.0) {
            self.len = 0;
            return false;
        }
        let mut out = [[0.0; 3]; MAX_CLIPPED_VERTICES];
        let mut n = 0;
        for i in 0..self.len {
            let j = (i + 1) % self.len;
            let (p, q) = (self.vertices[i], self.vertices[j]);
            let (dp, dq) = (d[i], d[j]);
            if dp >= 0.0 {
                out[n] = p;
                n += 1;
            }
            if (dp >= 0.0) != (dq >= 0.0) {
                let (inside, d_in, outside, d_out) = if dp >= 0.0 {
                    (p, dp, q, dq)
                } else {
                    (q, dq, p, dp)
                };
                let t = d_in / (d_in - d_out);
                out[n] = std::array::from_fn(|k| inside[k] + (outside[k] - inside[k]) * t);
                n += 1;
            }
        }
        self.vertices = out;
        self.len = n;
        n >= 3
    }
}

/// A vertex snapped to the sub-pixel grid, with 1/z for perspective-correct depth.
#[derive(Clone, Copy, Debug)]
struct ScreenVertex {
    x: i64,
    y: i64,
    inv_z: f32,
}

#[derive(Clone, Copy, Debug)]
struct Shade {
    color: [u8; 3],
    seg_id: u32,
}

/// Twice the signed area of (a, b, p); positive when p lies on the interior side of a -> b for
/// triangles wound clockwise on screen (y down).
fn edge(a: ScreenVertex, b: ScreenVertex, px: i64, py: i64) -> i64 {
    (b.x - a.x) * (py - a.y) - (b.y - a.y) * (px - a.x)
}

/// Top-left rule for that winding: a pixel centre exactly on an edge belongs to the triangle
/// only if the edge is a top edge (horizontal, going right) or a left edge (going up).
fn is_top_left(a: ScreenVertex, b: ScreenVertex) -> bool {
    (a.y == b.y && b.x > a.x) || b.y < a.y
}

struct Canvas<'a> {
    width: usize,
    height: usize,
    depth: &'a mut [f32],
    /// Empty when RGB is not rendered.
    rgb: &'a mut [u8],
    /// Empty when segmentation is not rendered.
    seg: &'a mut [u32],
}

impl Canvas<'_> {
    fn fill_triangle(
        &mut self,
        v0: ScreenVertex,
        v1: ScreenVertex,
        v2: ScreenVertex,
        shade: Shade,
    ) {
        let area = edge(v0, v1, v2.x, v2.y);
        let (v1, v2, area) = match area.signum() {
            0 => return,
            1 => (v1, v2, area),
            _ => (v2, v1, -area),
        };
        // Pixel c has its centre at c * ONE + HALF; keep the columns/rows whose centres fall
        // inside the bounding box.
        let first = |min: i64| (min - HALF + ONE - 1).div_euclid(ONE);
        let last = |max: i64| (max - HALF).div_euclid(ONE);
        let col0 = first(v0.x.min(v1.x).min(v2.x)).max(0);
        let col1 = last(v0.x.max(v1.x).max(v2.x)).min(self.width as i64 - 1);
        let row0 = first(v0.y.min(v1.y).min(v2.y)).max(0);
        let row1 = last(v0.y.max(v1.y).max(v2.y)).min(self.height as i64 - 1);
        if col0 > col1 || row0 > row1 {
            return;
        }
        // Edge k is opposite vertex k, so its value over the area is vertex k's barycentric.
        let edges = [(v1, v2), (v2, v0), (v0, v1)];
        let (px, py) = (col0 * ONE + HALF, row0 * ONE + HALF);
        let mut row_start = [0i64; 3];
        let mut step_x = [0i64; 3];
        let mut step_y = [0i64; 3];
        for (k, &(a, b)) in edges.iter().enumerate() {
            let bias = if is_top_left(a, b) { 0 } else { -1 };
            row_start[k] = edge(a, b, px, py) + bias;
            step_x[k] = -(b.y - a.y) * ONE;
            step_y[k] = (b.x - a.x) * ONE;
        }
        let inv_area = 1.0 / area as f64;
        let weight = [v0, v1, v2].map(|v| (v.inv_z as f64 * inv_area) as f32);
        let write_rgb = !self.rgb.is_empty();
        let write_seg = !self.seg.is_empty();
        for row in row0..=row1 {
            let mut e = row_start;
            let row_offset = row as usize * self.width;
            for col in col0..=col1 {
                if (e[0] | e[1] | e[2]) >= 0 {
                    let inv_z =
                        e[0] as f32 * weight[0] + e[1] as f32 * weight[1] + e[2] as f32 * weight[2];
                    let z = 1.0 / inv_z;
                    let i = row_offset + col as usize;
                    if z < self.depth[i] {
                        self.depth[i] = z;
                        if write_rgb {
                            self.rgb[3 * i..3 * i + 3].copy_from_slice(&shade.color);
                        }
                        if write_seg {
                            self.seg[i] = shade.seg_id;
                        }
                    }
                }
                for k in 0..3 {
                    e[k] += step_x[k];
                }
            }
            for k in 0..3 {
                row_start[k] += step_y[k];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vertex(u: f64, v: f64) -> ScreenVertex {
        ScreenVertex {
            x: (u * ONE as f64).round() as i64,
            y: (v * ONE as f64).round() as i64,
            inv_z: 1.0,
        }
    }

    /// How many of `triangles` cover each pixel of a 12x12 image.
    fn coverage(triangles: &[[ScreenVertex; 3]]) -> Vec<u32> {
        let (width, height) = (12, 12);
        let mut count = vec![0; width * height];
        for &[a, b, c] in triangles {
            let mut depth = vec![f32::INFINITY; width * height];
            let mut seg = vec![0; width * height];
            let mut canvas = Canvas {
                width,
                height,
                depth: &mut depth,
                rgb: &mut [],
                seg: &mut seg,
            };
            canvas.fill_triangle(
                a,
                b,
                c,
                Shade {
                    color: [0; 3],
                    seg_id: 1,
                },
            );
            for (n, s) in count.iter_mut().zip(&seg) {
                *n += s;
            }
        }
        count
    }

    /// Edges and a shared vertex lying exactly on pixel centres: each pixel of the square
    /// [1.5, 9.5)^2 must be drawn exactly once, whatever the split and the winding.
    #[test]
    fn fill_rule_draws_shared_edges_and_vertices_exactly_once() {
        let [a, b, c, d] =
            [(1.5, 1.5), (9.5, 1.5), (9.5, 9.5), (1.5, 9.5)].map(|(u, v)| vertex(u, v));
        let m = vertex(5.5, 5.5);
        let splits = [
            vec![[a, b, c], [a, c, d]],
            vec![[a, c, b], [d, c, a]],
            vec![[a, b, m], [b, c, m], [c, d, m], [d, a, m]],
            vec![[m, b, a], [b, m, c], [d, c, m], [m, a, d]],
        ];
        for triangles in splits {
            let count = coverage(&triangles);
            for row in 0..12 {
                for col in 0..12 {
                    let inside = (1..=8).contains(&row) && (1..=8).contains(&col);
                    assert_eq!(
                        count[row * 12 + col],
                        u32::from(inside),
                        "pixel ({row}, {col})"
                    );
                }
            }
        }
    }
}
