//! `navrl robot` on Zenoh: the threads of the inference worker and what feeds them.
//!
//! - inputs arrive on Zenoh's callbacks, are decoded and bounded there
//!   ([`crate::inputs`]), and the control loop's pass runs there too: a scan is
//!   decided on at once, a refused input is counted and answered with a stop;
//! - weights from `navrl/<run>/weights` (with a late-join `get`) go to the installer's
//!   mailbox, or a policy file is installed once and the topic is not subscribed;
//! - three threads: the control thread (the passes that a callback found running,
//!   and weights when no scan comes), the watchdog (its own timer) and the installer
//!   (decoding at a lower priority);
//! - stats every second on `navrl/<run>/stats/robot/<id>`, a liveliness token on
//!   `navrl/<run>/alive/robot/<id>`.
//!
//! Two transports for sensors and commands: navrl's own (`SensorFrame` in, `Command`
//! out on `navrl/<run>/robot/<id>/...`) or ROS 2 through rmw_zenoh's wire
//! (`LaserScan`, `Odometry`, `Path`, `PoseStamped`, `TFMessage` in, `Twist` or
//! `TwistStamped` out), with the robot announced in the ROS graph as a node.

use crate::config::{RobotConfig, RosConfig};
use crate::control::{ControlLoop, Driver, Mode, Shared};
use crate::controller::Stop;
use crate::inputs::{self, Inputs, Odom, Plan, Scan};
use crate::installer::Installer;
use crate::pi::PiMutex;
use crate::stats::RobotCounters;
use crate::watchdog::{self, CmdSink, Gate, Health};
use navrl_policy::{Arch, Policy};
use navrl_proto::{decode, encode, Command, Dims, InputCounts, Keys, RobotStats, SensorFrame, Stats};
use navrl_ros2::msg::{Header, LaserScan, Odometry, Path, PoseStamped, TfMessage, Time, Twist, TwistStamped, Vector3};
use navrl_ros2::{Node, NodeConfig, Qos, RosMessage, RosPublisher};
use std::future::Future;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// Everything `run` needs besides the sessions.
pub struct RobotOptions {
    pub cfg: RobotConfig,
    /// ROS 2 topics; None: navrl's own sensor and command keys.
    pub ros: Option<RosConfig>,
    pub keys: Keys,
    pub id: String,
    /// A policy loaded from a file: the weights topic is then not subscribed.
    pub policy: Option<Policy>,
    /// Architecture accepted from the weights topic (any when None).
    pub arch: Option<Arch>,
    /// Whose signature weights from the topic must carry.
    pub trust: navrl_proto::Trust,
}

/// What the robot did, at exit.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct RobotSummary {
    pub stats: RobotStats,
    pub weights_installed: u64,
}

fn z(e: zenoh::Error) -> anyhow::Error {
    anyhow::anyhow!("zenoh: {e}")
}

fn wall_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}

