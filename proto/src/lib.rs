//! navrl's wire contract: what every role sends and how.
//!
//! # Layout
//! - [`messages`]: transition batches, sample requests and batches (structure of
//!   arrays), versioned weights, role stats, replay flow control, robot frames.
//! - [`codec`]: the one codec: header (magic, schema version, kind) + bincode 2 body,
//!   with size limits and validation (kind, version, finite values, dimensions).
//! - [`floats`]: float arrays encoded as raw little-endian bytes.
//! - [`keys`]: key expressions.
//! - [`net`]: the Zenoh session configuration shared by all roles.
//! - [`error`]: why a payload was refused.
//! - [`auth`]: ed25519-signed weights.
//! - [`cuts`]: where a lockstep run's consistent cuts live on disk.

pub mod auth;
pub mod codec;
pub mod cuts;
pub mod error;
pub mod floats;
pub mod keys;
pub mod messages;
pub mod net;

pub use auth::Trust;
pub use codec::{decode, decode_unvalidated, encode, peek_kind, Dims, Kind, Message, MAX_PAYLOAD};
pub use error::ProtoError;
pub use floats::F32s;
pub use keys::Keys;
pub use messages::*;
pub use net::NetConfig;
