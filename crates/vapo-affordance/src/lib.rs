//! `vapo-affordance`: self-supervised labels, the affordance model and Hough voting.

pub mod sample;
