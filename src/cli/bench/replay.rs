//! `navrl bench replay`: the replay server over Zenoh on TCP loopback, ingesting in
//! memory, logged without fsync, and logged with fsync (`navrl replay-server`'s
//! default), then sampling from the last; and the time a snapshot of a full table of
//! the default capacity takes to encode. With `--table prioritized` the server holds a
//! prioritised table and every batch served sends its priorities back, as the learner
//! does.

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
    /// The table kind: uniform (the default) or prioritized.
    #[arg(long, default_value = "uniform")]
    table: String,
    #[arg(long)]
    json: bool,
}

/// How the bench's server keeps what it stores.
#[derive(Clone, Copy, PartialEq)]
enum Keep {
    Memory,
    /// The log written, trusted to the page cache.
    Disk,
    /// The log fsynced before acknowledging: `navrl replay-server`'s default.
    Fsync,
}

struct Ingest {
    acked: u64,
    seconds: f64,
}

/// Publishes for `seconds` as fast as Zenoh takes it, then waits until the server
/// acknowledges everything (its origin watermark): acknowledged is what a worker may
/// forget, so that is the figure.
async fn ingest(client: &zenoh::Session, keys: &navrl_proto::Keys, rx: &tokio::sync::watch::Receiver<navrl_proto::ReplayStats>, batch: &mut navrl_proto::TransitionBatch, seconds: f64) -> Result<Ingest> {
    use navrl_proto::encode;
    let publisher = client.declare_publisher(keys.transitions(&batch.worker)).congestion_control(zenoh::qos::CongestionControl::Block).await.map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
    let n = batch.seq.len() as u64;
    let t0 = Instant::now();
    let mut next = 0u64;
    while t0.elapsed().as_secs_f64() < seconds {
        for (k, s) in batch.seq.iter_mut().enumerate() {
            *s = next + k as u64;
        }
        next += n;
        publisher.put(encode(&*batch)).await.map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
    }
    let watermark = |st: &navrl_proto::ReplayStats| st.origins.iter().find(|o| o.worker == batch.worker && o.epoch == batch.epoch).map_or(0, |o| o.watermark);
    let mut rx = rx.clone();
    let deadline = Instant::now() + Duration::from_secs(10);
    while watermark(&rx.borrow()) < next && Instant::now() < deadline {
        let _ = tokio::time::timeout(Duration::from_millis(50), rx.changed()).await;
    }
    let acked = watermark(&rx.borrow());
    Ok(Ingest { acked, seconds: t0.elapsed().as_secs_f64() })
}

pub async fn run(b: ReplayBench) -> Result<()> {
    use navrl_proto::{encode, Dims, F32s, Keys, NetConfig, TransitionBatch};
    let arch = navrl_policy::Arch::default();
    let dims = Dims { obs_dim: arch.zdim(), act_dim: arch.adim };
    let keys = Keys::new("bench").map_err(anyhow::Error::msg)?;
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
        ..Default::default()
    };
    let message_bytes = encode(&batch).len();
    let mut rates = vec![];
    let mut sampled = None;
    // The default (fsync) last: its server also serves the sampling phase.
    for keep in [Keep::Memory, Keep::Disk, Keep::Fsync] {
        let dir = tempfile::tempdir()?;
        let endpoint = format!("tcp/127.0.0.1:{}", crate::cli::common::free_port()?);
        let server_net = NetConfig { mode: Some("peer".into()), listen: vec![endpoint.clone()], ..Default::default() };
        let client_net = NetConfig { mode: Some("peer".into()), listen: vec!["tcp/127.0.0.1:0".into()], connect: vec![endpoint.clone()], ..Default::default() };
        let server = crate::cli::common::open_session(&server_net).await?;
        let client = crate::cli::common::open_session(&client_net).await?;
        // No rate limit: the ingest figure is the server's own ceiling.
        let cfg = navrl_replay::ReplayConfig {
            capacity: 100_000,
            limiter: navrl_replay::limiter::LimiterConfig { samples_per_insert: 0.0, min_size: 1, error_buffer: 1e12 },
            stats_interval_ms: 100,
            data_dir: (keep != Keep::Memory).then(|| dir.path().to_path_buf()),
            fsync: keep == Keep::Fsync,
            table: b.table.clone(),
            ..Default::default()
        };
        let kind = cfg.table_kind().map_err(anyhow::Error::msg)?;
        anyhow::ensure!(kind != navrl_proto::TableKind::Fifo, "bench replay samples a uniform or prioritized table, not fifo");
        let (tx, rx) = tokio::sync::watch::channel(Default::default());
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let srv = tokio::spawn(navrl_replay::run(server.clone(), cfg, dims, keys.clone(), "bench".into(), 1, Some(tx), async move {
            let _ = stop_rx.await;
        }));
        tokio::time::sleep(Duration::from_millis(800)).await;
        let got = ingest(&client, &keys, &rx, &mut batch, b.seconds).await?;
        rates.push(got.acked as f64 / got.seconds);
        if !b.json {
            let what = match keep {
                Keep::Memory => "in memory",
                Keep::Disk => "logged, no fsync",
                Keep::Fsync => "logged and fsynced (the default)",
            };
            println!("ingest {what}: {} transitions acknowledged in {:.2} s in messages of {n} ({message_bytes} bytes): {:.0} transitions/s", got.acked, got.seconds, got.acked as f64 / got.seconds);
        }
        if keep == Keep::Fsync {
            sampled = Some(sample(&client, &keys, &b, kind).await?);
        }
        let _ = stop_tx.send(());
        let _ = srv.await;
        crate::cli::common::close_session(client).await;
        crate::cli::common::close_session(server).await;
        batch.epoch += 1;
    }
    let s = sampled.expect("the fsync phase samples");
    let snap = snapshot(&batch);
    if !b.json {
        println!("snapshot of a full default table: {} items, {} bytes, encoded in {:.0} ms on the server's loop", snap.items, snap.bytes, snap.ms);
        println!("sampling: {} batches of {} ({} bytes) in {:.2} s with {} in flight: {:.0} batches/s, p50 {:.2} ms, p99 {:.2} ms", s.served, b.batch, s.bytes, s.seconds, b.inflight, s.per_s, s.p50_ms, s.p99_ms);
    }
    println!(
        "{}",
        serde_json::json!({"bench": "replay", "table": b.table, "ingest_transitions_per_s": rates[2].round(), "ingest_no_fsync_per_s": rates[1].round(), "ingest_memory_per_s": rates[0].round(), "fsync_cost": ((1.0 - rates[2] / rates[1]) * 1000.0).round() / 1000.0, "per_message": n, "message_bytes": message_bytes, "sample_batches_per_s": s.per_s.round(), "sample_batch": b.batch, "sample_bytes": s.bytes, "inflight": b.inflight, "sample_p50_ms": (s.p50_ms * 1000.0).round() / 1000.0, "sample_p99_ms": (s.p99_ms * 1000.0).round() / 1000.0, "snapshot_items": snap.items, "snapshot_bytes": snap.bytes, "snapshot_encode_ms": snap.ms.round()})
    );
    Ok(())
}

