//! The replay server on Zenoh.
//!
//! - transitions arrive on `navrl/<run>/transitions/*` (a bounded FIFO handler: when
//!   it is full, Zenoh's reader waits, which is the backpressure a publisher with
//!   `CongestionControl::Block` expects);
//! - sample requests arrive on the `navrl/<run>/replay/sample` queryable; one that
//!   cannot be answered yet waits (rate limiter, lockstep, empty table) up to
//!   `query_wait_ms`, then is finalised with an error reply so the asker never hangs;
//!   one that can never be answered is refused at once; at most `query_limit` wait,
//!   and every waiting one is tried, not only the oldest;
//! - priority updates for a prioritised table arrive on `navrl/<run>/replay/priorities`
//!   (a ring handler: under load the oldest are dropped, priorities are advice);
//! - stats go out on `navrl/<run>/stats/replay/<id>` every `stats_interval_ms` (and
//!   whenever flow control flips): workers read `accepting` and their origin's
//!   watermark from them, and the watermark is what the log has committed to disk;
//! - a liveliness token on `navrl/<run>/alive/replay/<id>`; workers' tokens are
//!   watched so that a cluster's hub logs who joins and who leaves (or dies).

use crate::persist::Persistence;
use crate::state::{Offer, ReplayConfig, ReplayState};
use anyhow::Context;
use navrl_proto::{decode, encode, Dims, Keys, PriorityUpdate, ReplayStats, SampleRequest, Stats};
use std::collections::{BTreeMap, VecDeque};
use std::future::Future;
use std::time::{Duration, Instant};
use tokio::sync::watch;
use zenoh::handlers::{FifoChannel, RingChannel};
use zenoh::qos::CongestionControl;
use zenoh::query::Query;

/// What the embedding process can watch while the server runs.
#[derive(Clone)]
pub struct ReplayHandle {
    pub stats: watch::Receiver<ReplayStats>,
}

/// Logs the first occurrences of each problem, then every power of two.
fn noisy(counts: &mut BTreeMap<&'static str, u64>, key: &'static str) -> bool {
    let c = counts.entry(key).or_insert(0);
    *c += 1;
    c.is_power_of_two()
}

