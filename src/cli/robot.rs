//! `navrl robot`: the on-robot inference worker. Weights from the run's weights topic
//! (or a file), sensors in, velocity commands out, a watchdog on its own timer; over
//! navrl's keys or, with `--ros`, over ROS 2 as rmw_zenoh puts it on the wire.

use super::common::{close_session, open_session, runtime, shutdown_signal};
use super::roles::RoleArgs;
use anyhow::Context;
use clap::Args;
use navrl_proto::{Keys, NetConfig};
use std::path::PathBuf;
use std::time::Duration;

#[derive(Args)]
pub struct RobotArgs {
    #[command(flatten)]
    pub role: RoleArgs,
    /// Drive with this policy file and ignore the weights topic.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Speak ROS 2 (rmw_zenoh): LaserScan, Odometry, Path, PoseStamped and TF in,
    /// Twist out (names in `[ros]`).
    #[arg(long)]
    pub ros: bool,
    /// The robot's rmw_zenohd (repeatable; default tcp/127.0.0.1:7447).
    #[arg(long)]
    pub ros_connect: Vec<String>,
    /// peer, client (default) or router, towards the ROS graph.
    #[arg(long)]
    pub ros_mode: Option<String>,
    /// A Zenoh JSON5 config for the ROS session (e.g. rmw_zenoh's session config).
    #[arg(long)]
    pub ros_zenoh_config: Option<PathBuf>,
    /// The node's namespace (overrides `ros.namespace`).
    #[arg(long)]
    pub namespace: Option<String>,
    /// Publish geometry_msgs/TwistStamped instead of Twist.
    #[arg(long)]
    pub twist_stamped: bool,
    /// Control period in seconds (overrides `robot.control_period`).
    #[arg(long)]
    pub control_period: Option<f32>,
    /// Write the stats (latencies, stops by reason, refusals) here as JSON at exit.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Stop after this many seconds (0: until Ctrl-C or SIGTERM).
    #[arg(long, default_value_t = 0.0)]
    pub seconds: f64,
}

pub fn run(a: RobotArgs) -> anyhow::Result<()> {
    let mut cfg = a.role.config()?;
    if let Some(ns) = &a.namespace {
        cfg.ros.namespace = ns.clone();
    }
    if !a.ros_connect.is_empty() {
        cfg.ros.connect = a.ros_connect.clone();
    }
    if let Some(m) = &a.ros_mode {
        cfg.ros.mode = m.clone();
    }
    if a.ros_zenoh_config.is_some() {
        cfg.ros.zenoh_config = a.ros_zenoh_config.clone();
    }
    if a.twist_stamped {
        cfg.ros.twist_stamped = true;
    }
    if let Some(p) = a.control_period {
        cfg.robot.control_period = p;
    }
    cfg.validate().map_err(anyhow::Error::msg)?;
    let id = a.role.id.clone().unwrap_or_else(|| super::roles::host_id("robot"));
    let keys = Keys::new(&cfg.run.name).map_err(anyhow::Error::msg)?;
    let policy = match &a.weights {
        Some(p) => {
            Some(navrl_policy::Policy::from_bundle(&navrl_policy::weights::read_file(p)?, None).with_context(|| format!("loading policy {}", p.display()))?)
        }
        None => None,
    };
    let ros_net = NetConfig { mode: Some(cfg.ros.mode.clone()), listen: cfg.ros.listen.clone(), connect: cfg.ros.connect.clone(), multicast_scouting: false, zenoh_config: cfg.ros.zenoh_config.clone(), ..Default::default() };
    // A policy file is trusted as the user gave it; weights from the topic must be signed.
    let trust = if policy.is_some() { navrl_proto::Trust::Anyone } else { cfg.net.trust()? };
    // In ROS mode the weights come through the ROS router too, unless navrl's own
    // endpoints are given: one router (the robot's rmw_zenohd) can carry both.
    let own_navrl = !a.ros || !(cfg.net.connect.is_empty() && cfg.net.listen.is_empty() && cfg.net.zenoh_config.is_none());
    let opts = navrl_inference::RobotOptions { cfg: cfg.robot.clone(), ros: a.ros.then(|| cfg.ros.clone()), keys, id: id.clone(), policy, arch: None, trust };
    let summary_path = a.summary.clone();
    let seconds = a.seconds;
    runtime()?.block_on(async move {
        let signal = shutdown_signal();
        let ros = if a.ros { Some(open_session(&ros_net).await.context("the ROS 2 session")?) } else { None };
        let navrl = match (&ros, own_navrl) {
            (Some(r), false) => weights_session(&ros_net, r).await,
            _ => open_session(&cfg.net).await.context("the navrl session")?,
        };
        let stop = async move {
            if seconds > 0.0 {
                tokio::select! {
                    _ = signal => {}
                    _ = tokio::time::sleep(Duration::from_secs_f64(seconds)) => {}
                }
            } else {
                signal.await;
            }
        };
        let sum = navrl_inference::run(navrl.clone(), ros.clone(), opts, stop).await?;
        let mut json = serde_json::to_value(&sum)?;
        json["log_lines_dropped"] = super::progress::log_lines_dropped().into();
        if let Some(p) = &summary_path {
            std::fs::write(p, serde_json::to_string_pretty(&json)?).with_context(|| format!("writing {}", p.display()))?;
        }
        println!("{}", serde_json::json!({"role": "robot", "robot": id, "summary": json}));
        if let Some(r) = ros {
            close_session(r).await;
        }
        close_session(navrl).await;
        Ok(())
    })
}

/// The session for weights and stats when they come through the ROS router: a link of
/// its own to that router. On the ROS session's link a many-megabyte weights message
/// holds Zenoh's send queue at its priority while it is cut into fragments, and the
/// scans behind it wait (measured: 144-149 ms gaps in the command stream). Falls back
/// to sharing the ROS session when a second one cannot be opened.
async fn weights_session(ros_net: &NetConfig, ros: &zenoh::Session) -> zenoh::Session {
    let loopback = |e: &String| e.replace("/0.0.0.0:", "/127.0.0.1:").replace("/[::]:", "/[::1]:");
    let connect = if ros_net.connect.is_empty() { ros_net.listen.iter().map(loopback).collect() } else { ros_net.connect.clone() };
    let net = NetConfig { listen: vec![], connect, ..ros_net.clone() };
    match open_session(&net).await {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!("robot: no second session to the ROS router for weights ({e:#}); they share the ROS session's link, where a large weights message delays the scans behind it");
            ros.clone()
        }
    }
}
