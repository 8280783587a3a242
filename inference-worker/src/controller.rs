//! The on-robot decision, free of networking: observation -> raw state (eq. 1) ->
//! stack (eq. 3) -> normalise (eq. 2) -> encode -> act, then the velocity increments
//! become a velocity command within the robot's limits. A decision the robot cannot
//! trust is a [`Stop`] with its reason instead.

use crate::config::RobotConfig;
use crate::inputs::Scan;
use navrl_policy::obs::{raw_state, FrameStack, ObsInput, ScanView};
use navrl_policy::Policy;
use navrl_sim::shield::Shield;

/// Why the robot is commanded to stand still.
#[derive(Clone, Debug, PartialEq)]
pub enum Stop {
    NoWeights,
    /// No scan (or no odometry) received for this long (ms), measured on arrival;
    /// None: none received yet.
    NoScan(Option<u64>),
    NoOdom(Option<u64>),
    /// The scan's header stamp is this far (ms) behind the robot's clock.
    StaleStamp(u64),
    /// A refused input (topic and reason).
    Malformed(String),
    /// A return this close (m) ahead, in the direction of travel.
    Obstacle(f32),
    /// NaN readings ahead (REP 117: blocked, never free).
    NanAhead(usize),
    NonFiniteOutput,
    /// The decision took this long (us), more than the control period.
    Overrun(u64),
    /// The plan's frame cannot be related to the odometry's.
    Frame(String),
    NoGoal,
    GoalReached,
    /// `navrl robot` is shutting down: its last command.
    Shutdown,
}

impl Stop {
    /// Stable counter label.
    pub fn label(&self) -> &'static str {
        match self {
            Stop::NoWeights => "no_weights",
            Stop::NoScan(_) => "no_scan",
            Stop::NoOdom(_) => "no_odom",
            Stop::StaleStamp(_) => "stale_stamp",
            Stop::Malformed(_) => "malformed_input",
            Stop::Obstacle(_) => "obstacle",
            Stop::NanAhead(_) => "nan_ahead",
            Stop::NonFiniteOutput => "non_finite_output",
            Stop::Overrun(_) => "overrun",
            Stop::Frame(_) => "frame",
            Stop::NoGoal => "no_goal",
            Stop::GoalReached => "goal_reached",
            Stop::Shutdown => "shutdown",
        }
    }

    pub fn describe(&self, cfg: &RobotConfig) -> String {
        match self {
            Stop::NoWeights => "no weights received yet".into(),
            Stop::NoScan(Some(ms)) => format!("no scan for {ms} ms (limit {})", cfg.stale_ms),
            Stop::NoScan(None) => "no scan received yet".into(),
            Stop::NoOdom(Some(ms)) => format!("no odometry for {ms} ms (limit {})", cfg.stale_ms),
            Stop::NoOdom(None) => "no odometry received yet".into(),
            Stop::StaleStamp(ms) => format!("scan stamped {ms} ms behind the robot's clock (limit {})", cfg.stale_ms),
            Stop::Malformed(why) => format!("refused input: {why}"),
            Stop::Obstacle(d) => format!("obstacle {d:.2} m ahead (emergency distance {})", cfg.emergency_distance),
            Stop::NanAhead(n) => format!("{n} NaN readings ahead (REP 117: treated as blocked)"),
            Stop::NonFiniteOutput => "policy output is not finite".into(),
            Stop::Overrun(us) => format!("decision took {us} us, over the {:.0} ms period", cfg.control_period * 1e3),
            Stop::Frame(why) => format!("cannot place the robot in the plan's frame: {why}"),
            Stop::NoGoal => "no plan or goal received".into(),
            Stop::GoalReached => "goal reached".into(),
            Stop::Shutdown => "navrl robot stopping".into(),
        }
    }

    /// Safety stops, as opposed to having arrived.
    pub fn is_safety(&self) -> bool {
        !matches!(self, Stop::GoalReached | Stop::Shutdown)
    }
}

/// What the decision sees, in the goal's frame.
pub struct Observation<'a> {
    /// x, y, heading.
    pub pose: [f32; 3],
    /// v, omega (measured).
    pub velocity: [f32; 2],
    /// The local goal (the carrot).
    pub goal: [f32; 2],
    /// The plan's final target (the carrot where the transport carries no target).
    pub target: [f32; 2],
    pub scan: &'a Scan,
    /// Episode boundary: forget the history.
    pub reset: bool,
}

pub struct Controller {
    pub cfg: RobotConfig,
    policy: Option<Policy>,
    stack: FrameStack,
    s: Vec<f32>,
    z: Vec<f32>,
    prev_action: [f32; 2],
    shield: Shield,
    /// Actions the shield replaced, since start.
    pub shield_replaced: u64,
}

impl Controller {
    pub fn new(cfg: RobotConfig) -> Self {
        let shield = Shield::new(cfg.shield_config());
        Controller { cfg, policy: None, stack: FrameStack::new(1, 1), s: vec![], z: vec![], prev_action: [0.0; 2], shield, shield_replaced: 0 }
    }

