//! `navrl bench <sim|learner|inference|replay>`: each prints human lines, then one
//! JSON object as its last line.

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use navrl_sim::{Env, EnvConfig, Scenario};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: What,
}

#[derive(Subcommand)]
enum What {
    /// Simulator steps per second on one core, scan read every step.
    Sim(SimBench),
    /// DDPG updates per second on one thread (the reference architecture).
    Learner(LearnerBench),
    /// Batch-1 decision latency: normalise + stack + encoder + actor.
    Inference(InferenceBench),
    /// Replay server over Zenoh on TCP loopback: ingest and sampling.
    Replay(ReplayBench),
}

#[derive(Args)]
struct ReplayBench {
    /// Seconds per phase (ingest, then sampling).
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Transitions per message.
    #[arg(long, default_value_t = 64)]
    per_message: usize,
    /// Sample queries in flight.
    #[arg(long, default_value_t = 8)]
    inflight: usize,
    #[arg(long, default_value_t = 256)]
    batch: u32,
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct ArchArgs {
    /// Stacked state size z (2 x (15 + K sectors)).
    #[arg(long, default_value_t = 72)]
    zdim: usize,
    #[arg(long, default_value_t = 32)]
    latent: usize,
    #[arg(long, default_value_t = 256)]
    hidden: usize,
    /// full, no-dr, no-gate or no-smooth.
    #[arg(long, default_value = "full")]
    variant: String,
}

impl ArchArgs {
    fn arch(&self) -> Result<navrl_policy::Arch> {
        anyhow::ensure!(self.zdim % 2 == 0 && self.zdim >= 30, "--zdim must be even and at least 30 (2 x 15 base features)");
        let variant = navrl_policy::Variant::parse(&self.variant).with_context(|| format!("unknown variant `{}`", self.variant))?;
        anyhow::ensure!(!variant.is_ppo(), "the learner benchmark measures DDPG variants");
        Ok(navrl_policy::Arch {
            variant,
            obs: navrl_policy::obs::ObsConfig { sectors: self.zdim / 2 - navrl_policy::obs::BASE_FEATURES },
            latent: self.latent,
            hidden: self.hidden,
            ..Default::default()
        })
    }
}

#[derive(Args)]
struct LearnerBench {
    #[command(flatten)]
    arch: ArchArgs,
    #[arg(long, default_value_t = 256)]
    batch: usize,
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Product kernel: gemm (default) or nalgebra.
    #[arg(long, default_value = "gemm")]
    gemm: String,
    /// With the twin critic and target smoothing of the training default; without
    /// it (the default here) the update is the peer's: one critic, eq. 6 exactly.
    #[arg(long)]
    twin: bool,
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct InferenceBench {
    #[command(flatten)]
    arch: ArchArgs,
    /// An exported policy to time (its architecture replaces the one above); a freshly
    /// initialised network of the given architecture when absent.
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Decisions to time (after 2,000 warm-up decisions).
    #[arg(long, default_value_t = 100_000)]
    decisions: usize,
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct SimBench {
    /// World file; the generated 20 m x 20 m training world (test split, scenario 0) when absent.
    #[arg(long)]
    world: Option<PathBuf>,
    /// Seconds to run.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Environments stepped in turn (a rollout worker's batch).
    #[arg(long, default_value_t = 1)]
    envs: usize,
    /// Print only the JSON line.
    #[arg(long)]
    json: bool,
}

pub fn run(a: BenchArgs) -> Result<()> {
    match a.what {
        What::Sim(b) => sim(b),
        What::Learner(b) => learner(b),
        What::Inference(b) => inference(b),
        What::Replay(b) => super::common::runtime()?.block_on(replay(b)),
    }
}

fn sim(b: SimBench) -> Result<()> {
    use rand::{RngExt, SeedableRng};
    let (sc, name) = match &b.world {
        Some(p) => (Scenario::load(p).with_context(|| format!("loading world {}", p.display()))?, p.display().to_string()),
        None => (navrl_sim::scenario::generate(navrl_sim::Split::Test, 0)?, "generated 20x20 training world (test-0)".into()),
    };
    let sc = Arc::new(sc);
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0);
    let mut envs: Vec<Env> = (0..b.envs.max(1)).map(|_| Env::new(sc.clone(), EnvConfig::default())).collect();
    let clearance = sc.robot.radius + 0.1;
    // Resets as ir-sim's bench does them: a random free start, on collision, arrival or 300 steps.
    let reset = |e: &mut Env, rng: &mut rand_pcg::Pcg64Mcg| {
        let p = e.random_free_point(rng, clearance);
        let h = rng.random_range(-3.14..3.14);
        let seed = rng.random();
        e.reset_at(0, p, h, seed);
    };
    for e in envs.iter_mut() {
        reset(e, &mut rng);
    }
    let (mut steps, mut resets, mut checksum) = (0u64, 0u64, 0.0f64);
    let t0 = Instant::now();
    let deadline = b.seconds;
    while t0.elapsed().as_secs_f64() < deadline {
        for _ in 0..256 {
            for e in envs.iter_mut() {
                let a = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
                let r = e.step(a);
                // Read the scan, as a training loop would.
                checksum += e.sensors().scan.ranges.iter().filter(|x| x.is_finite()).sum::<f32>() as f64;
                steps += 1;
                if r.outcome.is_some() || e.steps() >= 300 {
                    reset(e, &mut rng);
                    resets += 1;
                }
            }
        }
    }
    let dt = t0.elapsed().as_secs_f64();
    let sps = steps as f64 / dt;
    if !b.json {
        println!("world: {name}");
        println!("beams {} envs {} steps {steps} resets {resets} (scan checksum {checksum:.0})", sc.lidar.beams, envs.len());
        println!("steps_per_s {sps:.0}");
    }
    println!(
        "{}",
        serde_json::json!({"bench": "sim", "world": name, "steps_per_s": sps.round(), "beams": sc.lidar.beams, "envs": envs.len(), "steps": steps, "resets": resets, "seconds": dt})
    );
    Ok(())
}

fn random_batch(arch: &navrl_policy::Arch, n: usize, seed: u64) -> navrl_policy::Batch {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let zd = arch.zdim();
    let mut v = |k: usize, s: f32| -> Vec<f32> { (0..k).map(|_| rng.random_range(-s..s)).collect() };
    navrl_policy::Batch {
        obs_dim: zd,
        act_dim: arch.adim,
        obs: v(n * zd, 3.0),
        next_obs: v(n * zd, 3.0),
        action: v(n * arch.adim, 1.0),
        prev_action: v(n * arch.adim, 1.0),
        reward: v(n, 1.0),
        done: vec![0.0; n],
        ..Default::default()
    }
}

fn learner(b: LearnerBench) -> Result<()> {
    let kernel = match b.gemm.as_str() {
        "gemm" => navrl_policy::linalg::Kernel::Gemm,
        "nalgebra" => navrl_policy::linalg::Kernel::Nalgebra,
        other => anyhow::bail!("unknown --gemm `{other}` (gemm or nalgebra)"),
    };
    navrl_policy::linalg::set_kernel(kernel);
    let arch = b.arch.arch()?;
    let (twin_critic, target_noise) = if b.twin { (true, 0.2) } else { (false, 0.0) };
    let cfg = navrl_policy::DdpgConfig { batch: b.batch, twin_critic, target_noise, ..Default::default() };
    let mut d = navrl_policy::Ddpg::<f32>::new(arch.clone(), cfg, 0);
    let batch = random_batch(&arch, b.batch, 1);
    for _ in 0..20 {
        d.update(&batch);
    }
    let (mut n, t0) = (0u64, Instant::now());
    while t0.elapsed().as_secs_f64() < b.seconds {
        d.update(&batch);
        n += 1;
    }
    let dt = t0.elapsed().as_secs_f64();
    let ups = n as f64 / dt;
    if !b.json {
        println!("variant {} zdim {} latent {} hidden {} batch {} kernel {}", arch.variant.name(), arch.zdim(), arch.latent, arch.hidden, b.batch, b.gemm);
        println!("updates_per_s {ups:.1}");
    }
    println!(
        "{}",
        serde_json::json!({"bench": "learner", "updates_per_s": (ups * 10.0).round() / 10.0, "variant": arch.variant.name(), "zdim": arch.zdim(), "latent": arch.latent, "hidden": arch.hidden, "batch": b.batch, "kernel": b.gemm, "twin_critic": b.twin, "updates": n, "seconds": dt})
    );
    Ok(())
}

fn inference(b: InferenceBench) -> Result<()> {
    use navrl_policy::obs::{raw_state, FrameStack, ObsInput, ScanView};
    let mut policy = match &b.policy {
        Some(p) => {
            let bytes = std::fs::read(p).with_context(|| format!("reading policy {}", p.display()))?;
            navrl_policy::Policy::from_safetensors(&bytes, None).with_context(|| format!("loading policy {}", p.display()))?
        }
        None => {
            let arch = b.arch.arch()?;
            let d = navrl_policy::Ddpg::<f32>::new(arch.clone(), Default::default(), 0);
            navrl_policy::Policy::from_bundle(&d.export_policy(1), Some(&arch))?
        }
    };
    let arch = policy.arch.clone();
    let ranges: Vec<f32> = (0..180).map(|i| 1.0 + (i % 17) as f32 * 0.3).collect();
    let scan = ScanView { angle_min: -std::f32::consts::PI, angle_increment: std::f32::consts::TAU / 180.0, range_min: 0.0, range_max: 6.0, ranges: &ranges };
    let sd = arch.obs.state_dim();
    let mut s = vec![0.0f32; sd];
    let mut z = vec![0.0f32; 2 * sd];
    let mut stack = FrameStack::new(sd);
    let mut lat = Vec::with_capacity(b.decisions);
    let mut full = Vec::with_capacity(b.decisions);
    let mut prev = [0.0f32; 2];
    for k in 0..b.decisions + 2000 {
        let inp = ObsInput { pose: [k as f32 * 1e-3, 2.0, 0.3], velocity: [0.5, 0.1], goal: [9.0, 9.0], scan, prev_action: prev };
        let t0 = Instant::now();
        raw_state(&arch.obs, &inp, &mut s);
        // The decision proper: stack, normalise, encode, act.
        let t1 = Instant::now();
        stack.push(&s, &mut z);
        prev = policy.decide(&z, prev);
        let t2 = Instant::now();
        if k >= 2000 {
            lat.push((t2 - t1).as_nanos() as f64 / 1e3);
            full.push((t2 - t0).as_nanos() as f64 / 1e3);
        }
    }
    full.sort_by(f64::total_cmp);
    let full_p50 = full[full.len() / 2];
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| lat[((lat.len() as f64 * p) as usize).min(lat.len() - 1)];
    let (p50, p99) = (q(0.5), q(0.99));
    if !b.json {
        println!("variant {} zdim {} latent {} hidden {}: {} decisions (raw state from a 180-beam scan included)", arch.variant.name(), arch.zdim(), arch.latent, arch.hidden, lat.len());
        println!("p50_us {p50:.2} p99_us {p99:.2} (with raw-state features from the scan: p50 {full_p50:.2} us)");
    }
    println!(
        "{}",
        serde_json::json!({"bench": "inference", "p50_us": (p50 * 100.0).round() / 100.0, "p99_us": (p99 * 100.0).round() / 100.0, "p50_with_features_us": (full_p50 * 100.0).round() / 100.0, "variant": arch.variant.name(), "zdim": arch.zdim(), "latent": arch.latent, "hidden": arch.hidden, "decisions": lat.len(), "last_action": prev})
    );
    Ok(())
}

async fn replay(b: ReplayBench) -> Result<()> {
    use navrl_proto::{encode, Dims, F32s, Keys, NetConfig, SampleRequest, TableKind, TransitionBatch};
    let arch = navrl_policy::Arch::default();
    let dims = Dims { obs_dim: arch.zdim(), act_dim: arch.adim };
    let keys = Keys::new("bench").map_err(anyhow::Error::msg)?;
    let endpoint = format!("tcp/127.0.0.1:{}", super::common::free_port()?);
    let server_net = NetConfig { mode: Some("peer".into()), listen: vec![endpoint.clone()], ..Default::default() };
    let client_net = NetConfig { mode: Some("peer".into()), listen: vec!["tcp/127.0.0.1:0".into()], connect: vec![endpoint.clone()], ..Default::default() };
    let server = super::common::open_session(&server_net).await?;
    let client = super::common::open_session(&client_net).await?;
    // In memory, no rate limit: the ingest figure is the server's own ceiling.
    let cfg = navrl_replay::ReplayConfig {
        capacity: 100_000,
        limiter: navrl_replay::limiter::LimiterConfig { samples_per_insert: 0.0, min_size: 1, error_buffer: 1e12 },
        stats_interval_ms: 100,
        ..Default::default()
    };
    let (tx, rx) = tokio::sync::watch::channel(Default::default());
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let srv = tokio::spawn(navrl_replay::run(server.clone(), cfg, dims, keys.clone(), "bench".into(), 1, Some(tx), async move {
        let _ = stop_rx.await;
    }));
    tokio::time::sleep(Duration::from_millis(800)).await;
    let publisher = client.declare_publisher(keys.transitions("w0")).congestion_control(zenoh::qos::CongestionControl::Block).await.map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
    let n = b.per_message;
    let (o, a) = (dims.obs_dim, dims.act_dim);
    let mut batch = TransitionBatch {
        worker: "w0".into(),
        epoch: 1,
        floor: 0,
        obs_dim: o as u32,
        act_dim: a as u32,
        seq: vec![0; n],
        policy_version: vec![1; n],
        env_slot: (0..n as u32).collect(),
        step: vec![0; n],
        obs: F32s((0..n * o).map(|i| (i % 97) as f32 * 0.01).collect()),
        next_obs: F32s((0..n * o).map(|i| (i % 89) as f32 * 0.01).collect()),
        action: F32s(vec![0.1; n * a]),
        prev_action: F32s(vec![0.0; n * a]),
        reward: F32s(vec![0.5; n]),
        done: vec![0; n],
        truncated: vec![0; n],
        logp: F32s::default(),
    };
    let message_bytes = encode(&batch).len();
    // Ingest: publish as fast as Zenoh takes it, count what the server stored.
    let start_inserted = rx.borrow().inserted;
    let t0 = Instant::now();
    let mut next = 0u64;
    while t0.elapsed().as_secs_f64() < b.seconds {
        for (k, s) in batch.seq.iter_mut().enumerate() {
            *s = next + k as u64;
        }
        next += n as u64;
        publisher.put(encode(&batch)).await.map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
    }
    // Let the server drain what is in flight, then read its count.
    let mut rx2 = rx.clone();
    let deadline = Instant::now() + Duration::from_secs(5);
    while rx2.borrow().inserted - start_inserted < next && Instant::now() < deadline {
        let _ = tokio::time::timeout(Duration::from_millis(200), rx2.changed()).await;
    }
    let ingest_s = t0.elapsed().as_secs_f64();
    let stored = rx.borrow().inserted - start_inserted;
    let ingest = stored as f64 / ingest_s;

    // Sampling: `inflight` queries outstanding, batches of `batch`.
    let mut lat = vec![];
    let mut set = tokio::task::JoinSet::new();
    let t1 = Instant::now();
    let req = encode(&SampleRequest { batch: b.batch, table: TableKind::Uniform, seed: None, wait_for_inserted: 0 });
    let mut served = 0u64;
    let mut bytes = 0usize;
    loop {
        while set.len() < b.inflight && t1.elapsed().as_secs_f64() < b.seconds {
            let (c, k, r) = (client.clone(), keys.sample(), req.clone());
            set.spawn(async move {
                let t = Instant::now();
                let replies = c.get(&k).payload(r).timeout(Duration::from_secs(5)).await.ok()?;
                let reply = replies.recv_async().await.ok()?;
                let len = reply.result().ok()?.payload().len();
                Some((t.elapsed(), len))
            });
        }
        match set.join_next().await {
            Some(Ok(Some((d, len)))) => {
                served += 1;
                bytes = len;
                lat.push(d.as_secs_f64() * 1e3);
            }
            Some(_) => {}
            None => break,
        }
    }
    let sample_s = t1.elapsed().as_secs_f64();
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| if lat.is_empty() { f64::NAN } else { lat[((lat.len() as f64 * p) as usize).min(lat.len() - 1)] };
    let _ = stop_tx.send(());
    let _ = srv.await;
    super::common::close_session(client).await;
    super::common::close_session(server).await;
    let bps = served as f64 / sample_s;
    if !b.json {
        println!("ingest: {stored} transitions in {ingest_s:.2} s in messages of {n} ({message_bytes} bytes): {ingest:.0} transitions/s");
        println!("sampling: {served} batches of {} ({bytes} bytes) in {sample_s:.2} s with {} in flight: {bps:.0} batches/s, p50 {:.2} ms, p99 {:.2} ms", b.batch, b.inflight, q(0.5), q(0.99));
    }
    println!(
        "{}",
        serde_json::json!({"bench": "replay", "ingest_transitions_per_s": ingest.round(), "per_message": n, "message_bytes": message_bytes, "sample_batches_per_s": bps.round(), "sample_batch": b.batch, "sample_bytes": bytes, "inflight": b.inflight, "sample_p50_ms": (q(0.5) * 1000.0).round() / 1000.0, "sample_p99_ms": (q(0.99) * 1000.0).round() / 1000.0})
    );
    Ok(())
}