/// Runs until `shutdown`. `ros` is the session to the ROS graph (rmw_zenoh's router)
/// in ROS mode; `navrl` carries weights and stats (and the sensors in native mode).
pub async fn run(navrl: zenoh::Session, ros: Option<zenoh::Session>, opts: RobotOptions, shutdown: impl Future<Output = ()>) -> anyhow::Result<RobotSummary> {
    opts.cfg.validate().map_err(anyhow::Error::msg)?;
    navrl_proto::messages::check_id("robot id", &opts.id).map_err(anyhow::Error::msg)?;
    let cfg = opts.cfg.clone();
    let mode = if opts.ros.is_some() { Mode::Ros } else { Mode::Native };
    let counters: Arc<PiMutex<RobotCounters>> = Default::default();
    let shared = Arc::new(Shared { inputs: Mutex::new(Inputs::default()), wake: Default::default() });
    let health = Arc::new(Health::new(mode == Mode::Ros));
    let installer = Installer::new(opts.arch.clone(), opts.trust.clone());
    let last_stamp = Arc::new(AtomicU64::new(0));

    // The command sink first: the gate, and the driver that the inputs' callbacks run,
    // publish through it. The handles live until the end.
    let mut keep: Vec<Box<dyn std::any::Any + Send>> = vec![];
    let (sink, base_frame, node): (Box<dyn CmdSink>, String, Option<Node>) = match (&opts.ros, &ros) {
        (Some(rc), Some(rs)) => {
            let node = Node::new(rs.clone(), NodeConfig::from_env(&rc.node_name, &rc.namespace)?).await?;
            let sink: Box<dyn CmdSink> = if rc.twist_stamped {
                Box::new(RosSink::Stamped(node.publisher::<TwistStamped>(&rc.cmd_topic, Qos::DEFAULT).await?, rc.base_frame.clone()))
            } else {
                Box::new(RosSink::Plain(node.publisher::<Twist>(&rc.cmd_topic, Qos::DEFAULT).await?))
            };
            tracing::info!("robot: ROS 2 node {} in namespace {} (domain {})", rc.node_name, rc.namespace, node.config().domain);
            (sink, rc.base_frame.clone(), Some(node))
        }
        (Some(_), None) => anyhow::bail!("ROS mode needs a session to the ROS graph"),
        (None, _) => {
            let p = navrl.declare_publisher(opts.keys.robot_cmd(&opts.id)).congestion_control(CongestionControl::Drop).express(true).await.map_err(z)?;
            (Box::new(NativeSink { publisher: p, stamp: last_stamp.clone() }), String::new(), None)
        }
    };
    let gate = Arc::new(Gate::new(sink, counters.clone(), cfg.clone()));
    let driver = Driver::new(ControlLoop::new(cfg.clone(), mode, base_frame), shared.clone(), health.clone(), gate.clone(), installer.clone());
    match (&opts.ros, node) {
        (Some(rc), Some(node)) => {
            subscribe_ros(&node, rc, &cfg, &driver, &health, &mut keep).await?;
            keep.push(Box::new(node));
        }
        _ => subscribe_native(&navrl, &opts, &cfg, &driver, &health, &last_stamp, &mut keep).await?,
    }

    // Weights: a file, or the topic with a late-join get.
    match opts.policy.clone() {
        Some(p) => {
            tracing::info!("robot: policy version {} from file; the weights topic is not used", p.version);
            installer.install_now(p);
        }
        None => {
            let inst = installer.clone();
            let sub = navrl.declare_subscriber(opts.keys.weights()).callback(move |s| inst.offer(s.payload().clone())).await.map_err(z)?;
            keep.push(Box::new(sub));
            let inst = installer.clone();
            navrl.get(opts.keys.weights()).timeout(Duration::from_secs(3)).callback(move |r| {
                if let Ok(s) = r.result() {
                    inst.offer(s.payload().clone());
                }
            }).await.map_err(z)?;
        }
    }
    let stats_pub = navrl.declare_publisher(opts.keys.stats("robot", &opts.id)).congestion_control(CongestionControl::Drop).await.map_err(z)?;
    let _token = navrl.liveliness().declare_token(opts.keys.alive("robot", &opts.id)).await.map_err(z)?;

    let stop = Arc::new(AtomicBool::new(false));
    let threads = {
        let (h, g, s) = (health.clone(), gate.clone(), stop.clone());
        let wd = std::thread::Builder::new().name("robot-watchdog".into()).spawn(move || watchdog::run(h, g, s))?;
        let inst = installer.clone();
        let ins = std::thread::Builder::new().name("robot-installer".into()).spawn(move || inst.run())?;
        let d = driver.clone();
        let cl = std::thread::Builder::new().name("robot-control".into()).spawn(move || d.run())?;
        [wd, ins, cl]
    };
    let shield = if cfg.shield { format!("shield margin {} m", cfg.shield_margin) } else { "no shield".into() };
    tracing::info!("robot {} up: {:.0} Hz, stale after {} ms, emergency distance {} m, {shield}", opts.id, 1.0 / cfg.control_period, cfg.stale_ms, cfg.emergency_distance);

    let mut tick = tokio::time::interval(Duration::from_secs(1));
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            _ = tick.tick() => {
                let st = robot_stats(&opts.id, &health, &counters, &installer, &shared);
                let _ = stats_pub.put(encode(&Stats::Robot(st))).await;
            }
        }
    }
    driver.shut();
    stop.store(true, Ordering::Relaxed);
    installer.stop.store(true, Ordering::Relaxed);
    for t in threads {
        if t.join().is_err() {
            anyhow::bail!("a robot thread panicked");
        }
    }
    // The last command is a stop: the robot does not coast on the last decision.
    gate.stop(&Stop::Shutdown, health.version.load(Ordering::Relaxed), false);
    let stats = robot_stats(&opts.id, &health, &counters, &installer, &shared);
    let _ = stats_pub.put(encode(&Stats::Robot(stats.clone()))).await;
    drop(keep);
    let installed = installer.installed.load(Ordering::Relaxed);
    Ok(RobotSummary { stats, weights_installed: installed })
}

