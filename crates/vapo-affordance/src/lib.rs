//! `vapo-affordance`: self-supervised labels, the affordance model and Hough voting.

pub mod augment;
pub mod camera;
pub mod field;
pub mod hough;
pub mod inference;
pub mod labels;
pub mod loss;
pub mod metrics;
pub mod model;
pub mod overlay;
pub mod plot;
pub mod run;
pub mod sample;
pub mod scenes;
pub mod train;
pub mod unet;
