//! The labelling stage's error.

use std::path::PathBuf;

use thiserror::Error;

/// Everything that can go wrong while labelling or reading labels.
#[derive(Debug, Error)]
pub enum LabelError {
    #[error("invalid label config {field}: {reason}")]
    InvalidConfig { field: String, reason: String },
    #[error("episode {episode}, {field}: {reason}")]
    Episode {
        episode: usize,
        field: String,
        reason: String,
    },
    #[error("reading play data: {0}")]
    PlayData(Box<dyn std::error::Error + Send + Sync>),
    #[error("splitting by episode needs at least 2 episodes, got {found}")]
    TooFewEpisodes { found: usize },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {source}", path.display())]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("{}, {field}: {reason}", path.display())]
    Npz {
        path: PathBuf,
        field: String,
        reason: String,
    },
    #[error("{}, {field}: {reason}", path.display())]
    Format {
        path: PathBuf,
        field: String,
        reason: String,
    },
    #[error(transparent)]
    Field(#[from] crate::field::FieldError),
    #[error(transparent)]
    Render(#[from] vapo_sim::render::RenderError),
    #[error(transparent)]
    Lock(#[from] vapo_io::lock::LockError),
    #[error("{}: {reason}", path.display())]
    Output { path: PathBuf, reason: String },
}
