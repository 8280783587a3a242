//! The training-world generator: Table 3's counts, solvable legs, long paths, and
//! train/test splits that share no layout, obstacle combination, target sequence,
//! speed or steering pattern. Also the difficulty floor on the test split.

use navrl_sim::controllers::{CarrotFollower, RandomActions, StraightToGoal};
use navrl_sim::eval::{evaluate, split_scenarios};
use navrl_sim::movers::BehaviourSpec;
use navrl_sim::scenario::generator::Combination;
use navrl_sim::{EnvConfig, Split, Summary};
use std::collections::HashSet;

fn signature(sc: &navrl_sim::Scenario) -> (String, String) {
    let layout = format!("{:?}", sc.spec.statics.iter().map(|s| format!("{s:?}")).collect::<Vec<_>>());
    let targets = sc.spec.goals.iter().map(|g| format!("{:.0},{:.0}", g[0], g[1])).collect::<Vec<_>>().join(";");
    (layout, targets)
}

#[test]
fn scenarios_match_table_3_and_are_solvable() {
    for split in [Split::Train, Split::Test] {
        for i in 0..8 {
            let sc = navrl_sim::scenario::generate(split, i).unwrap();
            assert_eq!(sc.legs.len(), 12, "12 target points");
            assert_eq!(sc.movers.len(), 6, "6 dynamic units");
            assert_eq!(sc.world.bounds.size(), navrl_sim::Vec2::splat(20.0));
            let combo = sc.spec.info["combination"].clone();
            assert!(combo.contains("gates") && combo.contains("loops") && combo.contains("channels") && combo.contains("corners") && combo.contains("dynamic"), "five scene kinds: {combo}");
            for (k, l) in sc.legs.iter().enumerate() {
                // Solvable: a collision-free path exists (A* on the map inflated by the radius).
                let path = sc.planner.shortest(l.start, l.goal).expect("solvable");
                assert!((path.length() - l.shortest).abs() < 1e-3);
                assert!(l.shortest > 12.0 && l.shortest < 24.0, "{split:?} {i} leg {k}: {} m", l.shortest);
                for p in &path.points {
                    assert!(sc.planner.grid.at_point(*p) >= sc.robot.radius - 0.01, "path point {p:?} too close");
                }
            }
        }
    }
}

#[test]
fn splits_are_disjoint() {
    let train: Vec<_> = (0..40).map(|i| navrl_sim::scenario::generate(Split::Train, i).unwrap()).collect();
    let test: Vec<_> = (0..20).map(|i| navrl_sim::scenario::generate(Split::Test, i).unwrap()).collect();
    let tr_combo: HashSet<String> = train.iter().map(|s| s.spec.info["combination"].clone()).collect();
    let te_combo: HashSet<String> = test.iter().map(|s| s.spec.info["combination"].clone()).collect();
    assert!(tr_combo.is_disjoint(&te_combo), "obstacle combinations overlap");
    let tr: HashSet<(String, String)> = train.iter().map(signature).collect();
    for s in &test {
        let (layout, targets) = signature(s);
        assert!(!tr.iter().any(|(l, _)| *l == layout), "layout shared");
        assert!(!tr.iter().any(|(_, t)| *t == targets), "target sequence shared");
    }
    // Dynamics: test speeds above every training speed, disjoint steering patterns.
    let (tr_hi, te_lo) = (Split::Train.speeds()[1], Split::Test.speeds()[0]);
    assert!(te_lo >= tr_hi);
    let kinds = |split: Split| split.behaviours().iter().map(BehaviourSpec::kind).collect::<HashSet<_>>();
    assert!(kinds(Split::Train).is_disjoint(&kinds(Split::Test)));
    for s in &test {
        for m in &s.movers {
            assert!(m.behaviours.iter().all(|b| kinds(Split::Test).contains(b.kind())));
            assert!(m.speed.bounds().0 >= te_lo);
        }
    }
    assert!(Combination::of(Split::Test).iter().all(|c| c.split() == Split::Test));
}

#[test]
fn difficulty_floor_on_the_test_split() {
    let sc = split_scenarios(Split::Test, 10).unwrap();
    let straight = Summary::of(&evaluate(&sc, &mut StraightToGoal, &EnvConfig::default()));
    let random = Summary::of(&evaluate(&sc, &mut RandomActions::new(3), &EnvConfig::default()));
    let carrot = Summary::of(&evaluate(&sc, &mut CarrotFollower, &EnvConfig::default()));
    eprintln!("difficulty floor on 120 test legs: carrot follower {:.1}%, straight-to-goal {:.1}%, random {:.1}%", 100.0 * carrot.success_rate, 100.0 * straight.success_rate, 100.0 * random.success_rate);
    // Following the guide path blindly gets far, but the units and the tight spots
    // stop it: avoidance is needed for the rest.
    assert!(carrot.success_rate <= 0.80 && carrot.collision_rate >= 0.15, "carrot follower: {:.1}% success, {:.1}% collisions", 100.0 * carrot.success_rate, 100.0 * carrot.collision_rate);
    assert!(straight.success_rate <= 0.40, "straight-to-goal succeeds on {:.1}%", 100.0 * straight.success_rate);
    assert!(random.success_rate <= 0.05, "random succeeds on {:.1}%", 100.0 * random.success_rate);
}

#[test]
fn generation_is_deterministic() {
    let a = navrl_sim::scenario::generate(Split::Test, 3).unwrap();
    let b = navrl_sim::scenario::generate(Split::Test, 3).unwrap();
    assert_eq!(a.spec, b.spec);
}

#[test]
fn pillar_grids_add_lattices_narrower_than_the_layout_gap_and_leave_none_unchanged() {
    use navrl_sim::scenario::file::StaticSpec;
    use navrl_sim::scenario::generator::{generate_with, GenConfig};
    let none = GenConfig { pillar_grids: 0, ..GenConfig::default() };
    let two = GenConfig { pillar_grids: 2, ..GenConfig::default() };
    for i in 0..4 {
        let paper = navrl_sim::scenario::generate(Split::Train, i).unwrap();
        assert_eq!(signature(&generate_with(&none, Split::Train, i).unwrap()), signature(&paper), "layout {i}: no lattices, the paper's draws");
        let sc = generate_with(&two, Split::Train, i).unwrap();
        assert_eq!(sc.legs.len(), 12, "layout {i}: still 12 solvable legs");
        // A lattice's pillars share one drawn radius; no other circle does.
        let mut by_radius: Vec<(f32, Vec<[f32; 2]>)> = vec![];
        for s in &sc.spec.statics {
            if let StaticSpec::Circle { center, radius } = s {
                match by_radius.iter_mut().find(|(r, _)| r == radius) {
                    Some((_, v)) => v.push(*center),
                    None => by_radius.push((*radius, vec![*center])),
                }
            }
        }
        let lattices: Vec<_> = by_radius.iter().filter(|(_, v)| v.len() >= 6).collect();
        assert_eq!(lattices.len(), 2, "layout {i}: two lattices of 6 or 9 pillars");
        for (r, centres) in lattices {
            let gap = centres.iter().enumerate().flat_map(|(k, a)| centres[k + 1..].iter().map(move |b| ((a[0] - b[0]).hypot(a[1] - b[1])) - 2.0 * r)).fold(f32::INFINITY, f32::min);
            assert!((0.65 - 1e-4..1.0).contains(&gap), "layout {i}: gap {gap} m between pillars, want 0.65-1.0 (the layout's gap is 0.9)");
            assert!(gap > 2.0 * sc.robot.radius, "layout {i}: gap {gap} m does not pass the robot");
        }
    }
}
