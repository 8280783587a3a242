//! `navrl robot --ros`, the real binary, driven by this test as its robot: the test is
//! the Zenoh router (where rmw_zenohd would be), publishes scan, odometry, a plan and
//! TF at 20 Hz through navrl's ROS 2 node code, and listens to `/cmd_vel`.
//!
//! - every watchdog reason, one case each: the zero command comes within one control
//!   period (50 ms) of the condition, measured on this side of the wire, and the
//!   robot's stats count the stop under its reason;
//! - refused weights keep the current policy; a large weights message installs
//!   without delaying the commands or the watchdog;
//! - 100,000 random or mutated messages on every input topic: no panic, no hang,
//!   the stop stream keeps its period, and every topic's counters add up, while the
//!   robot's stderr is a full pipe that nobody reads (a stalled terminal or journal).
//!
//! Deadlines are read against the machine's own pauses ([`util::stall`]): a bare
//! real-time timer per CPU in this process. A pause of the whole machine (a virtual
//! machine's host taking its cores) in a deadline's window is added to that deadline
//! and printed; the robot may add no more than the deadline to it.

mod util;

use navrl_policy::{Arch, Ddpg, DdpgConfig};
use navrl_proto::{decode, encode, Dims, Keys, Stats, Weights};
use navrl_ros2::msg::*;
use navrl_ros2::{Node, NodeConfig, Qos, RosPublisher};
use rand::{RngExt, SeedableRng};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use util::stall::StallProbe;
use util::{navrl, Proc};
use zenoh::Wait;

const PERIOD: Duration = Duration::from_millis(50);
const STALE_MS: u64 = 150;

/// What the test's robot publishes each period.
#[derive(Clone)]
struct Scene {
    /// Bumped by every change, so the test knows when the change went on the wire.
    version: u64,
    scan: bool,
    odom: bool,
    /// How far behind the odometry the scan's stamp is.
    scan_lag_ms: u64,
    front: f32,
    nan_front: bool,
}

impl Default for Scene {
    fn default() -> Self {
        Scene { version: 0, scan: true, odom: true, scan_lag_ms: 0, front: 6.0, nan_front: false }
    }
}

struct Pubs {
    scan: RosPublisher<LaserScan>,
    odom: RosPublisher<Odometry>,
    plan: RosPublisher<Path>,
    tf: RosPublisher<TfMessage>,
}

fn wall_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as u64
}

fn scan_msg(s: &Scene, stamp: u64) -> LaserScan {
    let n = 180;
    let mut ranges = vec![4.0f32; n];
    // Beams 80..100 look ahead (angle_min -pi, 2 pi / 180 per beam).
    for r in &mut ranges[82..99] {
        *r = if s.nan_front { f32::NAN } else { s.front };
    }
    LaserScan { header: Header { stamp: Time::from_nanos(stamp), frame_id: "base_link".into() }, angle_min: -std::f32::consts::PI, angle_max: std::f32::consts::PI, angle_increment: std::f32::consts::TAU / n as f32, range_min: 0.05, range_max: 6.0, ranges, ..Default::default() }
}

fn odom_msg(stamp: u64) -> Odometry {
    let mut o = Odometry { header: Header { stamp: Time::from_nanos(stamp), frame_id: "odom".into() }, child_frame_id: "base_link".into(), ..Default::default() };
    o.pose.pose.position = Point { x: 1.0, y: 0.0, z: 0.0 };
    o.twist.twist.linear.x = 0.3;
    o
}

fn plan_msg() -> Path {
    let poses = (0..=40).map(|i| PoseStamped { header: Header { frame_id: "map".into(), ..Default::default() }, pose: Pose { position: Point { x: 0.5 * i as f64, y: 0.0, z: 0.0 }, ..Default::default() } }).collect();
    Path { header: Header { frame_id: "map".into(), ..Default::default() }, poses }
}

