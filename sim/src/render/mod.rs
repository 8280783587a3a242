//! Pictures: episodes (map, units and their trails, the robot's path, goals,
//! collisions) and line charts (learning curves), as SVG, rasterised to PNG.
//!
//! - `svg`: a small SVG writer with a world-to-pixel transform.
//! - `episode`: one episode on its map.
//! - `animate`: one episode as an animated GIF.
//! - `chart`: line charts.
//! - `png`: SVG to PNG with resvg and a bundled DejaVu Sans.

pub mod animate;
pub mod chart;
pub mod episode;
pub mod png;
pub mod svg;

pub use animate::animate_episode;
pub use chart::{bar_chart, line_chart, BarGroup, Series};
pub use episode::render_episode;
pub use png::svg_to_png;
