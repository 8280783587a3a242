//! `navrl bench replay`: the replay server over Zenoh on TCP loopback.

use anyhow::Result;
use clap::Args;
use std::time::{Duration, Instant};

#[derive(Args)]
pub struct ReplayBench {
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

pub async fn run(b: ReplayBench) -> Result<()> {
    use navrl_proto::{encode, Dims, F32s, Keys, NetConfig, SampleRequest, TableKind, TransitionBatch};
    let arch = navrl_policy::Arch::default();
    let dims = Dims { obs_dim: arch.zdim(), act_dim: arch.adim };
    let keys = Keys::new("bench").map_err(anyhow::Error::msg)?;
    let endpoint = format!("tcp/127.0.0.1:{}", crate::cli::common::free_port()?);
    let server_net = NetConfig { mode: Some("peer".into()), listen: vec![endpoint.clone()], ..Default::default() };
    let client_net = NetConfig { mode: Some("peer".into()), listen: vec!["tcp/127.0.0.1:0".into()], connect: vec![endpoint.clone()], ..Default::default() };
    let server = crate::cli::common::open_session(&server_net).await?;
    let client = crate::cli::common::open_session(&client_net).await?;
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
    crate::cli::common::close_session(client).await;
    crate::cli::common::close_session(server).await;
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
