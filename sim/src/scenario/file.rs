//! The world file format (YAML), documented in `docs/world-format.md`.
//!
//! ```yaml
//! name: peer
//! bounds: [[0, 0], [10, 10]]      # optional when a map gives them
//! walls: true                      # segments along the bounds
//! control_period: 0.1
//! max_steps: 300
//! goal_tolerance: 0.3
//! robot: {radius: 0.2, v_max: 1.0}
//! lidar: {beams: 180, fov: 3.14, range_max: 7.0, noise_std: 0.08}
//! start: [2, 2, 0]                 # x, y, heading (heading may be omitted: random)
//! goals: [[9, 9]]
//! statics:
//!   - {type: circle, center: [5, 2], radius: 0.8}
//!   - {type: box, center: [8, 5], size: [1.0, 1.2], angle: 1.0}
//!   - {type: map, file: ../maps/depot.yaml}
//! movers:
//!   - shape: {type: disc, radius: 0.6}
//!     start: [3, 7]
//!     speed: [0.0, 0.2]
//!     behaviours: [{type: wander, turn_std: 1.0}]
//! ```

use crate::error::{Result, SimError};
use crate::geom::{Obstacle, Rect, Vec2};
use crate::lidar::LidarConfig;
use crate::movers::{BehaviourSpec, MoverShape, MoverSpec, Span};
use crate::plan::astar::PLAN_RES;
use crate::robot::RobotConfig;
use crate::rosmap::OccupancyMap;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The most cells the planner's grid may have (about 410 m x 410 m at its 0.1 m): the
/// grid and every search over it scale with the area, so a mistyped bound must be an
/// error, not an allocation that fails or a world that takes minutes to build.
pub const MAX_PLAN_CELLS: f64 = (1u64 << 24) as f64;
/// The most waypoints a patrol draws for itself (each is searched for at every reset).
pub const MAX_PATROL_COUNT: usize = 64;

/// A static shape as written in a world file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum StaticSpec {
    Segment { a: [f32; 2], b: [f32; 2] },
    Polyline {
        points: Vec<[f32; 2]>,
        #[serde(default)]
        closed: bool,
    },
    Circle { center: [f32; 2], radius: f32 },
    Box {
        center: [f32; 2],
        size: [f32; 2],
        #[serde(default)]
        angle: f32,
    },
    /// Convex hull of the points.
    Polygon { points: Vec<[f32; 2]> },
    /// A ROS map_server YAML, relative to the world file.
    Map {
        file: String,
        #[serde(default = "yes")]
        unknown_is_obstacle: bool,
    },
}

pub(crate) fn yes() -> bool {
    true
}
fn default_period() -> f32 {
    0.1
}
fn default_steps() -> u32 {
    300
}
fn default_tol() -> f32 {
    0.3
}

/// A whole world file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldFile {
    #[serde(default)]
    pub name: String,
    #[serde(default)]
    pub bounds: Option<[[f32; 2]; 2]>,
    #[serde(default = "yes")]
    pub walls: bool,
    #[serde(default = "default_period")]
    pub control_period: f32,
    #[serde(default = "default_steps")]
    pub max_steps: u32,
    #[serde(default = "default_tol")]
    pub goal_tolerance: f32,
    #[serde(default)]
    pub robot: RobotConfig,
    #[serde(default)]
    pub lidar: LidarConfig,
    /// `[x, y]` or `[x, y, heading]`.
    pub start: Vec<f32>,
    pub goals: Vec<[f32; 2]>,
    #[serde(default)]
    pub statics: Vec<StaticSpec>,
    #[serde(default)]
    pub movers: Vec<MoverSpec>,
    /// Free-form facts a generator records (split, seed, scene kinds).
    #[serde(default)]
    pub info: BTreeMap<String, String>,
}

/// Geometry resolved from a world file.
pub struct Resolved {
    pub bounds: Rect,
    pub obstacles: Vec<Obstacle>,
}

impl WorldFile {
    pub fn parse(text: &str, name: &str) -> Result<WorldFile> {
        let wf: WorldFile = serde_yaml_ng::from_str(text).map_err(|e| SimError::Parse { path: name.into(), reason: e.to_string() })?;
        wf.validate(name)?;
        Ok(wf)
    }

    pub fn to_yaml(&self) -> String {
        serde_yaml_ng::to_string(self).expect("world files always serialise")
    }

