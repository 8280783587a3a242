//! navrl's replay server: stores transitions from every worker exactly once, serves
//! sample batches to the learner under a rate limiter, survives restarts.
//!
//! # Layout
//! - [`table`]: uniform and FIFO tables (structure of arrays).
//! - [`limiter`]: Reverb's samples-per-insert rate limiter.
//! - [`dedup`]: exactly-once bookkeeping by origin, gap counts.
//! - [`persist`]: snapshot + append log, checksummed, atomic renames.
//! - [`state`]: the state machine tying them together (no networking).
//! - [`service`]: the Zenoh side: subscriber, queryable, stats, liveliness.

pub mod dedup;
pub mod limiter;
pub mod persist;
pub mod service;
pub mod state;
pub mod table;

pub use service::{run, ReplayHandle};
pub use state::{ReplayConfig, ReplayState};
