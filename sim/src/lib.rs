//! navrl's 2D navigation simulator: the task of the paper (section 3.1, Table 2,
//! section 4.1 and Table 3), fast enough that rollout workers spend their time
//! learning rather than waiting.
//!
//! # Layout
//! - [`geom`]: shapes over parry2d, angular extents for beam culling.
//! - [`world`]: static geometry with a grid index; clearance and collision queries.
//! - [`robot`]: differential drive, velocity-increment actions, exact arc integration.
//! - [`lidar`]: LaserScan-shaped scans with culling and Gaussian noise.
//! - [`movers`]: dynamic disturbance units and their behaviours.
//! - [`plan`]: clearance grid, A*, guide paths and shortest-path lengths.
//! - [`rosmap`]: ROS map_server maps (YAML + PGM) merged into boxes.
//! - [`scenario`]: world files, the training-world generator and its splits, the field test.
//! - [`env`]: one episode: step, reward, metrics, sensors.
//! - [`reward`], [`metrics`]: the formulas, with their docs.
//! - [`controllers`]: DWA and the difficulty-floor baselines.
//! - [`shield`]: a safety filter any controller can drive behind.
//! - [`eval`], [`batch`]: evaluation runs, batched stepping and episode sources.
//! - [`render`]: SVG/PNG episodes and charts.

pub mod batch;
pub mod controllers;
pub mod env;
pub mod error;
pub mod eval;
pub mod geom;
pub mod lidar;
pub mod metrics;
pub mod movers;
pub mod plan;
pub mod render;
pub mod reward;
pub mod robot;
pub mod rosmap;
pub mod scenario;
pub mod shield;
pub mod world;

pub use env::{Env, EnvConfig, EnvCut, Randomise, Sensors, StepResult};
pub use error::SimError;
pub use geom::Vec2;
pub use lidar::{LaserScan, LidarConfig};
pub use metrics::{EpisodeMetrics, Outcome, Summary};
pub use scenario::{Scenario, Split, WorldFile};
