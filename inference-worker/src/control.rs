//! The control loop: one decision per scan, as soon as it arrives.
//!
//! On each new scan it takes the newest odometry, plan and transforms, places the
//! robot in the plan's frame, takes the carrot, decides, and publishes through the
//! gate; a refused input is answered with a stop at once. A decision that overruns the
//! period is not published (the watchdog has stopped the robot by then). New weights
//! are picked up from the installer between decisions.
//!
//! The pass runs on the Zenoh callback that delivered the input, as a ROS 2 node's
//! scan callback would: handing each scan to another thread costs a wake-up, which on
//! a virtual machine is most of a decision's latency. The control thread takes any
//! input that arrives while a pass is running, and picks up weights when no scans come.

use crate::config::RobotConfig;
use crate::controller::{Controller, Observation, Stop};
use crate::follow::Follower;
use crate::inputs::{Inputs, Plan, Scan};
use crate::installer::Installer;
use crate::tf::Tf2;
use crate::watchdog::{Gate, Health};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, TryLockError};
use std::time::Instant;

/// Where the goal comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// navrl sensor frames: pose, velocity and the carrot in one message.
    Native,
    /// ROS 2 topics: scan, odometry, a plan or goal, TF.
    Ros,
}

/// The inputs and the condition variable the control loop sleeps on.
pub struct Shared {
    pub inputs: Mutex<Inputs>,
    pub wake: Condvar,
}

impl Shared {
    pub fn lock(&self) -> std::sync::MutexGuard<'_, Inputs> {
        self.inputs.lock().unwrap_or_else(|p| p.into_inner())
    }
}

pub struct ControlLoop {
    pub cfg: RobotConfig,
    pub mode: Mode,
    /// The robot's body frame (the scan is rotated into it when TF knows the laser).
    pub base_frame: String,
    controller: Controller,
    follower: Option<Follower>,
    target: Option<[f64; 2]>,
    scan: Scan,
    last_plan: u64,
    warned_laser: bool,
    /// Where the last decision placed the robot: a jump is a new episode.
    last_pose: Option<Tf2>,
    /// The installed policy's `arch.obs.carrot_margin`: the carrot it was trained on.
    carrot_margin: f32,
}

/// What one wake-up found to do.
enum Work {
    Idle,
    Fault(String),
    Decide { arrival: Instant, pose: Tf2, velocity: [f32; 2], goal: Option<[f32; 2]>, reset: bool },
    Refuse(Stop),
}

impl ControlLoop {
    pub fn new(cfg: RobotConfig, mode: Mode, base_frame: String) -> ControlLoop {
        ControlLoop { controller: Controller::new(cfg.clone()), cfg, mode, base_frame, follower: None, target: None, scan: Scan::default(), last_plan: 0, warned_laser: false, last_pose: None, carrot_margin: navrl_policy::obs::features::CARROT_MARGIN }
    }

