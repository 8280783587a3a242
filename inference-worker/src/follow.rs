//! Following the robot's own plan: the carrot on it, taken exactly as the simulator
//! takes it (`sim::plan::PathTracker::visible_carrot`: 1.5 m ahead of the robot's
//! projection, stepped back until the straight line to it is clear). The simulator
//! tests that line against its static map; the robot has no map, so it tests it
//! against its scan: no return within the body's clearance of the segment.

use crate::inputs::{Plan, Scan};
use crate::tf::Tf2;
use navrl_sim::plan::path::PathTracker;
use navrl_sim::plan::Path;
use navrl_sim::Vec2;

pub struct Follower {
    path: Path,
    tracker: PathTracker,
    pub frame: String,
    target: Vec2,
}

impl Follower {
    /// Starts following `plan` from the robot's position `at` (in the plan's frame).
    pub fn new(plan: &Plan, at: [f64; 2]) -> Follower {
        let mut pts: Vec<Vec2> = plan.points.iter().map(|p| Vec2::new(p[0] as f32, p[1] as f32)).collect();
        if pts.len() == 1 {
            // A one-pose plan is its target: reach it from where the robot is.
            pts.insert(0, Vec2::new(at[0] as f32, at[1] as f32));
        }
        let path = Path::new(pts);
        let target = *path.points.last().expect("non-empty");
        let tracker = PathTracker::new(&path, Vec2::new(at[0] as f32, at[1] as f32));
        Follower { path, tracker, frame: plan.frame.clone(), target }
    }

    /// The carrot for a robot at `pose` (in the plan's frame) seeing `scan`.
    pub fn carrot(&mut self, pose: Tf2, scan: &Scan, lookahead: f32, clearance: f32) -> [f32; 2] {
        let p = Vec2::new(pose.x as f32, pose.y as f32);
        self.tracker.update(&self.path, p);
        let c = self.tracker.visible_carrot(&self.path, lookahead, |c| scan_clear(scan, pose, c, clearance));
        [c.x, c.y]
    }

    pub fn target(&self) -> [f32; 2] {
        [self.target.x, self.target.y]
    }

    pub fn distance_to_target(&self, pose: Tf2) -> f32 {
        (Vec2::new(pose.x as f32, pose.y as f32) - self.target).length()
    }

    /// Lateral distance from the plan at the last update (m).
    pub fn offset(&self) -> f32 {
        self.tracker.offset
    }
}

/// Whether the segment from the robot to `c` keeps `clearance` from every return of
/// `scan`: the simulator's own function (`sim::plan::sight`), which the policies trained
/// with `arch.obs.goal = "scan_carrot"` saw.
pub fn scan_clear(scan: &Scan, pose: Tf2, c: Vec2, clearance: f32) -> bool {
    navrl_sim::plan::sight::scan_clear(scan.beams(), [pose.x as f32, pose.y as f32, pose.yaw as f32], c, clearance)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan(ranges: Vec<f32>) -> Scan {
        let n = ranges.len();
        Scan { angle_min: -std::f32::consts::PI, angle_increment: std::f32::consts::TAU / n as f32, range_min: 0.05, range_max: 6.0, ranges, ..Default::default() }
    }

    #[test]
    fn carrot_steps_back_behind_a_return() {
        let plan = Plan { frame: "map".into(), points: vec![[0.0, 0.0], [10.0, 0.0]], straight: false };
        let mut f = Follower::new(&plan, [0.0, 0.0]);
        let open = scan(vec![f32::INFINITY; 360]);
        let c = f.carrot(Tf2::IDENTITY, &open, 1.5, 0.25);
        assert!((c[0] - 1.5).abs() < 1e-5 && c[1].abs() < 1e-5, "{c:?}");
        // A return 1.0 m straight ahead: the carrot comes back to before it.
        let mut r = vec![f32::INFINITY; 360];
        r[180] = 1.0;
        let c = f.carrot(Tf2::IDENTITY, &scan(r), 1.5, 0.25);
        assert!(c[0] < 1.0, "{c:?}");
        // The same in a rotated frame: robot at (5, 5) facing +y, plan along +y.
        let plan = Plan { frame: "map".into(), points: vec![[5.0, 5.0], [5.0, 15.0]], straight: false };
        let mut f = Follower::new(&plan, [5.0, 5.0]);
        let pose = Tf2 { x: 5.0, y: 5.0, yaw: std::f64::consts::FRAC_PI_2 };
        let mut r = vec![f32::INFINITY; 360];
        r[180] = 1.0;
        let c = f.carrot(pose, &scan(r), 1.5, 0.25);
        assert!(c[1] < 6.0 && (c[0] - 5.0).abs() < 1e-4, "{c:?}");
        assert!((f.distance_to_target(pose) - 10.0).abs() < 1e-4);
    }

    /// Along the field route, driven by DWA, the carrot the robot takes from the plan and
    /// its scan is the simulator's scan carrot (`arch.obs.goal = "scan_carrot"`), while
    /// the map's carrot, which steps back for walls only, is elsewhere near units.
    #[test]
    fn the_robots_carrot_is_the_simulators_scan_carrot_on_the_field_route() {
        use navrl_sim::controllers::{Controller, Dwa};
        let sc = std::sync::Arc::new(navrl_sim::scenario::field::field_scenario().unwrap());
        let mut env = navrl_sim::Env::new(sc, navrl_sim::EnvConfig::default());
        env.reset(0, 7);
        let mut dwa = Dwa::default();
        dwa.reset(7);
        let plan_of = |env: &navrl_sim::Env| Plan { frame: "map".into(), points: env.guide().points.iter().map(|p| [p.x as f64, p.y as f64]).collect(), straight: false };
        let mut plan = plan_of(&env);
        let r = env.robot();
        let mut f = Follower::new(&plan, [r.x as f64, r.y as f64]);
        let mut map_apart = 0usize;
        for step in 0..900 {
            if env.outcome().is_some() {
                break;
            }
            let now = plan_of(&env);
            let r = env.robot().clone();
            if now != plan {
                plan = now;
                f = Follower::new(&plan, [r.x as f64, r.y as f64]);
            }
            let sen = env.sensors();
            let scan = Scan { angle_min: sen.scan.angle_min, angle_increment: sen.scan.angle_increment, range_min: sen.scan.range_min, range_max: sen.scan.range_max, ranges: sen.scan.ranges.clone(), ..Default::default() };
            let robot = f.carrot(Tf2 { x: r.x as f64, y: r.y as f64, yaw: r.theta as f64 }, &scan, 1.5, 0.25);
            let apart = |c: [f32; 2]| (robot[0] - c[0]).hypot(robot[1] - c[1]);
            let d = apart(env.scan_carrot(navrl_sim::env::CARROT_MARGIN));
            assert!(d < 1e-3, "step {step}: the robot's carrot {robot:?} is {d} m from the simulator's scan carrot");
            let map = env.carrot(1.5);
            map_apart += (apart([map.x, map.y]) > 0.5) as usize;
            let a = dwa.act(&env);
            env.step(a);
        }
        assert!(map_apart > 10, "the map's carrot should differ near the corridor's walker ({map_apart} steps)");
    }

    #[test]
    fn nan_readings_block() {
        let mut r = vec![f32::INFINITY; 360];
        r[180] = f32::NAN;
        assert!(!scan_clear(&scan(r), Tf2::IDENTITY, Vec2::new(1.0, 0.0), 0.25));
    }
}
