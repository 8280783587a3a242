//! `navrl bench robot`: `navrl robot`'s real path over Zenoh on TCP loopback, from a
//! scan published to the velocity command received, ROS 2 wire by default.
//!
//! The robot runs in this process (the same service `navrl robot` runs, its own
//! sessions, a client of this benchmark's router, where rmw_zenohd would be), on
//! weights from the weights topic. The phases:
//! - 20 Hz (`loop_*`): a scan (with odometry and TF) every period, and every second
//!   a new version of the weights at the deployed size, which the robot installs;
//! - 20 Hz under large weights (`loop_large_*`): the same, but instead a large weights
//!   message (H = 2048 by default, about 17 MB, its checksum broken so the robot keeps
//!   its policy after decoding and hashing all of it) arrives twice;
//! - flat out: the next scan as soon as the command for the last one arrives;
//! - the transport's floor (`floor_*`): the same sessions with no navrl in between,
//!   TF, odometry and a scan put at 20 Hz and the scan echoed; and again
//!   (`floor_large_*`) while the same two large messages go to the robot's other
//!   session, to a subscriber that drops them.
//!
//! `watchdog_max_late_ms` is how late the robot's watchdog timer ever woke over the
//! run, large messages included; `timer_max_late_ms` is the same for a bare thread
//! beside it, and `steal_pct` the CPU time the hypervisor took: the machine's share.

use anyhow::Result;
use clap::Args;
use navrl_policy::{Arch, Ddpg, DdpgConfig};
use navrl_proto::{encode, Keys, NetConfig, Weights};
use navrl_ros2::msg::*;
use navrl_ros2::{Node, NodeConfig, Qos};
use std::time::{Duration, Instant};

#[derive(Args)]
pub struct RobotBench {
    /// Seconds at 20 Hz.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Seconds flat out.
    #[arg(long, default_value_t = 5.0)]
    flat_seconds: f64,
    /// Hidden width of the large weights message.
    #[arg(long, default_value_t = 2048)]
    large_hidden: usize,
    /// A Zenoh JSON5 config file for all of the benchmark's sessions (router and
    /// robot), e.g. your rmw_zenohd's.
    #[arg(long)]
    zenoh_config: Option<std::path::PathBuf>,
    /// The robot's `robot.realtime_priority` (0: the normal scheduler).
    #[arg(long)]
    realtime_priority: Option<u8>,
    #[arg(long)]
    json: bool,
}

/// Signed as the learner signs it.
fn weights(b: &navrl_policy::Bundle, run: &str, key: &navrl_proto::auth::SigningKey) -> Weights {
    let mut w = navrl_learner::core::bundle_to_weights(run, b);
    navrl_proto::auth::sign(&mut w, key);
    w
}

fn wall_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}

fn quantiles(mut v: Vec<f64>) -> (f64, f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() as f64 * p) as usize).min(v.len() - 1)];
    (q(0.5), q(0.99), *v.last().unwrap())
}