fn tf_msg(stamp: u64) -> TfMessage {
    TfMessage { transforms: vec![TransformStamped { header: Header { stamp: Time::from_nanos(stamp), frame_id: "map".into() }, child_frame_id: "odom".into(), transform: Transform::default() }] }
}

/// A policy that drives (its output layer pushed towards +1), at any size.
fn policy_bundle(hidden: usize, version: u64) -> navrl_policy::Bundle {
    let arch = Arch { hidden, latent: 16, ..Arch::default() };
    let mut d = Ddpg::<f32>::new(arch, DdpgConfig { deploy_target: false, ..Default::default() }, 5);
    d.actor.body.layers.last_mut().unwrap().b.as_mut().unwrap().value.iter_mut().for_each(|b| *b = 3.0);
    d.export_policy(version)
}

/// The test's learner key: the robot is given its public half.
fn key() -> navrl_proto::auth::SigningKey {
    navrl_proto::auth::SigningKey::from_bytes(&[0x42; 32])
}

/// Weights as the learner publishes them: signed.
fn weights_msg(b: &navrl_policy::Bundle, run: &str) -> Weights {
    let mut w = navrl_learner::core::bundle_to_weights(run, b);
    navrl_proto::auth::sign(&mut w, &key());
    w
}

/// Finite weights whose actions are not: +-3e38 in the first layer, mixed signs after.
fn overflowing(version: u64) -> navrl_policy::Bundle {
    let arch = Arch { hidden: 64, latent: 16, ..Arch::default() };
    let mut d = Ddpg::<f32>::new(arch, DdpgConfig { deploy_target: false, ..Default::default() }, 5);
    d.actor.body.layers[0].w.value.iter_mut().enumerate().for_each(|(k, w)| *w = if k % 3 == 0 { -3e38 } else { 3e38 });
    d.actor.body.layers[1].w.value.iter_mut().enumerate().for_each(|(k, w)| *w = if k % 2 == 0 { -1.0 } else { 1.0 });
    d.export_policy(version)
}

struct Harness {
    router: zenoh::Session,
    /// Holds the test robot's node tokens.
    _node: Arc<Node>,
    scene: Arc<Mutex<Scene>>,
    cmds: Arc<Mutex<Vec<(Instant, f64, f64)>>>,
    /// When each scan (true) or odometry (false) went out, with the scene's version.
    sent: Arc<Mutex<Vec<(Instant, bool, u64)>>>,
    stats: Arc<Mutex<Option<navrl_proto::RobotStats>>>,
    stop: Arc<AtomicBool>,
    feeder: Option<std::thread::JoinHandle<()>>,
    robot: Option<Proc>,
    keys: Keys,
    dir: tempfile::TempDir,
    probe: StallProbe,
    /// The robot's stalled stderr and the pipe's capacity.
    log: Option<(std::io::PipeReader, usize)>,
}

