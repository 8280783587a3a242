//! One episode drawn on its map.

use super::svg::Svg;
use crate::env::Recording;
use crate::geom::{Geometry, Obstacle, Vec2};
use crate::metrics::EpisodeMetrics;
use crate::movers::MoverShape;
use crate::scenario::Scenario;

const WALL: &str = "#37474f";
const OBST: &str = "#b0bec5";
const ROBOT: &str = "#1565c0";
const UNIT: &str = "#ef6c00";
const GUIDE: &str = "#90caf9";

fn draw_obstacle(svg: &mut Svg, o: &Obstacle, fill: &str, stroke: &str) {
    match &o.geometry {
        Geometry::Segment(_) => {
            let p = o.outline();
            svg.line(svg.px(p[0]), svg.px(p[1]), stroke, 3.0, r#"stroke-linecap="round""#);
        }
        Geometry::Circle(b) => {
            let r = b.radius * svg.scale();
            svg.circle(svg.px(o.pose.translation), r, fill, stroke, "");
        }
        _ => {
            let pts: Vec<(f32, f32)> = o.outline().iter().map(|p| svg.px(*p)).collect();
            svg.polygon(&pts, fill, stroke, "");
        }
    }
}

/// Static obstacles and the dashed guide path.
pub(super) fn draw_statics(svg: &mut Svg, sc: &Scenario, guide: &[Vec2]) {
    for o in &sc.world.obstacles {
        draw_obstacle(svg, o, OBST, WALL);
    }
    let g: Vec<(f32, f32)> = guide.iter().map(|p| svg.px(*p)).collect();
    svg.polyline(&g, GUIDE, 2.0, r#"stroke-dasharray="6 4""#);
}

/// Mover `k` at the end of `trail` (its positions so far), heading along its motion.
pub(super) fn draw_mover(svg: &mut Svg, sc: &Scenario, k: usize, trail: &[Vec2]) {
    let (Some(last), Some(spec)) = (trail.last(), sc.movers.get(k)) else { return };
    match spec.shape {
        MoverShape::Disc { radius } => {
            let r = radius * svg.scale();
            svg.circle(svg.px(*last), r, UNIT, "#bf360c", r#"fill-opacity="0.8""#)
        }
        MoverShape::Box { size } => {
            let heading = if trail.len() >= 2 {
                let d = *last - trail[trail.len() - 2];
                d.y.atan2(d.x)
            } else {
                0.0
            };
            let b = Obstacle::rect(*last, Vec2::new(size[0], size[1]), heading);
            draw_obstacle(svg, &b, UNIT, "#bf360c");
        }
    }
}

/// The robot's body and a heading tick.
pub(super) fn draw_robot(svg: &mut Svg, sc: &Scenario, s: &crate::robot::RobotState) {
    let c = svg.px(Vec2::new(s.x, s.y));
    svg.circle(c, sc.robot.radius * svg.scale(), "none", ROBOT, r#"stroke-width="2""#);
    let h = (c.0 + 14.0 * s.theta.cos(), c.1 - 14.0 * s.theta.sin());
    svg.line(c, h, ROBOT, 2.0, "");
}

/// Renders an episode: statics, the guide path, units with their trails, the robot's
/// path coloured by time, start, goal, and the collision point if any.
pub fn render_episode(sc: &Scenario, leg: usize, guide: &[Vec2], rec: &Recording, metrics: Option<&EpisodeMetrics>, title: &str) -> String {
    let mut svg = Svg::for_world(sc.world.bounds, 900.0, 56.0);
    draw_statics(&mut svg, sc, guide);
    for (k, trail) in rec.movers.iter().enumerate() {
        let pts: Vec<(f32, f32)> = trail.iter().map(|p| svg.px(*p)).collect();
        svg.polyline(&pts, UNIT, 1.5, r#"stroke-opacity="0.45""#);
        draw_mover(&mut svg, sc, k, trail);
    }
    let path: Vec<(f32, f32)> = rec.robot.iter().map(|s| svg.px(Vec2::new(s.x, s.y))).collect();
    // Light halo under the path so it reads over obstacles.
    svg.polyline(&path, "white", 5.0, "");
    svg.polyline(&path, ROBOT, 2.5, "");
    let l = &sc.legs[leg % sc.legs.len()];
    svg.circle(svg.px(l.start), 7.0, "#43a047", "white", r#"stroke-width="2""#);
    for (k, gl) in sc.legs.iter().enumerate() {
        let c = svg.px(gl.goal);
        let active = k == leg;
        svg.circle(c, if active { 9.0 } else { 5.0 }, if active { "#e53935" } else { "#ef9a9a" }, "white", r#"stroke-width="2""#);
        svg.text((c.0 + 9.0, c.1 - 7.0), 11.0, "start", "#b71c1c", &format!("{}", k + 1));
    }
    if let Some(last) = rec.robot.last() {
        draw_robot(&mut svg, sc, last);
    }
    if let Some(p) = rec.collision {
        let (x, y) = svg.px(p);
        svg.line((x - 9.0, y - 9.0), (x + 9.0, y + 9.0), "#d50000", 4.0, "");
        svg.line((x - 9.0, y + 9.0), (x + 9.0, y - 9.0), "#d50000", 4.0, "");
    }
    svg.text((20.0, 24.0), 17.0, "start", "#212121", title);
    if let Some(m) = metrics {
        let s = format!(
            "{} | path {:.1} m (shortest {:.1}) | SPL {:.2} | time {:.1} s | jitter {:.3} | min clearance {:.2} m",
            m.outcome.name(), m.path_length, m.shortest, m.spl, m.time_s, m.jitter, m.min_clearance
        );
        svg.text((20.0, 46.0), 12.5, "start", "#455a64", &s);
    }
    svg.finish()
}
