//! The safety watchdog, on a timer thread of its own, and the one gate every
//! command goes through.
//!
//! The watchdog reads nothing but atomics the other threads write (arrival times of
//! scans and odometry, whether a decision is running and since when, whether a policy
//! is installed), so no decision, weights decode or network stall can delay it. It
//! ticks five times per control period; whenever one of its conditions holds it
//! publishes a zero command with the reason, once per control period while it lasts.
//!
//! Conditions it owns: no weights, no scan or no odometry for `stale_ms` (measured on
//! arrival), a decision running longer than the period. The control loop owns those
//! it sees in the data (stale stamps, refused inputs, obstacles, NaN readings ahead,
//! non-finite outputs, frames) and checks the watchdog's before publishing a command
//! that moves the robot.

use crate::config::RobotConfig;
use crate::controller::Stop;
use crate::pi::PiMutex;
use crate::stats::RobotCounters;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Where commands go (ROS `/cmd_vel`, or navrl's command key).
pub trait CmdSink: Send + Sync {
    /// `stop` is None for a command that moves the robot.
    fn send(&self, v: f32, w: f32, stop: Option<(&Stop, &str)>, version: u64);
}

/// State the watchdog reads: nanoseconds since `t0`, 0 for never.
pub struct Health {
    pub t0: Instant,
    pub last_scan: AtomicU64,
    pub last_odom: AtomicU64,
    /// Start of the decision in progress (0: none running).
    pub deciding_since: AtomicU64,
    pub has_policy: AtomicBool,
    pub version: AtomicU64,
    /// Odometry arrives on its own topic (ROS); the native frame carries it.
    pub odom_required: bool,
    /// How late the watchdog's timer ever woke (us): an atomic, so that recording it
    /// takes no lock another thread might hold.
    pub max_late_us: AtomicU64,
}

impl Health {
    pub fn new(odom_required: bool) -> Health {
        Health { t0: Instant::now(), last_scan: AtomicU64::new(0), last_odom: AtomicU64::new(0), deciding_since: AtomicU64::new(0), has_policy: AtomicBool::new(false), version: AtomicU64::new(0), odom_required, max_late_us: AtomicU64::new(0) }
    }

    /// Nanoseconds since start, never 0.
    pub fn now(&self) -> u64 {
        (self.t0.elapsed().as_nanos() as u64).max(1)
    }

    pub fn mark(&self, which: &AtomicU64, at: Instant) {
        which.store((at.saturating_duration_since(self.t0).as_nanos() as u64).max(1), Ordering::Release);
    }

    /// The watchdog's own reasons, at `now`.
    pub fn timer_reason(&self, now: u64, cfg: &RobotConfig) -> Option<Stop> {
        if !self.has_policy.load(Ordering::Acquire) {
            return Some(Stop::NoWeights);
        }
        let stale = cfg.stale_ms * 1_000_000;
        let age = |a: &AtomicU64| match a.load(Ordering::Acquire) {
            0 => None,
            t => Some(now.saturating_sub(t)),
        };
        match age(&self.last_scan) {
            None => return Some(Stop::NoScan(None)),
            Some(a) if a > stale => return Some(Stop::NoScan(Some(a / 1_000_000))),
            _ => {}
        }
        if self.odom_required {
            match age(&self.last_odom) {
                None => return Some(Stop::NoOdom(None)),
                Some(a) if a > stale => return Some(Stop::NoOdom(Some(a / 1_000_000))),
                _ => {}
            }
        }
        let started = self.deciding_since.load(Ordering::Acquire);
        let period = (cfg.control_period as f64 * 1e9) as u64;
        if started != 0 && now.saturating_sub(started) > period {
            return Some(Stop::Overrun(now.saturating_sub(started) / 1000));
        }
        None
    }
}

struct GateState {
    /// The reason of the stop being published, and when it last went out.
    stopped: Option<(&'static str, Instant)>,
    /// Stop episodes logged per reason: the first ones, then every power of two, so a
    /// flood of bad input cannot flood the log.
    logged: std::collections::BTreeMap<&'static str, u64>,
}

/// The one way out for commands: serialises the control loop and the watchdog, counts
/// commands and stop episodes, and keeps stop commands at the control rate.
pub struct Gate {
    sink: Box<dyn CmdSink>,
    state: PiMutex<GateState>,
    pub counters: Arc<PiMutex<RobotCounters>>,
    pub cfg: RobotConfig,
}

impl Gate {
    pub fn new(sink: Box<dyn CmdSink>, counters: Arc<PiMutex<RobotCounters>>, cfg: RobotConfig) -> Gate {
        Gate { sink, state: PiMutex::new(GateState { stopped: None, logged: Default::default() }), counters, cfg }
    }

    /// A command that moves the robot.
    pub fn go(&self, v: f32, w: f32, version: u64) {
        let mut st = self.state.lock();
        st.stopped = None;
        self.sink.send(v, w, None, version);
        self.counters.lock().commands += 1;
    }

    /// A zero command with its reason. `repeat_only`: skip it if the same reason
    /// went out less than a period ago (the watchdog's steady stop stream).
    pub fn stop(&self, reason: &Stop, version: u64, repeat_only: bool) {
        let mut st = self.state.lock();
        let label = reason.label();
        let now = Instant::now();
        if repeat_only && st.stopped.is_some_and(|(l, t)| l == label && now.duration_since(t) < self.cfg.period()) {
            return;
        }
        let fresh = st.stopped.is_none_or(|(l, _)| l != label);
        let text = reason.describe(&self.cfg);
        let log = fresh.then(|| *st.logged.entry(label).and_modify(|n| *n += 1).or_insert(1)).filter(|n| n.is_power_of_two());
        st.stopped = Some((label, now));
        self.sink.send(0.0, 0.0, Some((reason, &text)), version);
        {
            let mut c = self.counters.lock();
            c.commands += 1;
            if fresh {
                *c.stops.entry(label).or_insert(0) += 1;
            }
        }
        // Logged after the command is out and the gate is free: a log line may wait
        // on its writer, a stop may not.
        drop(st);
        if let Some(n) = log {
            if reason.is_safety() {
                tracing::warn!("robot: stop: {text} ({n} {label} stops so far)");
            } else {
                tracing::info!("robot: {text}");
            }
        }
    }
}

/// The watchdog's timer: sleeps to the next tick, five per control period, and says
/// how late it woke. `navrl bench robot` and tests/util/stall.rs run bare ones beside
/// the watchdog.
pub struct Ticker {
    tick: Duration,
    next: Instant,
}

impl Ticker {
    pub fn new(cfg: &RobotConfig) -> Ticker {
        let tick = (cfg.period() / 5).max(Duration::from_millis(1));
        Ticker { tick, next: Instant::now() + tick }
    }

    /// Sleeps until the next tick; returns how late it woke.
    pub fn wait(&mut self) -> Duration {
        std::thread::sleep(self.next.saturating_duration_since(Instant::now()));
        let woke = Instant::now();
        let late = woke.saturating_duration_since(self.next);
        // A tick missed entirely (the machine stalled) is not made up in a burst.
        self.next = if late > self.tick { woke + self.tick } else { self.next + self.tick };
        late
    }
}

/// Runs the watchdog until `stop` is set.
pub fn run(health: Arc<Health>, gate: Arc<Gate>, stop: Arc<AtomicBool>) {
    let cfg = gate.cfg.clone();
    crate::sched::realtime_or_warn("watchdog", cfg.realtime_priority);
    let mut ticker = Ticker::new(&cfg);
    // The first wake-up pays for the thread's start; it is not the timer's lateness.
    let mut first = true;
    while !stop.load(Ordering::Relaxed) {
        let late = ticker.wait();
        if !std::mem::take(&mut first) {
            health.max_late_us.fetch_max(late.as_micros() as u64, Ordering::Relaxed);
        }
        if let Some(reason) = health.timer_reason(health.now(), &cfg) {
            gate.stop(&reason, health.version.load(Ordering::Relaxed), true);
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::sync::Mutex;

    /// Every command sent: (v, w, the stop's label).
    pub(crate) struct Record(pub(crate) Mutex<Vec<(f32, f32, Option<String>)>>);
    impl CmdSink for Arc<Record> {
        fn send(&self, v: f32, w: f32, stop: Option<(&Stop, &str)>, _version: u64) {
            self.0.lock().unwrap().push((v, w, stop.map(|(s, _)| s.label().to_string())));
        }
    }

    #[test]
    fn watchdog_stops_without_weights_and_without_scans() {
        let cfg = RobotConfig { control_period: 0.02, stale_ms: 40, ..Default::default() };
        let rec = Arc::new(Record(Mutex::new(vec![])));
        let health = Arc::new(Health::new(false));
        let gate = Arc::new(Gate::new(Box::new(rec.clone()), Default::default(), cfg.clone()));
        let stop = Arc::new(AtomicBool::new(false));
        let t = {
            let (h, g, s) = (health.clone(), gate.clone(), stop.clone());
            std::thread::spawn(move || run(h, g, s))
        };
        std::thread::sleep(Duration::from_millis(100));
        assert!(rec.0.lock().unwrap().iter().all(|c| c.2.as_deref() == Some("no_weights") && c.0 == 0.0));
        let n = rec.0.lock().unwrap().len();
        // One stop per period, not one per tick (25 ticks in 100 ms).
        assert!((1..=8).contains(&n), "got {n} stop commands in 5 periods");
        health.has_policy.store(true, Ordering::Release);
        health.mark(&health.last_scan, Instant::now());
        std::thread::sleep(Duration::from_millis(120));
        stop.store(true, Ordering::Relaxed);
        t.join().unwrap();
        let cmds = rec.0.lock().unwrap();
        assert!(cmds.iter().any(|c| c.2.as_deref() == Some("no_scan")), "{cmds:?}");
        let c = gate.counters.lock();
        assert_eq!(c.stops.get("no_weights"), Some(&1), "one stop episode per reason run");
    }

    #[test]
    fn a_decision_running_longer_than_a_period_is_an_overrun() {
        let cfg = RobotConfig::default();
        let h = Health::new(false);
        h.has_policy.store(true, Ordering::Release);
        let now = 1_000_000_000;
        h.last_scan.store(now - 1_000_000, Ordering::Release);
        h.deciding_since.store(now - 40_000_000, Ordering::Release);
        assert_eq!(h.timer_reason(now, &cfg), None, "40 ms into a 50 ms period");
        h.deciding_since.store(now - 60_000_000, Ordering::Release);
        assert_eq!(h.timer_reason(now, &cfg), Some(Stop::Overrun(60_000)));
    }
}