impl Harness {
    /// A router, the test's robot publishing at 20 Hz, and `navrl robot --ros`.
    /// `stalled_log`: the robot's stderr is a one-page pipe read only by `drain_log`.
    fn start(robot_args: &[&str], with_policy_file: bool, stalled_log: bool) -> Harness {
        // At the robot's watchdog priority (robot.realtime_priority's default).
        let probe = StallProbe::start(50);
        let (router, ep) = util::router(None);
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        let node = Arc::new(rt.block_on(Node::new(router.clone(), NodeConfig { domain: 0, namespace: "/".into(), name: "test_robot".into(), enclave: "/".into() })).unwrap());
        let pubs = rt.block_on(async { Pubs { scan: node.publisher("/scan", Qos::SENSOR_DATA).await.unwrap(), odom: node.publisher("/odom", Qos::DEFAULT).await.unwrap(), plan: node.publisher("/plan", Qos::DEFAULT).await.unwrap(), tf: node.publisher("/tf", Qos::DEFAULT).await.unwrap() } });
        let cmds: Arc<Mutex<Vec<(Instant, f64, f64)>>> = Default::default();
        let c2 = cmds.clone();
        let cmd_key = node.topic::<Twist>("/cmd_vel").unwrap().key;
        let sub = router
            .declare_subscriber(cmd_key)
            .callback(move |s| {
                let t = navrl_ros2::decode::<Twist>(&s.payload().to_bytes(), 4096).unwrap();
                c2.lock().unwrap().push((Instant::now(), t.linear.x, t.angular.z));
            })
            .wait()
            .unwrap();
        std::mem::forget(sub);
        let keys = Keys::new("robottest").unwrap();
        let stats: Arc<Mutex<Option<navrl_proto::RobotStats>>> = Default::default();
        let s2 = stats.clone();
        let ssub = router
            .declare_subscriber(keys.stats("robot", "*"))
            .callback(move |s| {
                if let Ok(Stats::Robot(r)) = decode::<Stats>(&s.payload().to_bytes(), &Dims { obs_dim: 0, act_dim: 0 }) {
                    *s2.lock().unwrap() = Some(r);
                }
            })
            .wait()
            .unwrap();
        std::mem::forget(ssub);
        let scene: Arc<Mutex<Scene>> = Default::default();
        let stop = Arc::new(AtomicBool::new(false));
        let sent: Arc<Mutex<Vec<(Instant, bool, u64)>>> = Default::default();
        let feeder = {
            let (scene, stop, sent) = (scene.clone(), stop.clone(), sent.clone());
            std::thread::spawn(move || {
                let mut k = 0u64;
                let mut next = Instant::now();
                while !stop.load(Ordering::Relaxed) {
                    let s = scene.lock().unwrap().clone();
                    let now = wall_ns();
                    // A failed put: the session closed under a failed test; stop quietly.
                    if pubs.tf.put(&tf_msg(now)).is_err() || (k % 20 == 0 && pubs.plan.put(&plan_msg()).is_err()) {
                        break;
                    }
                    if s.odom {
                        if pubs.odom.put(&odom_msg(now)).is_err() {
                            break;
                        }
                        sent.lock().unwrap().push((Instant::now(), false, s.version));
                    }
                    if s.scan {
                        if pubs.scan.put(&scan_msg(&s, now - s.scan_lag_ms * 1_000_000)).is_err() {
                            break;
                        }
                        sent.lock().unwrap().push((Instant::now(), true, s.version));
                    }
                    k += 1;
                    next += PERIOD;
                    std::thread::sleep(next.saturating_duration_since(Instant::now()));
                }
            })
        };
        let dir = tempfile::tempdir().unwrap();
        let mut cmd = navrl();
        cmd.args(["robot", "--ros", "--run", "robottest", "--id", "r1", "--ros-connect", &ep, "--summary"]).arg(dir.path().join("summary.json"));
        cmd.args(robot_args);
        if with_policy_file {
            let p = dir.path().join("policy.safetensors");
            std::fs::write(&p, policy_bundle(64, 1).to_safetensors()).unwrap();
            cmd.arg("--weights").arg(&p);
        } else {
            cmd.arg("--weights-public-key").arg(navrl_proto::auth::hex(key().verifying_key().as_bytes()));
        }
        let (robot, log) = if stalled_log {
            let (r, w, cap) = util::stalled_pipe();
            (Proc::start_with_stderr(cmd, w), Some((r, cap)))
        } else {
            (Proc::start(cmd), None)
        };
        Harness { router, _node: node, scene, cmds, sent, stats, stop, feeder: Some(feeder), robot: Some(robot), keys, dir, probe, log }
    }

    /// Changes the scene; returns its new version.
    fn set(&self, f: impl FnOnce(&mut Scene)) -> u64 {
        let mut s = self.scene.lock().unwrap();
        f(&mut s);
        s.version += 1;
        s.version
    }

