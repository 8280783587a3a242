//! The field test of section 4.4: a 52 m route through an indoor corridor, an
//! indoor-outdoor transition and an open area, with 3 narrow doors, 2 right-angle
//! turns and 4 groups of dynamic units; 0.8 m/s target speed, 20 Hz control.
//!
//! Layout (metres): corridor A runs east along y = 2 from x = 2 to 24 (doors at x = 8
//! and x = 16); corridor B runs north along x = 24 to y = 16 (door at y = 9, the
//! transition); the route then turns east into a 20 m x 14 m open area to the goal at
//! (40, 16). 22 + 14 + 16 = 52 m.

use super::file::{StaticSpec, WorldFile};
use super::Scenario;
use crate::error::Result;
use crate::lidar::LidarConfig;
use crate::movers::{BehaviourSpec, MoverShape, MoverSpec, Span};
use crate::robot::RobotConfig;
use std::collections::BTreeMap;
use std::path::Path;

/// Number of rounds the paper runs.
pub const ROUNDS: usize = 20;

fn seg(a: [f32; 2], b: [f32; 2]) -> StaticSpec {
    StaticSpec::Segment { a, b }
}

/// Door across a corridor: two wall stubs leaving a `width` gap centred at `c`.
fn door(horizontal_wall: bool, fixed: f32, from: f32, to: f32, c: f32, width: f32) -> [StaticSpec; 2] {
    let (l, h) = (c - width / 2.0, c + width / 2.0);
    if horizontal_wall {
        [seg([from, fixed], [l, fixed]), seg([h, fixed], [to, fixed])]
    } else {
        [seg([fixed, from], [fixed, l]), seg([fixed, h], [fixed, to])]
    }
}

fn mover(shape: MoverShape, start: [f32; 2], speed: [f32; 2], behaviours: Vec<BehaviourSpec>, area: [[f32; 2]; 2]) -> MoverSpec {
    MoverSpec { shape, start, heading: None, speed: Span::Range(speed), behaviours, area: Some(area), yields: true }
}

/// The field-test world as a file.
pub fn field_world() -> WorldFile {
    let mut statics = vec![
        // Corridor A (indoor), 2 m wide.
        seg([0.0, 1.0], [25.0, 1.0]),
        seg([0.0, 3.0], [23.0, 3.0]),
        seg([0.0, 1.0], [0.0, 3.0]),
        // Corridor B (transition), 2 m wide.
        seg([25.0, 1.0], [25.0, 9.0]),
        seg([23.0, 3.0], [23.0, 17.0]),
        // Open area (outdoor): x 25..45, y 9..23, entered at y 15..17.
        seg([25.0, 9.0], [25.0, 15.0]),
        seg([23.0, 17.0], [25.0, 17.0]),
        seg([25.0, 17.0], [25.0, 23.0]),
        seg([25.0, 23.0], [45.0, 23.0]),
        seg([45.0, 23.0], [45.0, 9.0]),
        seg([45.0, 9.0], [25.0, 9.0]),
        // Scattered outdoor obstacles.
        StaticSpec::Box { center: [30.0, 13.0], size: [1.5, 1.0], angle: 0.3 },
        StaticSpec::Circle { center: [34.0, 19.5], radius: 0.6 },
        StaticSpec::Box { center: [37.0, 12.5], size: [1.0, 1.0], angle: 0.0 },
        StaticSpec::Circle { center: [42.0, 19.0], radius: 0.5 },
    ];
    statics.extend(door(false, 8.0, 1.0, 3.0, 2.0, 0.95));
    statics.extend(door(false, 16.0, 1.0, 3.0, 2.2, 0.95));
    statics.extend(door(true, 9.0, 23.0, 25.0, 24.0, 1.0));
    let disc = |r: f32| MoverShape::Disc { radius: r };
    let movers = vec![
        // Group 1: someone walking the corridor between the doors.
        mover(disc(0.25), [12.0, 2.5], [0.3, 0.5], vec![BehaviourSpec::Patrol { waypoints: vec![[9.5, 2.5], [14.5, 2.5]], count: 0 }], [[8.5, 1.0], [15.5, 3.0]]),
        // Group 2: two people crossing at the transition.
        mover(disc(0.25), [24.0, 12.0], [0.3, 0.5], vec![BehaviourSpec::Patrol { waypoints: vec![[23.5, 11.0], [24.5, 13.5]], count: 0 }], [[23.0, 9.5], [25.0, 15.0]]),
        mover(disc(0.22), [24.0, 6.0], [0.2, 0.4], vec![BehaviourSpec::Bounce], [[23.0, 3.5], [25.0, 8.5]]),
        // Group 3: wanderers in the open area.
        mover(disc(0.3), [30.0, 18.0], [0.3, 0.6], vec![BehaviourSpec::Wander { turn_std: Span::Range([0.5, 1.0]) }], [[26.0, 14.0], [36.0, 22.0]]),
        mover(MoverShape::Box { size: [0.7, 0.45] }, [33.0, 15.0], [0.3, 0.5], vec![BehaviourSpec::Wander { turn_std: Span::Fixed(0.6) }], [[27.0, 10.0], [38.0, 20.0]]),
        // Group 4: crossing the route near the goal.
        mover(disc(0.25), [38.0, 17.0], [0.3, 0.6], vec![BehaviourSpec::Cross { half_width: Span::Range([1.5, 2.5]) }], [[25.0, 9.0], [45.0, 23.0]]),
        mover(disc(0.25), [36.0, 14.0], [0.3, 0.5], vec![BehaviourSpec::Zigzag { amplitude: Span::Fixed(0.8), period: Span::Fixed(3.0) }], [[33.0, 10.0], [44.0, 22.0]]),
    ];
    let mut info = BTreeMap::new();
    info.insert("kind".into(), "field-test".into());
    WorldFile {
        name: "field-test".into(),
        bounds: Some([[0.0, 0.0], [46.0, 24.0]]),
        walls: true,
        control_period: 0.05,
        max_steps: 2400,
        goal_tolerance: 0.3,
        robot: RobotConfig { v_max: 0.8, ..RobotConfig::default() },
        lidar: LidarConfig::default(),
        start: vec![2.0, 2.0, 0.0],
        goals: vec![[40.0, 16.0]],
        statics,
        movers,
        info,
    }
}

/// The field-test scenario.
pub fn field_scenario() -> Result<Scenario> {
    Scenario::build(field_world(), Path::new("."), "field-test")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn route_is_about_52_m() {
        let s = field_scenario().unwrap();
        let l = s.legs[0].shortest;
        assert!((48.0..54.0).contains(&l), "shortest path {l}");
        let doors = s.spec.statics.iter().filter(|x| matches!(x, StaticSpec::Segment { a, b } if (a[0] - b[0]).abs() < 1.0 && (a[1] - b[1]).abs() < 1.0)).count();
        assert_eq!(doors, 6, "three doors of two stubs each");
    }
}
