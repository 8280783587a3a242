//! navrl's learner service.
//!
//! # Layout
//! - [`core`]: the algorithm state, weights versions, checkpoints (no networking).
//! - [`eval`]: evaluation on the held-out split.
//! - [`select`]: which validated weights a run keeps (`learner.select`).
//! - [`service`]: the Zenoh side: sample queries in flight, weight broadcasts,
//!   evaluation, checkpoints.
//! - [`tensorboard`]: event files for TensorBoard.
//! - [`workers`]: what the learner hears from the workers' stats.

pub mod core;
pub mod eval;
pub mod select;
pub mod service;
pub mod tensorboard;
pub mod workers;

pub use service::{run, LearnerConfig, LearnerIo, LearnerShared};