    /// The first scan sent with scene `version` or later.
    fn first_scan_with(&self, version: u64) -> Instant {
        let t0 = Instant::now();
        loop {
            if let Some(e) = self.sent.lock().unwrap().iter().find(|e| e.1 && e.2 >= version) {
                return e.0;
            }
            assert!(t0.elapsed() < Duration::from_secs(2), "scene {version} never went out");
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// The last scan (or odometry) sent before `t`.
    fn last_sent_before(&self, scan: bool, t: Instant) -> Instant {
        self.sent.lock().unwrap().iter().rev().find(|e| e.1 == scan && e.0 < t).map(|e| e.0).expect("something was sent")
    }

    /// Waits until the robot drives (non-zero commands) with the given policy version.
    fn wait_driving(&self, timeout: Duration) {
        let t0 = Instant::now();
        loop {
            let since = Instant::now() - PERIOD * 2;
            let moving = self.cmds.lock().unwrap().iter().rev().take_while(|c| c.0 > since).filter(|c| c.1 != 0.0).count();
            if moving >= 2 {
                return;
            }
            assert!(t0.elapsed() < timeout, "the robot never drove; commands: {:?}", self.cmds.lock().unwrap().iter().rev().take(5).collect::<Vec<_>>());
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// The first zero command after `t`, as a delay from `onset`.
    fn stop_after(&self, t: Instant, onset: Instant, timeout: Duration) -> Duration {
        let t0 = Instant::now();
        loop {
            if let Some(c) = self.cmds.lock().unwrap().iter().find(|c| c.0 > t && c.1 == 0.0 && c.2 == 0.0) {
                return c.0.saturating_duration_since(onset);
            }
            assert!(t0.elapsed() < timeout, "no stop command within {timeout:?}");
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Stops counted under `reason` in the robot's stats (published every second).
    fn stops(&self, reason: &str) -> u64 {
        self.stats.lock().unwrap().as_ref().and_then(|s| s.stops.iter().find(|(k, _)| k == reason).map(|(_, v)| *v)).unwrap_or(0)
    }

    fn wait_stat(&self, what: &str, f: impl Fn(&navrl_proto::RobotStats) -> bool) -> navrl_proto::RobotStats {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.stats.lock().unwrap().clone() {
                if f(&s) {
                    return s;
                }
            }
            assert!(t0.elapsed() < Duration::from_secs(10), "stats never showed {what}: {:?}", self.stats.lock().unwrap());
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn publish_weights(&self, w: &Weights) {
        self.router.put(self.keys.weights(), encode(w)).congestion_control(zenoh::qos::CongestionControl::Block).wait().unwrap();
    }

    /// The longest gap between commands from `t` to now (its ends included: a stream
    /// that died counts to now), and the longest less the machine's pause within it.
    fn longest_gap_after(&self, t: Instant) -> (Duration, Duration) {
        let mut during = vec![t];
        during.extend(self.cmds.lock().unwrap().iter().filter(|c| c.0 > t).map(|c| c.0));
        during.push(Instant::now());
        let excess = |w: &[Instant]| (w[1] - w[0]).saturating_sub(self.probe.max_in(w[0], w[1]));
        let gap = during.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(Duration::MAX);
        (gap, during.windows(2).map(excess).max().unwrap_or(Duration::MAX))
    }

    /// The robot's watchdog lateness (ms) may exceed the machine's own longest pause by
    /// less than one period.
    fn check_watchdog_late(&self, summary: &serde_json::Value) {
        let late = summary["stats"]["watchdog_max_late_ms"].as_f64().unwrap();
        let pause = self.probe.max().as_secs_f64() * 1e3;
        eprintln!("watchdog's timer at most {late:.1} ms late; {}", self.probe.describe());
        assert!(late < PERIOD.as_secs_f64() * 1e3 + pause, "the watchdog woke {late} ms late, the machine's own timer at most {pause:.1} ms: {summary}");
    }

    /// How full the robot's stalled stderr is (bytes, capacity); from now on it is
    /// read, to ours.
    fn drain_log(&mut self) -> Option<(usize, usize)> {
        use std::io::Read;
        use std::os::fd::AsRawFd;
        let (mut r, cap) = self.log.take()?;
        let mut held: libc::c_int = 0;
        // SAFETY: FIONREAD writes the count of unread bytes of our pipe into `held`.
        unsafe { libc::ioctl(r.as_raw_fd(), libc::FIONREAD, &mut held) };
        std::thread::spawn(move || {
            let mut buf = vec![0u8; 1 << 16];
            while let Ok(n @ 1..) = r.read(&mut buf) {
                eprint!("{}", String::from_utf8_lossy(&buf[..n]));
            }
        });
        Some((held.max(0) as usize, cap))
    }

    /// Stops the robot (SIGTERM), returns its summary.
    fn finish(&mut self) -> serde_json::Value {
        let mut p = self.robot.take().unwrap();
        p.signal(libc::SIGTERM);
        assert!(p.finish(Duration::from_secs(15)).success(), "navrl robot failed");
        self.stop.store(true, Ordering::Relaxed);
        let _ = self.feeder.take().unwrap().join();
        serde_json::from_str(&std::fs::read_to_string(self.dir.path().join("summary.json")).unwrap()).unwrap()
    }
}

/// When the condition of a case began, from what the test sent.
enum Onset {
    /// The first scan showing the change (stale stamp, NaN, obstacle).
    Scan(u64),
    /// `stale_ms` after the last scan (true) or odometry (false) before the stop.
    Silence(bool),
    /// The scan whose decision produced the stop (a non-finite output).
    Decision,
}

/// One case: from driving, inject a condition, see the stop, check its reason, restore.
fn case(h: &Harness, reason: &str, inject: impl FnOnce(&Harness) -> Onset, restore: impl FnOnce(&Harness)) -> Duration {
    h.wait_driving(Duration::from_secs(10));
    let before = h.stops(reason);
    let t = Instant::now();
    let onset = inject(h);
    let stop = h.stop_after(t, t, Duration::from_secs(3));
    let stop_at = t + stop;
    let onset = match onset {
        Onset::Scan(v) => h.first_scan_with(v),
        Onset::Silence(scan) => h.last_sent_before(scan, stop_at) + Duration::from_millis(STALE_MS),
        Onset::Decision => h.last_sent_before(true, stop_at),
    };
    let reaction = stop_at.saturating_duration_since(onset);
    let pause = h.probe.max_in(onset, stop_at);
    h.wait_stat(reason, |s| s.stops.iter().any(|(k, v)| k == reason && *v > before));
    restore(h);
    eprintln!("{reason}: zero command {:.1} ms after the condition (the machine paused {:.1} ms meanwhile)", reaction.as_secs_f64() * 1e3, pause.as_secs_f64() * 1e3);
    assert!(reaction <= PERIOD + pause, "{reason}: the stop came {reaction:?} after the condition, more than one control period beyond the machine's own pause ({pause:?})");
    reaction
}

#[test]
fn watchdog_stops_within_one_period_for_every_reason() {
    let mut h = Harness::start(&[], false, false);
    // No weights yet: stops, with the reason, at the control rate.
    h.wait_stat("no_weights", |s| s.stops.iter().any(|(k, _)| k == "no_weights"));
    std::thread::sleep(Duration::from_millis(500));
    let n = h.cmds.lock().unwrap().iter().filter(|c| c.0 > Instant::now() - Duration::from_millis(400)).count();
    assert!((5..=12).contains(&n), "a stop every period without weights: {n} in 400 ms");
    assert!(h.cmds.lock().unwrap().iter().all(|c| c.1 == 0.0 && c.2 == 0.0));
    h.publish_weights(&weights_msg(&policy_bundle(64, 1), "robottest"));
    let mut table = vec![];
    let restore = |f: fn(&mut Scene)| move |h: &Harness| {
        h.set(f);
    };
    table.push(("no_scan", case(&h, "no_scan", |h| { h.set(|s| s.scan = false); Onset::Silence(true) }, restore(|s| s.scan = true))));
    table.push(("no_odom", case(&h, "no_odom", |h| { h.set(|s| s.odom = false); Onset::Silence(false) }, restore(|s| s.odom = true))));
    table.push(("stale_stamp", case(&h, "stale_stamp", |h| Onset::Scan(h.set(|s| s.scan_lag_ms = 400)), restore(|s| s.scan_lag_ms = 0))));
    table.push(("nan_ahead", case(&h, "nan_ahead", |h| Onset::Scan(h.set(|s| s.nan_front = true)), restore(|s| s.nan_front = false))));
    table.push(("obstacle", case(&h, "obstacle", |h| Onset::Scan(h.set(|s| s.front = 0.15)), restore(|s| s.front = 6.0))));
    // A weights message with a NaN is refused, and so are unsigned and forged ones
    // (a forger's highest version included); the robot keeps driving on version 1.
    h.wait_driving(Duration::from_secs(5));
    let mut bad = weights_msg(&policy_bundle(64, 2), "robottest");
    bad.tensors[0].data.0[3] = f32::NAN;
    // One at a time: the installer's mailbox keeps only the newest payload.
    h.publish_weights(&bad);
    h.wait_stat("the NaN weights refused", |s| s.weights_refused >= 1);
    let mut unsigned = navrl_learner::core::bundle_to_weights("robottest", &policy_bundle(64, 2));
    h.publish_weights(&unsigned);
    h.wait_stat("the unsigned weights refused", |s| s.weights_refused >= 2);
    unsigned.version = u64::MAX;
    navrl_proto::auth::sign(&mut unsigned, &navrl_proto::auth::SigningKey::from_bytes(&[7; 32]));
    h.publish_weights(&unsigned);
    h.wait_stat("the forged weights refused", |s| s.weights_refused >= 3);
    let t = Instant::now();
    std::thread::sleep(PERIOD * 6);
    let after: Vec<_> = h.cmds.lock().unwrap().iter().filter(|c| c.0 > t).cloned().collect();
    assert!(after.len() >= 3 && after.iter().all(|c| c.1 != 0.0), "refused weights must not stop the robot: {after:?}");
    assert_eq!(h.stats.lock().unwrap().as_ref().unwrap().policy_version, 1);
    // A wall 0.3 m ahead: beyond the emergency distance (0.25 m), nearer than the
    // policy's 0.3 m/s and its push for more need to brake 5 cm clear. The shield
    // steps in, and the live stats say so.
    let before = h.stats.lock().unwrap().as_ref().unwrap().shield_replaced;
    h.set(|s| s.front = 0.3);
    h.wait_stat("the shield stepping in", |s| s.shield_replaced > before);
    h.set(|s| s.front = 6.0);
    h.wait_driving(Duration::from_secs(5));
    // Finite weights with a non-finite output: installed, then every decision stops.
    table.push(("non_finite_output", case(&h, "non_finite_output", |h| {
        h.publish_weights(&weights_msg(&overflowing(3), "robottest"));
        Onset::Decision
    }, |h| h.publish_weights(&weights_msg(&policy_bundle(64, 4), "robottest")))));
    // A large weights message (H = 2048, about 36 MB) installs off the control loop:
    // commands keep their period while it decodes.
    h.wait_driving(Duration::from_secs(10));
    let big = weights_msg(&policy_bundle(2048, 5), "robottest");
    let t = Instant::now();
    h.publish_weights(&big);
    h.wait_stat("version 5", |s| s.policy_version == 5);
    let took = t.elapsed();
    std::thread::sleep(PERIOD * 4);
    let (gap, excess) = h.longest_gap_after(t);
    eprintln!("large weights installed in {:.0} ms; longest gap between commands meanwhile {:.1} ms, {:.1} ms beyond the machine's pauses", took.as_secs_f64() * 1e3, gap.as_secs_f64() * 1e3, excess.as_secs_f64() * 1e3);
    assert!(excess <= PERIOD * 2, "commands stalled {gap:?} while large weights installed ({excess:?} beyond the machine's own pause)");
    h.wait_driving(Duration::from_secs(10));
    let summary = h.finish();
    let s = &summary["stats"];
    eprintln!("watchdog reaction (ms): {:?}; robot summary: {summary}", table.iter().map(|(r, d)| (r, (d.as_secs_f64() * 1e4).round() / 10.0)).collect::<Vec<_>>());
    h.check_watchdog_late(&summary);
    assert_eq!(s["weights_refused"], 3, "{summary}");
    assert!(s["shield_replaced"].as_u64().unwrap() > 0, "{summary}");
    for (topic, c) in s["inputs"].as_array().unwrap().iter().map(|c| (c["topic"].as_str().unwrap().to_string(), c)) {
        let refused: u64 = c["refused"].as_array().unwrap().iter().map(|r| r[1].as_u64().unwrap()).sum();
        assert_eq!(c["received"].as_u64().unwrap(), c["accepted"].as_u64().unwrap() + refused, "{topic}: {c}");
    }
}

/// Random and mutated payloads of every input type.
fn hostile(rng: &mut rand_pcg::Pcg64Mcg, valid: &[u8]) -> Vec<u8> {
    match rng.random_range(0..6) {
        0 => (0..rng.random_range(0..2048)).map(|_| rng.random()).collect(),
        1 => {
            let mut b = valid.to_vec();
            for _ in 0..rng.random_range(1..8) {
                let i = rng.random_range(0..b.len());
                b[i] = rng.random();
            }
            b
        }
        2 => valid[..rng.random_range(0..valid.len())].to_vec(),
        3 => {
            let mut b = valid.to_vec();
            b.extend((0..rng.random_range(1..64)).map(|_| rng.random::<u8>()));
            b
        }
        4 => vec![0x00, 0x01, 0x00, 0x00].into_iter().chain(std::iter::repeat_n(0xff, rng.random_range(4..64))).collect(),
        _ => {
            // A length prefix claiming far more than is there.
            let mut b = valid.to_vec();
            let at = 4 + 4 * rng.random_range(0..(b.len() - 4) / 4);
            b[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
            b
        }
    }
}

#[test]
fn hostile_frames_on_every_input_topic() {
    let mut h = Harness::start(&[], true, true);
    h.wait_driving(Duration::from_secs(15));
    let per_topic = 100_000usize;
    let now = wall_ns();
    // Valid messages to mutate, and values that decode but must be refused.
    let mut nan_odom = odom_msg(now);
    nan_odom.pose.pose.position.x = f64::NAN;
    let mut wild_scan = scan_msg(&Scene::default(), now);
    wild_scan.angle_min = 1e9;
    let topics: Vec<(&str, Vec<u8>, Vec<u8>)> = vec![
        ("scan", navrl_ros2::encode(&scan_msg(&Scene::default(), now)), navrl_ros2::encode(&wild_scan)),
        ("odom", navrl_ros2::encode(&odom_msg(now)), navrl_ros2::encode(&nan_odom)),
        ("plan", navrl_ros2::encode(&plan_msg()), navrl_ros2::encode(&Path { poses: vec![PoseStamped { pose: Pose { position: Point { x: f64::INFINITY, y: 0.0, z: 0.0 }, ..Default::default() }, ..Default::default() }], ..Default::default() })),
        ("goal", navrl_ros2::encode(&PoseStamped::default()), navrl_ros2::encode(&PoseStamped { pose: Pose { position: Point { x: f64::NAN, y: 0.0, z: 0.0 }, ..Default::default() }, ..Default::default() })),
        ("tf", navrl_ros2::encode(&tf_msg(now)), navrl_ros2::encode(&TfMessage { transforms: vec![TransformStamped { header: Header { frame_id: "a".into(), ..Default::default() }, child_frame_id: "a".into(), ..Default::default() }] })),
        ("tf_static", navrl_ros2::encode(&tf_msg(now)), navrl_ros2::encode(&TfMessage { transforms: vec![TransformStamped::default(); 5000] })),
    ];
    let keys: Vec<String> = ["/scan", "/odom", "/plan", "/goal_pose", "/tf", "/tf_static"]
        .iter()
        .zip(["sensor_msgs/msg/LaserScan", "nav_msgs/msg/Odometry", "nav_msgs/msg/Path", "geometry_msgs/msg/PoseStamped", "tf2_msgs/msg/TFMessage", "tf2_msgs/msg/TFMessage"])
        .map(|(t, ty)| navrl_ros2::names::topic_key(0, t, &navrl_ros2::typehash::dds_type_name(ty), &navrl_ros2::typehash::rihs01(ty).unwrap()))
        .collect();
    let before = h.stats.lock().unwrap().clone().unwrap();
    let sent_at = Instant::now();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(11);
    let pubs: Vec<zenoh::pubsub::Publisher<'static>> = keys.iter().map(|k| h.router.declare_publisher(k.clone()).congestion_control(zenoh::qos::CongestionControl::Block).wait().unwrap()).collect();
    for i in 0..per_topic {
        for (p, (_, valid, wild)) in pubs.iter().zip(&topics) {
            let payload = if i % 10 == 0 { wild.clone() } else { hostile(&mut rng, valid) };
            p.put(payload).wait().unwrap();
        }
    }
    let flood = sent_at.elapsed();
    // Commands kept coming at the control rate throughout (stops, mostly).
    let during = h.cmds.lock().unwrap().iter().filter(|c| c.0 > sent_at).count();
    let (gap, excess) = h.longest_gap_after(sent_at);
    eprintln!("{} hostile messages in {:.1} s; {during} commands meanwhile, longest gap {:.1} ms, {:.1} ms beyond the machine's pauses", per_topic * topics.len(), flood.as_secs_f64(), gap.as_secs_f64() * 1e3, excess.as_secs_f64() * 1e3);
    assert!(during as f64 >= flood.as_secs_f64() / PERIOD.as_secs_f64() * 0.7, "the stop stream kept its period");
    assert!(excess <= PERIOD * 3, "commands stalled {gap:?} during the flood ({excess:?} beyond the machine's own pause)");
    // All along, the robot's stderr was full and unread: its log lines waited, its
    // commands did not.
    let (held, cap) = h.drain_log().unwrap();
    eprintln!("the robot's stderr: {held} bytes waiting in a {cap}-byte pipe that nobody read");
    // Within one log line of full: the next line could not be written.
    assert!(held + 512 >= cap, "the robot logged less than the stalled pipe holds ({held} of {cap} bytes): the stall was never felt");
    // Still alive and deciding afterwards.
    h.wait_driving(Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(1200));
    let summary = h.finish();
    let s = &summary["stats"];
    let count = |name: &str, st: &serde_json::Value| -> (u64, u64, u64) {
        let c = st["inputs"].as_array().unwrap().iter().find(|c| c["topic"] == name).cloned().unwrap_or_default();
        let refused: u64 = c["refused"].as_array().map(|a| a.iter().map(|r| r[1].as_u64().unwrap()).sum()).unwrap_or(0);
        (c["received"].as_u64().unwrap_or(0), c["accepted"].as_u64().unwrap_or(0), refused)
    };
    let before = serde_json::to_value(&before).unwrap();
    for (name, _, _) in &topics {
        let (r1, a1, f1) = count(name, s);
        let (r0, _, _) = count(name, &before);
        assert_eq!(r1, a1 + f1, "{name}: received = accepted + refused");
        assert!(r1 - r0 >= per_topic as u64, "{name}: every hostile message was received and counted ({} of {per_topic})", r1 - r0);
        assert!(f1 as usize >= per_topic / 10, "{name}: the hostile values were refused ({f1})");
    }
    h.check_watchdog_late(&summary);
    assert!(s["stops"].as_array().unwrap().iter().any(|r| r[0] == "malformed_input"), "{summary}");
}
