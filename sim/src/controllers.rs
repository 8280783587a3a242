//! Non-learning controllers, all through one trait so that the same evaluation code
//! measures the policy, DWA and the difficulty-floor baselines.
//!
//! - `Dwa`: the Dynamic Window Approach (Fox, Burgard, Thrun 1997), the planner nav2's
//!   DWB descends from, following the guide path's carrot and avoiding what the lidar sees.
//! - `CarrotFollower`: drives at full speed at the carrot the policy is given (the
//!   same point on the guide path), with no obstacle avoidance: the honest difficulty
//!   floor, since it follows the planner's path as the policy can.
//! - `StraightToGoal`: drives at the leg's final target at full speed, ignoring the
//!   guide path and obstacles.
//! - `RandomActions`: uniform random actions.

use crate::env::{Env, GoalSpec};
use crate::geom::{wrap_angle, Vec2};
use crate::robot::integrate_arc;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// Anything that drives the robot: maps what the environment shows to a normalised action.
pub trait Controller {
    fn name(&self) -> String;
    /// Called at the start of every episode.
    fn reset(&mut self, _seed: u64) {}
    fn act(&mut self, env: &Env) -> [f32; 2];
    /// The carrot this controller steers to, for recordings: by default the one
    /// `Env::sensors` gives (the carrot follower's).
    fn goal_spec(&self) -> GoalSpec {
        GoalSpec::default()
    }
    /// For a filter over another controller (`shield::Shielded`): the actions it
    /// replaced, and all it was asked for, since it was built.
    fn replaced(&self) -> Option<[u64; 2]> {
        None
    }
}

/// Turns a velocity target into the normalised increment that reaches it fastest.
pub fn increment_towards(env: &Env, v: f32, w: f32) -> [f32; 2] {
    let (dt, r, rc) = (env.control_period(), env.robot(), env.robot_limits());
    [
        ((v - r.v) / (rc.a_max * dt)).clamp(-1.0, 1.0),
        ((w - r.w) / (rc.alpha_max * dt)).clamp(-1.0, 1.0),
    ]
}

/// Full speed ahead, steering at `p` (proportional on the heading error).
fn pursue(env: &Env, p: Vec2) -> [f32; 2] {
    let r = env.robot();
    let d = p - Vec2::new(r.x, r.y);
    let err = wrap_angle(d.y.atan2(d.x) - r.theta);
    let max = env.robot_limits();
    increment_towards(env, max.v_max, (3.0 * err).clamp(-max.w_max, max.w_max))
}

/// Drives straight at the leg's final target, ignoring the guide path and obstacles.
#[derive(Default)]
pub struct StraightToGoal;

impl Controller for StraightToGoal {
    fn name(&self) -> String {
        "straight-to-goal".into()
    }
    fn act(&mut self, env: &Env) -> [f32; 2] {
        pursue(env, env.goal())
    }
}

/// Drives at the carrot the policy sees (`Env::sensors().goal`), no avoidance.
#[derive(Default)]
pub struct CarrotFollower;

impl Controller for CarrotFollower {
    fn name(&self) -> String {
        "carrot-follower".into()
    }
    fn act(&mut self, env: &Env) -> [f32; 2] {
        let g = env.sensors().goal;
        pursue(env, Vec2::new(g[0], g[1]))
    }
}

/// Uniform random actions in [-1, 1]^2.
pub struct RandomActions {
    rng: Pcg64Mcg,
}

impl RandomActions {
    pub fn new(seed: u64) -> Self {
        RandomActions { rng: Pcg64Mcg::seed_from_u64(seed) }
    }
}

impl Controller for RandomActions {
    fn name(&self) -> String {
        "random".into()
    }
    fn reset(&mut self, seed: u64) {
        self.rng = Pcg64Mcg::seed_from_u64(seed ^ 0x5241_4e44);
    }
    fn act(&mut self, _env: &Env) -> [f32; 2] {
        [self.rng.random_range(-1.0..1.0), self.rng.random_range(-1.0..1.0)]
    }
}

/// DWA settings. Defaults follow common DWB tunings for a small diff-drive base.
#[derive(Clone, Debug)]
pub struct DwaConfig {
    /// Simulated time of each candidate trajectory (s).
    pub horizon: f32,
    pub v_samples: usize,
    pub w_samples: usize,
    /// How far ahead on the guide path the goal point sits (m).
    pub lookahead: f32,
    pub w_goal: f32,
    /// Weight of the end point's distance to the guide path (DWB's PathDist critic).
    pub w_path: f32,
    pub w_heading: f32,
    pub w_clearance: f32,
    pub w_speed: f32,
    /// Trajectories closer than this to a lidar return are rejected (m, from the body).
    pub safety: f32,
}

