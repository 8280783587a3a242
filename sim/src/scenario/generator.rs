//! The paper's training world (Table 3, section 4.1): 20 m x 20 m, 18 static obstacle
//! groups, 6 dynamic units, 12 targets visited in sequence, built from five scene
//! kinds: straight channel, corner, narrow gate, loop path, dynamic interference area.
//!
//! Splits are disjoint by construction:
//! - **obstacle combinations**: the counts of each scene kind form a combination; a
//!   fixed quarter of all combinations belongs to the test split only;
//! - **layouts and target sequences** follow from split-tagged seeds (and are checked
//!   disjoint in the tests);
//! - **dynamics**: test units move faster than any training unit and use steering
//!   patterns (crossing, zigzag) that training never shows (bounce, patrol, wander).

use super::file::{StaticSpec, WorldFile};
use super::Scenario;
use crate::error::{Result, SimError};
use crate::geom::{Obstacle, Rect, Vec2};
use crate::lidar::LidarConfig;
use crate::movers::{BehaviourSpec, MoverShape, MoverSpec, Span};
use crate::plan::Planner;
use crate::robot::RobotConfig;
use crate::world::World;
use rand::{Rng, RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use std::collections::BTreeMap;
use std::path::Path;

/// Which split a scenario belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    Train,
    /// Validation: the training distribution (combinations, dynamics), its own layouts.
    /// For model selection, so that the test split is only ever used for reporting.
    Val,
    Test,
}

impl Split {
    pub fn tag(self) -> u64 {
        match self {
            Split::Train => 0x7472_6169_6e00_0001,
            Split::Val => 0x7661_6c00_0000_0003,
            Split::Test => 0x7465_7374_0000_0002,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
    pub fn parse(s: &str) -> Option<Split> {
        match s {
            "train" => Some(Split::Train),
            "val" => Some(Split::Val),
            "test" => Some(Split::Test),
            _ => None,
        }
    }
    /// The split whose obstacle combinations and dynamics this one uses.
    pub fn family(self) -> Split {
        match self {
            Split::Val => Split::Train,
            s => s,
        }
    }
    /// Speeds (m/s) of the dynamic units.
    pub fn speeds(self) -> [f32; 2] {
        match self.family() {
            Split::Train | Split::Val => [0.15, 0.45],
            Split::Test => [0.45, 0.6],
        }
    }
    /// Steering patterns of the dynamic units; one is drawn per unit and episode.
    pub fn behaviours(self) -> Vec<BehaviourSpec> {
        match self.family() {
            Split::Train | Split::Val => vec![
                BehaviourSpec::Bounce,
                BehaviourSpec::Patrol { waypoints: vec![], count: 3 },
                BehaviourSpec::Wander { turn_std: Span::Range([0.3, 1.2]) },
            ],
            Split::Test => vec![
                BehaviourSpec::Cross { half_width: Span::Range([1.5, 3.0]) },
                BehaviourSpec::Zigzag { amplitude: Span::Range([0.4, 1.0]), period: Span::Range([2.0, 5.0]) },
            ],
        }
    }
}

/// Counts of the structured scene kinds; the rest of the 18 groups is clutter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Combination {
    pub gates: u8,
    pub loops: u8,
    pub channels: u8,
    pub corners: u8,
    pub dynamic_areas: u8,
}

impl Combination {
    fn all() -> Vec<Combination> {
        let mut v = vec![];
        for gates in 1..=2 {
            for loops in 1..=2 {
                for channels in 1..=3 {
                    for corners in 1..=3 {
                        for dynamic_areas in 1..=2 {
                            v.push(Combination { gates, loops, channels, corners, dynamic_areas });
                        }
                    }
                }
            }
        }
        v
    }

    /// The split that owns this combination: a fixed, hash-chosen quarter is test-only.
    pub fn split(&self) -> Split {
        let key = (self.gates as u64) | (self.loops as u64) << 8 | (self.channels as u64) << 16 | (self.corners as u64) << 24 | (self.dynamic_areas as u64) << 32;
        if splitmix(key ^ 0x5eed) % 4 == 0 { Split::Test } else { Split::Train }
    }

    pub fn of(split: Split) -> Vec<Combination> {
        Combination::all().into_iter().filter(|c| c.split() == split.family()).collect()
    }

