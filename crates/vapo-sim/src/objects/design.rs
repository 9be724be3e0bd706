//! A small construction kit for the procedural generators: objects are assembled from lofted
//! cross-sections, rings and primitives in a design frame (Z up, roughly in their resting pose),
//! then put at rest on the table in the object frame by [`Design::finish`].

use std::f64::consts::{PI, TAU};

use super::geometry::place_at_rest;
use super::{GraspRegion, ObjectSet, ObjectSpec};
use crate::math::{Iso, Point3, Translation3, UnitQuaternion, Vector3};
use crate::shape::{Part, Primitive};

/// The outline of a cross-section, in (across, up) coordinates around its centre.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Outline {
    /// A rectangle with its corners cut by `chamfer` (a fraction of the smaller side, 0..0.5):
    /// the cross-section of handles and blades.
    Rect {
        width: f64,
        height: f64,
        chamfer: f64,
    },
    /// A regular polygon (circumradius `radius`) with a flat side at the bottom, so that a
    /// lying handle cannot roll.
    Polygon { sides: usize, radius: f64 },
    /// A circle.
    Round { radius: f64 },
}

/// Number of sides used for a round outline when it is lofted into a hull.
const ROUND_SIDES: usize = 24;

/// A cross-section: an outline whose centre is offset by (across, up) from the loft axis.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Section {
    pub outline: Outline,
    pub offset: [f64; 2],
}

impl Section {
    pub fn rect(width: f64, height: f64, chamfer: f64) -> Section {
        Section::centred(Outline::Rect {
            width,
            height,
            chamfer,
        })
    }

    pub fn polygon(sides: usize, radius: f64) -> Section {
        Section::centred(Outline::Polygon { sides, radius })
    }

    pub fn round(radius: f64) -> Section {
        Section::centred(Outline::Round { radius })
    }

    fn centred(outline: Outline) -> Section {
        Section {
            outline,
            offset: [0.0, 0.0],
        }
    }

    pub fn shifted(self, across: f64, up: f64) -> Section {
        Section {
            offset: [across, up],
            ..self
        }
    }

    /// The outline's vertices in (across, up) coordinates, offset included.
    fn points(&self) -> Vec<[f64; 2]> {
        let [da, du] = self.offset;
        let regular = |sides: usize, radius: f64| -> Vec<[f64; 2]> {
            (0..sides)
                .map(|k| {
                    let phi = -PI / 2.0 + PI / sides as f64 + TAU * k as f64 / sides as f64;
                    [da + radius * phi.cos(), du + radius * phi.sin()]
                })
                .collect()
        };
        match self.outline {
            Outline::Rect {
                width,
                height,
                chamfer,
            } => {
                let (w, h) = (width / 2.0, height / 2.0);
                let c = chamfer * width.min(height);
                [
                    [w, h - c],
                    [w - c, h],
                    [c - w, h],
                    [-w, h - c],
                    [-w, c - h],
                    [c - w, -h],
                    [w - c, -h],
                    [w, c - h],
                ]
                .iter()
                .map(|[a, u]| [da + a, du + u])
                .collect()
            }
            Outline::Polygon { sides, radius } => regular(sides, radius),
            Outline::Round { radius } => regular(ROUND_SIDES, radius),
        }
    }

    /// Extent across the loft axis (horizontal for a horizontal loft): what fingers closing
    /// across the section grip.
    pub fn width(&self) -> f64 {
        match self.outline {
            Outline::Round { radius } => 2.0 * radius,
            _ => {
                let across = self.points().iter().map(|p| p[0]).collect::<Vec<_>>();
                across.iter().cloned().fold(f64::MIN, f64::max)
                    - across.iter().cloned().fold(f64::MAX, f64::min)
            }
        }
    }
}

/// The horizontal direction across a loft axis and the direction "up" perpendicular to both.
fn loft_frame(axis: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let across = Vector3::z()
        .cross(axis)
        .try_normalize(1e-9)
        .unwrap_or_else(Vector3::y);
    (across, axis.cross(&across))
}

/// One level of a [`Ring`]: inner and outer ellipses (semi-axes along x and y) at height `z`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RingLevel {
    pub z: f64,
    pub inner: [f64; 2],
    pub outer: [f64; 2],
}

/// A (possibly flared, possibly elliptical) ring wall between two levels, built from convex
/// segments: pan and bowl walls, racket frames. Segment k spans the angles
/// `phase + (k ± 1/2) 2π/segments`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Ring {
    pub centre: Point3<f64>,
    pub segments: usize,
    pub phase: f64,
    pub bottom: RingLevel,
    pub top: RingLevel,
}

impl Ring {
    fn angle(&self, k: f64) -> f64 {
        self.phase + TAU * k / self.segments as f64
    }

    fn point(&self, semi_axes: [f64; 2], angle: f64, z: f64) -> Point3<f64> {
        self.centre + Vector3::new(semi_axes[0] * angle.cos(), semi_axes[1] * angle.sin(), z)
    }

    /// The middle of segment k's wall at height z (between the bottom and top levels) and the
    /// horizontal thickness of the wall there, for circular rings.
    pub fn wall_midpoint(&self, k: usize, z: f64) -> (Point3<f64>, f64) {
        let t = (z - self.bottom.z) / (self.top.z - self.bottom.z);
        let lerp = |a: f64, b: f64| a + (b - a) * t;
        let inner = lerp(self.bottom.inner[0], self.top.inner[0]);
        let outer = lerp(self.bottom.outer[0], self.top.outer[0]);
        let chord = (PI / self.segments as f64).cos();
        let angle = self.angle(k as f64);
        let radius = 0.5 * (inner + outer) * chord;
        (
            self.centre + Vector3::new(radius * angle.cos(), radius * angle.sin(), z),
            (outer - inner) * chord,
        )
    }

