//! The rollout worker on Zenoh.
//!
//! Two halves: the environment loop runs on its own thread (it is CPU-bound), the
//! Zenoh side on the async runtime. Between them:
//! - a bounded channel of transition batches (env -> network): when the network side
//!   falls behind, the environment loop blocks instead of piling up memory;
//! - a watch channel of policies (network -> env): the env loop picks the newest up
//!   at its next step;
//! - `Control`: atomics for stop, pause (unacknowledged buffer full, or the replay
//!   server holding inserts back) and counters for stats.
//!
//! Delivery is exactly once end to end: every published batch stays in a bounded
//! buffer until the replay server's stats show its origin's watermark past it. If the
//! replay server goes away (its liveliness token disappears) nothing is published;
//! when it comes back, or when the watermark stalls, the unacknowledged batches are
//! sent again and the server's dedup drops what it already has.

use crate::rollout::{Rollout, RolloutConfig, RolloutCut};
use anyhow::Context;
use navrl_policy::{Arch, Bundle, Policy};
use navrl_proto::cuts::Cuts;
use navrl_proto::{decode, encode, Dims, Keys, Stats, TransitionBatch, Weights, WorkerStats};
use navrl_sim::EnvConfig;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::future::Future;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};
use zenoh::handlers::{FifoChannel, RingChannel};
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorkerConfig {
    /// Transitions per published message.
    pub publish_every: usize,
    /// Most unacknowledged transitions kept for resending; the env loop pauses beyond it.
    pub buffer_limit: usize,
    /// Resend unacknowledged batches after the watermark stalls this long (ms).
    pub resend_after_ms: u64,
    /// On stop, wait at most this long (ms) for the replay server to acknowledge what is
    /// outstanding, resending when it stalls.
    pub drain_ms: u64,
    pub stats_interval_ms: u64,
    /// Lockstep: env steps per environment per weights version (0: free running).
    pub lockstep_steps: u64,
    /// Stop after this many environment steps (0: run until told to stop).
    pub max_env_steps: u64,
    /// The replay server whose stats (acknowledgements, flow control) this worker
    /// takes, while its liveliness token is up; other publishers are ignored.
    pub replay_id: String,
    /// Lockstep: where to write this worker's part of each cut (set by `navrl train`).
    #[serde(skip)]
    pub cuts: Option<Cuts>,
    /// Lockstep resume: the cut file to continue from (set by `navrl train`).
    #[serde(skip)]
    pub restore: Option<PathBuf>,
}

impl Default for WorkerConfig {
    fn default() -> Self {
        WorkerConfig { publish_every: 128, buffer_limit: 100_000, resend_after_ms: 4_000, drain_ms: 10_000, stats_interval_ms: 1_000, lockstep_steps: 0, max_env_steps: 0, replay_id: "replay-0".into(), cuts: None, restore: None }
    }
}

/// Shared between the env thread and the network side.
#[derive(Default)]
pub struct Control {
    pub stop: AtomicBool,
    pub paused: AtomicBool,
    pub env_steps: AtomicU64,
    pub episodes: AtomicU64,
    /// Success rate and mean return of recent episodes, as f32 bits.
    pub success_bits: AtomicU64,
    pub return_bits: AtomicU64,
    pub policy_version: AtomicU64,
}

/// What a worker did, when it stops.
#[derive(Clone, Debug, Default)]
pub struct WorkerSummary {
    pub stats: WorkerStats,
    /// Transitions produced (every seq handed out).
    pub produced: u64,
    /// Transitions the replay server stored (`stats.acknowledged`).
    pub acknowledged: u64,
    /// Transitions it refused for invalid content (`stats.refused`).
    pub refused: u64,
}

/// The replay server's word on this worker's origin.
#[derive(Clone, Debug, Default)]
struct Acks {
    /// Every seq below it is resolved (stored, refused or lost): the buffer may drop it.
    watermark: u64,
    refused: u64,
    lost: u64,
    /// Stored for good: the most the server has reported (a restarted server without
    /// its data counts again from the worker's floor).
    stored: u64,
}

impl Acks {
    fn acknowledged(&self) -> u64 {
        self.stored
    }