struct Snapshot {
    items: usize,
    bytes: usize,
    ms: f64,
}

/// Encodes a snapshot of a table of the default capacity, full: the pause a snapshot
/// costs the replay server's loop (the body is then written on a blocking thread).
fn snapshot(batch: &navrl_proto::TransitionBatch) -> Snapshot {
    use navrl_replay::{dedup::Origins, limiter::RateLimiter, persist::Persistence, table::Table};
    let cap = navrl_replay::ReplayConfig::default().capacity;
    let mut t = Table::new(batch.obs_dim as usize, batch.act_dim as usize, cap, false);
    while t.len() < cap {
        for k in 0..batch.len() {
            t.push_from(batch, k, 0);
        }
    }
    let t0 = Instant::now();
    let body = Persistence::encode_parts(&t, &Origins::default(), &RateLimiter::new(Default::default()), 0);
    Snapshot { items: t.len(), bytes: body.len(), ms: t0.elapsed().as_secs_f64() * 1000.0 }
}

struct Sampled {
    served: u64,
    bytes: usize,
    seconds: f64,
    per_s: f64,
    p50_ms: f64,
    p99_ms: f64,
}

/// `inflight` sample queries outstanding for `seconds`, batches of `batch`; from a
/// prioritised table each reply's keys go back as a priority update.
async fn sample(client: &zenoh::Session, keys: &navrl_proto::Keys, b: &ReplayBench, table: navrl_proto::TableKind) -> Result<Sampled> {
    use navrl_proto::{decode_unvalidated, encode, F32s, PriorityUpdate, SampleBatch, SampleRequest, TableKind};
    let prioritized = table == TableKind::Prioritized;
    let priorities = match prioritized {
        true => Some(client.declare_publisher(keys.priorities()).congestion_control(zenoh::qos::CongestionControl::Drop).await.map_err(|e| anyhow::anyhow!("zenoh: {e}"))?),
        false => None,
    };
    let mut lat = vec![];
    let mut set = tokio::task::JoinSet::new();
    let t1 = Instant::now();
    let req = encode(&SampleRequest { batch: b.batch, table, seed: None, wait_for_inserted: 0 });
    let mut served = 0u64;
    let mut bytes = 0usize;
    loop {
        while set.len() < b.inflight && t1.elapsed().as_secs_f64() < b.seconds {
            let (c, k, r) = (client.clone(), keys.sample(), req.clone());
            set.spawn(async move {
                let t = Instant::now();
                let replies = c.get(&k).payload(r).timeout(Duration::from_secs(5)).await.ok()?;
                let reply = replies.recv_async().await.ok()?;
                let payload = reply.result().ok()?.payload().to_bytes();
                let took = t.elapsed();
                // The keys, for the priority update, decoded after the latency is taken.
                let key = if prioritized { decode_unvalidated::<SampleBatch>(&payload).ok()?.key } else { vec![] };
                Some((took, payload.len(), key))
            });
        }
        match set.join_next().await {
            Some(Ok(Some((d, len, key)))) => {
                served += 1;
                bytes = len;
                lat.push(d.as_secs_f64() * 1e3);
                if let (Some(p), false) = (&priorities, key.is_empty()) {
                    let priority = F32s(key.iter().map(|k| (k % 7) as f32 * 0.5).collect());
                    p.put(encode(&PriorityUpdate { key, priority })).await.map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
                }
            }
            Some(_) => {}
            None => break,
        }
    }
    let seconds = t1.elapsed().as_secs_f64();
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| if lat.is_empty() { f64::NAN } else { lat[((lat.len() as f64 * p) as usize).min(lat.len() - 1)] };
    Ok(Sampled { served, bytes, seconds, per_s: served as f64 / seconds, p50_ms: q(0.5), p99_ms: q(0.99) })
}
