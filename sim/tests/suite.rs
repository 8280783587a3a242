//! The generalisation suite (worlds/suite and nav2's maps in worlds/maps): every world
//! loads with every leg reachable, and each is what its README says it is.

use navrl_sim::{Scenario, Vec2};
use std::path::{Path, PathBuf};

fn worlds() -> Vec<PathBuf> {
    let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../worlds"));
    let mut v: Vec<PathBuf> = ["suite", "maps"].iter().flat_map(|d| std::fs::read_dir(root.join(d)).unwrap().map(|e| e.unwrap().path())).filter(|p| p.extension().is_some_and(|e| e == "yaml")).collect();
    v.sort();
    v
}

fn load(name: &str) -> Scenario {
    let p = worlds().into_iter().find(|p| p.file_stem().unwrap() == name).unwrap_or_else(|| panic!("no world {name}"));
    Scenario::load(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn every_suite_world_loads_with_reachable_legs() {
    let all = worlds();
    assert_eq!(all.len(), 8, "five drawn worlds and nav2's three maps: {all:?}");
    for p in &all {
        let s = Scenario::load(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(s.legs.len() >= 2, "{}", p.display());
        assert!(s.legs.iter().all(|l| l.shortest > 2.0 && l.guide.points.len() >= 2), "{}", p.display());
    }
}

#[test]
fn the_office_doors_are_0_9_m_and_the_crowds_have_eight_or_more_units() {
    let office = load("office");
    // Half a door's width from its centre to either jamb (the map's 5 cm cells).
    for x in [1.7f32, 8.3, 11.7, 18.3] {
        for y in [6.0f32, 8.0] {
            let c = office.world.clearance(Vec2::new(x, y), 2.0);
            assert!((0.40..=0.50).contains(&c), "door at ({x}, {y}): clearance {c}");
        }
    }
    let crowd = load("crowd");
    assert!(crowd.movers.len() >= 8 && crowd.movers.iter().all(|m| m.yields));
    let rude = load("crowd-non-yielding");
    assert!(rude.movers.len() >= 8);
    assert_eq!(rude.movers.iter().filter(|m| !m.yields).count(), 4);
    assert!(load("corridor").legs.iter().all(|l| l.shortest > 35.0));
    assert!(load("maze").legs.iter().any(|l| l.shortest > 20.0), "the maze's legs wind");
}
