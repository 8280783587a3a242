//! The simulator as a robot on the network, in real time at the scenario's period.
//!
//! Every period it applies the newest velocity command (zero when none came for
//! `cmd_timeout`, as a base's command timeout does), steps the simulator, and
//! publishes what a robot publishes:
//! - ROS 2 (rmw_zenoh's wire, a node in the ROS graph): `LaserScan` on the scan topic
//!   in frame `laser`, `Odometry` in `odom` (whose origin is where the episode
//!   starts, as a robot's odometry is where it was switched on), `/tf` with
//!   `map -> odom -> base_link`, `/tf_static` with `base_link -> laser` (every second,
//!   for late joiners), and the leg's A* guide path on the plan topic in `map` (every
//!   second and after every replan). Commands: `Twist` or `TwistStamped`.
//! - navrl's keys: one `SensorFrame` per period (pose, velocity, the carrot, scan) on
//!   `navrl/<run>/robot/<id>/sensors`, commands from `.../cmd`.
//!
//! Episodes end as `navrl eval`'s do, with the same metrics; the first starts with
//! the first command received, so a robot that is still loading loses no time.

use crate::drive::{increments, Episode, Pose2};
use navrl_proto::{decode, encode, Command, Dims, F32s, Keys, RobotStats, SensorFrame, Stats};
use navrl_ros2::msg::{Header, LaserScan, Odometry, Path, Point, Pose, PoseStamped, Quaternion, TfMessage, Time, Transform, TransformStamped, Twist, TwistStamped, Vector3};
use navrl_ros2::{Node, NodeConfig, Qos, RosConfig, RosPublisher};
use navrl_sim::{Env, EnvConfig, EpisodeMetrics, Scenario};
use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;

pub struct SimRobotOptions {
    pub scenarios: Vec<Arc<Scenario>>,
    pub episodes: Vec<Episode>,
    pub env: EnvConfig,
    /// ROS 2 topics; None: navrl's sensor and command keys.
    pub ros: Option<RosConfig>,
    pub keys: Keys,
    /// The robot id of navrl's keys (native mode) and of the stats it reads.
    pub id: String,
    /// Native mode: the frame's goal is the carrot stepped back for every return of the
    /// scan (`Env::scan_carrot`), for policies trained with `arch.obs.goal =
    /// "scan_carrot"`; else the map's carrot. In ROS mode the robot takes its own.
    pub scan_carrot: bool,
    /// Native mode: the line to the frame's carrot keeps this beyond the radius (m), as
    /// the policy's `arch.obs.carrot_margin`.
    pub carrot_margin: f32,
    /// A command older than this is no command (s).
    pub cmd_timeout: Duration,
    /// Longest wait for the first command.
    pub wait_for_robot: Duration,
}

/// What the run measured.
#[derive(Clone, Debug, Default)]
pub struct SimRobotReport {
    pub episodes: Vec<EpisodeMetrics>,
    /// The robot's own stats (decision latency as it measured it), when it publishes them.
    pub robot: Option<RobotStats>,
    pub commands: u64,
    /// Periods stepped with no fresh command (the base stopped by its timeout).
    pub periods_without_command: u64,
    pub periods: u64,
}

fn z(e: zenoh::Error) -> anyhow::Error {
    anyhow::anyhow!("zenoh: {e}")
}

fn wall_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}

fn header(frame: &str, ns: u64) -> Header {
    Header { stamp: Time::from_nanos(ns), frame_id: frame.into() }
}

fn pose_msg(x: f64, y: f64, yaw: f64) -> Pose {
    Pose { position: Point { x, y, z: 0.0 }, orientation: Quaternion::from_yaw(yaw) }
}

fn transform(parent: &str, child: &str, p: Pose2, ns: u64) -> TransformStamped {
    TransformStamped { header: header(parent, ns), child_frame_id: child.into(), transform: Transform { translation: Vector3 { x: p.x, y: p.y, z: 0.0 }, rotation: Quaternion::from_yaw(p.yaw) } }
}

/// The newest command (v, w, when) and how many came.
#[derive(Default)]
struct Commands {
    latest: Option<(f32, f32, Instant)>,
    count: u64,
}

type Latest = Arc<Mutex<Commands>>;

fn received(l: &Latest, v: f32, w: f32) {
    let mut c = l.lock().unwrap_or_else(|p| p.into_inner());
    c.latest = Some((v, w, Instant::now()));
    c.count += 1;
}

struct RosOut {
    _node: Node,
    scan: RosPublisher<LaserScan>,
    odom: RosPublisher<Odometry>,
    tf: RosPublisher<TfMessage>,
    tf_static: RosPublisher<TfMessage>,
    plan: RosPublisher<Path>,
    base: String,
}

enum Out {
    Ros(Box<RosOut>),
    /// The publisher, and the carrot its sensor frames give as the goal.
    Native(zenoh::pubsub::Publisher<'static>, navrl_sim::env::GoalSpec),
}

/// Everything published about one step.
struct Step<'a> {
    env: &'a Env,
    origin: Pose2,
    reset: bool,
    plan_due: bool,
}