    /// Installs a policy (version order is the installer's business); resets the
    /// history. Returns the previous policy, so the caller can drop it elsewhere.
    pub fn set_policy(&mut self, p: Policy) -> Option<Policy> {
        let (sd, zd) = (p.arch.obs.state_dim(), p.arch.zdim());
        if self.s.len() != sd || self.z.len() != zd {
            self.s = vec![0.0; sd];
            self.z = vec![0.0; zd];
            self.stack = FrameStack::new(sd, p.arch.obs.frames);
        }
        self.stack.reset();
        self.prev_action = [0.0; 2];
        self.policy.replace(p)
    }

    pub fn version(&self) -> u64 {
        self.policy.as_ref().map(|p| p.version).unwrap_or(0)
    }

    pub fn has_policy(&self) -> bool {
        self.policy.is_some()
    }

    /// Forgets the history: the next state is stacked with itself.
    pub fn reset(&mut self) {
        self.stack.reset();
        self.prev_action = [0.0; 2];
    }

    /// A velocity command `(v, w)`, or why not. Allocates nothing.
    pub fn decide(&mut self, o: &Observation) -> Result<(f32, f32), Stop> {
        if o.reset {
            self.reset();
        }
        let Some(policy) = self.policy.as_mut() else {
            return Err(Stop::NoWeights);
        };
        let sc = o.scan;
        let scan = ScanView { angle_min: sc.angle_min, angle_increment: sc.angle_increment, range_min: sc.range_min, range_max: sc.range_max, ranges: &sc.ranges };
        let inp = ObsInput { pose: o.pose, velocity: o.velocity, goal: o.goal, target: o.target, scan, prev_action: self.prev_action };
        raw_state(&policy.arch.obs, &inp, &mut self.s);
        self.stack.push(&self.s, &mut self.z);
        let a = policy.decide(&self.z, self.prev_action);
        if !(a[0].is_finite() && a[1].is_finite()) {
            self.prev_action = [0.0; 2];
            return Err(Stop::NonFiniteOutput);
        }
        let c = &self.cfg;
        let mut a = [a[0].clamp(-1.0, 1.0), a[1].clamp(-1.0, 1.0)];
        if c.shield {
            let verdict = self.shield.filter(sc.beams(), o.velocity[0], o.velocity[1], &c.limits(), c.control_period, a);
            self.shield_replaced += verdict.replaced as u64;
            a = verdict.action;
        }
        let v = (o.velocity[0] + a[0] * c.a_max * c.control_period).clamp(c.v_min, c.v_max);
        let w = (o.velocity[1] + a[1] * c.alpha_max * c.control_period).clamp(-c.w_max, c.w_max);
        if v > 0.0 {
            let (front, nan) = front_min(sc, c.emergency_half_angle_deg.to_radians());
            if nan > 0 {
                self.prev_action = [0.0; 2];
                return Err(Stop::NanAhead(nan));
            }
            if front < c.emergency_distance {
                // Turning in place (v = 0) stays allowed at the next decision: it is how
                // the robot gets out.
                self.prev_action = [0.0; 2];
                return Err(Stop::Obstacle(front));
            }
        }
        self.prev_action = a;
        Ok((v, w))
    }
}

