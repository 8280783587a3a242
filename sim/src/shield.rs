//! A safety shield: a hard filter between any controller and the robot that lets an
//! action through only if the robot could still brake to a standstill from it
//! without its body coming within a margin of a lidar return.
//!
//! It is a separate controller, not the learned policy: issue 13 counts the policy's
//! own collisions as `full`'s, and a shielded policy is its own row (`+shield`).
//!
//! The check. An action sets the next period's velocities (v1, w1). From there the
//! robot brakes at full deceleration, holding w1, until v = 0; every sample of that
//! swept arc must stay `margin + unseen_speed * t` clear of every return, where t is
//! the time into the manoeuvre (a return may be a unit walking towards the robot).
//! An action that fails is replaced by the nearest one on a grid over [-1, 1]^2 that
//! passes; if none passes, by braking with no turn. A robot already inside the margin
//! may only make moves that get no closer to any return and do not head towards the
//! returns inside it.
//!
//! Why it holds against static obstacles: a passed action leaves the robot in a state
//! whose braking continuation was checked, and that continuation (brake, no turn
//! increment) is always a candidate at the next step. The limits are the scan's:
//! obstacles between beams, range noise, and units faster than `unseen_speed`.

use crate::controllers::Controller;
use crate::env::Env;
use crate::geom::Vec2;
use crate::plan::sight::Beams;
use crate::robot::{integrate_arc, RobotConfig};
use serde::{Deserialize, Serialize};

/// Shield settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShieldConfig {
    /// Clearance kept from every return, from the body (m).
    pub margin: f32,
    /// Speed (m/s) at which a return is assumed to come closer during the braking
    /// manoeuvre: the margin grows by this times the time into it.
    pub unseen_speed: f32,
    /// Grid of replacement actions per axis (odd, so that 0 is on it).
    pub samples: usize,
}

impl Default for ShieldConfig {
    fn default() -> Self {
        ShieldConfig { margin: 0.05, unseen_speed: 0.0, samples: 9 }
    }
}

impl ShieldConfig {
    pub fn validate(&self) -> Result<(), String> {
        self.validate_as(|field| format!("shield.{field}"))
    }

    /// The range checks, each naming its setting as `key` spells a field for the
    /// caller (a config key, a flag).
    pub fn validate_as(&self, key: impl Fn(&str) -> String) -> Result<(), String> {
        let finite = |name: &str, x: f32, hi: f32| {
            if x.is_finite() && (0.0..=hi).contains(&x) { Ok(()) } else { Err(format!("{} is {x}: give 0 to {hi}", key(name))) }
        };
        finite("margin", self.margin, 1.0)?;
        finite("unseen_speed", self.unseen_speed, 3.0)?;
        if !(3..=33).contains(&self.samples) || self.samples % 2 == 0 {
            return Err(format!("{} is {}: give an odd number from 3 to 33", key("samples"), self.samples));
        }
        Ok(())
    }
}

/// What the shield did with one action.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Verdict {
    pub action: [f32; 2],
    /// The action was replaced.
    pub replaced: bool,
}

/// The shield, with its scratch so that a step allocates nothing.
#[derive(Clone, Debug, Default)]
pub struct Shield {
    pub cfg: ShieldConfig,
    points: Vec<Vec2>,
}

/// What a checked arc must keep to: `floor` from every return (centre to return),
/// and, inside the margin, no motion along `toward`.
#[derive(Clone, Copy, Debug)]
struct Bound {
    floor: f32,
    toward: Option<Vec2>,
}

/// Largest distance between two checked samples of an arc (m); the margin covers it.
const SAMPLE_STEP: f32 = 0.025;

impl Shield {
    pub fn new(cfg: ShieldConfig) -> Shield {
        Shield { cfg, points: Vec::with_capacity(256) }
    }

    /// Filters `action` (normalised velocity increments, as `RobotConfig::step` takes
    /// them) for a robot moving at `(v, w)` that sees `scan` (centred on its body) and is
    /// driven every `dt` seconds. A non-finite action or velocity is braked.
    pub fn filter(&mut self, scan: Beams, v: f32, w: f32, limits: &RobotConfig, dt: f32, action: [f32; 2]) -> Verdict {
        let ((v, w), action) = sanitise(v, w, action);
        let brake = [(-v / (limits.a_max * dt)).clamp(-1.0, 1.0), 0.0];
        let Some(action) = action else {
            return Verdict { action: brake, replaced: true };
        };
        let bound = self.bound(scan, v, limits, dt);
        if self.clear(v, w, limits, dt, action, bound) {
            return Verdict { action, replaced: false };
        }
        let n = self.cfg.samples.max(3);
        let mut best: Option<(f32, [f32; 2])> = None;
        for i in 0..n {
            for j in 0..n {
                let a = [-1.0 + 2.0 * i as f32 / (n - 1) as f32, -1.0 + 2.0 * j as f32 / (n - 1) as f32];
                let d = (a[0] - action[0]).powi(2) + (a[1] - action[1]).powi(2);
                if best.is_none_or(|(b, _)| d < b) && self.clear(v, w, limits, dt, a, bound) {
                    best = Some((d, a));
                }
            }
        }
        Verdict { action: best.map_or(brake, |(_, a)| a), replaced: true }
    }