/// Runs the server on `session` until `shutdown` resolves; a clean stop flushes the
/// log and writes a final snapshot, so nothing accepted is lost.
pub async fn run(
    session: zenoh::Session,
    cfg: ReplayConfig,
    dims: Dims,
    keys: Keys,
    id: String,
    seed: u64,
    stats_tx: Option<watch::Sender<ReplayStats>>,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<ReplayStats> {
    let (mut state, report) = ReplayState::open(cfg.clone(), dims, seed).map_err(anyhow::Error::msg).context("opening the replay state")?;
    if report.snapshot_items + report.log_records > 0 {
        tracing::info!("replay: restored {} items from the snapshot and {} log records", report.snapshot_items, report.log_records);
    }
    for p in &report.problems {
        tracing::error!("replay: {p}");
    }
    let z = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
    let subscriber = session.declare_subscriber(keys.transitions_all()).with(FifoChannel::new(4096)).await.map_err(z)?;
    let priorities = session.declare_subscriber(keys.priorities()).with(RingChannel::new(1024)).await.map_err(z)?;
    let queryable = session.declare_queryable(keys.sample()).with(FifoChannel::new(1024)).await.map_err(z)?;
    // Stats are periodic: dropping one under congestion is harmless, blocking on a slow
    // subscriber could stall this loop and, through Zenoh's backpressure, the workers.
    let stats_pub = session.declare_publisher(keys.stats("replay", &id)).congestion_control(CongestionControl::Drop).await.map_err(z)?;
    let _token = session.liveliness().declare_token(keys.alive("replay", &id)).await.map_err(z)?;
    let workers_alive = session.liveliness().declare_subscriber(keys.alive_role("worker")).history(true).with(FifoChannel::new(256)).await.map_err(z)?;
    tracing::info!("replay server {id} up: table {} x {}, run {}", cfg.table, cfg.capacity, keys.run());

    let mut waiting: VecDeque<(Query, SampleRequest, Instant)> = VecDeque::new();
    // Acknowledgements follow the log's commits.
    let mut durable_tick = tokio::time::interval(Duration::from_millis(cfg.commit_interval_ms.clamp(5, 100)));
    let mut stats_tick = tokio::time::interval(Duration::from_millis(cfg.stats_interval_ms.max(10)));
    let mut snap_tick = tokio::time::interval(Duration::from_secs(cfg.snapshot_interval_s.max(1)));
    snap_tick.tick().await;
    let mut snap_job: Option<tokio::task::JoinHandle<Result<(), crate::persist::PersistError>>> = None;
    let mut warned: BTreeMap<&'static str, u64> = BTreeMap::new();
    let mut was_accepting = true;
    let wait = Duration::from_millis(cfg.query_wait_ms);
    tokio::pin!(shutdown);

    loop {
        tokio::select! {
            biased;
            _ = &mut shutdown => break,
            r = subscriber.recv_async() => {
                let Ok(sample) = r else { break };
                let bytes = sample.payload().to_bytes();
                let from = Keys::last_chunk(sample.key_expr().as_str());
                if let Offer::Rejected(e) = state.offer(Some(from), &bytes) {
                    if noisy(&mut warned, e.reason()) {
                        tracing::warn!("replay: refused transitions on {}: {e} ({} so far)", sample.key_expr(), warned[e.reason()]);
                    }
                }
                serve_waiting(&mut state, &mut waiting).await;
            }
            r = priorities.recv_async() => {
                let Ok(sample) = r else { break };
                let refused = match decode::<PriorityUpdate>(&sample.payload().to_bytes(), &dims) {
                    Ok(u) => state.prioritize(&u).err().map(|why| ("priorities_unused", why)),
                    Err(e) => {
                        state.reject(&e);
                        Some(("bad_priorities", e.to_string()))
                    }
                };
                if let Some((key, why)) = refused {
                    if noisy(&mut warned, key) {
                        tracing::warn!("replay: refused a priority update on {}: {why} ({} so far)", sample.key_expr(), warned[key]);
                    }
                }
            }
            r = queryable.recv_async() => {
                let Ok(query) = r else { break };
                let req = match query.payload().map(|p| decode::<SampleRequest>(&p.to_bytes(), &dims)) {
                    Some(Ok(req)) => req,
                    Some(Err(e)) => {
                        state.reject(&e);
                        if noisy(&mut warned, "bad_request") {
                            tracing::warn!("replay: bad sample request: {e}");
                        }
                        let _ = query.reply_err(format!("bad sample request: {e}")).await;
                        continue;
                    }
                    None => {
                        let _ = query.reply_err("sample request without payload").await;
                        continue;
                    }
                };
                if let Some(why) = state.impossible(&req) {
                    *state.rejected.entry("impossible_request").or_insert(0) += 1;
                    if noisy(&mut warned, "impossible_request") {
                        tracing::warn!("replay: refused a sample request: {why}");
                    }
                    let _ = query.reply_err(format!("impossible sample request: {why}")).await;
                    continue;
                }
                if waiting.len() >= cfg.query_limit {
                    *state.rejected.entry("queries_full").or_insert(0) += 1;
                    let _ = query.reply_err(format!("{} sample requests already waiting", waiting.len())).await;
                    continue;
                }
                waiting.push_back((query, req, Instant::now()));
                serve_waiting(&mut state, &mut waiting).await;
            }
            r = workers_alive.recv_async() => {
                let Ok(s) = r else { break };
                let worker = Keys::last_chunk(s.key_expr().as_str());
                if s.kind() == zenoh::sample::SampleKind::Put {
                    tracing::info!("replay: worker {worker} joined");
                } else {
                    tracing::warn!("replay: worker {worker} left (liveliness token gone)");
                }
            }
            _ = durable_tick.tick() => state.refresh_durable(),
            _ = stats_tick.tick() => {
                state.tick(now_ms());
                state.refresh_durable();
                // Finalise queries that waited too long: the asker gets an answer, not a hang.
                let mut k = 0;
                while k < waiting.len() {
                    if waiting[k].2.elapsed() <= wait {
                        k += 1;
                        continue;
                    }
                    let (q, req, _) = waiting.remove(k).unwrap();
                    let _ = q.reply_err(format!("no batch of {} within {} ms (table {}, limiter holding)", req.batch, wait.as_millis(), state.table.len())).await;
                }
                let st = state.stats();
                was_accepting = st.accepting;
                publish_stats(&stats_pub, st, &stats_tx).await;
            }
            _ = snap_tick.tick() => {
                if snap_job.as_ref().is_some_and(|j| !j.is_finished()) {
                    continue;
                }
                if let Some(j) = snap_job.take() {
                    snapshot_result(&mut state, j.await);
                }
                if let Some((g, body)) = state.snapshot_body() {
                    let dir = state.persist.as_ref().unwrap().dir().to_path_buf();
                    snap_job = Some(tokio::task::spawn_blocking(move || Persistence::write_snapshot(&dir, g, &body)));
                }
            }
        }
        // Flow control flips are published at once, not at the next tick.
        if state.accepting() != was_accepting {
            was_accepting = state.accepting();
            publish_stats(&stats_pub, state.stats(), &stats_tx).await;
        }
    }

    // Clean stop: nothing accepted may be lost.
    if let Some(j) = snap_job.take() {
        snapshot_result(&mut state, j.await);
    }
    for (q, _, _) in waiting.drain(..) {
        let _ = q.reply_err("replay server shutting down").await;
    }
    if let Err(e) = state.sync() {
        tracing::error!("replay: the log could not commit its last records: {e}; they are not acknowledged");
    }
    if let Some((g, body)) = state.snapshot_body() {
        let dir = state.persist.as_ref().unwrap().dir().to_path_buf();
        let r = tokio::task::spawn_blocking(move || Persistence::write_snapshot(&dir, g, &body)).await;
        if snapshot_result(&mut state, r) {
            tracing::info!("replay: final snapshot written ({} items)", state.table.len());
        }
    }
    let _ = state.sync();
    if state.table.is_prioritized() {
        tracing::info!("replay: {} priorities set, {} for items already overwritten", state.priorities_applied, state.priorities_stale);
    }
    let st = state.stats();
    publish_stats(&stats_pub, st.clone(), &stats_tx).await;
    Ok(st)
}

fn now_ms() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis() as u64).unwrap_or(0)
}