fn robot_stats(id: &str, health: &Health, counters: &PiMutex<RobotCounters>, installer: &Installer, shared: &Shared) -> RobotStats {
    let c = counters.lock().clone();
    let (lp50, lp99, lmax) = c.loop_us.summary();
    let (dp50, dp99, dmax) = c.decide_us.summary();
    let inputs = shared
        .lock()
        .counts
        .iter()
        .map(|(t, k)| InputCounts { topic: t.to_string(), received: k.received, accepted: k.accepted, refused: k.refused.iter().map(|(r, n)| (r.clone(), *n)).collect() })
        .collect();
    RobotStats {
        robot: id.to_string(),
        policy_version: health.version.load(Ordering::Relaxed),
        decisions: c.decide_us.count(),
        commands: c.commands,
        shield_replaced: c.shield_replaced,
        loop_p50_us: lp50,
        loop_p99_us: lp99,
        loop_max_us: lmax,
        decide_p50_us: dp50,
        decide_p99_us: dp99,
        decide_max_us: dmax,
        watchdog_max_late_ms: health.max_late_us.load(Ordering::Relaxed) as f32 / 1e3,
        stops: c.stops.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
        weights_refused: installer.refused.load(Ordering::Relaxed),
        inputs,
        presence: navrl_proto::Presence::of_process(),
    }
}

/// Counts a message (stored by then, when accepted) and runs the control loop's pass.
fn accept(driver: &Driver, topic: &'static str, res: Result<(), (&'static str, String)>) {
    driver.shared().lock().count(topic, res);
    driver.kick();
}

async fn subscribe_native(
    s: &zenoh::Session,
    opts: &RobotOptions,
    cfg: &RobotConfig,
    driver: &Arc<Driver>,
    health: &Arc<Health>,
    last_stamp: &Arc<AtomicU64>,
    keep: &mut Vec<Box<dyn std::any::Any + Send>>,
) -> anyhow::Result<()> {
    let (d, h, c, st) = (driver.clone(), health.clone(), cfg.clone(), last_stamp.clone());
    let sub = s
        .declare_subscriber(opts.keys.robot_sensors(&opts.id))
        .callback(move |sample| {
            let at = Instant::now();
            let parsed = decode::<SensorFrame>(&sample.payload().to_bytes(), &Dims { obs_dim: 0, act_dim: 0 }).map_err(|e| (e.reason(), format!("sensor frame: {e}"))).and_then(|f| {
                let reset = f.reset;
                inputs::from_frame(&f, &c).map(|x| (x, reset)).map_err(|e| ("invalid", e))
            });
            let res = parsed.map(|((scan, odom, goal), reset)| {
                let mut inp = d.shared().lock();
                st.store(scan.stamp_ns, Ordering::Relaxed);
                inp.clock.observe(scan.stamp_ns, at);
                inp.scan = Some((scan, at));
                inp.scan_seq += 1;
                inp.odom = Some((odom, at));
                inp.native_goal = Some(goal);
                inp.reset |= reset;
                drop(inp);
                h.mark(&h.last_scan, at);
                h.mark(&h.last_odom, at);
            });
            accept(&d, "sensors", res);
        })
        .await
        .map_err(z)?;
    keep.push(Box::new(sub));
    Ok(())
}

/// Declares one ROS subscription whose samples go through `handle`.
async fn ros_sub<M: RosMessage + 'static>(
    node: &Node,
    topic: &str,
    qos: Qos,
    label: &'static str,
    limit: usize,
    driver: &Arc<Driver>,
    keep: &mut Vec<Box<dyn std::any::Any + Send>>,
    handle: impl Fn(M, Instant, &mut Inputs) -> Result<(), String> + Send + Sync + 'static,
) -> anyhow::Result<()> {
    let (t, token) = node.subscription::<M>(topic, qos).await?;
    let d = driver.clone();
    let sub = node
        .session()
        .declare_subscriber(t.key.clone())
        .callback(move |sample| {
            let at = Instant::now();
            let res = match navrl_ros2::decode::<M>(&sample.payload().to_bytes(), limit) {
                Ok(m) => handle(m, at, &mut d.shared().lock()).map_err(|e| ("invalid", e)),
                Err(e) => Err((e.reason(), e.to_string())),
            };
            accept(&d, label, res);
        })
        .await
        .map_err(z)?;
    tracing::info!("robot: subscribed {} ({})", t.name, M::TYPE);
    keep.push(Box::new(sub));
    keep.push(Box::new(token));
    Ok(())
}