impl Out {
    async fn publish(&self, s: Step<'_>) -> anyhow::Result<()> {
        let e = s.env;
        let r = e.robot();
        let ns = wall_ns();
        match self {
            Out::Native(p, goal) => {
                let sen = e.sensors_for(*goal);
                let f = SensorFrame {
                    stamp_ns: ns,
                    pose: sen.pose,
                    velocity: sen.velocity,
                    goal: sen.goal,
                    angle_min: sen.scan.angle_min,
                    angle_increment: sen.scan.angle_increment,
                    range_min: sen.scan.range_min,
                    range_max: sen.scan.range_max,
                    ranges: F32s(sen.scan.ranges.clone()),
                    reset: s.reset,
                };
                p.put(encode(&f)).await.map_err(z)?;
            }
            Out::Ros(o) => {
                let world = Pose2 { x: r.x as f64, y: r.y as f64, yaw: r.theta as f64 };
                let odom = s.origin.relative(world);
                o.tf.put_async(&TfMessage { transforms: vec![transform("map", "odom", s.origin, ns), transform("odom", &o.base, odom, ns)] }).await?;
                if s.plan_due {
                    o.tf_static.put_async(&TfMessage { transforms: vec![transform(&o.base, "laser", Pose2::default(), ns)] }).await?;
                    let poses = e.guide().points.iter().map(|p| PoseStamped { header: header("map", ns), pose: pose_msg(p.x as f64, p.y as f64, 0.0) }).collect();
                    o.plan.put_async(&Path { header: header("map", ns), poses }).await?;
                }
                let mut om = Odometry { header: header("odom", ns), child_frame_id: o.base.clone(), ..Default::default() };
                om.pose.pose = pose_msg(odom.x, odom.y, odom.yaw);
                om.twist.twist = Twist { linear: Vector3 { x: r.v as f64, y: 0.0, z: 0.0 }, angular: Vector3 { x: 0.0, y: 0.0, z: r.w as f64 } };
                o.odom.put_async(&om).await?;
                let sc = e.sensors().scan;
                let scan = LaserScan {
                    header: header("laser", ns),
                    angle_min: sc.angle_min,
                    angle_max: sc.angle_max,
                    angle_increment: sc.angle_increment,
                    time_increment: 0.0,
                    scan_time: e.scenario.control_period,
                    range_min: sc.range_min,
                    range_max: sc.range_max,
                    ranges: sc.ranges.clone(),
                    intensities: vec![],
                };
                o.scan.put_async(&scan).await?;
            }
        }
        Ok(())
    }
}