    /// Reads what is new under the lock; the decision itself runs outside it.
    fn take_work(&mut self, inp: &mut Inputs) -> Work {
        if let Some(f) = inp.fault.take() {
            return Work::Fault(f);
        }
        if inp.scan_seq == inp.scan_taken {
            return Work::Idle;
        }
        inp.scan_taken = inp.scan_seq;
        if !self.controller.has_policy() {
            return Work::Refuse(Stop::NoWeights);
        }
        let Some((scan, arrival)) = inp.scan.as_ref() else { return Work::Idle };
        let arrival = *arrival;
        self.scan.clone_from(scan);
        let Some((odom, _)) = inp.odom.clone() else { return Work::Refuse(Stop::NoOdom(None)) };
        if self.mode == Mode::Native {
            let reset = std::mem::take(&mut inp.reset);
            return Work::Decide { arrival, pose: odom.pose, velocity: [odom.v, odom.w], goal: inp.native_goal, reset };
        }
        let stale = self.cfg.stale_ms * 1_000_000;
        let Some(now) = inp.clock.now_ns(Instant::now()) else { return Work::Refuse(Stop::StaleStamp(0)) };
        let behind = now.saturating_sub(self.scan.stamp_ns);
        if behind > stale {
            return Work::Refuse(Stop::StaleStamp(behind / 1_000_000));
        }
        let tf_stale = self.cfg.tf_stale_ms * 1_000_000;
        // The laser's yaw on the body, when TF knows it.
        if !self.scan.frame.is_empty() && self.scan.frame != self.base_frame {
            match inp.tf.lookup(&self.base_frame, &self.scan.frame, now, tf_stale) {
                Ok(t) => self.scan.angle_min += t.yaw as f32,
                Err(e) if !self.warned_laser => {
                    tracing::warn!("robot: scan frame `{}` not placed on `{}` ({e}); taking it as aligned with the body", self.scan.frame, self.base_frame);
                    self.warned_laser = true;
                }
                Err(_) => {}
            }
        }
        let mut reset = false;
        if inp.plan_seq != self.last_plan {
            self.last_plan = inp.plan_seq;
            if let Some((frame, goal)) = inp.pending_goal.take() {
                // A goal pose without a plan: a straight line from where the robot is.
                match self.pose_in(inp, &frame, &odom, now, tf_stale) {
                    Ok(p) => inp.plan = Some(Plan { frame, points: vec![[p.x, p.y], goal], straight: true }),
                    Err(e) => {
                        inp.pending_goal = Some((frame, goal));
                        self.last_plan = 0;
                        return Work::Refuse(Stop::Frame(e));
                    }
                }
            }
            if let Some(plan) = &inp.plan {
                let t = plan.target();
                // A new target is a new episode; a replan towards the same one is not.
                reset = self.target.is_none_or(|o| (o[0] - t[0]).hypot(o[1] - t[1]) > self.cfg.goal_tolerance as f64);
                self.target = Some(t);
                let at = self.pose_in(inp, &plan.frame.clone(), &odom, now, tf_stale).map(|p| [p.x, p.y]).unwrap_or(plan.points[0]);
                self.follower = Some(Follower::new(plan, at));
            }
        }
        let Some(f) = &self.follower else { return Work::Refuse(Stop::NoGoal) };
        let frame = f.frame.clone();
        match self.pose_in(inp, &frame, &odom, now, tf_stale) {
            Ok(pose) => {
                // Half a metre between two scans is no drive: the robot was carried
                // (or a simulator reset it), and the old history means nothing.
                let jumped = self.last_pose.is_some_and(|p| (p.x - pose.x).hypot(p.y - pose.y) > 0.5);
                self.last_pose = Some(pose);
                Work::Decide { arrival, pose, velocity: [odom.v, odom.w], goal: None, reset: reset || jumped }
            }
            Err(e) => Work::Refuse(Stop::Frame(e)),
        }
    }

    /// The robot's pose in `frame`: odometry itself when the frames agree, else
    /// through TF (`frame <- odom frame`).
    fn pose_in(&self, inp: &Inputs, frame: &str, odom: &crate::inputs::Odom, now: u64, stale: u64) -> Result<Tf2, String> {
        if frame.is_empty() || frame == odom.frame || odom.frame.is_empty() {
            return Ok(odom.pose);
        }
        inp.tf.lookup(frame, &odom.frame, now, stale).map(|t| t.compose(&odom.pose))
    }

    /// One decision for the scan just taken.
    fn decide(&mut self, pose: Tf2, velocity: [f32; 2], goal: Option<[f32; 2]>, reset: bool) -> Result<(f32, f32), Stop> {
        let (goal, target) = match goal {
            Some(g) => (g, g),
            None => {
                let f = self.follower.as_mut().expect("Ros decisions have a follower");
                let g = f.carrot(pose, &self.scan, self.cfg.lookahead, self.cfg.radius + self.carrot_margin);
                if f.distance_to_target(pose) <= self.cfg.goal_tolerance {
                    return Err(Stop::GoalReached);
                }
                (g, f.target())
            }
        };
        let o = Observation { pose: [pose.x as f32, pose.y as f32, pose.yaw as f32], velocity, goal, target, scan: &self.scan, reset };
        self.controller.decide(&o)
    }
}

/// The control loop with what a pass needs, shared by the inputs' callbacks (which
/// run a pass at once) and the control thread (which runs the passes they could not).
pub struct Driver {
    lp: Mutex<ControlLoop>,
    shared: Arc<Shared>,
    health: Arc<Health>,
    gate: Arc<Gate>,
    installer: Arc<Installer>,
    stop: AtomicBool,
}

impl Driver {
    pub fn new(lp: ControlLoop, shared: Arc<Shared>, health: Arc<Health>, gate: Arc<Gate>, installer: Arc<Installer>) -> Arc<Driver> {
        Arc::new(Driver { lp: Mutex::new(lp), shared, health, gate, installer, stop: AtomicBool::new(false) })
    }

    /// Ends the passes: when it returns, none is running and none will run, so that
    /// the shutdown's stop is the last command.
    pub fn shut(&self) {
        self.stop.store(true, Ordering::SeqCst);
        self.shared.wake.notify_all();
        drop(self.lp.lock());
    }

