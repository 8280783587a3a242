//! `navrl sim robot`: the simulator as a robot on the network, in real time. It
//! publishes what a robot publishes (scan, odometry, TF and its plan over ROS 2, or
//! navrl's sensor frames), drives with the velocity commands it receives, and scores
//! every episode as `navrl eval` does. With `navrl robot` on the other side it is the
//! whole robot path over Zenoh, nothing mocked: hardware in the loop without hardware.
//!
//! # Layout
//! - [`drive`]: the base controller, the odometry frame, the episode schedule.
//! - [`service`]: the Zenoh side and the real-time loop.

pub mod drive;
pub mod service;

pub use drive::{schedule, Episode};
pub use service::{run, SimRobotOptions, SimRobotReport};