    /// Whether `filter` would let `action` through unchanged, without looking for a
    /// replacement: the one check, for a reward that charges what the shield refuses.
    pub fn passes(&mut self, scan: Beams, v: f32, w: f32, limits: &RobotConfig, dt: f32, action: [f32; 2]) -> bool {
        let ((v, w), Some(action)) = sanitise(v, w, action) else {
            return false;
        };
        let bound = self.bound(scan, v, limits, dt);
        self.clear(v, w, limits, dt, action, bound)
    }

    /// Gathers the returns within reach of this period's manoeuvre and the bound its
    /// arcs must keep to.
    fn bound(&mut self, scan: Beams, v: f32, limits: &RobotConfig, dt: f32) -> Bound {
        let reach = (v.abs() + limits.a_max * dt).powi(2) / (2.0 * limits.a_max) + (v.abs() + limits.a_max * dt) * dt * 2.0;
        let horizon = (v.abs() + limits.a_max * dt) / limits.a_max + 2.0 * dt;
        self.gather(scan, reach + limits.radius + self.cfg.margin + self.cfg.unseen_speed * horizon);
        // Already within the margin: let through what gets no closer than now, and
        // does not move towards the returns inside it. The second rule is what stops
        // range noise from letting the robot creep in: a scan that shows the wall a
        // centimetre farther would otherwise allow a centimetre closer. Returns on
        // every side (a gap narrower than the margin) give no direction: there only the
        // first rule holds, or the robot could not drive through.
        let zone = limits.radius + self.cfg.margin;
        let here = self.points.iter().map(|q| q.length()).fold(f32::INFINITY, f32::min);
        let (inside, n_inside) = self.points.iter().filter(|q| q.length() < zone).fold((Vec2::ZERO, 0usize), |(s, n), q| (s + *q / q.length().max(1e-6), n + 1));
        let one_sided = n_inside > 0 && inside.length() >= 0.5 * n_inside as f32;
        Bound { floor: zone.min(here - 1e-3), toward: one_sided.then(|| inside / inside.length()) }
    }

    /// The scan's returns within `reach` of the robot, in its frame.
    fn gather(&mut self, scan: Beams, reach: f32) {
        self.points.clear();
        for (i, &d) in scan.ranges.iter().enumerate() {
            // REP 117's -inf (too close) is a return at range_min; so, to a shield, are
            // a NaN (no valid reading: blocked, never free) and a reading below it.
            // Beyond range_max nothing was seen.
            let d = if d.is_nan() || d < scan.range_min { scan.range_min.max(0.0) } else { d };
            if d < reach && d <= scan.range_max {
                let a = scan.angle_min + scan.angle_increment * i as f32;
                self.points.push(Vec2::new(a.cos(), a.sin()) * d);
            }
        }
    }

    /// Whether `action` and then braking keeps the body within `bound` of every
    /// gathered return (plus the growing margin for motion).
    fn clear(&self, v0: f32, w0: f32, limits: &RobotConfig, dt: f32, action: [f32; 2], bound: Bound) -> bool {
        let mut v = (v0 + action[0] * limits.a_max * dt).clamp(limits.v_min, limits.v_max);
        let w = (w0 + action[1] * limits.alpha_max * dt).clamp(-limits.w_max, limits.w_max);
        let (mut x, mut y, mut th, mut t) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
        while v != 0.0 {
            let n = ((v.abs() * dt) / SAMPLE_STEP).ceil().max(1.0) as usize;
            for k in 1..=n {
                let (px, py, _) = integrate_arc(x, y, th, v, w, dt * k as f32 / n as f32);
                let need = bound.floor + self.cfg.unseen_speed * (t + dt * k as f32 / n as f32);
                let p = Vec2::new(px, py);
                if bound.toward.is_some_and(|u| p.dot(u) > 1e-4) || self.points.iter().any(|q| (*q - p).length() < need) {
                    return false;
                }
            }
            (x, y, th) = integrate_arc(x, y, th, v, w, dt);
            t += dt;
            let dv = limits.a_max * dt;
            v = if v.abs() <= dv { 0.0 } else { v - dv * v.signum() };
        }
        true
    }
}

