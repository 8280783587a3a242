//! ROS 2 over Zenoh, the way `rmw_zenoh` (Jazzy 0.2.4 and later, Kilted, Rolling)
//! puts it on the wire, without a ROS install: a navrl process is a ROS 2 node that
//! `ros2 node list`, `ros2 topic list` and `ros2 topic echo` see.
//!
//! Choices: CDR through `cdr-encoding` (serde CDR, RustDDS's codec, works with any
//! zenoh); keys, attachments and liveliness tokens written here against rmw_zenoh's
//! `docs/design.md`, on navrl's pinned zenoh (`hiroz`, the Zenoh team's ROS 2 crate,
//! pins zenoh 1.9).
//!
//! # Layout
//! - [`msg`]: the message types (LaserScan, Odometry, Path, PoseStamped, Twist,
//!   TwistStamped, TFMessage and what they nest).
//! - [`cdr`]: encapsulation header + CDR body, with size limits.
//! - [`typehash`]: RIHS01 type hashes computed from the `.msg` definitions.
//! - [`names`]: topic resolution, data keys, liveliness tokens, QoS strings.
//! - [`attachment`]: the 33-byte attachment on every sample.
//! - [`node`]: a node on a Zenoh session: tokens, typed publishers with attachments.
//! - [`config`]: `[ros]`: node, namespace, topics, session.

pub mod attachment;
pub mod cdr;
pub mod config;
pub mod msg;
pub mod names;
pub mod node;
pub mod typehash;

pub use cdr::{decode, encode, CdrError};
pub use config::RosConfig;
pub use msg::RosMessage;
pub use names::{Qos, Token};
pub use node::{Node, NodeConfig, RosError, RosPublisher, Topic};