impl Default for DwaConfig {
    fn default() -> Self {
        DwaConfig { horizon: 1.6, v_samples: 9, w_samples: 17, lookahead: 2.0, w_goal: 1.0, w_path: 1.5, w_heading: 0.3, w_clearance: 0.4, w_speed: 0.8, safety: 0.04 }
    }
}

/// The Dynamic Window Approach over the lidar's returns.
pub struct Dwa {
    pub cfg: DwaConfig,
    points: Vec<Vec2>,
}

impl Dwa {
    pub fn new(cfg: DwaConfig) -> Self {
        Dwa { cfg, points: Vec::with_capacity(512) }
    }
}

impl Default for Dwa {
    fn default() -> Self {
        Dwa::new(DwaConfig::default())
    }
}

impl Controller for Dwa {
    fn name(&self) -> String {
        "dwa".into()
    }

    fn goal_spec(&self) -> GoalSpec {
        GoalSpec { lookahead: Some(self.cfg.lookahead), ..GoalSpec::default() }
    }

    fn act(&mut self, env: &Env) -> [f32; 2] {
        let rc = env.robot_limits();
        let dt = env.control_period();
        let s = env.sensors();
        let r = env.robot();
        let p0 = Vec2::new(r.x, r.y);
        // Lidar returns in the world frame, only those the horizon can reach.
        let reach = rc.v_max * self.cfg.horizon + rc.radius + 0.5;
        self.points.clear();
        for (i, &d) in s.scan.ranges.iter().enumerate() {
            if d.is_finite() && d < reach {
                let a = r.theta + s.scan.angle_min + s.scan.angle_increment * i as f32;
                self.points.push(p0 + Vec2::new(a.cos(), a.sin()) * d.max(0.0));
            }
        }
        let goal = env.goal_of(self.goal_spec());
        let (v_lo, v_hi) = ((r.v - rc.a_max * dt).max(rc.v_min), (r.v + rc.a_max * dt).min(rc.v_max));
        let (w_lo, w_hi) = ((r.w - rc.alpha_max * dt).max(-rc.w_max), (r.w + rc.alpha_max * dt).min(rc.w_max));
        let steps = (self.cfg.horizon / dt).round().max(1.0) as usize;
        let guide = env.guide();
        // A trajectory may come closer than `safety` only if it does not get closer
        // than where the robot already is (so that it can back out of a tight spot).
        let here = self.points.iter().map(|q| (*q - p0).length()).fold(f32::INFINITY, f32::min) - rc.radius;
        let floor = self.cfg.safety.min(here - 1e-3);
        let mut best: Option<(f32, f32, f32)> = None;
        for iv in 0..self.cfg.v_samples {
            let v = v_lo + (v_hi - v_lo) * iv as f32 / (self.cfg.v_samples - 1).max(1) as f32;
            for iw in 0..self.cfg.w_samples {
                let w = w_lo + (w_hi - w_lo) * iw as f32 / (self.cfg.w_samples - 1).max(1) as f32;
                let (mut x, mut y, mut th) = (r.x, r.y, r.theta);
                let mut clear = f32::INFINITY;
                for _ in 0..steps {
                    (x, y, th) = integrate_arc(x, y, th, v, w, dt);
                    let p = Vec2::new(x, y);
                    for q in &self.points {
                        clear = clear.min((*q - p).length());
                    }
                }
                let clear = clear - rc.radius;
                // Admissible: can stop before the nearest return.
                if clear < floor || v * v > 2.0 * rc.a_max * clear.max(0.0) + 1e-6 && clear < 1.0 {
                    continue;
                }
                let end = Vec2::new(x, y);
                let to_goal = goal - end;
                let heading_err = wrap_angle(to_goal.y.atan2(to_goal.x) - th).abs();
                let (_, off_path, _) = guide.project(end);
                let score = -self.cfg.w_goal * to_goal.length() - self.cfg.w_path * off_path - self.cfg.w_heading * heading_err
                    + self.cfg.w_clearance * clear.min(1.0)
                    + self.cfg.w_speed * v / rc.v_max;
                if best.is_none_or(|(b, _, _)| score > b) {
                    best = Some((score, v, w));
                }
            }
        }
        match best {
            Some((_, v, w)) => increment_towards(env, v, w),
            None => {
                // Nothing admissible: brake and turn toward the goal.
                let d = goal - p0;
                let err = wrap_angle(d.y.atan2(d.x) - r.theta);
                increment_towards(env, 0.0, err.signum() * rc.w_max)
            }
        }
    }
}