/// Counts and logs a failed snapshot; true when it was written.
fn snapshot_result(state: &mut ReplayState, r: Result<Result<(), crate::persist::PersistError>, tokio::task::JoinError>) -> bool {
    match r {
        Ok(Ok(())) => true,
        Ok(Err(e)) => {
            state.snapshot_failed(&e.to_string());
            false
        }
        Err(e) => {
            state.snapshot_failed(&format!("the snapshot task failed: {e}"));
            false
        }
    }
}

async fn publish_stats(p: &zenoh::pubsub::Publisher<'_>, mut st: ReplayStats, tx: &Option<watch::Sender<ReplayStats>>) {
    st.presence = navrl_proto::Presence::of_process();
    let st = Stats::Replay(st);
    if let Err(e) = p.put(encode(&st)).await {
        tracing::debug!("replay: stats publish failed: {e}");
    }
    if let (Some(tx), Stats::Replay(st)) = (tx, st) {
        let _ = tx.send(st);
    }
}

/// Answers every waiting query the state allows, oldest first: one that cannot be
/// answered yet does not hold back the others.
async fn serve_waiting(state: &mut ReplayState, waiting: &mut VecDeque<(Query, SampleRequest, Instant)>) {
    let mut k = 0;
    while k < waiting.len() {
        let Some(batch) = state.try_sample(&waiting[k].1) else {
            k += 1;
            continue;
        };
        let (q, _, _) = waiting.remove(k).unwrap();
        let ke = q.key_expr().clone();
        if let Err(e) = q.reply(ke, encode(&batch)).await {
            tracing::debug!("replay: reply failed: {e}");
        }
        // Dropping `q` finalises the query.
    }
}