    pub fn label(&self) -> String {
        format!("gates{}-loops{}-channels{}-corners{}-dynamic{}", self.gates, self.loops, self.channels, self.corners, self.dynamic_areas)
    }
}

/// Most pillar lattices a layout takes: 18 groups, up to 12 of them the paper's kinds,
/// so 4 leave 2 clutter pieces.
pub const MAX_PILLAR_GRIDS: u8 = 4;

/// Why `n` lattices cannot be asked for, if they cannot (for callers to prefix with
/// their own key or flag).
pub fn check_pillar_grids(n: u8) -> std::result::Result<(), String> {
    if n > MAX_PILLAR_GRIDS {
        return Err(format!("must be 0..={MAX_PILLAR_GRIDS} (each takes a clutter piece's place), got {n}"));
    }
    Ok(())
}

/// Knobs of the generator (defaults: Table 3).
#[derive(Clone, Debug)]
pub struct GenConfig {
    pub size: f32,
    pub static_groups: usize,
    pub dynamic_units: usize,
    pub targets: usize,
    /// Range of the shortest-path length of a leg (m).
    pub leg_length: [f32; 2],
    /// Gap kept between obstacle groups (m), so that corridors stay passable.
    pub gap: f32,
    /// Free space a start or target keeps around the robot's body (m): targets sit in
    /// open floor, not wedged against a wall. Cramped maps need less.
    pub target_clearance: f32,
    /// Lattices of pillars whose gaps (0.65-1.0 m) are narrower than `gap`, as the
    /// tb3 sandbox's (0.75 m): a departure for training layouts only, 0 in the paper's
    /// scene kinds and in every validation and test layout.
    pub pillar_grids: u8,
    pub robot: RobotConfig,
    pub lidar: LidarConfig,
}

impl Default for GenConfig {
    fn default() -> Self {
        GenConfig {
            size: 20.0,
            static_groups: 18,
            dynamic_units: 6,
            targets: 12,
            leg_length: [14.0, 23.0],
            gap: 0.9,
            target_clearance: 0.5,
            pillar_grids: 0,
            robot: RobotConfig::default(),
            lidar: LidarConfig::default(),
        }
    }
}

/// SplitMix64: decorrelates seeds.
pub fn splitmix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// Scenario `index` of `split` with the default configuration. Deterministic.
pub fn generate(split: Split, index: u64) -> Result<Scenario> {
    generate_with(&GenConfig::default(), split, index)
}

pub fn generate_with(cfg: &GenConfig, split: Split, index: u64) -> Result<Scenario> {
    // Too many would fail every attempt and be reported as no solvable layout.
    check_pillar_grids(cfg.pillar_grids).map_err(|e| SimError::Generate(format!("pillar_grids {e}")))?;
    for attempt in 0..50u64 {
        let seed = splitmix(split.tag() ^ splitmix(index) ^ attempt.wrapping_mul(0x1000_0001));
        if let Some(wf) = try_layout(cfg, split, index, attempt, seed) {
            match Scenario::build(wf, Path::new("."), &format!("{}-{index}", split.name())) {
                Ok(s) => return Ok(s),
                Err(e) => tracing::debug!("generator attempt {attempt} rejected: {e}"),
            }
        }
    }
    Err(SimError::Generate(format!("no solvable layout for {} scenario {index} after 50 attempts", split.name())))
}

/// Places targets and dynamic units on an existing world (a ROS map, say).
pub fn generate_on(base: &WorldFile, dir: &Path, cfg: &GenConfig, split: Split, index: u64) -> Result<Scenario> {
    let name = format!("{}-{}-{index}", base.name, split.name());
    let res = base.resolve_statics(dir, &name)?;
    let world = World::new(res.bounds, res.obstacles);
    let planner = Planner::new(&world, base.robot.radius);
    let mut last_err = String::from("no free cells far enough apart");
    for attempt in 0..50u64 {
        let mut rng = Pcg64Mcg::seed_from_u64(splitmix(split.tag() ^ splitmix(index ^ 0xabcd) ^ attempt));
        let Some((start, goals)) = place_targets(&planner, cfg, &mut rng) else { continue };
        let mut wf = base.clone();
        wf.name = name.clone();
        wf.start = vec![start.x, start.y];
        wf.goals = goals.iter().map(|g| [g.x, g.y]).collect();
        wf.movers = place_movers(&world, cfg, split, &[], &mut rng);
        wf.info.insert("split".into(), split.name().into());
        wf.info.insert("index".into(), index.to_string());
        match Scenario::build(wf, dir, &name) {
            Ok(s) => return Ok(s),
            Err(e) => last_err = e.to_string(),
        }
    }
    Err(SimError::Generate(format!("{name}: could not place {} reachable targets ({last_err})", cfg.targets)))
}

/// One layout attempt: statics, then targets and units. `None` if placement failed.
fn try_layout(cfg: &GenConfig, split: Split, index: u64, attempt: u64, seed: u64) -> Option<WorldFile> {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let combos = Combination::of(split);
    let combo = combos[rng.random_range(0..combos.len())];
    let mut layout = Layout { size: cfg.size, gap: cfg.gap, specs: vec![], bodies: vec![], areas: vec![] };
    let structured = combo.gates + combo.loops + combo.channels + combo.corners + combo.dynamic_areas;
    let clutter = cfg.static_groups.checked_sub(structured as usize + cfg.pillar_grids as usize)?;
    // Walls with doors first: they partition the map, everything else fits around them.
    for k in 0..combo.gates {
        layout.gate_wall(k % 2 == 1, &mut rng)?;
    }
    for _ in 0..combo.loops {
        layout.place(&mut rng, |r, s| loop_island(r, s))?;
    }
    for _ in 0..combo.channels {
        layout.place(&mut rng, |r, s| channel(r, s))?;
    }
    for _ in 0..combo.corners {
        layout.place(&mut rng, |r, s| corner(r, s))?;
    }
    for _ in 0..combo.dynamic_areas {
        layout.dynamic_area(&mut rng)?;
    }
    // After the paper's kinds, so that with none the draws (and layouts) are unchanged.
    for _ in 0..cfg.pillar_grids {
        layout.place(&mut rng, |r, s| pillar_grid(r, s))?;
    }
    for _ in 0..clutter {
        layout.place(&mut rng, |r, s| clutter_piece(r, s))?;
    }
    let bounds = Rect::new(Vec2::ZERO, Vec2::splat(cfg.size));
    let mut bodies = layout.bodies.clone();
    let (a, b) = (bounds.min, bounds.max);
    let c = [a, Vec2::new(b.x, a.y), b, Vec2::new(a.x, b.y)];
    for k in 0..4 {
        bodies.push(Obstacle::segment(c[k], c[(k + 1) % 4]));
    }
    let world = World::new(bounds, bodies);
    let planner = Planner::new(&world, cfg.robot.radius);
    let (start, goals) = place_targets(&planner, cfg, &mut rng)?;
    let movers = place_movers(&world, cfg, split, &layout.areas, &mut rng);
    let mut info = BTreeMap::new();
    info.insert("split".into(), split.name().into());
    info.insert("index".into(), index.to_string());
    info.insert("attempt".into(), attempt.to_string());
    info.insert("combination".into(), combo.label());
    Some(WorldFile {
        name: format!("{}-{index}", split.name()),
        bounds: Some([[0.0, 0.0], [cfg.size, cfg.size]]),
        walls: true,
        control_period: 0.1,
        max_steps: 300,
        goal_tolerance: 0.3,
        robot: cfg.robot.clone(),
        lidar: cfg.lidar.clone(),
        start: vec![start.x, start.y],
        goals: goals.iter().map(|g| [g.x, g.y]).collect(),
        statics: layout.specs,
        movers,
        info,
    })
}

/// Statics placed so far, as file specs and as bodies for overlap checks.
struct Layout {
    size: f32,
    gap: f32,
    specs: Vec<StaticSpec>,
    bodies: Vec<Obstacle>,
    areas: Vec<Rect>,
}

fn body_of(s: &StaticSpec) -> Vec<Obstacle> {
    let v = |p: &[f32; 2]| Vec2::new(p[0], p[1]);
    match s {
        StaticSpec::Segment { a, b } => vec![Obstacle::segment(v(a), v(b))],
        StaticSpec::Polyline { points, .. } => points.windows(2).map(|w| Obstacle::segment(v(&w[0]), v(&w[1]))).collect(),
        StaticSpec::Circle { center, radius } => vec![Obstacle::circle(v(center), *radius)],
        StaticSpec::Box { center, size, angle } => vec![Obstacle::rect(v(center), v(size), *angle)],
        StaticSpec::Polygon { points } => Obstacle::polygon(&points.iter().map(v).collect::<Vec<_>>()).into_iter().collect(),
        StaticSpec::Map { .. } => vec![],
    }
}

fn shape_distance(a: &Obstacle, b: &Obstacle) -> f32 {
    parry2d::query::distance(&a.pose, a.shape(), &b.pose, b.shape()).map(|d| d.distance).unwrap_or(0.0)
}

impl Layout {
    /// Keeps the group only if it stays `gap` clear of every other group and the walls.
    fn accept(&mut self, group: Vec<StaticSpec>, margin: f32) -> bool {
        let bodies: Vec<Obstacle> = group.iter().flat_map(body_of).collect();
        let inner = Rect::new(Vec2::splat(margin), Vec2::splat(self.size - margin));
        let ok = bodies.iter().all(|b| inner.contains(b.aabb.min) && inner.contains(b.aabb.max))
            && bodies.iter().all(|b| self.bodies.iter().all(|o| !o.aabb.inflate(margin).intersects(&b.aabb) || shape_distance(o, b) >= margin));
        if ok {
            self.specs.extend(group);
            self.bodies.extend(bodies);
        }
        ok
    }