/// The velocities with a non-finite one taken as 0, and the action clamped to
/// [-1, 1]^2, or None when it is not finite (the shield brakes).
fn sanitise(v: f32, w: f32, action: [f32; 2]) -> ((f32, f32), Option<[f32; 2]>) {
    let finite = |x: f32| if x.is_finite() { x } else { 0.0 };
    ((finite(v), finite(w)), action.iter().all(|a| a.is_finite()).then(|| action.map(|a| a.clamp(-1.0, 1.0))))
}

/// Any controller behind a shield, counting what the shield replaced.
pub struct Shielded {
    inner: Box<dyn Controller>,
    shield: Shield,
    replaced: u64,
    actions: u64,
}

impl Shielded {
    pub fn new(inner: Box<dyn Controller>, cfg: ShieldConfig) -> Shielded {
        Shielded { inner, shield: Shield::new(cfg), replaced: 0, actions: 0 }
    }
}

impl Controller for Shielded {
    fn name(&self) -> String {
        format!("{}+shield", self.inner.name())
    }
    fn reset(&mut self, seed: u64) {
        self.inner.reset(seed);
    }
    fn goal_spec(&self) -> crate::env::GoalSpec {
        self.inner.goal_spec()
    }
    fn act(&mut self, env: &Env) -> [f32; 2] {
        let proposed = self.inner.act(env);
        let r = env.robot();
        let v = self.shield.filter(env.sensors().scan.into(), r.v, r.w, env.robot_limits(), env.control_period(), proposed);
        self.actions += 1;
        self.replaced += v.replaced as u64;
        v.action
    }
    fn replaced(&self) -> Option<[u64; 2]> {
        Some([self.replaced, self.actions])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lidar::LaserScan;
    use crate::controllers::StraightToGoal;
    use crate::eval::evaluate;
    use crate::{EnvConfig, Outcome, Scenario};
    use std::sync::Arc;

    /// A scan of 180 beams all around with a wall `d` m ahead (perpendicular to +x).
    fn wall_ahead(d: f32) -> LaserScan {
        let mut s = LaserScan::empty(&crate::LidarConfig::default());
        for i in 0..s.ranges.len() {
            let a = s.angle_min + s.angle_increment * i as f32;
            s.ranges[i] = if a.cos() > 0.05 { (d / a.cos()).min(6.0) } else { f32::INFINITY };
        }
        s
    }

    #[test]
    fn an_action_with_room_to_brake_passes_unchanged() {
        let mut sh = Shield::default();
        let v = sh.filter((&wall_ahead(3.0)).into(), 0.8, 0.0, &RobotConfig::default(), 0.1, [1.0, 0.3]);
        assert_eq!(v, Verdict { action: [1.0, 0.3], replaced: false });
    }

    #[test]
    fn full_speed_at_a_near_wall_is_replaced_by_an_action_that_can_stop() {
        let (limits, dt) = (RobotConfig::default(), 0.1);
        // At 1 m/s, braking takes 0.33 m plus this period's 0.1 m: a wall 0.55 m from
        // the centre (0.35 m from the body) leaves no room for speeding up.
        let mut sh = Shield::default();
        let scan = wall_ahead(0.55);
        let v = sh.filter((&scan).into(), 1.0, 0.0, &limits, dt, [1.0, 0.0]);
        assert!(v.replaced && v.action[0] < 0.0, "{v:?}");
        // Whatever it chose, braking from there stops the body clear of the wall.
        let (mut s, mut a) = (crate::robot::RobotState { v: 1.0, ..Default::default() }, v.action);
        for _ in 0..20 {
            s = limits.step(&s, a, dt);
            a = [-1.0, 0.0];
            if s.v <= 0.0 {
                break;
            }
        }
        assert!(0.55 - s.x >= limits.radius, "stopped at x = {}", s.x);
    }

    /// `passes` is `filter`'s first check alone: it agrees with whether `filter` replaces.
    #[test]
    fn passes_agrees_with_filter() {
        let limits = RobotConfig::default();
        let mut sh = Shield::default();
        let mut seen = [0usize; 2];
        for d in [0.25, 0.4, 0.55, 0.8, 1.5, 3.0] {
            let scan = wall_ahead(d);
            for v in [0.0, 0.4, 1.0, f32::NAN] {
                for a in [[1.0, 0.0], [0.0, 0.0], [-1.0, 0.0], [0.5, 1.0], [f32::NAN, 0.0]] {
                    let pass = sh.passes((&scan).into(), v, 0.0, &limits, 0.1, a);
                    assert_eq!(pass, !sh.filter((&scan).into(), v, 0.0, &limits, 0.1, a).replaced, "wall {d} m, v {v}, action {a:?}");
                    seen[pass as usize] += 1;
                }
            }
        }
        assert!(seen[0] > 0 && seen[1] > 0, "both verdicts occur: {seen:?}");
    }

    /// 180 beams all around on walls parallel to +x at y = `left` and y = -`right`.
    fn corridor(left: f32, right: f32) -> LaserScan {
        let mut s = LaserScan::empty(&crate::LidarConfig::default());
        for i in 0..s.ranges.len() {
            let a = s.angle_min + s.angle_increment * i as f32;
            let y = if a.sin() > 0.0 { left } else { right };
            s.ranges[i] = if a.sin().abs() > 0.05 { (y / a.sin().abs()).min(6.0) } else { f32::INFINITY };
        }
        s
    }

    #[test]
    fn inside_the_margin_it_refuses_moves_towards_a_wall_but_not_along_a_gap() {
        let limits = RobotConfig::default();
        // One wall 2 cm from the body on the left: driving on is let through, turning
        // into it is not.
        let wall = corridor(0.22, 3.0);
        let mut sh = Shield::default();
        assert!(!sh.filter((&wall).into(), 0.3, 0.0, &limits, 0.1, [0.0, 0.0]).replaced);
        assert!(sh.filter((&wall).into(), 0.3, 0.0, &limits, 0.1, [0.0, 1.0]).replaced);
        // A gap 2 cm wider than the body on each side, one return behind on the left
        // missing (as range noise would leave it outside the margin): the rest point
        // ahead-right on balance, but that is no side to refuse, so it drives on.
        let mut gap = corridor(0.22, 0.22);
        let angle = |i: usize| gap.angle_min + gap.angle_increment * i as f32;
        let behind_left = (0..gap.ranges.len()).find(|&i| angle(i).sin() > 0.0 && angle(i).cos() < -0.2 && gap.ranges[i] < 0.25).unwrap();
        gap.ranges[behind_left] = f32::INFINITY;
        assert!(!sh.filter((&gap).into(), 0.3, 0.0, &limits, 0.1, [0.0, 0.0]).replaced);
    }

    #[test]
    fn a_non_finite_action_or_velocity_brakes() {
        let mut sh = Shield::default();
        let limits = RobotConfig::default();
        let v = sh.filter((&wall_ahead(3.0)).into(), 0.6, 0.0, &limits, 0.1, [f32::NAN, 0.0]);
        assert!(v.replaced && v.action[0] < 0.0 && v.action[1] == 0.0, "{v:?}");
        let v = sh.filter((&wall_ahead(3.0)).into(), f32::NAN, f32::INFINITY, &limits, 0.1, [0.5, 0.0]);
        assert!(v.action.iter().all(|a| a.is_finite()), "{v:?}");
    }

    #[test]
    fn nan_returns_count_as_blocked() {
        let mut scan = wall_ahead(3.0);
        let ahead = scan.ranges.len() / 2;
        scan.ranges[ahead] = f32::NAN;
        scan.range_min = 0.45;
        let v = Shield::default().filter((&scan).into(), 1.0, 0.0, &RobotConfig::default(), 0.1, [1.0, 0.0]);
        assert!(v.replaced, "{v:?}");
    }

    #[test]
    fn bad_settings_are_refused_with_their_name() {
        for (cfg, name) in [
            (ShieldConfig { margin: f32::NAN, ..Default::default() }, "shield.margin"),
            (ShieldConfig { unseen_speed: -1.0, ..Default::default() }, "shield.unseen_speed"),
            (ShieldConfig { samples: 8, ..Default::default() }, "shield.samples"),
        ] {
            assert!(cfg.validate().unwrap_err().contains(name), "{cfg:?}");
        }
        assert!(ShieldConfig::default().validate().is_ok());
    }

    #[test]
    fn a_shielded_straight_line_never_hits_the_maze_that_stops_it_unshielded() {
        // The maze has no units: every contact would be the shield's failure.
        let sc = Arc::new(Scenario::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../worlds/suite/maze.yaml"))).unwrap());
        let cfg = EnvConfig::default();
        let bare = evaluate(std::slice::from_ref(&sc), &mut StraightToGoal, &cfg);
        let mut shielded = Shielded::new(Box::new(StraightToGoal), ShieldConfig::default());
        let safe = evaluate(std::slice::from_ref(&sc), &mut shielded, &cfg);
        let hits = |m: &[crate::EpisodeMetrics]| m.iter().filter(|e| e.outcome == Outcome::Collision).count();
        assert!(hits(&bare) >= bare.len() / 2, "unshielded: {} of {} collide", hits(&bare), bare.len());
        assert_eq!(hits(&safe), 0, "shielded: {:?}", safe.iter().map(|e| e.outcome).collect::<Vec<_>>());
        let [replaced, actions] = shielded.replaced().unwrap();
        assert!(replaced > 0 && replaced < actions);
    }
}
