//! The Franka Panda: kinematics.
pub mod kinematics;