pub async fn run(b: RobotBench) -> Result<()> {
    let z = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
    let ep = format!("tcp/127.0.0.1:{}", crate::cli::common::free_port()?);
    let router = crate::cli::common::open_session(&NetConfig { mode: Some("router".into()), listen: vec![ep.clone()], zenoh_config: b.zenoh_config.clone(), ..Default::default() }).await?;
    let client = NetConfig { mode: Some("client".into()), connect: vec![ep.clone()], zenoh_config: b.zenoh_config.clone(), ..Default::default() };
    let robot_ros = crate::cli::common::open_session(&client).await?;
    let robot_navrl = crate::cli::common::open_session(&client).await?;
    let keys = Keys::new("bench").map_err(anyhow::Error::msg)?;
    let key = navrl_proto::auth::SigningKey::from_bytes(&[0x5a; 32]);
    let mut cfg = navrl_inference::RobotConfig::default();
    if let Some(p) = b.realtime_priority {
        cfg.realtime_priority = p;
    }
    let timer_cfg = cfg.clone();
    let opts = navrl_inference::RobotOptions { cfg, ros: Some(Default::default()), keys: keys.clone(), id: "bench".into(), policy: None, arch: None, trust: navrl_proto::Trust::Key(key.verifying_key()) };
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let robot = tokio::spawn(navrl_inference::run(robot_navrl.clone(), Some(robot_ros.clone()), opts, async move {
        let _ = stop_rx.await;
    }));

    // The benchmark's side: a robot's publishers and a /cmd_vel subscriber.
    let node = Node::new(router.clone(), NodeConfig { domain: 0, namespace: "/".into(), name: "bench_robot".into(), enclave: "/".into() }).await?;
    let (scan_p, odom_p, plan_p, tf_p) = (node.publisher::<LaserScan>("/scan", Qos::SENSOR_DATA).await?, node.publisher::<Odometry>("/odom", Qos::DEFAULT).await?, node.publisher::<Path>("/plan", Qos::DEFAULT).await?, node.publisher::<TfMessage>("/tf", Qos::DEFAULT).await?);
    // A tokio channel: the benchmark waits for commands without blocking a worker
    // thread that the router's and the robot's sessions share.
    let (tx, mut cmds) = tokio::sync::mpsc::unbounded_channel::<(Instant, f64)>();
    let _sub = router
        .declare_subscriber(node.topic::<Twist>("/cmd_vel")?.key)
        .callback(move |s| {
            if let Ok(t) = navrl_ros2::decode::<Twist>(&s.payload().to_bytes(), 4096) {
                let _ = tx.send((Instant::now(), t.linear.x));
            }
        })
        .await
        .map_err(z)?;
    let arch = Arch::default();
    let deployed = Ddpg::<f32>::new(arch.clone(), DdpgConfig { deploy_target: false, ..Default::default() }, 1);
    let small = encode(&weights(&deployed.export_policy(1), "bench", &key));
    let n = 180;
    let scan = |stamp: u64| LaserScan { header: Header { stamp: Time::from_nanos(stamp), frame_id: "base_link".into() }, angle_min: -std::f32::consts::PI, angle_max: std::f32::consts::PI, angle_increment: std::f32::consts::TAU / n as f32, range_min: 0.05, range_max: 6.0, ranges: (0..n).map(|i| 2.0 + (i % 11) as f32 * 0.3).collect(), ..Default::default() };
    let odom = |stamp: u64| {
        let mut o = Odometry { header: Header { stamp: Time::from_nanos(stamp), frame_id: "odom".into() }, child_frame_id: "base_link".into(), ..Default::default() };
        o.twist.twist.linear.x = 0.3;
        o
    };
    let plan = Path { header: Header { frame_id: "odom".into(), ..Default::default() }, poses: (0..=40).map(|i| PoseStamped { pose: Pose { position: Point { x: 0.5 * i as f64, y: 0.0, z: 0.0 }, ..Default::default() }, ..Default::default() }).collect() };
    // One sample: scan (after odometry and TF) out, the next command back.
    macro_rules! sample {
        () => {{
            while cmds.try_recv().is_ok() {}
            let now = wall_ns();
            tf_p.put(&TfMessage { transforms: vec![] })?;
            odom_p.put(&odom(now))?;
            let t = Instant::now();
            scan_p.put(&scan(now))?;
            tokio::time::timeout(Duration::from_millis(500), cmds.recv()).await.ok().flatten().map(|(at, v)| (at.duration_since(t).as_secs_f64() * 1e6, v))
        }};
    }
    // Warm up until commands move the robot (weights installed, plan known).
    let t0 = Instant::now();
    loop {
        // Until the robot has subscribed, what is put on the weights key reaches nobody.
        router.put(keys.weights(), small.clone()).await.map_err(z)?;
        plan_p.put(&plan)?;
        if sample!().is_some_and(|(_, v)| v != 0.0) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
        anyhow::ensure!(t0.elapsed() < Duration::from_secs(20), "navrl robot never drove in the benchmark");
    }
    let cpu0 = navrl_inference::sched::cpu_ticks();
    let (timer_stop, timer) = reference_timer(timer_cfg);
    let mut big = weights(&Ddpg::<f32>::new(Arch { hidden: b.large_hidden, ..arch.clone() }, Default::default(), 2).export_policy(1000), "bench", &key);
    big.tensors[0].data.0[0] += 1.0;
    let big = encode(&big);
    let big_len = big.len();
    let period = Duration::from_millis(50);
    let steps = (b.seconds / 0.05) as usize;
    // Weights of the deployed size, a new version every second, as a learner sends them.
    let updates: Vec<Vec<u8>> = (0..steps.div_ceil(20) as u64).map(|i| encode(&weights(&deployed.export_policy(2 + i), "bench", &key))).collect();
    // Two 20 Hz phases: [0] with those updates, [1] with the two large messages.
    let (mut at20, mut missed) = ([vec![], vec![]], [0, 0]);
    for phase in 0..2 {
        let mut next = Instant::now();
        for k in 0..steps {
            let payload = match phase {
                0 if k % 20 == 10 => Some(updates[k / 20].clone()),
                1 if large_at(k, steps) => Some(big.clone()),
                _ => None,
            };
            if let Some(payload) = payload {
                spawn_put(&router, keys.weights(), payload);
            }
            if k % 20 == 0 {
                plan_p.put(&plan)?;
            }
            match sample!() {
                Some((us, _)) => at20[phase].push(us),
                None => missed[phase] += 1,
            }
            next += period;
            tokio::time::sleep(next.saturating_duration_since(Instant::now())).await;
        }
    }
    let mut flat = vec![];
    let t1 = Instant::now();
    while t1.elapsed().as_secs_f64() < b.flat_seconds {
        if let Some((us, _)) = sample!() {
            flat.push(us);
        }
    }
    let flat_rate = flat.len() as f64 / t1.elapsed().as_secs_f64();
    let now = wall_ns();
    let inputs = [navrl_ros2::encode(&TfMessage { transforms: vec![] }), navrl_ros2::encode(&odom(now)), navrl_ros2::encode(&scan(now))].map(zenoh::bytes::ZBytes::from);
    let floor = transport_floor(&router, &robot_ros, None, steps, inputs.clone()).await?;
    let floor_large = transport_floor(&router, &robot_ros, Some((&robot_navrl, big.clone())), steps, inputs).await?;
    timer_stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let timer_late_ms = timer.join().map_err(|_| anyhow::anyhow!("the reference timer panicked"))?;
    let steal = cpu0.zip(navrl_inference::sched::cpu_ticks()).map(|((s0, t0), (s1, t1))| 100.0 * (s1 - s0) as f64 / (t1 - t0).max(1) as f64);
    let _ = stop_tx.send(());
    let summary = robot.await??;
    for s in [robot_ros, robot_navrl, router] {
        crate::cli::common::close_session(s).await;
    }
    let [at20, at20_large] = at20;
    let (p50, p99, max) = quantiles(at20);
    let (l50, l99, lmax) = quantiles(at20_large);
    let (f50, f99, fmax) = quantiles(flat);
    let (z50, z99, _) = quantiles(floor);
    let (zl50, zl99, zlmax) = quantiles(floor_large);
    let st = &summary.stats;
    if !b.json {
        println!("20 Hz, weights of the deployed size every second ({steps} scans, {} without a command): scan published to command received p50 {p50:.0} us, p99 {p99:.0} us, max {max:.0} us", missed[0]);
        println!("20 Hz, two {} MB weights messages meanwhile ({steps} scans, {} without a command): p50 {l50:.0} us, p99 {l99:.0} us, max {lmax:.0} us", big_len >> 20, missed[1]);
        println!("flat out: {flat_rate:.0} scans/s, p50 {f50:.0} us, p99 {f99:.0} us, max {fmax:.0} us");
        println!("the transport alone (TF, odometry and a scan put, the scan echoed in a callback of the robot's ROS session, same router, 20 Hz): p50 {z50:.0} us, p99 {z99:.0} us");
        println!("the transport alone while the same two large messages go to the robot's other session: p50 {zl50:.0} us, p99 {zl99:.0} us, max {zlmax:.0} us");
        if let Some(x) = steal {
            println!("CPU time the hypervisor took from this machine meanwhile (steal): {x:.2} %");
        }
        println!("a bare timer thread beside it (same scheduling, same 10 ms tick, nothing else to do) woke at most {timer_late_ms:.2} ms late");
        println!("decision (robot's own): p50 {:.1} us, p99 {:.1} us; watchdog woke at most {:.2} ms late while {} MB weights messages were decoded and refused ({} refused)", st.decide_p50_us, st.decide_p99_us, st.watchdog_max_late_ms, big_len >> 20, st.weights_refused);
    }
    println!(
        "{}",
        serde_json::json!({"bench": "robot", "transport": "ros2", "loop_p50_us": p50.round(), "loop_p99_us": p99.round(), "loop_max_us": max.round(), "missed": missed[0], "loop_large_p50_us": l50.round(), "loop_large_p99_us": l99.round(), "loop_large_max_us": lmax.round(), "missed_large": missed[1], "flat_p50_us": f50.round(), "flat_p99_us": f99.round(), "flat_scans_per_s": flat_rate.round(), "floor_p50_us": z50.round(), "floor_p99_us": z99.round(), "floor_large_p50_us": zl50.round(), "floor_large_p99_us": zl99.round(), "floor_large_max_us": zlmax.round(), "steal_pct": steal.map(|x| (x * 100.0).round() / 100.0), "decide_p50_us": (st.decide_p50_us as f64 * 10.0).round() / 10.0, "decide_p99_us": (st.decide_p99_us as f64 * 10.0).round() / 10.0, "watchdog_max_late_ms": (st.watchdog_max_late_ms as f64 * 100.0).round() / 100.0, "timer_max_late_ms": (timer_late_ms * 100.0).round() / 100.0, "large_weights_bytes": big_len, "large_weights_refused": st.weights_refused, "weights_installed": summary.weights_installed})
    );
    Ok(())
}