    /// Takes in the origin's stats; logs refusals not seen before.
    fn update(&mut self, id: &str, o: &navrl_proto::OriginStats) -> bool {
        if o.refused > self.refused {
            let fresh = o.refused - self.refused;
            for r in o.refusals.iter().filter(|r| r.last >= self.watermark) {
                tracing::warn!("worker {id}: replay server refused {} transitions (seq {}..={}): {}", r.count, r.first, r.last, r.reason);
            }
            tracing::warn!("worker {id}: {fresh} transitions refused ({} so far); they are not acknowledged", o.refused);
        }
        let moved = o.watermark > self.watermark;
        self.watermark = self.watermark.max(o.watermark);
        self.refused = self.refused.max(o.refused);
        self.lost = o.lost;
        self.stored = self.stored.max(o.watermark.saturating_sub(o.refused + o.lost));
        moved
    }
}

struct Pending {
    first: u64,
    last: u64,
    payload: Vec<u8>,
    sent_at: Option<Instant>,
}

/// Runs a worker on `session` until `shutdown` resolves (or `max_env_steps`).
#[allow(clippy::too_many_arguments)]
pub async fn run(
    session: zenoh::Session,
    cfg: WorkerConfig,
    rollout_cfg: RolloutConfig,
    env_cfg: EnvConfig,
    arch: Arch,
    keys: Keys,
    id: String,
    epoch: u64,
    seed: u64,
    stream: (u64, u64),
    trust: navrl_proto::Trust,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<WorkerSummary> {
    navrl_proto::messages::check_id("worker id", &id).map_err(anyhow::Error::msg)?;
    let dims = Dims { obs_dim: arch.zdim(), act_dim: arch.adim };
    let mut rollout = Rollout::new(rollout_cfg, env_cfg, &arch, &id, epoch, seed, stream.0, stream.1).context("building the worker's environments")?;
    if let Some(p) = &cfg.restore {
        let cut: RolloutCut = serde_json::from_slice(&std::fs::read(p).with_context(|| format!("reading {}", p.display()))?).with_context(|| format!("decoding the cut {}", p.display()))?;
        rollout.restore(cut).map_err(anyhow::Error::msg).with_context(|| format!("restoring worker {id} from {}", p.display()))?;
        tracing::info!("worker {id}: continuing from {} at {} env steps", p.display(), rollout.env_steps);
    }
    // A restored worker keeps its origin: the replay server's dedup state is its.
    let epoch = rollout.epoch;
    let restored_seq = rollout.next_seq;
    let z = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
    let publisher = session.declare_publisher(keys.transitions(&id)).congestion_control(CongestionControl::Block).await.map_err(z)?;
    let stats_pub = session.declare_publisher(keys.stats("worker", &id)).congestion_control(CongestionControl::Drop).await.map_err(z)?;
    // Ring handlers never push back on Zenoh: only the newest weights and replay stats
    // matter, and a blocked reader here must not stall the links (see docs/architecture.md).
    let weights_sub = session.declare_subscriber(keys.weights()).with(RingChannel::new(2)).await.map_err(z)?;
    // Only the configured replay server's stats and token count.
    let replay_stats = session.declare_subscriber(keys.stats("replay", &cfg.replay_id)).with(RingChannel::new(4)).await.map_err(z)?;
    let replay_alive = session.liveliness().declare_subscriber(keys.alive("replay", &cfg.replay_id)).history(true).with(FifoChannel::new(64)).await.map_err(z)?;
    let _token = session.liveliness().declare_token(keys.alive("worker", &id)).await.map_err(z)?;

    let ctl = Arc::new(Control::default());
    let (policy_tx, policy_rx) = watch::channel::<Option<Policy>>(None);
    let (batch_tx, mut batch_rx) = mpsc::channel::<TransitionBatch>(8);
    let env_ctl = ctl.clone();
    let env_cfg = cfg.clone();
    let env = std::thread::Builder::new()
        .name(format!("env-{id}"))
        .spawn(move || env_loop(rollout, env_cfg, env_ctl, policy_rx, batch_tx))
        .context("starting the environment thread")?;

    // Late joiner: ask the learner for its latest weights right away.
    let mut current_version = 0u64;
    let mut newest_seen = 0u64;
    let mut weights_refused = 0u64;
    let mut implausible_stats = 0u64;
    if let Ok(replies) = session.get(keys.weights()).timeout(Duration::from_secs(2)).await {
        while let Ok(r) = replies.recv_async().await {
            if let Ok(s) = r.result() {
                adopt(&s.payload().to_bytes(), &dims, &arch, &trust, &mut current_version, &mut newest_seen, &policy_tx, &mut weights_refused);
            }
        }
    }

    let mut unacked: VecDeque<Pending> = VecDeque::new();
    let mut unacked_items = 0usize;
    let (mut sent, mut resent, mut produced) = (0u64, 0u64, restored_seq);
    let mut acks = Acks::default();
    let mut replay_up = false;
    let mut accepting = true;
    let mut last_progress = Instant::now();
    let mut stats_tick = tokio::time::interval(Duration::from_millis(cfg.stats_interval_ms.max(50)));
    let t0 = Instant::now();
    let resend_after = Duration::from_millis(cfg.resend_after_ms);
    let mut env_done = false;
    tokio::pin!(shutdown);

    loop {
        tokio::select! {
            _ = &mut shutdown, if !env_done => {
                ctl.stop.store(true, Ordering::Relaxed);
                env_done = true;
            }
            b = batch_rx.recv() => {
                let Some(mut b) = b else {
                    // The env thread ended (stopped or reached max_env_steps).
                    break;
                };
                produced = produced.max(b.seq.last().map(|s| s + 1).unwrap_or(produced));
                // Everything below the oldest batch still held was acknowledged and dropped.
                b.floor = unacked.front().map(|p| p.first).unwrap_or(b.seq[0]);
                let p = Pending { first: b.seq[0], last: *b.seq.last().unwrap(), payload: encode(&b), sent_at: None };
                unacked_items += b.len();
                unacked.push_back(p);
                if replay_up {
                    let p = unacked.back_mut().unwrap();
                    if publisher.put(p.payload.clone()).await.is_ok() {
                        p.sent_at = Some(Instant::now());
                        sent += p.last - p.first + 1;
                    }
                }
            }
            w = weights_sub.recv_async() => {
                if let Ok(s) = w {
                    adopt(&s.payload().to_bytes(), &dims, &arch, &trust, &mut current_version, &mut newest_seen, &policy_tx, &mut weights_refused);
                }
            }
            a = replay_alive.recv_async() => {
                if let Ok(s) = a {
                    let up = s.kind() == SampleKind::Put;
                    if up && !replay_up {
                        tracing::info!("worker {id}: replay server {} up; sending {} unacknowledged transitions", Keys::last_chunk(s.key_expr().as_str()), unacked_items);
                        let (n, first) = resend(&publisher, &mut unacked).await;
                        resent += n.saturating_sub(first);
                        sent += first;
                        last_progress = Instant::now();
                    } else if !up && replay_up {
                        tracing::warn!("worker {id}: replay server gone; buffering (up to {} transitions)", cfg.buffer_limit);
                    }
                    replay_up = up;
                }
            }
            r = replay_stats.recv_async() => {
                let Ok(s) = r else { continue };
                let Ok(Stats::Replay(st)) = decode::<Stats>(&s.payload().to_bytes(), &dims) else { continue };
                if !replay_up {
                    continue;
                }
                let mine = st.origins.iter().find(|o| o.worker == id && o.epoch == epoch);
                if let Some(o) = mine.filter(|o| !plausible(o, produced)) {
                    implausible_stats += 1;
                    if implausible_stats.is_power_of_two() {
                        tracing::warn!("worker {id}: ignored replay stats acknowledging {} with only {produced} produced ({implausible_stats} so far)", o.watermark);
                    }
                    continue;
                }
                accepting = st.accepting;
                if let Some(o) = mine {
                    if acks.update(&id, o) {
                        last_progress = Instant::now();
                    }
                }
                let watermark = acks.watermark;
                while unacked.front().is_some_and(|p| p.last < watermark) {
                    let p = unacked.pop_front().unwrap();
                    unacked_items -= (p.last - p.first + 1) as usize;
                }
            }
            _ = stats_tick.tick() => {
                // Stalled watermark with data outstanding: send it again (dedup makes it safe).
                if replay_up && accepting && !unacked.is_empty() && last_progress.elapsed() > resend_after {
                    let (n, first) = resend(&publisher, &mut unacked).await;
                    resent += n.saturating_sub(first);
                    sent += first;
                    last_progress = Instant::now();
                }
                let st = worker_stats(&id, epoch, &ctl, (sent, resent, &acks), unacked_items, (current_version, newest_seen, weights_refused), t0);
                let _ = stats_pub.put(encode(&Stats::Worker(st))).await;
            }
        }
        let pause = unacked_items >= cfg.buffer_limit || !accepting;
        ctl.paused.store(pause, Ordering::Relaxed);
    }

    // Give the replay server a moment to acknowledge what is outstanding (a durable
    // acknowledgement can trail the insert by a group commit, or more under load).
    let deadline = Instant::now() + Duration::from_millis(cfg.drain_ms);
    while !unacked.is_empty() && replay_up && Instant::now() < deadline {
        if let Ok(Ok(s)) = tokio::time::timeout(Duration::from_millis(200), replay_stats.recv_async()).await {
            if let Ok(Stats::Replay(st)) = decode::<Stats>(&s.payload().to_bytes(), &dims) {
                if let Some(o) = st.origins.iter().find(|o| o.worker == id && o.epoch == epoch && plausible(o, produced)) {
                    if acks.update(&id, o) {
                        last_progress = Instant::now();
                    }
                }
            }
        }
        if last_progress.elapsed() > resend_after {
            tracing::info!("worker {id}: stopping; resending {unacked_items} unacknowledged transitions (watermark {} stalled {:?})", acks.watermark, last_progress.elapsed());
            let (n, first) = resend(&publisher, &mut unacked).await;
            resent += n.saturating_sub(first);
            sent += first;
            last_progress = Instant::now();
        }
        while unacked.front().is_some_and(|p| p.last < acks.watermark) {
            let p = unacked.pop_front().unwrap();
            unacked_items -= (p.last - p.first + 1) as usize;
        }
    }
    env.join().map_err(|_| anyhow::anyhow!("worker {id}: the environment thread panicked"))?;
    let stats = worker_stats(&id, epoch, &ctl, (sent, resent, &acks), unacked_items, (current_version, newest_seen, weights_refused), t0);
    let _ = stats_pub.put(encode(&Stats::Worker(stats.clone()))).await;
    if unacked_items > 0 {
        tracing::warn!("worker {id}: stopping with {unacked_items} transitions unacknowledged");
    }
    Ok(WorkerSummary { stats, produced, acknowledged: acks.acknowledged(), refused: acks.refused })
}

/// Sends every unacknowledged batch again; returns (batches' transitions, of which first sends).
async fn resend(publisher: &zenoh::pubsub::Publisher<'_>, unacked: &mut VecDeque<Pending>) -> (u64, u64) {
    let (mut n, mut first) = (0, 0);
    for p in unacked.iter_mut() {
        if publisher.put(p.payload.clone()).await.is_ok() {
            let k = p.last - p.first + 1;
            n += k;
            if p.sent_at.is_none() {
                first += k;
            }
            p.sent_at = Some(Instant::now());
        }
    }
    (n, first)
}

/// An acknowledgement no honest replay server sends: more than was produced, or more
/// refused or lost than acknowledged.
fn plausible(o: &navrl_proto::OriginStats, produced: u64) -> bool {
    o.watermark <= produced && o.refused.saturating_add(o.lost) <= o.watermark
}

/// Checks and installs new weights; anything not newer, unsigned or forged, malformed
/// or mismatched is refused with a log line and a count, and the current policy stays.
#[allow(clippy::too_many_arguments)]
fn adopt(bytes: &[u8], dims: &Dims, arch: &Arch, trust: &navrl_proto::Trust, current: &mut u64, newest: &mut u64, tx: &watch::Sender<Option<Policy>>, refused: &mut u64) {
    let mut refuse = |why: String| {
        *refused += 1;
        if refused.is_power_of_two() {
            tracing::warn!("worker: refused weights: {why} ({refused} so far); keeping version {current}");
        }
    };
    let w = match decode::<Weights>(bytes, dims) {
        Ok(w) => w,
        Err(e) => return refuse(e.to_string()),
    };
    if w.version <= *current {
        return;
    }
    if let Err(e) = trust.check(&w) {
        return refuse(format!("version {}: {e}", w.version));
    }
    let version = w.version;
    let bundle = Bundle::from_parts(w.meta, w.tensors.into_iter().map(|t| (t.name, t.shape.iter().map(|d| *d as usize).collect(), t.data.0)));
    match Policy::from_bundle(&bundle, Some(arch)) {
        Ok(p) => {
            *newest = (*newest).max(version);
            *current = version;
            let _ = tx.send(Some(p));
        }
        Err(e) => refuse(format!("version {version}: {e}")),
    }
}

#[allow(clippy::too_many_arguments)]
fn worker_stats(id: &str, epoch: u64, ctl: &Control, (sent, resent, acks): (u64, u64, &Acks), buffered: usize, (current, newest, weights_refused): (u64, u64, u64), t0: Instant) -> WorkerStats {
    let steps = ctl.env_steps.load(Ordering::Relaxed);
    WorkerStats {
        worker: id.to_string(),
        epoch,
        env_steps: steps,
        episodes: ctl.episodes.load(Ordering::Relaxed),
        sent,
        resent,
        acknowledged: acks.acknowledged(),
        refused: acks.refused,
        buffered: buffered as u64,
        policy_version: current,
        policy_lag: newest.saturating_sub(current),
        weights_refused,
        success_rate: f32::from_bits(ctl.success_bits.load(Ordering::Relaxed) as u32),
        mean_return: f32::from_bits(ctl.return_bits.load(Ordering::Relaxed) as u32),
        steps_per_s: (steps as f64 / t0.elapsed().as_secs_f64().max(1e-3)) as f32,
        presence: navrl_proto::Presence::of_process(),
    }
}

/// Writes this worker's part of the cut at `round`. A cut that cannot be written is
/// logged and skipped: the run goes on, and resumes from an earlier cut if it must.
fn write_cut(rollout: &Rollout, cuts: &Cuts, round: u64) {
    let path = cuts.worker_file(round, &rollout.worker);
    let res = match rollout.cut() {
        Some(c) => serde_json::to_vec(&c).map_err(|e| e.to_string()).and_then(|b| navrl_proto::cuts::write_atomic(&path, &b).map_err(|e| e.to_string())),
        None => Err("its episode source cannot be cut".into()),
    };
    if let Err(e) = res {
        tracing::error!("worker {}: lockstep cut at round {round} not written to {}: {e}", rollout.worker, path.display());
    }
}

/// The environment thread.
fn env_loop(mut rollout: Rollout, cfg: WorkerConfig, ctl: Arc<Control>, mut policy_rx: watch::Receiver<Option<Policy>>, out: mpsc::Sender<TransitionBatch>) {
    let mut batch = rollout.empty_batch();
    let per_round = cfg.lockstep_steps * rollout.envs() as u64;
    let mut round_steps = 0u64;
    loop {
        if ctl.stop.load(Ordering::Relaxed) || (cfg.max_env_steps > 0 && rollout.env_steps >= cfg.max_env_steps) {
            break;
        }
        if policy_rx.has_changed().unwrap_or(false) {
            if let Some(p) = policy_rx.borrow_and_update().clone() {
                ctl.policy_version.store(p.version, Ordering::Relaxed);
                rollout.set_policy(p);
            }
        }
        if cfg.lockstep_steps > 0 {
            // One round per weights version: wait for version (rounds done + 1).
            let want = rollout.env_steps / per_round.max(1) + 1;
            if rollout.policy_version().unwrap_or(0) < want {
                std::thread::sleep(Duration::from_millis(1));
                continue;
            }
        } else if ctl.paused.load(Ordering::Relaxed) || !rollout.ready() {
            std::thread::sleep(Duration::from_millis(2));
            continue;
        }
        rollout.step(&mut batch);
        round_steps += rollout.envs() as u64;
        ctl.env_steps.store(rollout.env_steps, Ordering::Relaxed);
        ctl.episodes.store(rollout.episodes, Ordering::Relaxed);
        let (succ, ret, _) = rollout.recent();
        ctl.success_bits.store(succ.to_bits() as u64, Ordering::Relaxed);
        ctl.return_bits.store(ret.to_bits() as u64, Ordering::Relaxed);
        let _ = rollout.drain_finished();
        let round_end = per_round > 0 && round_steps >= per_round;
        if round_end {
            rollout.flush(&mut batch);
        }
        if batch.len() >= cfg.publish_every || round_end {
            round_steps = if round_end { 0 } else { round_steps };
            let full = std::mem::replace(&mut batch, rollout.empty_batch());
            if out.blocking_send(full).is_err() {
                return;
            }
        }
        if let Some(cuts) = cfg.cuts.as_ref().filter(|_| round_end) {
            let round = rollout.env_steps / per_round;
            if cuts.due(round) {
                write_cut(&rollout, cuts, round);
            }
        }
    }
    rollout.flush(&mut batch);
    if !batch.is_empty() {
        let _ = out.blocking_send(batch);
    }
}
