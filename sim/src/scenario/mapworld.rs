//! A ROS map_server map on its own as a scenario: the start and `LEGS` goals are drawn
//! from its free space with a seed fixed by the map's name, so `navrl eval --world
//! map.yaml` needs no world file and gives the same legs every time.

use super::{Scenario, WorldFile};
use crate::error::{Result, SimError};
use crate::geom::Vec2;
use crate::plan::Planner;
use crate::world::World;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use std::path::Path;

pub const LEGS: usize = 12;
/// Legs are between these shortest-path lengths (m): long enough to need driving,
/// short enough for the default 300 steps.
const LEG_MIN: f32 = 3.0;
const LEG_MAX: f32 = 15.0;
/// Clearance beyond the robot's radius at the start and at every goal (m).
const CLEAR: f32 = 0.3;
const TRIES: usize = 4000;

/// Whether `text` is a map_server YAML (it names an image and a resolution).
pub fn is_ros_map(text: &str) -> bool {
    let keys: Vec<&str> = text.lines().filter_map(|l| l.split_once(':').map(|(k, _)| k.trim())).collect();
    keys.contains(&"image") && keys.contains(&"resolution")
}

/// The scenario of a map_server YAML at `path`.
pub fn map_scenario(path: &Path) -> Result<Scenario> {
    let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "map".into());
    let file = path.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let dir = path.parent().unwrap_or(Path::new("."));
    let label = path.display().to_string();
    let yaml = format!("name: {name}\nstart: [0, 0]\ngoals: [[0, 0]]\nstatics:\n  - {{type: map, file: {file:?}}}\n");
    let mut wf = WorldFile::parse(&yaml, &label)?;
    let res = wf.resolve_statics(dir, &label)?;
    let world = World::new(res.bounds, res.obstacles);
    let r = wf.robot.radius;
    let planner = Planner::new(&world, r);
    let seed = name.bytes().fold(0x6d61_70u64, |h, b| crate::scenario::generator::splitmix(h ^ b as u64));
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let b = world.bounds;
    let free = |rng: &mut Pcg64Mcg| -> Option<Vec2> {
        (0..TRIES).map(|_| Vec2::new(rng.random_range(b.min.x..b.max.x), rng.random_range(b.min.y..b.max.y))).find(|p| b.contains_disc(*p, r + CLEAR) && world.clearance(*p, r + CLEAR + 0.1) >= r + CLEAR)
    };
    let no_room = || SimError::invalid(&label, "map", format!("no free spot with {CLEAR} m of clearance around a {r} m robot in {TRIES} tries"));
    let start = free(&mut rng).ok_or_else(no_room)?;
    let mut goals = vec![];
    let mut from = start;
    for k in 0..LEGS {
        let g = (0..TRIES / 10)
            .filter_map(|_| free(&mut rng))
            .find(|g| planner.shortest(from, *g).is_some_and(|p| (LEG_MIN..=LEG_MAX).contains(&p.length())))
            .ok_or_else(|| SimError::invalid(&label, "map", format!("no reachable goal {LEG_MIN}-{LEG_MAX} m away for leg {}", k + 1)))?;
        goals.push([g.x, g.y]);
        from = g;
    }
    wf.start = vec![start.x, start.y];
    wf.goals = goals;
    wf.info.insert("from_map".into(), file);
    Scenario::build(wf, dir, &label)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nav2_depot_map_becomes_twelve_reachable_legs_the_same_every_time() {
        let p = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../worlds/maps/depot.yaml"));
        assert!(is_ros_map(&std::fs::read_to_string(p).unwrap()));
        assert!(!is_ros_map("name: x\nstart: [0, 0]\ngoals: [[1, 1]]\n"));
        let a = map_scenario(p).unwrap();
        assert_eq!(a.legs.len(), LEGS);
        assert!(a.legs.iter().all(|l| (LEG_MIN - 0.01..=LEG_MAX + 0.01).contains(&l.shortest)), "{:?}", a.legs.iter().map(|l| l.shortest).collect::<Vec<_>>());
        let b = map_scenario(p).unwrap();
        assert_eq!(a.spec, b.spec);
        assert_eq!(a.name, "depot");
    }
}
