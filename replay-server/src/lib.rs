//! navrl's replay server: stores transitions from every worker exactly once, serves
//! sample batches to the learner under a rate limiter, survives restarts.
//!
//! # Layout
//! - [`table`]: uniform, FIFO and prioritised tables (structure of arrays).
//! - [`priority`]: the prioritised table's sum tree.
//! - [`limiter`]: Reverb's samples-per-insert rate limiter.
//! - [`dedup`]: exactly-once bookkeeping by origin, gap counts.
//! - [`persist`]: snapshots and log replay, checksummed, atomic renames.
//! - [`wal`]: the write-ahead log's writer thread, group commit, failure recovery.
//! - [`state`]: the state machine tying them together (no networking).
//! - [`service`]: the Zenoh side: subscriber, queryable, stats, liveliness.

pub mod dedup;
pub mod limiter;
pub mod persist;
pub mod priority;
pub mod service;
pub mod state;
pub mod table;
pub mod wal;

pub use service::{run, ReplayHandle};
pub use state::{ReplayConfig, ReplayState};