/// Runs the episodes, then returns what happened (or stops early at `shutdown`).
pub async fn run(navrl: zenoh::Session, ros: Option<zenoh::Session>, opts: SimRobotOptions, shutdown: impl Future<Output = ()>) -> anyhow::Result<SimRobotReport> {
    let latest: Latest = Default::default();
    let mut keep: Vec<Box<dyn std::any::Any + Send>> = vec![];
    let out = match (&opts.ros, ros) {
        (Some(rc), Some(rs)) => {
            let node = Node::new(rs.clone(), NodeConfig::from_env("navrl_sim_robot", &rc.namespace)?).await?;
            let l = latest.clone();
            let key = if rc.twist_stamped {
                let (t, tok) = node.subscription::<TwistStamped>(&rc.cmd_topic, Qos::DEFAULT).await?;
                keep.push(Box::new(tok));
                let sub = rs.declare_subscriber(t.key.clone()).callback(move |s| {
                    if let Ok(m) = navrl_ros2::decode::<TwistStamped>(&s.payload().to_bytes(), 4096) {
                        received(&l, m.twist.linear.x as f32, m.twist.angular.z as f32);
                    }
                });
                keep.push(Box::new(sub.await.map_err(z)?));
                t.name
            } else {
                let (t, tok) = node.subscription::<Twist>(&rc.cmd_topic, Qos::DEFAULT).await?;
                keep.push(Box::new(tok));
                let sub = rs.declare_subscriber(t.key.clone()).callback(move |s| {
                    if let Ok(m) = navrl_ros2::decode::<Twist>(&s.payload().to_bytes(), 4096) {
                        received(&l, m.linear.x as f32, m.angular.z as f32);
                    }
                });
                keep.push(Box::new(sub.await.map_err(z)?));
                t.name
            };
            let ro = RosOut {
                scan: node.publisher(&rc.scan_topic, Qos::SENSOR_DATA).await?,
                odom: node.publisher(&rc.odom_topic, Qos::DEFAULT).await?,
                tf: node.publisher(&rc.tf_topic, Qos { depth: 100, ..Qos::DEFAULT }).await?,
                tf_static: node.publisher(&rc.tf_static_topic, Qos { durability: navrl_ros2::names::Durability::TransientLocal, depth: 1, ..Qos::DEFAULT }).await?,
                plan: node.publisher(&rc.plan_topic, Qos::DEFAULT).await?,
                base: rc.base_frame.clone(),
                _node: node,
            };
            tracing::info!("sim robot: ROS 2 node navrl_sim_robot publishing {} {} {} {}, commands from {key}", ro.scan.topic.name, ro.odom.topic.name, ro.plan.topic.name, ro.tf.topic.name);
            Out::Ros(Box::new(ro))
        }
        (Some(_), None) => anyhow::bail!("ROS mode needs a session to the ROS graph"),
        (None, _) => {
            let l = latest.clone();
            let sub = navrl
                .declare_subscriber(opts.keys.robot_cmd(&opts.id))
                .callback(move |s| {
                    if let Ok(c) = decode::<Command>(&s.payload().to_bytes(), &Dims { obs_dim: 0, act_dim: 0 }) {
                        received(&l, c.v, c.w);
                    }
                })
                .await
                .map_err(z)?;
            keep.push(Box::new(sub));
            Out::Native(navrl.declare_publisher(opts.keys.robot_sensors(&opts.id)).congestion_control(CongestionControl::Drop).express(true).await.map_err(z)?, navrl_sim::env::GoalSpec { scan_carrot: opts.scan_carrot, margin: opts.carrot_margin, lookahead: None })
        }
    };
    // The robot that drives this one publishes its stats under the run (its id is
    // its own business in ROS mode).
    let robot_stats: Arc<Mutex<Option<RobotStats>>> = Default::default();
    let rs = robot_stats.clone();
    let stats_sub = navrl
        .declare_subscriber(opts.keys.stats("robot", "*"))
        .callback(move |s| {
            if let Ok(Stats::Robot(r)) = decode::<Stats>(&s.payload().to_bytes(), &Dims { obs_dim: 0, act_dim: 0 }) {
                *rs.lock().unwrap() = Some(r);
            }
        })
        .await
        .map_err(z)?;
    keep.push(Box::new(stats_sub));

    let mut report = SimRobotReport::default();
    tokio::pin!(shutdown);
    let mut envs: Vec<Env> = opts.scenarios.iter().map(|s| Env::new(s.clone(), EnvConfig { record: false, ..opts.env.clone() })).collect();
    // Publish the first episode's start until the robot answers.
    let first = opts.episodes.first().copied();
    if let Some(ep) = first {
        envs[ep.scenario].reset(ep.leg, ep.seed);
    }
    let t_wait = Instant::now();
    let mut seen_first = false;
    while let Some(ep) = first {
        let env = &envs[ep.scenario];
        let r = env.robot();
        let origin = Pose2 { x: r.x as f64, y: r.y as f64, yaw: r.theta as f64 };
        out.publish(Step { env, origin, reset: true, plan_due: true }).await?;
        tokio::select! {
            _ = &mut shutdown => return Ok(report),
            _ = tokio::time::sleep(Duration::from_millis(50)) => {}
        }
        if latest.lock().unwrap().latest.is_some() {
            seen_first = true;
            break;
        }
        if t_wait.elapsed() > opts.wait_for_robot {
            anyhow::bail!("no velocity command within {:.0} s: is `navrl robot` running on the same network and run?", opts.wait_for_robot.as_secs_f64());
        }
    }
    if seen_first {
        tracing::info!("sim robot: commands arriving; {} episodes", opts.episodes.len());
    }
    'episodes: for (k, ep) in opts.episodes.iter().enumerate() {
        let env = &mut envs[ep.scenario];
        env.reset(ep.leg, ep.seed);
        let dt = env.scenario.control_period;
        let robot_cfg = env.scenario.robot.clone();
        let r = *env.robot();
        let origin = Pose2 { x: r.x as f64, y: r.y as f64, yaw: r.theta as f64 };
        out.publish(Step { env, origin, reset: true, plan_due: true }).await?;
        let mut tick = tokio::time::interval(Duration::from_secs_f32(dt));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        tick.tick().await;
        let mut last_plan = Instant::now();
        let mut guide_len = env.guide().length();
        loop {
            tokio::select! {
                _ = &mut shutdown => break 'episodes,
                _ = tick.tick() => {}
            }
            let cmd = match latest.lock().unwrap().latest {
                Some((v, w, at)) if at.elapsed() <= opts.cmd_timeout => (v, w),
                _ => {
                    report.periods_without_command += 1;
                    (0.0, 0.0)
                }
            };
            report.periods += 1;
            let r = *env.robot();
            let res = env.step(increments(cmd, r.v, r.w, &robot_cfg, dt));
            let replanned = (env.guide().length() - guide_len).abs() > 1e-4;
            guide_len = env.guide().length();
            let plan_due = replanned || last_plan.elapsed() >= Duration::from_secs(1);
            if plan_due {
                last_plan = Instant::now();
            }
            out.publish(Step { env, origin, reset: false, plan_due }).await?;
            if res.outcome.is_some() {
                let m = env.metrics();
                tracing::info!("sim robot: episode {}/{} ({} leg {}): {} in {} steps, path {:.1} m", k + 1, opts.episodes.len(), env.scenario.name, ep.leg + 1, m.outcome.name(), m.steps, m.path_length);
                report.episodes.push(m);
                break;
            }
        }
    }
    report.robot = robot_stats.lock().unwrap().clone();
    report.commands = latest.lock().unwrap().count;
    drop(keep);
    Ok(report)
}