/// Closest return within `half` of straight ahead (REP 117: -inf is at range_min,
/// +inf is no return), and the NaN readings there.
fn front_min(s: &Scan, half: f32) -> (f32, usize) {
    let (pi, tau) = (std::f32::consts::PI, std::f32::consts::TAU);
    let mut m = f32::INFINITY;
    let mut nan = 0;
    for (i, r) in s.ranges.iter().enumerate() {
        let a = s.angle_min + s.angle_increment * i as f32;
        let a = pi - (pi - a).rem_euclid(tau);
        if a.abs() <= half {
            if r.is_nan() {
                nan += 1;
            } else if *r < s.range_min {
                m = m.min(s.range_min);
            } else {
                m = m.min(*r);
            }
        }
    }
    (m, nan)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use navrl_policy::{Arch, Ddpg};

    pub(crate) fn scan(range: f32) -> Scan {
        Scan { angle_min: -std::f32::consts::PI, angle_increment: std::f32::consts::TAU / 180.0, range_min: 0.05, range_max: 6.0, ranges: vec![range; 180], ..Default::default() }
    }

    /// A policy that wants to accelerate (output bias towards +1).
    pub(crate) fn policy(version: u64) -> Policy {
        let (arch, mut d) = learner();
        d.actor.body.layers.last_mut().unwrap().b.as_mut().unwrap().value.iter_mut().for_each(|b| *b = 5.0);
        Policy::from_bundle(&d.export_policy(version), Some(&arch)).unwrap()
    }

    /// Finite weights whose output is not: +-3e38 overflows the first layer to +-inf,
    /// and the second layer's mixed signs turn inf - inf into NaN.
    pub(crate) fn overflowing_policy(version: u64) -> Policy {
        let (arch, mut d) = learner();
        d.actor.body.layers[0].w.value.iter_mut().enumerate().for_each(|(k, w)| *w = if k % 3 == 0 { -3e38 } else { 3e38 });
        d.actor.body.layers[1].w.value.iter_mut().enumerate().for_each(|(k, w)| *w = if k % 2 == 0 { -1.0 } else { 1.0 });
        Policy::from_bundle(&d.export_policy(version), Some(&arch)).unwrap()
    }

    fn learner() -> (Arch, Ddpg<f32>) {
        let arch = Arch { hidden: 16, latent: 8, ..Arch::default() };
        let d = Ddpg::<f32>::new(arch.clone(), navrl_policy::DdpgConfig { deploy_target: false, ..Default::default() }, 1);
        (arch, d)
    }

    fn obs(s: &Scan) -> Observation<'_> {
        Observation { pose: [1.0, 1.0, 0.0], velocity: [0.3, 0.0], goal: [5.0, 1.0], target: [5.0, 1.0], scan: s, reset: false }
    }

    #[test]
    fn stops_for_every_reason_it_decides() {
        let mut c = Controller::new(RobotConfig::default());
        assert_eq!(c.decide(&obs(&scan(3.0))), Err(Stop::NoWeights));
        c.set_policy(policy(3));
        let (v, _) = c.decide(&obs(&scan(3.0))).unwrap();
        assert!(v > 0.3 && v <= 0.8, "{v}");
        assert!(matches!(c.decide(&obs(&scan(0.1))), Err(Stop::Obstacle(d)) if (d - 0.1).abs() < 1e-6));
        let mut nan = scan(3.0);
        nan.ranges[90] = f32::NAN;
        assert_eq!(c.decide(&obs(&nan)), Err(Stop::NanAhead(1)));
        // NaN behind the robot does not stop it.
        let mut behind = scan(3.0);
        behind.ranges[0] = f32::NAN;
        assert!(c.decide(&obs(&behind)).is_ok());
        c.set_policy(overflowing_policy(4));
        assert_eq!(c.decide(&obs(&scan(3.0))), Err(Stop::NonFiniteOutput));
    }

    #[test]
    fn the_shield_slows_a_policy_that_speeds_at_a_near_ring_and_can_be_turned_off() {
        // A ring at 0.3 m: outside the emergency distance, inside what 0.375 m/s
        // needs to brake with 5 cm to spare.
        let ring = scan(0.3);
        let mut off = Controller::new(RobotConfig { shield: false, ..Default::default() });
        off.set_policy(policy(1));
        let (fast, _) = off.decide(&obs(&ring)).unwrap();
        assert_eq!(off.shield_replaced, 0);
        let mut on = Controller::new(RobotConfig::default());
        on.set_policy(policy(1));
        let (v, _) = on.decide(&obs(&ring)).unwrap();
        assert!(v < fast, "shielded {v}, unshielded {fast}");
        assert_eq!(on.shield_replaced, 1);
        // With room to brake it lets the policy's action through.
        let (v, _) = on.decide(&obs(&scan(3.0))).unwrap();
        assert!(v > 0.3 && on.shield_replaced == 1, "{v}");
    }

    #[test]
    fn stacks_as_deep_as_the_weights_it_runs() {
        let mut c = Controller::new(RobotConfig::default());
        c.set_policy(policy(1));
        let s = scan(3.0);
        assert!(c.decide(&obs(&s)).is_ok());
        // Same state size, twice the stack: the history must be rebuilt, not reused.
        let arch = Arch { hidden: 16, latent: 8, obs: navrl_policy::obs::ObsConfig { frames: 4, ..Default::default() }, ..Arch::default() };
        let bundle = Ddpg::<f32>::new(arch.clone(), navrl_policy::DdpgConfig { deploy_target: false, ..Default::default() }, 2).export_policy(2);
        c.set_policy(Policy::from_bundle(&bundle, Some(&arch)).unwrap());
        let (v, w) = c.decide(&obs(&s)).unwrap();
        // By hand: the episode's first state, stacked with itself four times.
        let o = obs(&s);
        let view = ScanView { angle_min: s.angle_min, angle_increment: s.angle_increment, range_min: s.range_min, range_max: s.range_max, ranges: &s.ranges };
        let mut st = vec![0.0; arch.obs.state_dim()];
        raw_state(&arch.obs, &ObsInput { pose: o.pose, velocity: o.velocity, goal: o.goal, target: o.target, scan: view, prev_action: [0.0; 2] }, &mut st);
        let z: Vec<f32> = st.iter().copied().cycle().take(arch.zdim()).collect();
        let a = Policy::from_bundle(&bundle, Some(&arch)).unwrap().decide(&z, [0.0; 2]);
        let k = &c.cfg;
        assert_eq!(v, (o.velocity[0] + a[0].clamp(-1.0, 1.0) * k.a_max * k.control_period).clamp(k.v_min, k.v_max));
        assert_eq!(w, (o.velocity[1] + a[1].clamp(-1.0, 1.0) * k.alpha_max * k.control_period).clamp(-k.w_max, k.w_max));
    }

    #[test]
    fn front_cone_wraps_any_start_angle() {
        let mut s = scan(3.0);
        s.angle_min += 4.0 * std::f32::consts::PI;
        s.ranges[90] = 0.2;
        assert!((front_min(&s, 0.5).0 - 0.2).abs() < 1e-6);
    }
}