    /// The inner outline at the middle height, as a polygon of `segments` vertices at the
    /// segment boundaries (used for a racket's string bed).
    pub fn inner_outline(&self, z: f64) -> Vec<Point3<f64>> {
        let mid = [
            0.5 * (self.bottom.inner[0] + self.top.inner[0]),
            0.5 * (self.bottom.inner[1] + self.top.inner[1]),
        ];
        (0..self.segments)
            .map(|k| self.point(mid, self.angle(k as f64 - 0.5), z))
            .collect()
    }
}

/// An object under construction in the design frame.
#[derive(Default)]
pub(crate) struct Design {
    parts: Vec<Part>,
    regions: Vec<GraspRegion>,
}

fn placed(shape: Primitive, pose: Iso, color: [u8; 3]) -> Part {
    Part { shape, pose, color }
}

/// The convex hull of `points` as a part, its points stored relative to their mean so that the
/// part's frame sits inside the part.
pub(crate) fn hull_part(points: &[Point3<f64>], color: [u8; 3]) -> Part {
    let mean = points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len() as f64;
    placed(
        Primitive::ConvexHull {
            points: points.iter().map(|p| (p.coords - mean).into()).collect(),
        },
        Iso::translation(mean.x, mean.y, mean.z),
        color,
    )
}

/// The rotation taking local Z onto `direction`.
fn z_onto(direction: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::z(), direction)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI))
}

impl Design {
    pub fn cuboid(
        &mut self,
        centre: Point3<f64>,
        half_extents: [f64; 3],
        rotation: UnitQuaternion<f64>,
        color: [u8; 3],
    ) {
        self.parts.push(placed(
            Primitive::Cuboid { half_extents },
            Iso::from_parts(Translation3::from(centre.coords), rotation),
            color,
        ));
    }

    /// A cylinder whose axis runs from `a` to `b`.
    pub fn cylinder(&mut self, a: Point3<f64>, b: Point3<f64>, radius: f64, color: [u8; 3]) {
        let axis = b - a;
        self.parts.push(placed(
            Primitive::Cylinder {
                half_height: axis.norm() / 2.0,
                radius,
            },
            Iso::from_parts(
                Translation3::from(nalgebra::center(&a, &b).coords),
                z_onto(&axis),
            ),
            color,
        ));
    }

    pub fn ball(&mut self, centre: Point3<f64>, radius: f64, color: [u8; 3]) {
        self.parts.push(placed(
            Primitive::Ball { radius },
            Iso::translation(centre.x, centre.y, centre.z),
            color,
        ));
    }

    pub fn hull(&mut self, points: &[Point3<f64>], color: [u8; 3]) {
        self.parts.push(hull_part(points, color));
    }

    /// Lofts the cross-section `start` at `a` into `end` at `b`: a cylinder when both are the
    /// same circle on the axis, otherwise the convex hull of the two outlines.
    pub fn loft(
        &mut self,
        a: Point3<f64>,
        b: Point3<f64>,
        start: &Section,
        end: &Section,
        color: [u8; 3],
    ) {
        if let (Outline::Round { radius: r0 }, Outline::Round { radius: r1 }) =
            (start.outline, end.outline)
        {
            if r0 == r1 && start.offset == [0.0; 2] && end.offset == [0.0; 2] {
                return self.cylinder(a, b, r0, color);
            }
        }
        let (across, up) = loft_frame(&(b - a).normalize());
        let ring = |origin: Point3<f64>, section: &Section| {
            section
                .points()
                .into_iter()
                .map(move |[s, t]| origin + across * s + up * t)
        };
        let points: Vec<Point3<f64>> = ring(a, start).chain(ring(b, end)).collect();
        self.hull(&points, color);
    }

    /// A ring wall, one convex hull per segment.
    pub fn ring(&mut self, ring: &Ring, color: [u8; 3]) {
        for k in 0..ring.segments {
            let angles = [ring.angle(k as f64 - 0.5), ring.angle(k as f64 + 0.5)];
            let points: Vec<Point3<f64>> = [ring.bottom, ring.top]
                .iter()
                .flat_map(|level| {
                    angles.iter().flat_map(move |&angle| {
                        [level.inner, level.outer].map(|semi| ring.point(semi, angle, level.z))
                    })
                })
                .collect();
            self.hull(&points, color);
        }
    }

    /// A grasp region in the design frame; `axis` need not be normalised.
    pub fn region(
        &mut self,
        centre: Point3<f64>,
        axis: Vector3<f64>,
        half_length: f64,
        width: f64,
    ) {
        self.regions.push(GraspRegion {
            centre,
            axis: axis.normalize(),
            half_length,
            width,
        });
    }

    /// Puts the design at rest in the object frame (see [`place_at_rest`]).
    pub fn finish(
        mut self,
        name: &str,
        family: &str,
        set: ObjectSet,
        mass: f64,
        friction: f64,
    ) -> ObjectSpec {
        let object_t_design =
            place_at_rest(&mut self.parts).expect("a generated design has volume");
        ObjectSpec {
            name: name.to_string(),
            family: family.to_string(),
            set: Some(set),
            parts: self.parts,
            mass,
            friction,
            grasp_regions: self
                .regions
                .iter()
                .map(|r| r.transformed(&object_t_design))
                .collect(),
        }
    }
}
