//! The inference worker on Zenoh: weights from `navrl/<run>/weights` (newest valid
//! version wins, a bad one is refused and the current kept), sensor frames from
//! `navrl/<run>/robot/<id>/sensors`, commands to `navrl/<run>/robot/<id>/cmd`.
//! Without frames the watchdog keeps publishing stop commands every control period.

use crate::controller::{Controller, RobotConfig};
use navrl_policy::{Arch, Bundle, Policy};
use navrl_proto::{decode, encode, Command, Dims, Keys, SensorFrame, Weights};
use std::future::Future;
use std::time::{Duration, Instant};
use zenoh::handlers::RingChannel;
use zenoh::qos::CongestionControl;

/// Counters of a finished run.
#[derive(Clone, Debug, Default)]
pub struct RobotSummary {
    pub decisions: u64,
    pub stops: u64,
    pub weights_refused: u64,
    pub policy_version: u64,
    /// Decision latency percentiles (us).
    pub p50_us: f64,
    pub p99_us: f64,
}

fn install(bytes: &[u8], arch: Option<&Arch>, c: &mut Controller, refused: &mut u64) {
    let dims = Dims { obs_dim: 0, act_dim: 0 };
    let w = match decode::<Weights>(bytes, &dims) {
        Ok(w) => w,
        Err(e) => {
            *refused += 1;
            tracing::warn!("robot: refused weights: {e}");
            return;
        }
    };
    if w.version <= c.version() {
        return;
    }
    let b = Bundle::from_parts(w.meta, w.tensors.into_iter().map(|t| (t.name, t.shape.iter().map(|d| *d as usize).collect(), t.data.0)));
    match Policy::from_bundle(&b, arch) {
        Ok(p) => {
            tracing::info!("robot: policy version {}", p.version);
            c.set_policy(p);
        }
        Err(e) => {
            *refused += 1;
            tracing::warn!("robot: refused weights version {}: {e}; keeping version {}", w.version, c.version());
        }
    }
}

/// Runs until `shutdown`. `arch` pins the architecture the robot accepts (any when None).
pub async fn run(session: zenoh::Session, cfg: RobotConfig, arch: Option<Arch>, keys: Keys, robot: String, shutdown: impl Future<Output = ()>) -> anyhow::Result<RobotSummary> {
    let z = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
    // Only the newest frame matters: a ring of one drops stale ones instead of queueing.
    let frames = session.declare_subscriber(keys.robot_sensors(&robot)).with(RingChannel::new(1)).await.map_err(z)?;
    let weights = session.declare_subscriber(keys.weights()).with(RingChannel::new(2)).await.map_err(z)?;
    let cmd_pub = session.declare_publisher(keys.robot_cmd(&robot)).congestion_control(CongestionControl::Drop).express(true).await.map_err(z)?;
    let _token = session.liveliness().declare_token(keys.alive("robot", &robot)).await.map_err(z)?;
    let mut c = Controller::new(cfg.clone());
    let mut refused = 0u64;
    if let Ok(replies) = session.get(keys.weights()).timeout(Duration::from_secs(2)).await {
        while let Ok(r) = replies.recv_async().await {
            if let Ok(s) = r.result() {
                install(&s.payload().to_bytes(), arch.as_ref(), &mut c, &mut refused);
            }
        }
    }
    let period = Duration::from_secs_f32(cfg.control_period);
    let mut watchdog = tokio::time::interval(period);
    let mut last_frame = Instant::now();
    let mut lat: Vec<f64> = Vec::new();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            w = weights.recv_async() => {
                if let Ok(s) = w {
                    install(&s.payload().to_bytes(), arch.as_ref(), &mut c, &mut refused);
                }
            }
            f = frames.recv_async() => {
                let Ok(s) = f else { break };
                last_frame = Instant::now();
                let t = Instant::now();
                let cmd = match decode::<SensorFrame>(&s.payload().to_bytes(), &Dims { obs_dim: 0, act_dim: 0 }) {
                    Ok(frame) => c.decide(&frame, 0),
                    Err(e) => Command { safe_stop: true, reason: format!("malformed sensor frame: {e}"), policy_version: c.version(), ..Default::default() },
                };
                if lat.len() < 1_000_000 {
                    lat.push(t.elapsed().as_secs_f64() * 1e6);
                }
                let _ = cmd_pub.put(encode(&cmd)).await;
            }
            _ = watchdog.tick() => {
                let age = last_frame.elapsed();
                if age > Duration::from_millis(cfg.stale_ms) {
                    c.stops += 1;
                    let cmd = Command { safe_stop: true, reason: format!("no sensor frame for {} ms", age.as_millis()), policy_version: c.version(), ..Default::default() };
                    let _ = cmd_pub.put(encode(&cmd)).await;
                }
            }
        }
    }
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| if lat.is_empty() { 0.0 } else { lat[((lat.len() as f64 * p) as usize).min(lat.len() - 1)] };
    Ok(RobotSummary { decisions: c.decisions, stops: c.stops, weights_refused: refused, policy_version: c.version(), p50_us: q(0.5), p99_us: q(0.99) })
}
