//! Franka Panda forward and inverse kinematics.