    /// Range and consistency checks, each naming the field.
    pub fn validate(&self, name: &str) -> Result<()> {
        let bad = |field: String, reason: String| Err(SimError::invalid(name, field, reason));
        let pos = |v: f32| v.is_finite() && v > 0.0;
        let fin2 = |p: &[f32; 2]| p.iter().all(|v| v.is_finite());
        if !pos(self.control_period) || self.control_period > 1.0 {
            return bad("control_period".into(), format!("must be in (0, 1] s, got {}", self.control_period));
        }
        if self.max_steps == 0 {
            return bad("max_steps".into(), "must be at least 1".into());
        }
        if !pos(self.goal_tolerance) {
            return bad("goal_tolerance".into(), format!("must be positive, got {}", self.goal_tolerance));
        }
        let r = &self.robot;
        for (f, v) in [("robot.radius", r.radius), ("robot.v_max", r.v_max), ("robot.w_max", r.w_max), ("robot.a_max", r.a_max), ("robot.alpha_max", r.alpha_max)] {
            if !pos(v) {
                return bad(f.into(), format!("must be positive, got {v}"));
            }
        }
        if !r.v_min.is_finite() || r.v_min > r.v_max {
            return bad("robot.v_min".into(), format!("must be finite and at most v_max, got {}", r.v_min));
        }
        let l = &self.lidar;
        if l.beams == 0 || l.beams > 10_000 {
            return bad("lidar.beams".into(), format!("must be in 1..=10000, got {}", l.beams));
        }
        if !pos(l.fov) || l.fov > std::f32::consts::TAU + 1e-4 {
            return bad("lidar.fov".into(), format!("must be in (0, 2 pi], got {}", l.fov));
        }
        if !pos(l.range_max) || !(l.range_min >= 0.0 && l.range_min < l.range_max) {
            return bad("lidar.range_min".into(), format!("need 0 <= range_min < range_max, got {} and {}", l.range_min, l.range_max));
        }
        if !(l.noise_std >= 0.0 && l.noise_std.is_finite()) {
            return bad("lidar.noise_std".into(), format!("must be >= 0, got {}", l.noise_std));
        }
        if !(self.start.len() == 2 || self.start.len() == 3) || self.start.iter().any(|v| !v.is_finite()) {
            return bad("start".into(), "must be [x, y] or [x, y, heading] with finite numbers".into());
        }
        if self.goals.is_empty() {
            return bad("goals".into(), "needs at least one goal".into());
        }
        for (i, g) in self.goals.iter().enumerate() {
            if !fin2(g) {
                return bad(format!("goals[{i}]"), "must be finite".into());
            }
        }
        if let Some([a, b]) = &self.bounds {
            if !fin2(a) || !fin2(b) || a[0] >= b[0] || a[1] >= b[1] {
                return bad("bounds".into(), "must be [[xmin, ymin], [xmax, ymax]] with min < max".into());
            }
        }
        for (i, s) in self.statics.iter().enumerate() {
            let f = |k: &str| format!("statics[{i}].{k}");
            match s {
                StaticSpec::Segment { a, b } => {
                    if !fin2(a) || !fin2(b) || a == b {
                        return bad(f("a"), "segment ends must be finite and distinct".into());
                    }
                }
                StaticSpec::Polyline { points, .. } => {
                    if points.len() < 2 || !points.iter().all(fin2) {
                        return bad(f("points"), "needs at least two finite points".into());
                    }
                }
                StaticSpec::Circle { center, radius } => {
                    if !fin2(center) {
                        return bad(f("center"), "must be finite".into());
                    }
                    if !pos(*radius) {
                        return bad(f("radius"), format!("must be positive, got {radius}"));
                    }
                }
                StaticSpec::Box { center, size, angle } => {
                    if !fin2(center) || !angle.is_finite() {
                        return bad(f("center"), "center and angle must be finite".into());
                    }
                    if !pos(size[0]) || !pos(size[1]) {
                        return bad(f("size"), format!("must be positive, got {size:?}"));
                    }
                }
                StaticSpec::Polygon { points } => {
                    if points.len() < 3 || !points.iter().all(fin2) {
                        return bad(f("points"), "needs at least three finite points".into());
                    }
                    let pts: Vec<Vec2> = points.iter().map(|p| Vec2::new(p[0], p[1])).collect();
                    if Obstacle::polygon(&pts).is_none() {
                        return bad(f("points"), "points are degenerate (collinear or repeated)".into());
                    }
                }
                StaticSpec::Map { file, .. } => {
                    if file.is_empty() {
                        return bad(f("file"), "must name a map YAML".into());
                    }
                }
            }
        }
        for (i, m) in self.movers.iter().enumerate() {
            let f = |k: &str| format!("movers[{i}].{k}");
            match &m.shape {
                MoverShape::Disc { radius } if !pos(*radius) => return bad(f("shape.radius"), format!("must be positive, got {radius}")),
                MoverShape::Box { size } if !pos(size[0]) || !pos(size[1]) => return bad(f("shape.size"), format!("must be positive, got {size:?}")),
                _ => {}
            }
            if !fin2(&m.start) {
                return bad(f("start"), "must be finite".into());
            }
            check_span(&m.speed).map_err(|r| SimError::invalid(name, f("speed"), r))?;
            if m.behaviours.is_empty() {
                return bad(f("behaviours"), "needs at least one behaviour".into());
            }
            for (k, b) in m.behaviours.iter().enumerate() {
                let fb = |p: &str| format!("movers[{i}].behaviours[{k}].{p}");
                let checks: Vec<(&str, &Span)> = match b {
                    BehaviourSpec::Wander { turn_std } => vec![("turn_std", turn_std)],
                    BehaviourSpec::Cross { half_width } => vec![("half_width", half_width)],
                    BehaviourSpec::Zigzag { amplitude, period } => vec![("amplitude", amplitude), ("period", period)],
                    BehaviourSpec::Patrol { waypoints, count } => {
                        if waypoints.is_empty() && *count == 0 {
                            return bad(fb("count"), "needs waypoints or a positive count".into());
                        }
                        if *count > MAX_PATROL_COUNT {
                            return bad(fb("count"), format!("must be at most {MAX_PATROL_COUNT}, got {count}"));
                        }
                        if !waypoints.iter().all(fin2) {
                            return bad(fb("waypoints"), "must be finite".into());
                        }
                        vec![]
                    }
                    BehaviourSpec::Bounce => vec![],
                };
                for (p, s) in checks {
                    check_span(s).map_err(|r| SimError::invalid(name, fb(p), r))?;
                }
                if let BehaviourSpec::Zigzag { period, .. } = b {
                    if period.bounds().0 <= 0.0 {
                        return bad(fb("period"), "must be positive".into());
                    }
                }
            }
            if let Some([a, b]) = &m.area {
                if !fin2(a) || !fin2(b) || a[0] >= b[0] || a[1] >= b[1] {
                    return bad(f("area"), "must be [[xmin, ymin], [xmax, ymax]] with min < max".into());
                }
            }
        }
        Ok(())
    }

