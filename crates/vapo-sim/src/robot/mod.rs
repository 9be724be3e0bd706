//! The Franka Panda: kinematics and link geometry.
pub mod geometry;
pub mod kinematics;
