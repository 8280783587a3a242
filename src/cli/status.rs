//! `navrl status`: joins a running cluster read-only and shows every role that is
//! alive (liveliness), with what its stats say: a live terminal view redrawn every
//! `--interval`, or one JSON snapshot (`--json`). It subscribes to
//! `navrl/<run>/stats/<role>/*` and `navrl/<run>/alive/**` and writes nothing, so under
//! the secure configuration the `monitor` user of deploy/zenoh/acl.json5 is enough.

use super::common::{close_session, open_session, runtime, shutdown_signal};
use clap::Args;
use navrl_proto::{decode, Dims, Keys, NetConfig, Stats};
use serde_json::{json, Value};
use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Args)]
pub struct StatusArgs {
    /// Endpoints to connect to (default tcp/127.0.0.1:7447).
    #[arg(long)]
    connect: Vec<String>,
    /// Run name (the second segment of every key expression).
    #[arg(long, default_value = "default")]
    run: String,
    /// A Zenoh JSON5 config used as the base (TLS, user/password).
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// peer, client or router (default client).
    #[arg(long)]
    mode: Option<String>,
    /// Print one JSON snapshot after listening `--seconds`, and exit.
    #[arg(long)]
    json: bool,
    #[arg(long, default_value_t = 3.0)]
    seconds: f64,
    /// Seconds between redraws of the live view.
    #[arg(long, default_value_t = 1.0)]
    interval: f64,
}

/// Rates come from the counters seen over this window.
const RATE_WINDOW: Duration = Duration::from_secs(10);

#[derive(Default)]
struct Entry {
    /// Liveliness: Some(since) while its token is there.
    alive: Option<Instant>,
    /// Seen alive once and gone since.
    left: bool,
    stats: Option<Stats>,
    /// (when, counters) of recent stats, for rates.
    history: VecDeque<(Instant, [u64; 2])>,
}

impl Entry {
    fn counters(s: &Stats) -> [u64; 2] {
        match s {
            Stats::Replay(r) => [r.inserted, r.sampled],
            Stats::Worker(w) => [w.env_steps, w.episodes],
            Stats::Learner(l) => [l.updates, l.version],
            Stats::Robot(r) => [r.decisions, r.commands],
        }
    }

    fn observe(&mut self, s: Stats, now: Instant) {
        let c = Self::counters(&s);
        // A restarted role's counters start again: so does its rate.
        if self.history.back().is_some_and(|(_, b)| c[0] < b[0]) {
            self.history.clear();
        }
        self.history.push_back((now, c));
        while self.history.front().is_some_and(|(t, _)| now.duration_since(*t) > RATE_WINDOW) {
            self.history.pop_front();
        }
        self.stats = Some(s);
    }

    /// Per-second rate of counter `k` over the window (None until two samples).
    fn rate(&self, k: usize) -> Option<f64> {
        let ((t0, a), (t1, b)) = (self.history.front()?, self.history.back()?);
        let dt = t1.duration_since(*t0).as_secs_f64();
        (dt > 0.2).then(|| b[k].saturating_sub(a[k]) as f64 / dt)
    }
}

type Roles = BTreeMap<(String, String), Entry>;

/// `navrl/<run>/<kind>/<role>/<id>` → (role, id).
fn role_id(key: &str) -> Option<(String, String)> {
    let p: Vec<&str> = key.split('/').collect();
    (p.len() >= 5).then(|| (p[3].to_string(), p[4].to_string()))
}

fn presence(s: &Stats) -> &navrl_proto::Presence {
    match s {
        Stats::Replay(r) => &r.presence,
        Stats::Worker(w) => &w.presence,
        Stats::Learner(l) => &l.presence,
        Stats::Robot(r) => &r.presence,
    }
}

fn round(x: f64, places: i32) -> f64 {
    let f = 10f64.powi(places);
    (x * f).round() / f
}