/// Whether scan `k` of a 20 Hz phase of `steps` is where a large message is put (twice).
fn large_at(k: usize, steps: usize) -> bool {
    k == steps / 3 || k == 2 * steps / 3
}

/// Puts a weights-sized payload without holding up the scans' timing (blocking
/// congestion control: none of it is dropped).
fn spawn_put(session: &zenoh::Session, key: String, payload: Vec<u8>) {
    let s = session.clone();
    tokio::spawn(async move { s.put(key, payload).congestion_control(zenoh::qos::CongestionControl::Block).await });
}

/// What Zenoh alone costs on this path: the router puts what a sample of the robot
/// phases puts (TF, odometry and a scan, `inputs`, in that order), a callback on the
/// robot's ROS session answers the scan with a command-sized sample, the router's
/// subscriber takes it; at 20 Hz, as the robot's scans come. `navrl robot`'s loop is
/// this plus its decision. With `large`, the 20 Hz phase's two large messages go to
/// the given session (the robot's navrl one) at the same points, to a subscriber that
/// drops them: what their transfer alone costs the loop on this machine.
async fn transport_floor(router: &zenoh::Session, robot: &zenoh::Session, large: Option<(&zenoh::Session, Vec<u8>)>, samples: usize, inputs: [zenoh::bytes::ZBytes; 3]) -> Result<Vec<f64>> {
    let z = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
    let large_key = "navrl/bench/floor/large";
    let (_large_sub, large) = match large {
        Some((s, bytes)) => (Some(s.declare_subscriber(large_key).callback(|_| {}).await.map_err(z)?), Some(bytes)),
        None => (None, None),
    };
    let echo = robot.declare_publisher("navrl/bench/floor/out").await.map_err(z)?;
    let _in = robot
        .declare_subscriber("navrl/bench/floor/in")
        .callback(move |_| {
            use zenoh::Wait;
            let _ = echo.put(vec![0u8; 52]).wait();
        })
        .await
        .map_err(z)?;
    let (tx, mut back) = tokio::sync::mpsc::unbounded_channel::<Instant>();
    let _out = router.declare_subscriber("navrl/bench/floor/out").callback(move |_| {
        let _ = tx.send(Instant::now());
    }).await.map_err(z)?;
    let p = router.declare_publisher("navrl/bench/floor/in").await.map_err(z)?;
    let [tf, odom, payload] = inputs;
    let (mut before, mut _drops) = (vec![], vec![]);
    for (key, bytes) in [("navrl/bench/floor/tf", tf), ("navrl/bench/floor/odom", odom)] {
        _drops.push(robot.declare_subscriber(key).callback(|_| {}).await.map_err(z)?);
        before.push((router.declare_publisher(key).await.map_err(z)?, bytes));
    }
    // Until the declarations have met, a put reaches nobody.
    let t0 = Instant::now();
    loop {
        p.put(payload.clone()).await.map_err(z)?;
        if tokio::time::timeout(Duration::from_millis(100), back.recv()).await.is_ok() {
            break;
        }
        anyhow::ensure!(t0.elapsed() < Duration::from_secs(10), "the transport floor's echo never answered");
    }
    let (period, mut next, mut out) = (Duration::from_millis(50), Instant::now(), vec![]);
    for k in 0..samples {
        if let (Some(bytes), true) = (&large, large_at(k, samples)) {
            spawn_put(router, large_key.to_string(), bytes.clone());
        }
        while back.try_recv().is_ok() {}
        for (q, bytes) in &before {
            q.put(bytes.clone()).await.map_err(z)?;
        }
        let t = Instant::now();
        p.put(payload.clone()).await.map_err(z)?;
        if let Ok(Some(at)) = tokio::time::timeout(Duration::from_millis(500), back.recv()).await {
            out.push(at.duration_since(t).as_secs_f64() * 1e6);
        }
        next += period;
        tokio::time::sleep(next.saturating_duration_since(Instant::now())).await;
    }
    Ok(out)
}

/// A thread that only sleeps on the watchdog's timer (`watchdog::Ticker`, the same
/// tick) under the watchdog's scheduling, and measures how late it wakes: the
/// machine's own lateness, next to which the watchdog's is read. Returns the maximum (ms).
fn reference_timer(cfg: navrl_inference::RobotConfig) -> (std::sync::Arc<std::sync::atomic::AtomicBool>, std::thread::JoinHandle<f64>) {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let s = stop.clone();
    let h = std::thread::spawn(move || {
        if cfg.realtime_priority > 0 {
            let _ = navrl_inference::sched::realtime(cfg.realtime_priority);
        }
        let (mut ticker, mut max) = (navrl_inference::watchdog::Ticker::new(&cfg), Duration::ZERO);
        while !s.load(std::sync::atomic::Ordering::Relaxed) {
            max = max.max(ticker.wait());
        }
        max.as_secs_f64() * 1e3
    });
    (stop, h)
}
