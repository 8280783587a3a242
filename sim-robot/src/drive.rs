//! The simulated robot's own parts, without networking: its base controller (velocity
//! commands tracked within the acceleration limits, as a real base does), its
//! odometry frame, and the episodes it runs.

use navrl_sim::eval::{episode_seed_rep, field_seed};
use navrl_sim::robot::RobotConfig;
use navrl_sim::Scenario;
use std::sync::Arc;

/// The normalised increments that move the body's velocity towards the command
/// within one period (the simulator takes actions as increments).
pub fn increments(cmd: (f32, f32), v: f32, w: f32, robot: &RobotConfig, dt: f32) -> [f32; 2] {
    let f = |target: f32, now: f32, limit: f32| if target.is_finite() { ((target - now) / (limit * dt)).clamp(-1.0, 1.0) } else { 0.0 };
    [f(cmd.0, v, robot.a_max), f(cmd.1, w, robot.alpha_max)]
}

/// A planar pose (x, y, yaw).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl Pose2 {
    /// `self^-1 * p`: `p` expressed in the frame `self` is the pose of.
    pub fn relative(&self, p: Pose2) -> Pose2 {
        let (s, c) = self.yaw.sin_cos();
        let (dx, dy) = (p.x - self.x, p.y - self.y);
        Pose2 { x: c * dx + s * dy, y: -s * dx + c * dy, yaw: p.yaw - self.yaw }
    }
}

/// One episode of the run: scenario, leg, seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Episode {
    pub scenario: usize,
    pub leg: usize,
    pub seed: u64,
}

/// `rounds` of every leg of every scenario, with `navrl eval --seeds`'s seeds (round r
/// is repetition r); the field test (`field`) uses `navrl eval --field`'s.
pub fn schedule(scenarios: &[Arc<Scenario>], rounds: usize, field: bool) -> Vec<Episode> {
    let mut out = vec![];
    for r in 0..rounds {
        for (i, sc) in scenarios.iter().enumerate() {
            for leg in 0..sc.legs.len() {
                let seed = if field { field_seed(r) } else { episode_seed_rep(i, leg, r) };
                out.push(Episode { scenario: i, leg, seed });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn increments_track_the_command() {
        let r = RobotConfig::default();
        // 0.15 m/s per period at a_max 1.5 and dt 0.1: a command 0.075 above is half an increment.
        let a = increments((0.575, 0.0), 0.5, 0.0, &r, 0.1);
        assert!((a[0] - 0.5).abs() < 1e-5 && a[1] == 0.0, "{a:?}");
        assert_eq!(increments((5.0, -9.0), 0.0, 0.0, &r, 0.1), [1.0, -1.0]);
        assert_eq!(increments((f32::NAN, 0.0), 0.3, 0.0, &r, 0.1), [0.0, 0.0]);
        // Applied by the robot model, the increment lands on the command.
        let s = r.step(&navrl_sim::robot::RobotState { v: 0.5, ..Default::default() }, increments((0.575, 0.0), 0.5, 0.0, &r, 0.1), 0.1);
        assert!((s.v - 0.575).abs() < 1e-6);
    }

    #[test]
    fn odometry_frame() {
        let origin = Pose2 { x: 2.0, y: 1.0, yaw: std::f64::consts::FRAC_PI_2 };
        let p = origin.relative(Pose2 { x: 2.0, y: 3.0, yaw: std::f64::consts::FRAC_PI_2 });
        assert!((p.x - 2.0).abs() < 1e-12 && p.y.abs() < 1e-12 && p.yaw.abs() < 1e-12, "{p:?}");
    }
}
