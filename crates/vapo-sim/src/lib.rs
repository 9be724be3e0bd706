//! `vapo-sim`: a headless Franka Panda tabletop simulator for visual-affordance robot learning.
//!
//! World frame: metres, Z up, origin at the robot base on the table surface (z = 0 is the table
//! top), the robot facing +X. Everything that is ground truth (object poses, grasp regions,
//! segmentation) is marked as such; learners must not read it.
//!
//! Modules, bottom up: [`math`] (pose types), [`shape`] (convex primitives shared by physics and
//! rendering), [`robot`] (Panda kinematics and its rigid bodies), [`objects`] (the object
//! library), [`render`] (cameras and the rasterizer), [`drawer`] and [`tidy`] (the cabinet's and
//! the tidy-up bin's geometry), [`world`] (the rapier world), [`scene`], [`env`] (the
//! Gymnasium-style API) and [`oracle`] (scripted ground-truth policies).

pub mod bench;
pub mod check;
pub mod control;
pub mod drawer;
pub mod env;
pub mod math;
pub mod objects;
pub mod observation;
pub mod oracle;
pub mod render;
pub mod robot;
pub mod scene;
pub mod shape;
pub mod tidy;
pub mod world;
