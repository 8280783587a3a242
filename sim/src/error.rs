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

/// Reads a file of at most `limit` bytes, refusing a larger one before reading it.
pub fn read_bounded(path: &std::path::Path, limit: u64) -> Result<Vec<u8>> {
    let io = |e: std::io::Error| SimError::Io { path: path.into(), source: e };
    let len = std::fs::metadata(path).map_err(io)?.len();
    if len > limit {
        return Err(SimError::Parse { path: path.display().to_string(), reason: format!("{len} bytes, more than the {limit}-byte limit for this kind of file") });
    }
    std::fs::read(path).map_err(io)
}

/// The same, as UTF-8 text.
pub fn read_text(path: &std::path::Path, limit: u64) -> Result<String> {
    String::from_utf8(read_bounded(path, limit)?).map_err(|_| SimError::Parse { path: path.display().to_string(), reason: "not UTF-8 text".into() })
}

/// Limits: world and map YAML files, map images.
pub const MAX_YAML: u64 = 16 << 20;
pub const MAX_IMAGE: u64 = 256 << 20;