/// The snapshot: the same figures the live view draws.
fn snapshot(run: &str, roles: &Roles) -> Value {
    let now_ms = super::common::now_epoch();
    let mut out = json!({"run": run, "roles": [], "workers": [], "replay": [], "learner": [], "robots": []});
    for ((role, id), e) in roles {
        let p = e.stats.as_ref().map(presence);
        let uptime = p.filter(|p| p.started_ms > 0).map(|p| now_ms.saturating_sub(p.started_ms) as f64 / 1e3);
        out["roles"].as_array_mut().unwrap().push(json!({"role": role, "id": id, "alive": e.alive.is_some(), "left": e.left, "host": p.map(|p| p.host.clone()), "uptime_s": uptime.map(|u| round(u, 1))}));
        let Some(s) = &e.stats else { continue };
        let (section, v) = match s {
            Stats::Worker(w) => (
                "workers",
                json!({"id": id, "epoch": w.epoch, "env_steps": w.env_steps, "env_steps_per_s": round(e.rate(0).unwrap_or(w.steps_per_s as f64), 1), "episodes": w.episodes, "sent": w.sent, "resent": w.resent, "buffered": w.buffered, "acknowledged": w.acknowledged, "refused": w.refused, "policy_version": w.policy_version, "policy_lag": w.policy_lag, "weights_refused": w.weights_refused, "success_rate": w.success_rate}),
            ),
            Stats::Replay(r) => (
                "replay",
                json!({"id": id, "size": r.size, "capacity": r.capacity, "inserted": r.inserted, "inserts_per_s": e.rate(0).map(|x| round(x, 1)), "sampled": r.sampled, "samples_per_s": e.rate(1).map(|x| round(x, 1)), "accepting": r.accepting, "pending": r.pending, "gaps": r.gaps, "duplicates": r.duplicates, "refused": r.refused, "rejected": r.rejected.iter().cloned().collect::<BTreeMap<String, u64>>(), "origins": r.origins.len(), "durability_error": r.durability_error, "snapshot_failures": r.snapshot_failures}),
            ),
            Stats::Learner(l) => (
                "learner",
                json!({"id": id, "updates": l.updates, "updates_per_s": round(l.updates_per_s as f64, 1), "version": l.version, "critic_loss": l.critic_loss, "q_mean": l.q_mean, "eval_success": l.eval_success, "eval_env_steps": l.eval_env_steps, "rollbacks": l.rollbacks}),
            ),
            Stats::Robot(r) => (
                "robots",
                json!({"id": id, "policy_version": r.policy_version, "decisions": r.decisions, "decisions_per_s": e.rate(0).map(|x| round(x, 1)), "loop_p50_us": r.loop_p50_us, "loop_p99_us": r.loop_p99_us, "decide_p99_us": r.decide_p99_us, "shield_replaced": r.shield_replaced, "stops": r.stops.iter().cloned().collect::<BTreeMap<String, u64>>(), "weights_refused": r.weights_refused}),
            ),
        };
        out[section].as_array_mut().unwrap().push(v);
    }
    out
}

