//! Scenarios: a world plus robot, sensor, goal sequence and moving units, with every
//! leg (start -> goal k) checked for solvability and given its shortest-path length.
//!
//! - `file`: the YAML world format.
//! - `generator`: the paper's 20 m x 20 m training world (Table 3), train/test splits.
//! - `field`: the 52 m field-test route of section 4.4.
//! - `mapworld`: a ROS map_server map alone, with legs drawn from its free space.

pub mod field;
pub mod file;
pub mod generator;
pub mod mapworld;

use crate::error::{Result, SimError};
use crate::geom::Vec2;
use crate::lidar::LidarConfig;
use crate::movers::MoverSpec;
use crate::plan::{Path, Planner};
use crate::robot::RobotConfig;
use crate::world::World;
pub use file::{StaticSpec, WorldFile};
pub use generator::{generate, Split};
use std::path::Path as FsPath;
use std::sync::Arc;

/// One leg of the goal sequence.
#[derive(Clone, Debug)]
pub struct Leg {
    pub start: Vec2,
    pub goal: Vec2,
    /// Length of the shortest collision-free path (m), the denominator of SPL.
    pub shortest: f32,
    /// The clearance-aware path a follower tracks.
    pub guide: Arc<Path>,
}

/// A world ready to run episodes in.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub name: String,
    pub world: Arc<World>,
    pub planner: Arc<Planner>,
    pub robot: RobotConfig,
    pub lidar: LidarConfig,
    pub control_period: f32,
    pub max_steps: u32,
    pub goal_tolerance: f32,
    pub start_heading: Option<f32>,
    pub movers: Vec<MoverSpec>,
    pub legs: Vec<Leg>,
    /// The file this scenario was built from (generated scenarios too).
    pub spec: WorldFile,
}

impl Scenario {
    /// A world file, or a map_server map on its own (`mapworld`): every `--world`
    /// takes both, so there is no loader of world files alone to pick by mistake.
    pub fn load(path: &FsPath) -> Result<Scenario> {
        let text = crate::error::read_text(path, 1 << 20)?;
        if mapworld::is_ros_map(&text) {
            return mapworld::map_scenario(path);
        }
        let name = path.display().to_string();
        let wf = WorldFile::parse(&text, &name)?;
        Scenario::build(wf, path.parent().unwrap_or(FsPath::new(".")), &name)
    }

    /// Builds a scenario, resolving maps relative to `dir`. Fails, naming the leg, if
    /// any goal cannot be reached.
    pub fn build(spec: WorldFile, dir: &FsPath, name: &str) -> Result<Scenario> {
        spec.validate(name)?;
        let res = spec.resolve(dir, name)?;
        let world = World::new(res.bounds, res.obstacles);
        let planner = Planner::new(&world, spec.robot.radius);
        let start = Vec2::new(spec.start[0], spec.start[1]);
        if world.disc_collides(start, spec.robot.radius) {
            return Err(SimError::invalid(name, "start", format!("({}, {}) collides with static geometry", start.x, start.y)));
        }
        let mut legs = Vec::with_capacity(spec.goals.len());
        let mut from = start;
        for (k, g) in spec.goals.iter().enumerate() {
            let goal = Vec2::new(g[0], g[1]);
            if world.disc_collides(goal, spec.robot.radius) {
                return Err(SimError::invalid(name, format!("goals[{k}]"), format!("({}, {}) collides with static geometry", goal.x, goal.y)));
            }
            let unreachable = || SimError::invalid(name, format!("goals[{k}]"), format!("no collision-free path from ({:.2}, {:.2}) to ({:.2}, {:.2})", from.x, from.y, goal.x, goal.y));
            let shortest = planner.shortest(from, goal).ok_or_else(unreachable)?;
            let guide = planner.guide(from, goal).ok_or_else(unreachable)?;
            legs.push(Leg { start: from, goal, shortest: shortest.length(), guide: Arc::new(guide) });
            from = goal;
        }
        Ok(Scenario {
            name: if spec.name.is_empty() { name.to_string() } else { spec.name.clone() },
            world: Arc::new(world),
            planner: Arc::new(planner),
            robot: spec.robot.clone(),
            lidar: spec.lidar.clone(),
            control_period: spec.control_period,
            max_steps: spec.max_steps,
            goal_tolerance: spec.goal_tolerance,
            start_heading: spec.start.get(2).copied(),
            movers: spec.movers.clone(),
            legs,
            spec,
        })
    }

    /// Rough heap footprint in bytes (shared parts counted once per scenario).
    pub fn memory_bytes(&self) -> usize {
        let g = &self.planner.grid;
        g.clearance.len() * 4 + self.world.obstacles.len() * 160 + self.legs.iter().map(|l| l.guide.points.len() * 12).sum::<usize>()
    }
}
