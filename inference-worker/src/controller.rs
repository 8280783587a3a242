//! The on-robot decision with its safety watchdog, free of networking.
//!
//! Every control period: sensor frame -> raw state -> stack -> normalise -> encode ->
//! act, then the velocity increments become a velocity command. The watchdog stops the
//! robot (zero velocities, `safe_stop` with the reason) whenever it cannot trust the
//! decision: no weights yet, a stale or malformed frame, an obstacle inside the
//! emergency distance ahead, or a non-finite policy output.

use navrl_policy::obs::{raw_state, FrameStack, ObsInput, ScanView};
use navrl_policy::Policy;
use navrl_proto::{Command, SensorFrame};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// Control period (s): 20 Hz on the paper's platform.
    pub control_period: f32,
    /// A frame older than this (ms) stops the robot.
    pub stale_ms: u64,
    /// A return closer than this within +-30 degrees ahead stops forward motion (m).
    pub emergency_distance: f32,
    /// Limits the increments are scaled by: the training robot's accelerations, but no
    /// reverse on a real robot (its scan does not see behind it) and the field test's
    /// 0.8 m/s top speed.
    pub v_min: f32,
    pub v_max: f32,
    pub w_max: f32,
    pub a_max: f32,
    pub alpha_max: f32,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig { control_period: 0.05, stale_ms: 150, emergency_distance: 0.25, v_min: 0.0, v_max: 0.8, w_max: 2.0, a_max: 1.5, alpha_max: 6.0 }
    }
}

pub struct Controller {
    pub cfg: RobotConfig,
    pub policy: Option<Policy>,
    stack: FrameStack,
    s: Vec<f32>,
    z: Vec<f32>,
    prev_action: [f32; 2],
    /// Decisions taken and watchdog stops, for stats.
    pub decisions: u64,
    pub stops: u64,
}

fn stop(stamp_ns: u64, version: u64, reason: &str) -> Command {
    Command { stamp_ns, v: 0.0, w: 0.0, policy_version: version, safe_stop: true, reason: reason.to_string() }
}

impl Controller {
    pub fn new(cfg: RobotConfig) -> Self {
        Controller { cfg, policy: None, stack: FrameStack::new(1), s: vec![], z: vec![], prev_action: [0.0; 2], decisions: 0, stops: 0 }
    }

    /// Installs a policy (the caller checked version order); resets the history.
    pub fn set_policy(&mut self, p: Policy) {
        let sd = p.arch.obs.state_dim();
        if self.s.len() != sd {
            self.s = vec![0.0; sd];
            self.z = vec![0.0; 2 * sd];
            self.stack = FrameStack::new(sd);
        }
        self.policy = Some(p);
    }

    pub fn version(&self) -> u64 {
        self.policy.as_ref().map(|p| p.version).unwrap_or(0)
    }

    /// The command for a frame received `age_ms` ago.
    pub fn decide(&mut self, f: &SensorFrame, age_ms: u64) -> Command {
        let version = self.version();
        let bad = |c: &mut Controller, why: &str| {
            c.stops += 1;
            c.prev_action = [0.0; 2];
            stop(f.stamp_ns, version, why)
        };
        if age_ms > self.cfg.stale_ms {
            return bad(self, &format!("sensor frame is {age_ms} ms old (limit {})", self.cfg.stale_ms));
        }
        if let Err(e) = navrl_proto::Message::validate(f, &navrl_proto::Dims { obs_dim: 0, act_dim: 0 }) {
            return bad(self, &format!("malformed sensor frame: {e}"));
        }
        let Some(policy) = self.policy.as_mut() else {
            return bad(self, "no weights received yet");
        };
        if f.reset {
            self.stack.reset();
            self.prev_action = [0.0; 2];
        }
        let scan = ScanView { angle_min: f.angle_min, angle_increment: f.angle_increment, range_min: f.range_min, range_max: f.range_max, ranges: &f.ranges.0 };
        let inp = ObsInput { pose: f.pose, velocity: f.velocity, goal: f.goal, scan, prev_action: self.prev_action };
        raw_state(&policy.arch.obs, &inp, &mut self.s);
        self.stack.push(&self.s, &mut self.z);
        let a = policy.decide(&self.z, self.prev_action);
        if !(a[0].is_finite() && a[1].is_finite()) {
            return bad(self, "policy output is not finite");
        }
        self.decisions += 1;
        let c = &self.cfg;
        let a = [a[0].clamp(-1.0, 1.0), a[1].clamp(-1.0, 1.0)];
        let mut v = (f.velocity[0] + a[0] * c.a_max * c.control_period).clamp(c.v_min, c.v_max);
        let w = (f.velocity[1] + a[1] * c.alpha_max * c.control_period).clamp(-c.w_max, c.w_max);
        let front = front_min(f, 30f32.to_radians());
        let mut cmd = Command { stamp_ns: f.stamp_ns, v, w, policy_version: version, safe_stop: false, reason: String::new() };
        if front < c.emergency_distance && v > 0.0 {
            // Turning in place stays allowed: it is how the robot gets out.
            v = 0.0;
            cmd.v = v;
            cmd.safe_stop = true;
            cmd.reason = format!("obstacle {front:.2} m ahead (emergency distance {})", c.emergency_distance);
            self.stops += 1;
        }
        self.prev_action = a;
        cmd
    }
}

/// Closest return within `half` of straight ahead (REP 117 readings cleaned).
fn front_min(f: &SensorFrame, half: f32) -> f32 {
    let mut m = f32::INFINITY;
    for (i, r) in f.ranges.0.iter().enumerate() {
        let a = f.angle_min + f.angle_increment * i as f32;
        let a = (a + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU) - std::f32::consts::PI;
        if a.abs() <= half {
            let r = if r.is_nan() { continue } else if *r == f32::NEG_INFINITY { 0.0 } else { *r };
            m = m.min(r);
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use navrl_policy::{Arch, Ddpg};
    use navrl_proto::F32s;

    fn frame(range: f32) -> SensorFrame {
        SensorFrame {
            stamp_ns: 1,
            pose: [1.0, 1.0, 0.0],
            velocity: [0.3, 0.0],
            goal: [5.0, 1.0],
            angle_min: -std::f32::consts::PI,
            angle_increment: std::f32::consts::TAU / 180.0,
            range_min: 0.0,
            range_max: 6.0,
            ranges: F32s(vec![range; 180]),
            reset: false,
        }
    }

    fn policy() -> Policy {
        let arch = Arch { hidden: 16, latent: 8, ..Arch::default() };
        Policy::from_bundle(&Ddpg::<f32>::new(arch.clone(), Default::default(), 1).export_policy(3), Some(&arch)).unwrap()
    }

    #[test]
    fn watchdog_stops_for_every_reason() {
        let mut c = Controller::new(RobotConfig::default());
        let cmd = c.decide(&frame(3.0), 0);
        assert!(cmd.safe_stop && cmd.reason.contains("no weights"));
        c.set_policy(policy());
        let ok = c.decide(&frame(3.0), 10);
        assert!(!ok.safe_stop && ok.policy_version == 3, "{ok:?}");
        assert!(ok.v >= 0.0 && ok.v <= 0.8);
        assert!(c.decide(&frame(3.0), 1000).reason.contains("old"));
        let mut nan = frame(3.0);
        nan.pose[0] = f32::NAN;
        assert!(c.decide(&nan, 0).reason.contains("malformed"));
        let close = c.decide(&frame(0.1), 0);
        assert!(close.safe_stop && close.v == 0.0 && close.reason.contains("ahead"));
    }
}