    pub fn shared(&self) -> &Shared {
        &self.shared
    }

    /// From an input's callback, after the input is stored: a pass now, unless one is
    /// running, whose thread then takes this input when it is done.
    pub fn kick(&self) {
        let mut lp = match self.lp.try_lock() {
            Ok(lp) => lp,
            Err(TryLockError::Poisoned(p)) => p.into_inner(),
            Err(TryLockError::WouldBlock) => return self.shared.wake.notify_one(),
        };
        // Read under the lock, which `shut` takes after setting it.
        if !self.stop.load(Ordering::SeqCst) {
            self.pass(&mut lp);
        }
    }

    /// The control thread: runs until `shut`.
    pub fn run(&self) {
        let (period, prio) = {
            let lp = self.lp.lock().unwrap_or_else(|p| p.into_inner());
            (lp.cfg.period(), lp.cfg.realtime_priority)
        };
        // One below the watchdog, which must be able to preempt a decision.
        if prio > 0 {
            crate::sched::realtime_or_warn("control", prio.saturating_sub(1).max(1));
        }
        loop {
            {
                let inp = self.shared.lock();
                if !inp.pending() && !self.stop.load(Ordering::SeqCst) {
                    drop(self.shared.wake.wait_timeout(inp, period));
                }
            }
            let mut lp = self.lp.lock().unwrap_or_else(|p| p.into_inner());
            if self.stop.load(Ordering::SeqCst) {
                return;
            }
            self.pass(&mut lp);
        }
    }

