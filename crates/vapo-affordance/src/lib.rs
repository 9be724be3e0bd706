//! `vapo-affordance`: self-supervised labels, the affordance model and Hough voting.

pub mod field;
pub mod hough;
pub mod loss;
pub mod model;
pub mod sample;
pub mod train;
pub mod unet;