    /// Builds the static geometry, loading maps relative to `dir`, and checks that the
    /// start and the goals lie inside the bounds.
    pub fn resolve(&self, dir: &Path, name: &str) -> Result<Resolved> {
        let res = self.resolve_statics(dir, name)?;
        let v = |p: &[f32; 2]| Vec2::new(p[0], p[1]);
        let s = Vec2::new(self.start[0], self.start[1]);
        if !res.bounds.contains_disc(s, self.robot.radius) {
            return Err(SimError::invalid(name, "start", format!("({}, {}) lies outside the bounds", s.x, s.y)));
        }
        for (i, g) in self.goals.iter().enumerate() {
            if !res.bounds.contains(v(g)) {
                return Err(SimError::invalid(name, format!("goals[{i}]"), format!("({}, {}) lies outside the bounds", g[0], g[1])));
            }
        }
        Ok(res)
    }

    /// The static geometry and bounds alone: what the generator needs from a base world,
    /// whose start and goals it replaces.
    pub fn resolve_statics(&self, dir: &Path, name: &str) -> Result<Resolved> {
        let v = |p: &[f32; 2]| Vec2::new(p[0], p[1]);
        let mut obstacles = Vec::new();
        let mut map_bounds: Option<Rect> = None;
        for (i, s) in self.statics.iter().enumerate() {
            match s {
                StaticSpec::Segment { a, b } => obstacles.push(Obstacle::segment(v(a), v(b))),
                StaticSpec::Polyline { points, closed } => {
                    for w in points.windows(2) {
                        if w[0] != w[1] {
                            obstacles.push(Obstacle::segment(v(&w[0]), v(&w[1])));
                        }
                    }
                    if *closed && points.first() != points.last() {
                        obstacles.push(Obstacle::segment(v(points.last().unwrap()), v(&points[0])));
                    }
                }
                StaticSpec::Circle { center, radius } => obstacles.push(Obstacle::circle(v(center), *radius)),
                StaticSpec::Box { center, size, angle } => obstacles.push(Obstacle::rect(v(center), v(size), *angle)),
                StaticSpec::Polygon { points } => {
                    let pts: Vec<Vec2> = points.iter().map(v).collect();
                    obstacles.push(Obstacle::polygon(&pts).ok_or_else(|| SimError::invalid(name, format!("statics[{i}].points"), "degenerate polygon"))?);
                }
                StaticSpec::Map { file, unknown_is_obstacle } => {
                    let m = OccupancyMap::load(&dir.join(file)).map_err(|e| SimError::invalid(name, format!("statics[{i}].file"), e.to_string()))?;
                    let b = m.bounds();
                    map_bounds = Some(match map_bounds {
                        Some(mb) => Rect::new(mb.min.min(b.min), mb.max.max(b.max)),
                        None => b,
                    });
                    obstacles.extend(m.obstacles(*unknown_is_obstacle));
                }
            }
        }
        let bounds = match (&self.bounds, map_bounds) {
            (Some([a, b]), _) => Rect::new(v(a), v(b)),
            (None, Some(mb)) => mb,
            (None, None) => return Err(SimError::invalid(name, "bounds", "required when no map gives them")),
        };
        let size = bounds.size();
        let cells = (size.x as f64 / PLAN_RES as f64).ceil() * (size.y as f64 / PLAN_RES as f64).ceil();
        if !(cells <= MAX_PLAN_CELLS) {
            return Err(SimError::invalid(name, "bounds", format!("{} m x {} m is too large: the planner's {PLAN_RES} m grid would have {cells:.3e} cells, more than {MAX_PLAN_CELLS:.0}", size.x, size.y)));
        }
        if self.walls {
            let (a, b) = (bounds.min, bounds.max);
            let c = [a, Vec2::new(b.x, a.y), b, Vec2::new(a.x, b.y)];
            for k in 0..4 {
                obstacles.push(Obstacle::segment(c[k], c[(k + 1) % 4]));
            }
        }
        Ok(Resolved { bounds, obstacles })
    }
}

