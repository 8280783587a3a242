//! Grid planning on the static world: solvability checks, shortest-path lengths (for
//! SPL) and clearance-aware guide paths (what the policy and DWA follow).
//!
//! - `grid`: occupancy grid with per-cell clearance.
//! - `astar`: A* and line-of-sight smoothing.
//! - `path`: polylines with arc-length projection, the carrot point and remaining length.

pub mod astar;
pub mod grid;
pub mod path;
pub mod sight;

pub use astar::Planner;
pub use grid::ClearanceGrid;
pub use path::Path;
