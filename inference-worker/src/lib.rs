//! navrl's on-robot inference worker: the same weight topic as the rollout workers,
//! sensor frames in, velocity commands out at the control rate, and a watchdog that
//! stops the robot whenever the decision cannot be trusted.
//!
//! # Layout
//! - [`controller`]: decision and watchdog (no networking).
//! - [`service`]: the Zenoh side.

pub mod controller;
pub mod service;

pub use controller::{Controller, RobotConfig};
pub use service::{run, RobotSummary};
