//! `vapo-play`: the scripted teleoperator, the recorder and the play-data format.
//!
//! - [`teleop`]: a stand-in for a person playing with a VR controller: it reads ground truth
//!   to choose what to do and acts with human-like noise, one absolute TCP target and gripper
//!   command per 30 Hz frame.
//! - [`recorder`]: plays and records episodes; [`recorder::collect`] writes a dataset and
//!   resumes an interrupted one.
//! - [`format`] and [`reader`]: the on-disk format (docs/data-format.md, "Play data") and its
//!   validating reader; [`episode`]: the in-memory episode both use.
//! - [`import`]: real robot recordings from a plain layout into the same format.
//! - [`view`]: an episode as a GIF or a frame as a PNG.
//!
//! Reading a dataset:
//!
//! ```no_run
//! use vapo_play::reader::Dataset;
//!
//! let dataset = Dataset::open("play_data")?;
//! let episode = dataset.episode(0)?; // recorded data only
//! let cams = &dataset.manifest().cameras;
//! let first_rgb = episode.static_cam.rgb_frame(0); // 200 x 200 x 3
//! let state = &episode.frames[0];
//! println!("{} frames, TCP at {:?}, {} bytes of RGB, static fx {}", episode.len(),
//!     state.robot.tcp_pos, first_rgb.len(), cams.static_camera.fx);
//! let truth = dataset.ground_truth(0)?; // evaluation only
//! # let _ = truth;
//! # Ok::<(), vapo_play::format::FormatError>(())
//! ```

pub mod episode;
pub mod format;
pub mod import;
pub mod reader;
pub mod recorder;
pub mod teleop;
pub mod view;

#[cfg(test)]
mod tests;