async fn subscribe_ros(node: &Node, rc: &RosConfig, cfg: &RobotConfig, driver: &Arc<Driver>, health: &Arc<Health>, keep: &mut Vec<Box<dyn std::any::Any + Send>>) -> anyhow::Result<()> {
    let scan_limit = 64 + cfg.max_beams * 8 + 4096;
    let (c, h) = (cfg.clone(), health.clone());
    ros_sub::<LaserScan>(node, &rc.scan_topic, Qos::SENSOR_DATA, "scan", scan_limit, driver, keep, move |m, at, inp| {
        let s = Scan::from_ros(&m, &c)?;
        inp.scan = Some((s, at));
        inp.scan_seq += 1;
        h.mark(&h.last_scan, at);
        Ok(())
    })
    .await?;
    let h = health.clone();
    ros_sub::<Odometry>(node, &rc.odom_topic, Qos::DEFAULT, "odom", 4096, driver, keep, move |m, at, inp| {
        let o = Odom::from_ros(&m)?;
        inp.clock.observe(o.stamp_ns, at);
        inp.odom = Some((o, at));
        h.mark(&h.last_odom, at);
        Ok(())
    })
    .await?;
    let c = cfg.clone();
    let plan_limit = 64 + cfg.max_plan_poses * 96;
    ros_sub::<Path>(node, &rc.plan_topic, Qos::DEFAULT, "plan", plan_limit, driver, keep, move |m, _at, inp| {
        inp.plan = Some(Plan::from_ros(&m, &c)?);
        inp.pending_goal = None;
        inp.plan_seq += 1;
        Ok(())
    })
    .await?;
    ros_sub::<PoseStamped>(node, &rc.goal_topic, Qos::DEFAULT, "goal", 4096, driver, keep, move |m, _at, inp| {
        inp.pending_goal = Some(Plan::goal_from_ros(&m)?);
        inp.plan = None;
        inp.plan_seq += 1;
        Ok(())
    })
    .await?;
    let tf_limit = 64 + cfg.max_transforms * 1024;
    for (topic, fixed, label) in [(&rc.tf_topic, false, "tf"), (&rc.tf_static_topic, true, "tf_static")] {
        let c = cfg.clone();
        let qos = if fixed { Qos { durability: navrl_ros2::names::Durability::TransientLocal, depth: 1, ..Qos::DEFAULT } } else { Qos { depth: 100, ..Qos::DEFAULT } };
        ros_sub::<TfMessage>(node, topic, qos, label, tf_limit, driver, keep, move |m, _at, inp| {
            for (parent, child, t, stamp) in inputs::transforms_from_ros(&m, &c)? {
                if !inp.tf.insert(&parent, &child, t, stamp, fixed) {
                    return Err(format!("tf: transform {parent} -> {child} refused (self loop or more than {} frames)", crate::tf::MAX_FRAMES));
                }
            }
            Ok(())
        })
        .await?;
    }
    Ok(())
}

/// navrl's command key.
struct NativeSink {
    publisher: zenoh::pubsub::Publisher<'static>,
    /// The newest frame's stamp, echoed in the command.
    stamp: Arc<AtomicU64>,
}

impl CmdSink for NativeSink {
    fn send(&self, v: f32, w: f32, stop: Option<(&Stop, &str)>, version: u64) {
        let cmd = Command { stamp_ns: self.stamp.load(Ordering::Relaxed), v, w, policy_version: version, safe_stop: stop.is_some_and(|(s, _)| s.is_safety()), reason: stop.map(|(_, t)| t.to_string()).unwrap_or_default() };
        if let Err(e) = self.publisher.put(encode(&cmd)).wait() {
            tracing::debug!("robot: command publish failed: {e}");
        }
    }
}

/// ROS 2 `/cmd_vel`.
enum RosSink {
    Plain(RosPublisher<Twist>),
    Stamped(RosPublisher<TwistStamped>, String),
}

impl CmdSink for RosSink {
    fn send(&self, v: f32, w: f32, _stop: Option<(&Stop, &str)>, _version: u64) {
        let twist = Twist { linear: Vector3 { x: v as f64, y: 0.0, z: 0.0 }, angular: Vector3 { x: 0.0, y: 0.0, z: w as f64 } };
        let r = match self {
            RosSink::Plain(p) => p.put(&twist),
            RosSink::Stamped(p, frame) => p.put(&TwistStamped { header: Header { stamp: Time::from_nanos(wall_ns()), frame_id: frame.clone() }, twist }),
        };
        if let Err(e) = r {
            tracing::debug!("robot: cmd_vel publish failed: {e}");
        }
    }
}