fn check_span(s: &Span) -> std::result::Result<(), String> {
    let (lo, hi) = s.bounds();
    if !(lo.is_finite() && hi.is_finite()) || lo < 0.0 || hi < lo {
        return Err(format!("must be a number >= 0 or a range [lo, hi] with 0 <= lo <= hi, got {s:?}"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const OK: &str = "bounds: [[0, 0], [10, 10]]\nstart: [1, 1]\ngoals: [[9, 9]]\nstatics:\n  - {type: circle, center: [5, 5], radius: 1}\n";

    #[test]
    fn parses_a_minimal_world() {
        let wf = WorldFile::parse(OK, "t.yaml").unwrap();
        assert_eq!(wf.statics.len(), 1);
        assert_eq!(wf.control_period, 0.1);
        let back = WorldFile::parse(&wf.to_yaml(), "back").unwrap();
        assert_eq!(back, wf);
    }

    #[test]
    fn bad_fields_are_named() {
        let cases = [
            (OK.replace("radius: 1", "radius: -1"), "statics[0].radius"),
            (OK.replace("goals: [[9, 9]]", "goals: []"), "goals"),
            (OK.replace("start: [1, 1]", "start: [1]"), "start"),
            (format!("{OK}control_period: 0\n"), "control_period"),
            (format!("{OK}lidar: {{beams: 0}}\n"), "lidar.beams"),
            (format!("{OK}movers:\n  - {{shape: {{type: disc, radius: 0.3}}, start: [2, 2], speed: 0.5, behaviours: [{{type: patrol, count: 1000000000000}}]}}\n"), "movers[0].behaviours[0].count"),
            (format!("{OK}movers:\n  - {{shape: {{type: disc, radius: 0.3}}, start: [2, 2], speed: [0.5, 0.1], behaviours: [{{type: bounce}}]}}\n"), "movers[0].speed"),
        ];
        for (text, field) in cases {
            let e = WorldFile::parse(&text, "w.yaml").unwrap_err().to_string();
            assert!(e.contains(field) && e.starts_with("w.yaml"), "{field}: {e}");
        }
        for bounds in ["[[0, 0], [1e30, 10]]", "[[-3e38, -3e38], [3e38, 3e38]]", "[[0, 0], [500, 500]]"] {
            let wf = WorldFile::parse(&OK.replace("[[0, 0], [10, 10]]", bounds), "w.yaml").unwrap();
            let Err(e) = wf.resolve(Path::new("."), "w.yaml") else { panic!("{bounds} resolved") };
            let e = e.to_string();
            assert!(e.starts_with("w.yaml") && e.contains("bounds") && e.contains("too large"), "{bounds}: {e}");
        }
        assert!(WorldFile::parse(&OK.replace("[[0, 0], [10, 10]]", "[[0, 0], [400, 400]]"), "w.yaml").unwrap().resolve(Path::new("."), "w.yaml").is_ok());
        let e = WorldFile::parse("statics: [{type: blob}]", "w.yaml").unwrap_err().to_string();
        assert!(e.contains("w.yaml") && e.contains("blob"), "{e}");
        let e = WorldFile::parse(&OK.replace("radius: 1", "radius: 1, colour: red"), "w.yaml").unwrap_err().to_string();
        assert!(e.contains("colour"), "{e}");
    }
}