    /// New weights if any, then whatever the inputs hold: a decision, a stop, or nothing.
    fn pass(&self, lp: &mut ControlLoop) {
        let (health, gate, installer) = (&self.health, &self.gate, &self.installer);
        if let Some(p) = installer.take() {
            use navrl_policy::obs::GoalInput;
            match (lp.mode, p.arch.obs.goal) {
                (Mode::Native, GoalInput::Target) => tracing::warn!("robot: policy v{} reads the final target (arch.obs.goal = target), which the native transport does not carry: it is given the carrot; use --ros for a plan with a target", p.version),
                (Mode::Native, GoalInput::ScanCarrot) => tracing::warn!("robot: policy v{} was trained on the scan's carrot (arch.obs.goal = scan_carrot); the native transport carries the map's carrot unless its sender sends the scan's (`navrl sim robot --scan-carrot`)", p.version),
                // docs/deployment.md, "The carrot": the cost measured on the field route.
                (Mode::Ros, GoalInput::Carrot) => tracing::warn!("robot: policy v{} was trained on the map's carrot (arch.obs.goal = carrot), which steps back for walls only; this robot has no map and steps it back for every return of its scan, units too. Near units its carrot is one the policy never saw: train with arch.obs.goal = \"scan_carrot\"", p.version),
                _ => {}
            }
            health.version.store(p.version, Ordering::Release);
            lp.carrot_margin = p.arch.obs.carrot_margin;
            if let Some(old) = lp.controller.set_policy(p) {
                installer.retire(old);
            }
            health.has_policy.store(true, Ordering::Release);
        }
        let work = lp.take_work(&mut self.shared.lock());
        let version = lp.controller.version();
        let period = lp.cfg.period();
        match work {
            Work::Idle => {}
            // A stop for a reason already stopped for within the period is not
            // repeated: a flood of bad input is not a flood of commands.
            Work::Fault(f) => gate.stop(&Stop::Malformed(f), version, true),
            Work::Refuse(s) => gate.stop(&s, version, true),
            Work::Decide { arrival, pose, velocity, goal, reset } => {
                health.deciding_since.store(health.now(), Ordering::Release);
                let t = Instant::now();
                let d = lp.decide(pose, velocity, goal, reset);
                let took = t.elapsed();
                health.deciding_since.store(0, Ordering::Release);
                let timer = health.timer_reason(health.now(), &lp.cfg);
                match (d, timer) {
                    _ if took > period => gate.stop(&Stop::Overrun(took.as_micros() as u64), version, true),
                    (Ok(_), Some(s)) => gate.stop(&s, version, true),
                    (Ok((v, w)), None) => gate.go(v, w, version),
                    (Err(s), _) => gate.stop(&s, version, true),
                }
                let mut c = gate.counters.lock();
                c.decide_us.push(took.as_secs_f32() * 1e6);
                c.loop_us.push(arrival.elapsed().as_secs_f32() * 1e6);
                c.shield_replaced = lp.controller.shield_replaced;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::tests::{policy, scan};
    use crate::inputs::{Odom, Plan};
    use crate::watchdog::tests::Record;
    use std::time::Duration;

    fn driver() -> (Arc<Driver>, Arc<Record>) {
        driver_in(Mode::Native)
    }

    /// A driver with a policy waiting in the installer.
    fn driver_in(mode: Mode) -> (Arc<Driver>, Arc<Record>) {
        let cfg = RobotConfig::default();
        let rec = Arc::new(Record(Mutex::new(vec![])));
        let shared = Arc::new(Shared { inputs: Mutex::new(Inputs::default()), wake: Condvar::new() });
        let gate = Arc::new(Gate::new(Box::new(rec.clone()), Default::default(), cfg.clone()));
        let installer = Installer::new(None, navrl_proto::Trust::Anyone);
        installer.install_now(policy(1));
        let lp = ControlLoop::new(cfg, mode, "base_link".into());
        (Driver::new(lp, shared, Arc::new(Health::new(false)), gate, installer), rec)
    }

    /// What a sensor callback stores before it kicks.
    fn scan_arrives(d: &Driver) {
        let at = Instant::now();
        d.health.mark(&d.health.last_scan, at);
        let mut inp = d.shared().lock();
        inp.scan = Some((scan(3.0), at));
        inp.scan_seq += 1;
        inp.odom = Some((Odom::default(), at));
        inp.native_goal = Some([5.0, 0.0]);
    }

    /// (v, the stop's label) of every command sent.
    fn sent(r: &Record) -> Vec<(f32, Option<String>)> {
        r.0.lock().unwrap().iter().map(|(v, _, stop)| (*v, stop.clone())).collect()
    }

    #[test]
    fn a_scan_is_decided_on_the_callback_that_kicks_and_none_after_shut() {
        let (d, rec) = driver();
        scan_arrives(&d);
        d.kick();
        let s = sent(&rec);
        assert!(s.len() == 1 && s[0].1.is_none() && s[0].0 > 0.0, "one command that moves, published before kick returned: {s:?}");
        d.kick();
        assert_eq!(sent(&rec).len(), 1, "a kick with no new scan decides nothing");
        d.shut();
        scan_arrives(&d);
        d.kick();
        assert_eq!(sent(&rec).len(), 1, "no decision after shut: {:?}", sent(&rec));
    }

    #[test]
    fn the_control_thread_decides_a_scan_that_came_while_a_pass_ran() {
        let (d, rec) = driver();
        let t = {
            let d = d.clone();
            std::thread::spawn(move || d.run())
        };
        let held = d.lp.lock().unwrap();
        scan_arrives(&d);
        d.kick();
        assert!(sent(&rec).is_empty(), "the kick found a pass running and left the scan to the thread");
        drop(held);
        let t0 = Instant::now();
        while sent(&rec).is_empty() && t0.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(1));
        }
        let s = sent(&rec);
        assert!(s.len() == 1 && s[0].1.is_none(), "the thread decided the scan once: {s:?}");
        d.shut();
        t.join().unwrap();
    }

    #[test]
    fn installing_a_policy_takes_its_carrot_margin() {
        let (d, _rec) = driver();
        assert_eq!(d.lp.lock().unwrap().carrot_margin, navrl_policy::obs::features::CARROT_MARGIN);
        let mut p = policy(2);
        p.arch.obs.carrot_margin = 0.3;
        d.installer.install_now(p);
        scan_arrives(&d);
        d.kick();
        assert_eq!(d.lp.lock().unwrap().carrot_margin, 0.3, "the margin the robot's carrot is stepped back by");
    }

    #[test]
    fn a_plan_in_a_frame_that_tf_cannot_reach_is_answered_with_a_frame_stop() {
        let (d, rec) = driver_in(Mode::Ros);
        scan_arrives(&d);
        {
            let (mut inp, at, stamp) = (d.shared().lock(), Instant::now(), 1_000_000_000);
            inp.clock.observe(stamp, at);
            if let Some((s, _)) = inp.scan.as_mut() {
                s.stamp_ns = stamp;
            }
            inp.odom = Some((Odom { frame: "odom".into(), stamp_ns: stamp, ..Default::default() }, at));
            inp.plan = Some(Plan { frame: "map".into(), points: vec![[0.0, 0.0], [5.0, 0.0]], straight: false });
            inp.plan_seq += 1;
        }
        d.kick();
        assert_eq!(sent(&rec), vec![(0.0, Some("frame".to_string()))], "no map -> odom transform: a stop, not a command");
    }
}
