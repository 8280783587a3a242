//! navrl's on-robot inference worker (`navrl robot`): the same weight topic as the
//! rollout workers, sensors in, velocity commands out, and a watchdog on its own timer
//! that stops the robot whenever the decision cannot be trusted. It speaks navrl's own
//! sensor and command keys, or ROS 2 through rmw_zenoh's wire with no ROS install.
//!
//! # Layout
//! - [`config`]: `[robot]` and `[ros]` settings.
//! - [`inputs`]: sensor, odometry, plan and TF messages, checked and bounded; the
//!   robot's clock (ROS time from the messages).
//! - [`tf`]: the planar transform tree.
//! - [`follow`]: the carrot on the robot's plan, as the simulator takes it.
//! - [`controller`]: the decision and its stop reasons (no networking).
//! - [`control`]: the control loop, one decision per scan.
//! - [`watchdog`]: the timer thread and the gate every command goes through.
//! - [`installer`]: new weights decoded and built off the control loop.
//! - [`pi`]: the priority-inheriting mutex of the locks the watchdog takes.
//! - [`sched`]: real-time scheduling for the watchdog and the control loop.
//! - [`stats`]: latencies, stops, refusals.
//! - [`service`]: the Zenoh side.

pub mod config;
pub mod control;
pub mod controller;
pub mod follow;
pub mod inputs;
pub mod installer;
pub mod pi;
pub mod sched;
pub mod service;
pub mod stats;
pub mod tf;
pub mod watchdog;

pub use config::{RobotConfig, RosConfig};
pub use controller::{Controller, Stop};
pub use service::{run, RobotOptions, RobotSummary};
