//! navrl's rollout worker: simulates episodes with the latest policy plus exploration
//! and publishes the transitions to the replay server, exactly once.
//!
//! # Layout
//! - [`rollout`]: the batched environment loop with exploration (no networking).
//! - [`service`]: the Zenoh side: publishing with acknowledgement and resend, weights,
//!   liveliness, stats.

pub mod rollout;
pub mod service;

pub use service::{run, WorkerConfig, WorkerSummary};
