//! `navrl sim robot`: the simulator as a robot on the network, in real time, scored
//! as `navrl eval` scores it. By default it is also the robot's Zenoh router on
//! tcp/127.0.0.1:7447, where a real robot's `rmw_zenohd` listens.

use super::common::{close_session, open_session, runtime, shutdown_signal};
use super::config::NavrlConfig;
use anyhow::Context;
use clap::Args;
use navrl_proto::{Keys, NetConfig};
use navrl_sim::{EnvConfig, Summary};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

#[derive(Args)]
pub struct SimRobotArgs {
    /// World files, or ROS map_server YAMLs alone, to drive (repeatable); every leg, `--rounds` times.
    #[arg(long)]
    pub world: Vec<PathBuf>,
    /// The field test of section 4.4: the 52 m route at 20 Hz.
    #[arg(long)]
    pub field: bool,
    /// Rounds (20 for --field unless given).
    #[arg(long)]
    pub rounds: Option<usize>,
    /// ROS 2 topics (rmw_zenoh's wire) instead of navrl's sensor and command keys.
    #[arg(long)]
    pub ros: bool,
    /// Commands as geometry_msgs/TwistStamped.
    #[arg(long)]
    pub twist_stamped: bool,
    #[arg(long)]
    pub namespace: Option<String>,
    /// Configuration file (`[ros]` topics, `[run] name`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Endpoints to listen on (default tcp/127.0.0.1:7447, as a router).
    #[arg(long)]
    pub listen: Vec<String>,
    #[arg(long)]
    pub connect: Vec<String>,
    /// peer, client or router (default router).
    #[arg(long)]
    pub mode: Option<String>,
    /// Run name of navrl's keys (robot stats, native sensors and commands).
    #[arg(long)]
    pub run: Option<String>,
    /// Robot id of navrl's sensor and command keys.
    #[arg(long, default_value = "sim")]
    pub id: String,
    /// A command older than this stops the base (ms).
    #[arg(long, default_value_t = 500)]
    pub cmd_timeout_ms: u64,
    /// Longest wait for the first command (s).
    #[arg(long, default_value_t = 60.0)]
    pub wait_s: f64,
    /// Write every episode here as CSV.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// navrl's keys: send the scan's carrot as the goal, for a policy trained with
    /// `arch.obs.goal = "scan_carrot"` (also when `--config` says so).
    #[arg(long)]
    pub scan_carrot: bool,
}

pub fn run(a: SimRobotArgs) -> anyhow::Result<()> {
    let mut cfg = match &a.config {
        Some(p) => NavrlConfig::load(p)?,
        None => NavrlConfig::default(),
    };
    if let Some(r) = &a.run {
        cfg.run.name = r.clone();
    }
    if let Some(ns) = &a.namespace {
        cfg.ros.namespace = ns.clone();
    }
    if a.twist_stamped {
        cfg.ros.twist_stamped = true;
    }
    cfg.validate().map_err(anyhow::Error::msg)?;
    let mut scenarios = vec![];
    if a.field {
        scenarios.push(Arc::new(navrl_sim::scenario::field::field_scenario()?));
    }
    for w in &a.world {
        scenarios.push(Arc::new(navrl_sim::Scenario::load(w)?));
    }
    if scenarios.is_empty() {
        anyhow::bail!("nothing to drive: give --world FILE or --field");
    }
    let rounds = a.rounds.unwrap_or(if a.field { navrl_sim::scenario::field::ROUNDS } else { 1 });
    let episodes = navrl_simrobot::schedule(&scenarios, rounds, a.field && a.world.is_empty());
    let keys = Keys::new(&cfg.run.name).map_err(anyhow::Error::msg)?;
    let net = NetConfig {
        mode: Some(a.mode.clone().unwrap_or_else(|| "router".into())),
        listen: if a.listen.is_empty() && a.connect.is_empty() { vec!["tcp/127.0.0.1:7447".into()] } else { a.listen.clone() },
        connect: a.connect.clone(),
        ..cfg.net.clone()
    };
    let opts = navrl_simrobot::SimRobotOptions { scenarios, episodes, env: EnvConfig::default(), ros: a.ros.then(|| cfg.ros.clone()), keys, id: a.id.clone(), scan_carrot: a.scan_carrot || cfg.arch.obs.goal == navrl_policy::obs::GoalInput::ScanCarrot, carrot_margin: cfg.arch.obs.carrot_margin, cmd_timeout: Duration::from_millis(a.cmd_timeout_ms), wait_for_robot: Duration::from_secs_f64(a.wait_s) };
    let report = runtime()?.block_on(async move {
        let stop = shutdown_signal();
        let s = open_session(&net).await.context("the sim robot's session")?;
        let r = navrl_simrobot::run(s.clone(), a.ros.then(|| s.clone()), opts, stop).await;
        close_session(s).await;
        r
    })?;
    let sum = Summary::of(&report.episodes);
    let name = if a.ros { "robot path (ROS 2)" } else { "robot path (navrl keys)" };
    println!("{} episodes through `navrl robot` in real time:\n\n{}", report.episodes.len(), Summary::table(&[(name, &sum)]));
    if let Some(r) = &report.robot {
        println!("decision latency as the robot measured it: p50 {:.1} us, p99 {:.1} us, max {:.1} us; scan to command p50 {:.1} us, p99 {:.1} us; stops {:?}; the shield replaced {} of {} actions", r.decide_p50_us, r.decide_p99_us, r.decide_max_us, r.loop_p50_us, r.loop_p99_us, r.stops, r.shield_replaced, r.decisions);
    }
    let deviation = navrl_sim::metrics::Stat::of(report.episodes.iter().map(|e| e.deviation_mean));
    println!("path deviation from the plan: mean {:.3} m, max {:.3} m", deviation.mean, report.episodes.iter().map(|e| e.deviation_max).fold(0.0f32, f32::max));
    if let Some(p) = &a.csv {
        let mut csv = super::report::EPISODE_CSV_HEADER.to_string();
        super::report::episode_rows(name, "robot", &report.episodes, &mut csv);
        std::fs::write(p, csv).with_context(|| format!("writing {}", p.display()))?;
    }
    println!("{}", serde_json::json!({"sim_robot": sum, "episodes": report.episodes.len(), "commands": report.commands, "periods": report.periods, "periods_without_command": report.periods_without_command, "deviation_mean": deviation.mean, "robot": report.robot}));
    Ok(())
}
