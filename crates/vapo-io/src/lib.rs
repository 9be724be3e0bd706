//! The bottom of the workspace: what every vapo crate needs to keep its files whole and its
//! settings checked, with no simulation or learning in it.
//!
//! - [`io`]: atomic writes (a reader sees the old file or the new, never half of one) and
//!   SHA-256 checksums;
//! - [`lock`]: a directory's single-writer lock, which names its holder;
//! - [`config`]: a typed config's defaults, then a TOML file, then `--set key=value`;
//! - [`artifact`]: which kind of vapo output a folder holds, so that a writer refuses another
//!   kind's folder by name;
//! - [`range`]: the bounds every count and rate setting is checked against.

pub mod artifact;
pub mod config;
pub mod io;
pub mod lock;
pub mod range;
