//! `vapo-play`: the scripted teleoperator, the recorder and the play-data format.

pub mod episode;
pub mod format;
pub mod import;
pub mod reader;
pub mod recorder;
pub mod teleop;
pub mod view;

#[cfg(test)]
mod tests;