    fn place<R: Rng>(&mut self, rng: &mut R, make: impl Fn(&mut R, f32) -> (Vec<StaticSpec>, f32)) -> Option<()> {
        for _ in 0..300 {
            let (group, extra) = make(rng, self.size);
            if self.accept(group, self.gap + extra) {
                return Some(());
            }
        }
        None
    }

    /// A full-width wall with two doors (the narrow gates), vertical or horizontal.
    fn gate_wall<R: Rng>(&mut self, horizontal: bool, rng: &mut R) -> Option<()> {
        let s = self.size;
        for _ in 0..100 {
            let at = rng.random_range(0.35 * s..0.65 * s);
            let widths = [rng.random_range(0.9..1.2f32), rng.random_range(0.9..1.2f32)];
            let mut doors = [rng.random_range(2.0..s - 2.0), rng.random_range(2.0..s - 2.0)];
            doors.sort_by(f32::total_cmp);
            if doors[1] - doors[0] < 4.0 {
                continue;
            }
            // Doors keep clear of any wall already crossing this one.
            let crossing = self.specs.iter().any(|sp| match sp {
                StaticSpec::Segment { a, b } => {
                    let (along, fixed) = if horizontal { (a[0], a[0] == b[0]) } else { (a[1], a[1] == b[1]) };
                    fixed && doors.iter().any(|d| (d - along).abs() < 2.0)
                }
                _ => false,
            });
            if crossing {
                continue;
            }
            let cuts = [0.0, doors[0] - widths[0] / 2.0, doors[0] + widths[0] / 2.0, doors[1] - widths[1] / 2.0, doors[1] + widths[1] / 2.0, s];
            for k in [0, 2, 4] {
                let (lo, hi) = (cuts[k], cuts[k + 1]);
                let (a, b) = if horizontal { ([lo, at], [hi, at]) } else { ([at, lo], [at, hi]) };
                self.specs.push(StaticSpec::Segment { a, b });
                self.bodies.push(Obstacle::segment(Vec2::new(a[0], a[1]), Vec2::new(b[0], b[1])));
            }
            return Some(());
        }
        None
    }

