//! Typed errors of the simulator. Every variant names the thing (file, field) and the reason.

use std::path::PathBuf;

/// What went wrong while loading, validating or generating a world.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A file could not be read from disk.
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file was read but is not well-formed YAML/PGM for its kind.
    #[error("{path}: {reason}")]
    Parse { path: String, reason: String },
    /// A field holds a value that is out of range or inconsistent.
    #[error("{path}: field `{field}`: {reason}")]
    Invalid {
        path: String,
        field: String,
        reason: String,
    },
    /// The scenario generator could not build a solvable layout.
    #[error("scenario generation failed: {0}")]
    Generate(String),
}

impl SimError {
    pub(crate) fn invalid(path: &str, field: impl Into<String>, reason: impl Into<String>) -> Self {
        SimError::Invalid {
            path: path.to_string(),
            field: field.into(),
            reason: reason.into(),
        }
    }
}

pub type Result<T> = std::result::Result<T, SimError>;
