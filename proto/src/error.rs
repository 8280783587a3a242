//! Why a payload was refused. Every variant has a short `reason()` used as a counter
//! label, and a message that names the field.

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProtoError {
    #[error("payload of {len} bytes exceeds the {limit}-byte limit for {kind}")]
    TooLarge { kind: &'static str, len: usize, limit: usize },
    #[error("payload of {0} bytes is shorter than the header")]
    TooShort(usize),
    #[error("bad magic {0:02x?} (not a navrl payload)")]
    BadMagic([u8; 4]),
    #[error("schema version {got} is not supported (this build speaks {want})")]
    Version { got: u16, want: u16 },
    #[error("unknown message kind {0}")]
    UnknownKind(u8),
    #[error("expected a {want} message, got {got}")]
    WrongKind { want: &'static str, got: &'static str },
    #[error("malformed {kind} body: {reason}")]
    Body { kind: &'static str, reason: String },
    #[error("{kind} has {trailing} trailing bytes")]
    Trailing { kind: &'static str, trailing: usize },
    #[error("{field}[{index}] is not finite")]
    NonFinite { field: &'static str, index: usize },
    #[error("{field}[{index}] is {value:e}, beyond the plausible magnitude {bound:e}")]
    OutOfRange { field: &'static str, index: usize, value: f32, bound: f32 },
    #[error("{field} is {got}, this run uses {want}")]
    Dims { field: &'static str, got: usize, want: usize },
    #[error("{field} holds {got} values, expected {want}")]
    Length { field: &'static str, got: usize, want: usize },
    #[error("invalid {field}: {reason}")]
    Invalid { field: &'static str, reason: String },
}

impl ProtoError {
    /// Short, stable label for counters.
    pub fn reason(&self) -> &'static str {
        match self {
            ProtoError::TooLarge { .. } => "too_large",
            ProtoError::TooShort(_) => "too_short",
            ProtoError::BadMagic(_) => "bad_magic",
            ProtoError::Version { .. } => "schema_version",
            ProtoError::UnknownKind(_) => "unknown_kind",
            ProtoError::WrongKind { .. } => "wrong_kind",
            ProtoError::Body { .. } => "malformed",
            ProtoError::Trailing { .. } => "trailing_bytes",
            ProtoError::NonFinite { .. } => "non_finite",
            ProtoError::OutOfRange { .. } => "out_of_range",
            ProtoError::Dims { .. } => "dimensions",
            ProtoError::Length { .. } => "length",
            ProtoError::Invalid { .. } => "invalid",
        }
    }
}
