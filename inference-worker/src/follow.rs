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
/// `scan`. A NaN or too-close reading counts as a return at `range_min`: blocked.
pub fn scan_clear(scan: &Scan, pose: Tf2, c: Vec2, clearance: f32) -> bool {
    // The carrot in the robot's frame.
    let (s, co) = (pose.yaw as f32).sin_cos();
    let d = Vec2::new(c.x - pose.x as f32, c.y - pose.y as f32);
    let local = Vec2::new(co * d.x + s * d.y, -s * d.x + co * d.y);
    let l2 = local.length_squared();
    for (i, &r) in scan.ranges.iter().enumerate() {
        let r = if r > scan.range_max || r == f32::INFINITY {
            continue;
        } else if r >= scan.range_min {
            r
        } else {
            scan.range_min
        };
        let a = scan.angle_min + scan.angle_increment * i as f32;
        let q = Vec2::new(r * a.cos(), r * a.sin());
        let t = if l2 > 0.0 { (q.dot(local) / l2).clamp(0.0, 1.0) } else { 0.0 };
        if (q - local * t).length() < clearance {
            return false;
        }
    }
    true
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

    #[test]
    fn nan_readings_block() {
        let mut r = vec![f32::INFINITY; 360];
        r[180] = f32::NAN;
        assert!(!scan_clear(&scan(r), Tf2::IDENTITY, Vec2::new(1.0, 0.0), 0.25));
    }
}