fn num(v: &Value) -> String {
    match v {
        Value::Null => "-".into(),
        Value::Number(n) => {
            let x = n.as_f64().unwrap_or(0.0);
            if x.abs() >= 1e6 {
                format!("{:.1}M", x / 1e6)
            } else if x.abs() >= 1e4 {
                format!("{:.0}k", x / 1e3)
            } else if x.fract() == 0.0 {
                format!("{x:.0}")
            } else {
                format!("{x:.2}")
            }
        }
        Value::Bool(b) => if *b { "yes" } else { "no" }.into(),
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// Weights versions are identifiers (an incarnation's start in their high bits), not
/// amounts: written out in full.
fn version(v: &Value) -> String {
    v.as_u64().map_or_else(|| "-".into(), |x| x.to_string())
}

/// The live view's text.
fn draw(s: &Value, connected: &str) -> String {
    let mut t = format!("navrl status: run {} on {connected}   (Ctrl-C to quit)\n\n", num(&s["run"]));
    let rows = |v: &Value| v.as_array().cloned().unwrap_or_default();
    t += &format!("{:<8} {:<14} {:<6} {:<20} {:>9}\n", "ROLE", "ID", "ALIVE", "HOST", "UPTIME");
    for r in rows(&s["roles"]) {
        let alive = if r["alive"] == true { "yes" } else if r["left"] == true { "LEFT" } else { "?" };
        let up = r["uptime_s"].as_f64().map_or_else(|| "-".into(), |u| format!("{u:.0}s"));
        t += &format!("{:<8} {:<14} {:<6} {:<20} {:>9}\n", num(&r["role"]), num(&r["id"]), alive, num(&r["host"]), up);
    }
    t += &format!("\nWORKERS {:<10} {:>10} {:>9} {:>8} {:>8} {:>8} {:>9} {:>20} {:>6}\n", "id", "steps/s", "episodes", "sent", "resent", "buffered", "refused", "version", "lag");
    for w in rows(&s["workers"]) {
        t += &format!("        {:<10} {:>10} {:>9} {:>8} {:>8} {:>8} {:>9} {:>20} {:>6}\n", num(&w["id"]), num(&w["env_steps_per_s"]), num(&w["episodes"]), num(&w["sent"]), num(&w["resent"]), num(&w["buffered"]), num(&w["refused"]), version(&w["policy_version"]), num(&w["policy_lag"]));
    }
    t += &format!("\nREPLAY  {:<10} {:>10} {:>10} {:>10} {:>10} {:>7} {:>6}  refusals\n", "id", "size", "inserts/s", "samples/s", "accepting", "pending", "gaps");
    for r in rows(&s["replay"]) {
        let refusals: Vec<String> = r["rejected"].as_object().map(|m| m.iter().map(|(k, v)| format!("{k} {}", num(v))).collect()).unwrap_or_default();
        t += &format!("        {:<10} {:>10} {:>10} {:>10} {:>10} {:>7} {:>6}  {}\n", num(&r["id"]), format!("{}/{}", num(&r["size"]), num(&r["capacity"])), num(&r["inserts_per_s"]), num(&r["samples_per_s"]), num(&r["accepting"]), num(&r["pending"]), num(&r["gaps"]), if refusals.is_empty() { "none".into() } else { refusals.join(", ") });
        if r["durability_error"].as_str().is_some_and(|e| !e.is_empty()) {
            t += &format!("        NOT DURABLE: {}\n", num(&r["durability_error"]));
        }
    }
    t += &format!("\nLEARNER {:<10} {:>10} {:>8} {:>20} {:>14} {:>10}\n", "id", "updates", "upd/s", "version", "test success", "rollbacks");
    for l in rows(&s["learner"]) {
        let eval = if l["eval_env_steps"].as_u64().unwrap_or(0) > 0 { format!("{:.1}%", 100.0 * l["eval_success"].as_f64().unwrap_or(0.0)) } else { "-".into() };
        t += &format!("        {:<10} {:>10} {:>8} {:>20} {:>14} {:>10}\n", num(&l["id"]), num(&l["updates"]), num(&l["updates_per_s"]), version(&l["version"]), eval, num(&l["rollbacks"]));
    }
    let robots = rows(&s["robots"]);
    if !robots.is_empty() {
        t += &format!("\nROBOTS  {:<10} {:>20} {:>12} {:>12} {:>12} {:>10}  stops\n", "id", "version", "loop p50 us", "loop p99 us", "decisions/s", "shielded");
        for r in robots {
            let stops: Vec<String> = r["stops"].as_object().map(|m| m.iter().map(|(k, v)| format!("{k} {}", num(v))).collect()).unwrap_or_default();
            t += &format!("        {:<10} {:>20} {:>12} {:>12} {:>12} {:>10}  {}\n", num(&r["id"]), version(&r["policy_version"]), num(&r["loop_p50_us"]), num(&r["loop_p99_us"]), num(&r["decisions_per_s"]), num(&r["shield_replaced"]), if stops.is_empty() { "none".into() } else { stops.join(", ") });
        }
    }
    t
}

pub fn run(a: StatusArgs) -> anyhow::Result<()> {
    runtime()?.block_on(watch(a))
}

async fn watch(a: StatusArgs) -> anyhow::Result<()> {
    // First, as in the roles: a Ctrl-C while the session opens stops it cleanly.
    let signal = shutdown_signal();
    let keys = Keys::new(&a.run).map_err(anyhow::Error::msg)?;
    let connect = if a.connect.is_empty() { vec!["tcp/127.0.0.1:7447".to_string()] } else { a.connect.clone() };
    for e in &connect {
        NetConfig::check_endpoint(e)?;
    }
    let net = NetConfig { mode: Some(a.mode.clone().unwrap_or_else(|| "client".into())), connect: connect.clone(), zenoh_config: a.zenoh_config.clone(), ..Default::default() }.with_env()?;
    let session = open_session(&net).await?;
    let z = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
    // One subscriber per role kind, not one on stats/**: under the ACL a writer is told
    // only of subscribers within what it may write (stats/worker/*, ...).
    let (stats_tx, mut stats) = tokio::sync::mpsc::channel::<(String, Vec<u8>)>(4096);
    let mut subscribers = vec![];
    for role in ["replay", "learner", "worker", "robot"] {
        let tx = stats_tx.clone();
        let sub = session
            .declare_subscriber(keys.stats(role, "*"))
            .callback(move |s| {
                let _ = tx.try_send((s.key_expr().as_str().to_string(), s.payload().to_bytes().into_owned()));
            })
            .await
            .map_err(z)?;
        subscribers.push(sub);
    }
    drop(stats_tx);
    let alive = session.liveliness().declare_subscriber(format!("navrl/{}/alive/**", keys.run())).history(true).with(zenoh::handlers::FifoChannel::new(1024)).await.map_err(z)?;
    // Stats carry no dimension-dependent part; any dimensions decode them.
    let dims = Dims { obs_dim: 1, act_dim: 1 };
    let mut roles = Roles::new();
    let mut refused = 0u64;
    let t0 = Instant::now();
    let mut tick = tokio::time::interval(Duration::from_secs_f64(if a.json { a.seconds.max(0.1) } else { a.interval.max(0.1) }));
    tick.tick().await;
    tokio::pin!(signal);
    let connected = connect.join(",");
    loop {
        tokio::select! {
            s = stats.recv() => {
                let Some((key, bytes)) = s else { break };
                let Some(k) = role_id(&key) else { continue };
                match decode::<Stats>(&bytes, &dims) {
                    Ok(st) => roles.entry(k).or_default().observe(st, Instant::now()),
                    Err(e) => {
                        refused += 1;
                        if refused.is_power_of_two() {
                            tracing::warn!("status: refused stats on {key}: {e} ({refused} so far)");
                        }
                    }
                }
            }
            s = alive.recv_async() => {
                let Ok(s) = s else { break };
                let Some(k) = role_id(s.key_expr().as_str()) else { continue };
                let e = roles.entry(k).or_default();
                if s.kind() == zenoh::sample::SampleKind::Put {
                    e.alive = Some(Instant::now());
                    e.left = false;
                } else {
                    e.alive = None;
                    e.left = true;
                }
            }
            _ = tick.tick() => {
                let snap = snapshot(&a.run, &roles);
                if a.json {
                    println!("{snap}");
                    break;
                }
                print!("\x1b[H\x1b[2J{}", draw(&snap, &connected));
                use std::io::Write;
                let _ = std::io::stdout().flush();
            }
            _ = &mut signal => break,
        }
    }
    drop((subscribers, alive));
    close_session(session).await;
    if a.json && t0.elapsed() < Duration::from_secs_f64(a.seconds.max(0.1)) {
        anyhow::bail!("the session closed before the snapshot");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_robots_shield_count_is_in_the_snapshot_and_the_view() {
        let mut roles = Roles::new();
        let r = navrl_proto::RobotStats { robot: "r1".into(), policy_version: 3, decisions: 1200, shield_replaced: 17, ..Default::default() };
        roles.entry(("robot".into(), "r1".into())).or_default().observe(Stats::Robot(r), Instant::now());
        let snap = snapshot("default", &roles);
        assert_eq!(snap["robots"][0]["shield_replaced"], 17, "{snap}");
        let view = draw(&snap, "tcp/127.0.0.1:7447");
        let row = view.lines().skip_while(|l| !l.starts_with("ROBOTS")).nth(1).expect("a robot row");
        // id, version, loop p50, loop p99, decisions/s (one sample: no rate), shielded, stops.
        assert_eq!(row.split_whitespace().collect::<Vec<_>>(), ["r1", "3", "0", "0", "-", "17", "none"], "{view}");
    }
}