    /// A 4 m x 4 m region with a few pillars, where dynamic units roam.
    fn dynamic_area<R: Rng>(&mut self, rng: &mut R) -> Option<()> {
        for _ in 0..300 {
            let c = Vec2::new(rng.random_range(3.0..self.size - 3.0), rng.random_range(3.0..self.size - 3.0));
            let pillars: Vec<StaticSpec> = (0..rng.random_range(2..=3))
                .map(|_| StaticSpec::Circle {
                    center: [c.x + rng.random_range(-1.5..1.5), c.y + rng.random_range(-1.5..1.5)],
                    radius: rng.random_range(0.15..0.3),
                })
                .collect();
            let bodies: Vec<Obstacle> = pillars.iter().flat_map(body_of).collect();
            let spread = bodies.iter().enumerate().all(|(i, a)| bodies[i + 1..].iter().all(|b| shape_distance(a, b) >= self.gap));
            if spread && self.accept(pillars, self.gap) {
                self.areas.push(Rect::new(c - Vec2::splat(2.0), c + Vec2::splat(2.0)));
                return Some(());
            }
        }
        None
    }
}

fn rot(p: Vec2, a: f32) -> Vec2 {
    let (s, c) = a.sin_cos();
    Vec2::new(c * p.x - s * p.y, s * p.x + c * p.y)
}

fn arr(p: Vec2) -> [f32; 2] {
    [p.x, p.y]
}

fn axis_angle<R: Rng>(rng: &mut R, jitter: f32) -> f32 {
    rng.random_range(0..4) as f32 * std::f32::consts::FRAC_PI_2 + rng.random_range(-jitter..jitter)
}

/// A block with room to drive all the way round it (the loop path).
fn loop_island<R: Rng>(rng: &mut R, size: f32) -> (Vec<StaticSpec>, f32) {
    let c = [rng.random_range(4.0..size - 4.0), rng.random_range(4.0..size - 4.0)];
    let sz = [rng.random_range(2.0..3.5), rng.random_range(2.0..3.5)];
    (vec![StaticSpec::Box { center: c, size: sz, angle: rng.random_range(-0.3..0.3) }], 0.5)
}

/// Two parallel walls: a straight channel 1.2-1.8 m wide.
fn channel<R: Rng>(rng: &mut R, size: f32) -> (Vec<StaticSpec>, f32) {
    let c = Vec2::new(rng.random_range(3.0..size - 3.0), rng.random_range(3.0..size - 3.0));
    let a = axis_angle(rng, 0.2);
    let (len, w) = (rng.random_range(3.0..5.0f32), rng.random_range(1.2..1.8f32));
    let walls = [-1.0f32, 1.0].map(|side| {
        let off = Vec2::new(0.0, side * w / 2.0);
        StaticSpec::Segment { a: arr(c + rot(Vec2::new(-len / 2.0, 0.0) + off, a)), b: arr(c + rot(Vec2::new(len / 2.0, 0.0) + off, a)) }
    });
    (walls.to_vec(), 0.0)
}

/// An L of two walls meeting at a right angle.
fn corner<R: Rng>(rng: &mut R, size: f32) -> (Vec<StaticSpec>, f32) {
    let c = Vec2::new(rng.random_range(3.0..size - 3.0), rng.random_range(3.0..size - 3.0));
    let a = axis_angle(rng, 0.1);
    let (l1, l2) = (rng.random_range(2.0..3.5f32), rng.random_range(2.0..3.5f32));
    let pts = [Vec2::new(l1, 0.0), Vec2::ZERO, Vec2::new(0.0, l2)].map(|p| arr(c + rot(p, a)));
    (vec![StaticSpec::Polyline { points: pts.to_vec(), closed: false }], 0.0)
}

/// A 2-3 by 3 lattice of pillars, turned at random, whose gaps only just pass the
/// robot: threading it is the skill the tb3 sandbox asks for and the layout's `gap`
/// otherwise never shows.
fn pillar_grid<R: Rng>(rng: &mut R, size: f32) -> (Vec<StaticSpec>, f32) {
    let c = Vec2::new(rng.random_range(3.5..size - 3.5), rng.random_range(3.5..size - 3.5));
    let a = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
    let radius = rng.random_range(0.12..0.2f32);
    let pitch = 2.0 * radius + rng.random_range(0.65..1.0f32);
    let (rows, cols) = (rng.random_range(2..=3), 3);
    let mut pillars = Vec::with_capacity(rows * cols);
    for i in 0..rows {
        for j in 0..cols {
            let p = Vec2::new((j as f32 - (cols - 1) as f32 / 2.0) * pitch, (i as f32 - (rows - 1) as f32 / 2.0) * pitch);
            pillars.push(StaticSpec::Circle { center: arr(c + rot(p, a)), radius });
        }
    }
    (pillars, 0.5)
}

/// A single box, circle or convex polygon.
fn clutter_piece<R: Rng>(rng: &mut R, size: f32) -> (Vec<StaticSpec>, f32) {
    let c = [rng.random_range(1.5..size - 1.5), rng.random_range(1.5..size - 1.5)];
    let spec = match rng.random_range(0..3) {
        0 => StaticSpec::Box { center: c, size: [rng.random_range(0.4..1.2), rng.random_range(0.4..1.2)], angle: rng.random_range(-1.5..1.5) },
        1 => StaticSpec::Circle { center: c, radius: rng.random_range(0.2..0.6) },
        _ => {
            let n = rng.random_range(5..=7);
            let r = rng.random_range(0.3..0.8f32);
            let pts = (0..n)
                .map(|k| {
                    let t = std::f32::consts::TAU * (k as f32 + rng.random_range(-0.3..0.3)) / n as f32;
                    let rr = r * rng.random_range(0.7..1.0);
                    [c[0] + rr * t.cos(), c[1] + rr * t.sin()]
                })
                .collect();
            StaticSpec::Polygon { points: pts }
        }
    };
    (vec![spec], 0.0)
}

/// A start and a target sequence whose legs have shortest paths in the configured range.
fn place_targets<R: Rng>(planner: &Planner, cfg: &GenConfig, rng: &mut R) -> Option<(Vec2, Vec<Vec2>)> {
    let g = &planner.grid;
    let min_clear = cfg.robot.radius + cfg.target_clearance;
    let free: Vec<usize> = (0..g.clearance.len()).filter(|&i| g.clearance[i] >= min_clear).collect();
    if free.is_empty() {
        return None;
    }
    let cell = |i: usize| g.center(i % g.nx, i / g.nx);
    let start = cell(free[rng.random_range(0..free.len())]);
    let mut goals = Vec::with_capacity(cfg.targets);
    let mut from = start;
    for _ in 0..cfg.targets {
        let dist = planner.distances_from(from);
        let [lo, hi] = cfg.leg_length;
        let cands: Vec<usize> = free.iter().copied().filter(|&i| dist[i] >= lo && dist[i] <= hi).collect();
        if cands.is_empty() {
            return None;
        }
        let next = cell(cands[rng.random_range(0..cands.len())]);
        goals.push(next);
        from = next;
    }
    Some((start, goals))
}

/// Dynamic units, spread over the interference areas (or the whole world).
fn place_movers<R: Rng>(world: &World, cfg: &GenConfig, split: Split, areas: &[Rect], rng: &mut R) -> Vec<MoverSpec> {
    let mut out = Vec::new();
    let speeds = split.speeds();
    for k in 0..cfg.dynamic_units {
        let shape = if rng.random_bool(0.7) {
            MoverShape::Disc { radius: rng.random_range(0.2..0.35) }
        } else {
            MoverShape::Box { size: [rng.random_range(0.5..0.8), rng.random_range(0.3..0.5)] }
        };
        let area = if areas.is_empty() { world.bounds } else { areas[k % areas.len()].inflate(1.0) };
        let area = Rect::new(area.min.max(world.bounds.min), area.max.min(world.bounds.max));
        let r = shape.bounding_radius();
        let mut start = area.center();
        for _ in 0..200 {
            let p = Vec2::new(rng.random_range(area.min.x..area.max.x), rng.random_range(area.min.y..area.max.y));
            if area.contains_disc(p, r) && world.clearance(p, r + 0.2) >= r + 0.1 {
                start = p;
                break;
            }
        }
        out.push(MoverSpec {
            shape,
            start: [start.x, start.y],
            heading: None,
            speed: Span::Range(speeds),
            behaviours: split.behaviours(),
            area: Some([[area.min.x, area.min.y], [area.max.x, area.max.y]]),
            yields: true,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn combinations_are_split_both_ways() {
        let (tr, te) = (Combination::of(Split::Train), Combination::of(Split::Test));
        assert!(!tr.is_empty() && !te.is_empty());
        assert!(tr.iter().all(|c| !te.contains(c)));
        assert_eq!(tr.len() + te.len(), 72);
    }
}
