//! The learner on Zenoh.
//!
//! - a sampler task keeps `inflight` sample queries outstanding, so that updates never
//!   wait on the network while the replay server has data;
//! - the update loop runs on its own thread and reads batches from a channel: the
//!   learning code never touches Zenoh;
//! - every `publish_every` updates the weights go out on `navrl/<run>/weights`, and a
//!   queryable on the same key answers late joiners with the newest version;
//! - evaluation on the held-out split every `eval_every_env_steps` (counted from the
//!   replay server's inserts), checkpoints every `checkpoint_every` updates and on stop.

use crate::core::{bundle_to_weights, LearnerCore};
use crate::eval::evaluate_policy;
use crate::select::{BestPolicy, Evaluated, Select, Selector};
use anyhow::Context;
use navrl_policy::{Arch, Bundle};
use navrl_proto::cuts::Cuts;
use navrl_proto::{decode, encode, Dims, F32s, Keys, LearnerStats, PriorityUpdate, SampleBatch, SampleRequest, Stats, TableKind};
use navrl_sim::{EnvConfig, Scenario, Summary};
use serde::{Deserialize, Serialize};
use std::future::Future;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use zenoh::handlers::{FifoChannel, RingChannel};
use zenoh::qos::CongestionControl;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearnerConfig {
    /// Updates between weight broadcasts (K).
    pub publish_every: u64,
    /// Sample queries kept in flight.
    pub inflight: usize,
    /// Query timeout (ms).
    pub query_timeout_ms: u64,
    /// Evaluate every this many environment steps (N episodes' worth).
    pub eval_every_env_steps: u64,
    /// When above 0: evaluate every this many finished episodes instead (the paper's
    /// "validation every 20 episodes"), counted by the embedding process from its
    /// workers' stats (`LearnerShared::episodes`): once at the first update past each
    /// multiple of N the count reaches, so a count that jumps two multiples (stats come
    /// each second, and an evaluation blocks updates) gives one evaluation, not two.
    pub eval_every_episodes: u64,
    /// Held-out test scenarios per evaluation (12 legs each).
    pub eval_scenarios: usize,
    /// Which validated weights are kept as the run's best (`crate::select`).
    pub select: Select,
    /// Checkpoint every this many updates (M); also on stop.
    pub checkpoint_every: u64,
    /// `ckpt-<updates>` files kept besides `latest`.
    pub checkpoint_keep: usize,
    /// Stop after this many updates (0: until told to stop).
    pub max_updates: u64,
    /// Lockstep: updates per round (one round per weights version); 0 = free running.
    pub lockstep_updates: u64,
    /// Lockstep: transitions expected per round (workers x envs x steps).
    pub lockstep_transitions: u64,
    pub stats_interval_ms: u64,
    /// The replay server whose inserts count as environment steps (evaluation times).
    pub replay_id: String,
    /// Ask a prioritised table for samples and send it the new priorities (set from
    /// `replay.table` by the command line).
    #[serde(skip)]
    pub prioritized: bool,
    /// Lockstep: where to write the learner's part of each cut (set by `navrl train`).
    #[serde(skip)]
    pub cuts: Option<Cuts>,
    /// Lockstep resume: the cut's learner file to continue from (set by `navrl train`).
    #[serde(skip)]
    pub restore: Option<PathBuf>,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        LearnerConfig {
            publish_every: 50,
            inflight: 4,
            query_timeout_ms: 10_000,
            eval_every_env_steps: 500_000,
            eval_every_episodes: 0,
            eval_scenarios: 20,
            select: Select::Best,
            checkpoint_every: 20_000,
            checkpoint_keep: 3,
            max_updates: 0,
            lockstep_updates: 0,
            lockstep_transitions: 0,
            stats_interval_ms: 1_000,
            replay_id: "replay-0".into(),
            prioritized: false,
            cuts: None,
            restore: None,
        }
    }
}

/// One evaluation's row of `eval.csv`.
#[derive(Clone, Debug, Serialize)]
pub struct EvalRow {
    /// `val` (model selection) or `test` (held out, reported only).
    pub split: String,
    pub env_steps: u64,
    /// Episodes the workers had finished (0 where no one counts them).
    pub episodes: u64,
    pub updates: u64,
    pub version: u64,
    pub wall_s: f64,
    pub summary: Summary,
}

/// State shared with whoever embeds the learner (the command line's progress bar).
#[derive(Default)]
pub struct LearnerShared {
    pub updates: AtomicU64,
    pub version: AtomicU64,
    pub env_steps: AtomicU64,
    /// Episodes finished by the workers, summed from their stats.
    pub episodes: AtomicU64,
    /// What the workers' stats said ([`crate::workers`]): the training episodes'
    /// recent success and return.
    pub workers: Mutex<crate::workers::WorkerTally>,
    /// Worker stats refused: undecodable, or implausible.
    pub stats_refused: AtomicU64,
    pub staleness_milli: AtomicU64,
    pub last_eval: Mutex<Option<EvalRow>>,
    /// The policy that did best on the validation split so far (the paper freezes the
    /// weights once validation is stable; navrl keeps the best and reports it).
    pub best: Mutex<Option<BestPolicy>>,
    pub stop: AtomicBool,
    /// Updates rolled back for a non-finite loss or weight.
    pub rollbacks: AtomicU64,
    /// Items in the replay table, from its latest stats.
    pub replay_size: AtomicU64,
}

pub struct LearnerIo {
    /// Where checkpoints and metrics go.
    pub run_dir: PathBuf,
    /// Held-out test split: evaluated for the learning curve, never used to choose.
    pub test_scenarios: Vec<Arc<Scenario>>,
    /// Validation split (training distribution, unseen layouts): chooses the best policy.
    pub val_scenarios: Vec<Arc<Scenario>>,
    pub env: EnvConfig,
    pub shared: Arc<LearnerShared>,
    /// Signs every weights message (consumers verify it); None publishes them unsigned.
    pub signer: Option<navrl_proto::auth::SigningKey>,
    /// The run's whole configuration, as text for TensorBoard.
    pub config_text: String,
}

/// `best.gif`: the new best policy on the first test leg, drawn on a thread of its own
/// so that updates go on (one at a time: a best that comes while the last one is still
/// being drawn waits for the next); a failure is logged, never fatal.
fn animate_best(policy: &navrl_policy::Policy, io: &LearnerIo, gif: &mut Option<std::thread::JoinHandle<()>>) {
    if gif.as_ref().is_some_and(|h| !h.is_finished()) {
        return;
    }
    let Some(sc) = io.test_scenarios.first().or(io.val_scenarios.first()).cloned() else { return };
    let (policy, env, path) = (policy.clone(), io.env.clone(), io.run_dir.join("best.gif"));
    let spawned = std::thread::Builder::new().name("learner-gif".into()).spawn(move || {
        if let Err(e) = crate::eval::write_animation(policy, sc, &env, &path) {
            tracing::warn!("learner: writing {}: {e:#}", path.display());
        }
    });
    match spawned {
        Ok(h) => *gif = Some(h),
        Err(e) => tracing::warn!("learner: no thread for best.gif: {e}"),
    }
}

/// The learner's TensorBoard file: a failed write is logged and counted, and ends
/// TensorBoard output (never training: the CSVs stay the record).
struct Board {
    w: Option<crate::tensorboard::EventWriter>,
    failures: u64,
}

impl Board {
    fn open(dir: &Path, config: &str) -> Board {
        let mut b = Board { w: None, failures: 0 };
        match crate::tensorboard::EventWriter::create(dir) {
            Ok(w) => {
                tracing::info!("learner: TensorBoard events in {}", w.path().display());
                b.w = Some(w);
                b.write(|w| w.text(0, "config", &format!("```toml\n{config}\n```")));
            }
            Err(e) => b.fail(&format!("creating an event file in {}: {e}", dir.display())),
        }
        b
    }

    fn fail(&mut self, why: &str) {
        self.failures += 1;
        self.w = None;
        tracing::warn!("learner: TensorBoard output stopped: {why} ({} failures)", self.failures);
    }

    fn write(&mut self, f: impl FnOnce(&mut crate::tensorboard::EventWriter) -> std::io::Result<()>) {
        if let Some(w) = self.w.as_mut() {
            if let Err(e) = f(w) {
                let p = w.path().display().to_string();
                self.fail(&format!("writing {p}: {e}"));
            }
        }
    }

    fn scalars(&mut self, step: u64, values: &[(&str, f64)]) {
        self.write(|w| w.scalars(step, values));
    }

    fn histogram(&mut self, step: u64, tag: &str, xs: &[f64]) {
        self.write(|w| w.histogram(step, tag, xs, 30));
    }
}

const CSV_HEADER: &str = "split,env_steps,episodes,updates,version,wall_s,success_rate,collision_rate,unit_collision_rate,timeout_rate,spl,path_length,path_cost,jitter,turning,pauses,min_clearance,return\n";

fn csv_row(r: &EvalRow) -> String {
    let s = &r.summary;
    format!(
        "{},{},{},{},{},{:.1},{:.4},{:.4},{:.4},{:.4},{:.4},{:.3},{:.3},{:.4},{:.3},{:.3},{:.3},{:.3}\n",
        r.split, r.env_steps, r.episodes, r.updates, r.version, r.wall_s, s.success_rate, s.collision_rate, s.unit_collision_rate, s.timeout_rate, s.spl.mean, s.path_length.mean, s.path_cost.mean, s.jitter.mean, s.turning.mean, s.pauses.mean, s.min_clearance.mean, s.episode_return.mean
    )
}

pub use navrl_proto::cuts::write_atomic;

pub fn latest_checkpoint(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints").join("latest.safetensors")
}

/// Runs the learner until `shutdown`, `max_updates`, or an unrecoverable error.
#[allow(clippy::too_many_arguments)]
pub async fn run(session: zenoh::Session, cfg: LearnerConfig, mut core: LearnerCore, keys: Keys, id: String, io: LearnerIo, shutdown: impl Future<Output = ()>) -> anyhow::Result<LearnerCore> {
    let arch = core.arch.clone();
    let dims = Dims { obs_dim: arch.zdim(), act_dim: arch.adim };
    let z = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
    std::fs::create_dir_all(io.run_dir.join("checkpoints")).with_context(|| format!("creating {}", io.run_dir.display()))?;
    let weights_pub = session.declare_publisher(keys.weights()).congestion_control(CongestionControl::Block).await.map_err(z)?;
    let weights_q = session.declare_queryable(keys.weights()).with(FifoChannel::new(64)).await.map_err(z)?;
    let stats_pub = session.declare_publisher(keys.stats("learner", &id)).congestion_control(CongestionControl::Drop).await.map_err(z)?;
    let replay_stats = session.declare_subscriber(keys.stats("replay", &cfg.replay_id)).with(RingChannel::new(4)).await.map_err(z)?;
    let worker_stats = session.declare_subscriber(keys.stats("worker", "*")).with(RingChannel::new(64)).await.map_err(z)?;
    // Only a prioritised table takes priorities back. They are advice: one dropped
    // under congestion only leaves an item's old one.
    let priorities_pub = match cfg.prioritized {
        true => Some(session.declare_publisher(keys.priorities()).congestion_control(CongestionControl::Drop).await.map_err(z)?),
        false => None,
    };
    let _token = session.liveliness().declare_token(keys.alive("learner", &id)).await.map_err(z)?;

    let signer = io.signer.clone();
    let wire = |b: &Bundle| {
        let mut w = bundle_to_weights(keys.run(), b);
        if let Some(k) = &signer {
            navrl_proto::auth::sign(&mut w, k);
        }
        encode(&w)
    };
    // A new incarnation's versions start above every earlier one's (lockstep runs
    // count from their checkpoint: their versions are part of what they reproduce).
    if cfg.lockstep_updates == 0 {
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis() as u64).unwrap_or(0);
        core.version = core.version.max(crate::core::version_floor(now));
    }
    // The first weights (or the resumed ones) go out before any update. A lockstep
    // run resumed from a cut sends again the version its workers' next round
    // follows (a version is a round there).
    let lockstep_resumed = cfg.lockstep_updates > 0 && core.version > 0;
    let first = if lockstep_resumed { core.policy_bundle() } else { core.publish() };
    if cfg.lockstep_updates > 0 && !lockstep_resumed {
        write_cut(&core, cfg.cuts.as_ref());
    }
    let mut latest: Vec<u8> = wire(&first);
    let _ = weights_pub.put(latest.clone()).await;
    io.shared.version.store(core.version, Ordering::Relaxed);

    let (batch_tx, batch_rx) = std::sync::mpsc::sync_channel::<SampleBatch>(cfg.inflight.max(1) * 2);
    let (weights_tx, mut weights_rx) = mpsc::channel::<(Bundle, Option<LearnerStats>)>(4);
    let (priorities_tx, mut priorities_rx) = mpsc::channel::<PriorityUpdate>(64);
    let env_steps = Arc::new(AtomicU64::new(0));
    let round = Arc::new(AtomicU64::new(core.version));
    let t0 = Instant::now();

    // What each sample query asks for follows the algorithm's own batch size.
    let request = match &core.algo {
        crate::core::Algo::Ddpg(d) => (d.cfg.batch as u32, if cfg.prioritized { TableKind::Prioritized } else { TableKind::Uniform }),
        crate::core::Algo::Ppo(p) => (p.cfg.rollout as u32, TableKind::Fifo),
    };
    // The update loop: batches in, weights out, no networking.
    let upd_cfg = cfg.clone();
    let upd_env = env_steps.clone();
    let upd_round = round.clone();
    let shared = io.shared.clone();
    let start = core.updates;
    let updater = std::thread::Builder::new().name("learner-update".into()).spawn(move || -> anyhow::Result<LearnerCore> {
        update_loop(&mut core, &upd_cfg, &io, batch_rx, (&weights_tx, &priorities_tx), &upd_env, &upd_round, t0)?;
        Ok(core)
    })?;

    let sampler_stop = Arc::new(AtomicBool::new(false));
    let sampler = tokio::spawn(sampler_loop(session.clone(), keys.clone(), cfg.clone(), dims, request, batch_tx, round.clone(), start, sampler_stop.clone()));

    let mut stats_tick = tokio::time::interval(Duration::from_millis(cfg.stats_interval_ms.max(50)));
    let mut last = LearnerStats::default();
    let (mut stats_accepted, mut implausible_stats): (Option<Instant>, u64) = (None, 0);
    tokio::pin!(shutdown);
    let mut stopping = false;
    loop {
        tokio::select! {
            _ = &mut shutdown, if !stopping => {
                stopping = true;
                io_stop(&sampler_stop);
            }
            w = weights_rx.recv() => {
                let Some((bundle, st)) = w else { break };
                latest = wire(&bundle);
                if let Err(e) = weights_pub.put(latest.clone()).await {
                    tracing::warn!("learner: weights publish failed: {e}");
                }
                if let Some(st) = st {
                    last = st;
                }
            }
            Some(u) = priorities_rx.recv() => {
                let Some(p) = &priorities_pub else { continue };
                if let Err(e) = p.put(encode(&u)).await {
                    tracing::debug!("learner: priorities publish failed: {e}");
                }
            }
            q = weights_q.recv_async() => {
                if let Ok(q) = q {
                    let ke = q.key_expr().clone();
                    let _ = q.reply(ke, latest.clone()).await;
                }
            }
            r = replay_stats.recv_async() => {
                if let Ok(s) = r {
                    if let Ok(Stats::Replay(st)) = decode::<Stats>(&s.payload().to_bytes(), &dims) {
                        // The first stats may carry a long run's history; after them no
                        // replay server inserts more than a few million a second.
                        let before = env_steps.load(Ordering::Relaxed);
                        let most = match stats_accepted {
                            None => 1_000_000_000,
                            Some(t) => 1_000_000 + (2_000_000.0 * t.elapsed().as_secs_f64()) as u64,
                        };
                        if st.inserted <= before.saturating_add(most) {
                            env_steps.fetch_max(st.inserted, Ordering::Relaxed);
                            shared.replay_size.store(st.size.min(st.capacity), Ordering::Relaxed);
                            stats_accepted = Some(Instant::now());
                        } else {
                            implausible_stats += 1;
                            if implausible_stats.is_power_of_two() {
                                tracing::warn!("learner: ignored replay stats claiming {} inserts (had {before}; {implausible_stats} so far)", st.inserted);
                            }
                        }
                    }
                }
            }
            w = worker_stats.recv_async() => {
                if let Ok(s) = w {
                    hear_worker(&s.payload().to_bytes(), &dims, &shared);
                }
            }
            _ = stats_tick.tick() => {
                let _ = stats_pub.put(encode(&Stats::Learner(LearnerStats { presence: navrl_proto::Presence::of_process(), ..last.clone() }))).await;
            }
        }
    }
    io_stop(&sampler_stop);
    let _ = sampler.await;
    let core = updater.join().map_err(|_| anyhow::anyhow!("learner update thread panicked"))??;
    Ok(core)
}

fn io_stop(flag: &AtomicBool) {
    flag.store(true, Ordering::Relaxed);
}

/// Keeps sample queries in flight and forwards the batches to the update loop.
#[allow(clippy::too_many_arguments)]
async fn sampler_loop(
    session: zenoh::Session,
    keys: Keys,
    cfg: LearnerConfig,
    dims: Dims,
    (batch, table): (u32, TableKind),
    out: std::sync::mpsc::SyncSender<SampleBatch>,
    round: Arc<AtomicU64>,
    // The first request's index: the updates done so far (a resumed lockstep run
    // asks for the batches it has not trained on yet).
    start: u64,
    stop: Arc<AtomicBool>,
) {
    let timeout = Duration::from_millis(cfg.query_timeout_ms);
    let lockstep = cfg.lockstep_updates > 0;
    let mut inflight = tokio::task::JoinSet::new();
    let mut next_index: u64 = if lockstep { start } else { 0 };
    let mut warned = 0u64;
    // Lockstep: requests carry seeds and an insert count, and results are forwarded
    // in request order, so the learner sees the same batches whatever the timing.
    let mut ordered: std::collections::BTreeMap<u64, SampleBatch> = Default::default();
    let mut next_out: u64 = next_index;
    let mut retry: std::collections::VecDeque<u64> = Default::default();
    let seed_base = 0x5eed_u64;
    while !stop.load(Ordering::Relaxed) {
        while inflight.len() < cfg.inflight.max(1) && (!retry.is_empty() || !lockstep || next_index < (round.load(Ordering::Relaxed)) * cfg.lockstep_updates) {
            let idx = match retry.pop_front() {
                Some(i) => i,
                None => {
                    next_index += 1;
                    next_index - 1
                }
            };
            let req = if lockstep {
                let r = idx / cfg.lockstep_updates.max(1) + 1;
                SampleRequest { batch, table, seed: Some(navrl_sim::scenario::generator::splitmix(seed_base ^ idx)), wait_for_inserted: r * cfg.lockstep_transitions }
            } else {
                SampleRequest { batch, table, seed: None, wait_for_inserted: 0 }
            };
            let s = session.clone();
            let key = keys.sample();
            inflight.spawn(async move { (idx, ask(&s, &key, &req, timeout, &dims).await) });
        }
        let Some(done) = (tokio::select! {
            d = inflight.join_next() => d,
            _ = tokio::time::sleep(Duration::from_millis(50)) => None,
        }) else { continue };
        let Ok((idx, res)) = done else { continue };
        match res {
            Ok(b) => {
                if lockstep {
                    ordered.insert(idx, b);
                    while let Some(b) = ordered.remove(&next_out) {
                        if out.send(b).is_err() {
                            return;
                        }
                        next_out += 1;
                    }
                } else if out.send(b).is_err() {
                    return;
                }
            }
            Err(e) => {
                warned += 1;
                if warned.is_power_of_two() {
                    tracing::info!("learner: sample {idx}: {e} ({warned} so far); retrying");
                }
                if lockstep {
                    // Ask again for the same index: its batch is fixed by its seed.
                    retry.push_back(idx);
                }
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    }
    // Stopping: ask nothing more, and give the queries in flight a moment to finish so
    // the replay server is not left answering nobody. A reply that comes later still
    // is dropped by `ask`'s callback, silently: it was only a sample.
    let _ = tokio::time::timeout(Duration::from_secs(1), async { while inflight.join_next().await.is_some() {} }).await;
}

/// One sample query. The reply goes through a callback into a oneshot, not a FIFO
/// handler: a FIFO whose receiver is gone logs an error for every late reply.
async fn ask(s: &zenoh::Session, key: &str, req: &SampleRequest, timeout: Duration, dims: &Dims) -> Result<SampleBatch, String> {
    let (tx, rx) = tokio::sync::oneshot::channel::<zenoh::query::Reply>();
    let tx = std::sync::Mutex::new(Some(tx));
    s.get(key)
        .payload(encode(req))
        .timeout(timeout)
        .callback(move |r| {
            if let Some(tx) = tx.lock().unwrap_or_else(|p| p.into_inner()).take() {
                let _ = tx.send(r);
            }
        })
        .await
        .map_err(|e| format!("query: {e}"))?;
    match rx.await {
        Ok(r) => match r.into_result() {
            Ok(sample) => decode::<SampleBatch>(&sample.payload().to_bytes(), dims).map_err(|e| format!("refused sample batch: {e}")),
            Err(e) => Err(format!("replay: {}", String::from_utf8_lossy(&e.payload().to_bytes()))),
        },
        Err(_) => Err("no reply (replay server not reachable yet)".to_string()),
    }
}

/// How many versions behind `current` a batch's transitions were acted, on average.
/// Version 0 marks steps taken before their worker had weights: they lag behind no
/// policy, and counted they put the average near 10^15 versions.
fn mean_lag(current: u64, versions: &[u64]) -> Option<f64> {
    let acted = versions.iter().filter(|&&v| v != 0);
    let n = acted.clone().count();
    (n > 0).then(|| acted.map(|&v| current.saturating_sub(v) as f64).sum::<f64>() / n as f64)
}

/// One worker stats message into `shared.workers`, and its episodes into
/// `shared.episodes` (never backwards: a restarted worker may count again from 0).
fn hear_worker(bytes: &[u8], dims: &Dims, shared: &LearnerShared) {
    let heard = match decode::<Stats>(bytes, dims) {
        Ok(Stats::Worker(w)) => {
            let mut tally = shared.workers.lock().unwrap();
            tally.hear(&w, Instant::now()).map(|()| tally.episodes())
        }
        Ok(_) => Err("not a worker's stats".to_string()),
        Err(e) => Err(format!("undecodable ({e})")),
    };
    match heard {
        Ok(episodes) => {
            shared.episodes.fetch_max(episodes, Ordering::Relaxed);
        }
        Err(why) => {
            let n = shared.stats_refused.fetch_add(1, Ordering::Relaxed) + 1;
            if n.is_power_of_two() {
                tracing::warn!("learner: refused worker stats: {why} ({n} refused so far)");
            }
        }
    }
}

fn first_line(path: &Path) -> std::io::Result<String> {
    use std::io::BufRead;
    let mut line = String::new();
    std::io::BufReader::new(std::fs::File::open(path)?).read_line(&mut line)?;
    Ok(line.trim_end().to_string())
}

#[allow(clippy::too_many_arguments)]
fn update_loop(
    core: &mut LearnerCore,
    cfg: &LearnerConfig,
    io: &LearnerIo,
    batches: std::sync::mpsc::Receiver<SampleBatch>,
    (weights, priorities): (&mpsc::Sender<(Bundle, Option<LearnerStats>)>, &mpsc::Sender<PriorityUpdate>),
    env_steps: &AtomicU64,
    round: &AtomicU64,
    t0: Instant,
) -> anyhow::Result<()> {
    let eval_csv = io.run_dir.join("eval.csv");
    if !eval_csv.exists() {
        std::fs::write(&eval_csv, CSV_HEADER).with_context(|| format!("writing {}", eval_csv.display()))?;
    }
    // Training statistics every 1000 updates (means over the last 1000).
    let train_csv = io.run_dir.join("train.csv");
    if !train_csv.exists() {
        std::fs::write(&train_csv, "updates,env_steps,wall_s,updates_per_s,critic_loss,actor_loss,q_mean,staleness,train_success,train_return\n").with_context(|| format!("writing {}", train_csv.display()))?;
    }
    // A run resumed from an older version keeps its train.csv's eight columns.
    let train_columns = first_line(&train_csv).with_context(|| format!("reading {}", train_csv.display()))?.ends_with(",train_return");
    let mut tb = Board::open(&io.run_dir.join("tb"), &io.config_text);
    let mut gif: Option<std::thread::JoinHandle<()>> = None;
    let mut selector = Selector::new(cfg.select);
    let mut tb_window = (Instant::now(), env_steps.load(Ordering::Relaxed));
    let mut acc = (0.0f64, 0.0f64, 0.0f64, 0u32);
    let mut next_eval = (env_steps.load(Ordering::Relaxed) / cfg.eval_every_env_steps.max(1)).saturating_add(1).saturating_mul(cfg.eval_every_env_steps.max(1));
    let every_ep = cfg.eval_every_episodes;
    let mut next_eval_ep = (io.shared.episodes.load(Ordering::Relaxed) / every_ep.max(1)).saturating_add(1).saturating_mul(every_ep.max(1));
    let mut window = (Instant::now(), core.updates);
    let mut ups = 0.0f32;
    let mut staleness = 0.0f64;
    let lockstep = cfg.lockstep_updates > 0;
    let mut priorities_dropped = 0u64;
    // The last state that was all finite: a diverged update rolls back to it.
    let mut good = core.good_state();
    let mut rollbacks = 0u64;
    let mut roll_back = |core: &mut LearnerCore, good: &crate::core::GoodState, why: &str| {
        rollbacks += 1;
        let at = core.updates;
        core.roll_back(good);
        tracing::error!("learner: {why} at update {at}; rolled back to update {} ({rollbacks} rollbacks so far)", core.updates);
        rollbacks
    };
    loop {
        // A resumed run may already be at its budget.
        if (io.shared.stop.load(Ordering::Relaxed) && !lockstep) || (cfg.max_updates > 0 && core.updates >= cfg.max_updates) {
            break;
        }
        let mut b = match batches.recv_timeout(Duration::from_millis(200)) {
            Ok(b) => b,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                if io.shared.stop.load(Ordering::Relaxed) {
                    break;
                }
                continue;
            }
            Err(_) => break,
        };
        if let Some(lag) = mean_lag(core.version, &b.policy_version) {
            staleness = 0.99 * staleness + 0.01 * lag;
        }
        let key = std::mem::take(&mut b.key);
        let st = core.train(b);
        if !st.finite() {
            io.shared.rollbacks.store(roll_back(core, &good, &format!("non-finite losses (critic {}, actor {})", st.critic_loss, st.actor_loss)), Ordering::Relaxed);
            continue;
        }
        if !key.is_empty() && core.td_abs().len() == key.len() {
            // Never blocks the updates: a full queue drops this batch's priorities.
            if priorities.try_send(PriorityUpdate { key, priority: F32s(core.td_abs().to_vec()) }).is_err() {
                priorities_dropped += 1;
                if priorities_dropped.is_power_of_two() {
                    tracing::warn!("learner: priority updates dropped, the publisher falls behind ({priorities_dropped} so far)");
                }
            }
        }
        acc = (acc.0 + st.critic_loss as f64, acc.1 + st.actor_loss as f64, acc.2 + st.q_mean as f64, acc.3 + 1);
        if core.updates % 1000 == 0 {
            let n = acc.3.max(1) as f64;
            // Empty while no worker heard in the last 10 s has finished an episode.
            let recent = io.shared.workers.lock().unwrap().recent(Instant::now());
            let train = match (train_columns, recent) {
                (false, _) => String::new(),
                (true, Some((succ, ret))) => format!(",{succ:.4},{ret:.3}"),
                (true, None) => ",,".into(),
            };
            // Read once: train.csv's row and TensorBoard's scalars share one step.
            let steps = env_steps.load(Ordering::Relaxed);
            let line = format!("{},{},{:.1},{:.1},{:.5},{:.5},{:.4},{:.3}{train}\n", core.updates, steps, t0.elapsed().as_secs_f64(), ups, acc.0 / n, acc.1 / n, acc.2 / n, staleness);
            std::fs::OpenOptions::new().append(true).open(&train_csv).and_then(|mut f| f.write_all(line.as_bytes())).with_context(|| format!("appending {}", train_csv.display()))?;
            let steps_per_s = steps.saturating_sub(tb_window.1) as f64 / tb_window.0.elapsed().as_secs_f64().max(1e-9);
            tb_window = (Instant::now(), steps);
            tb.scalars(
                steps,
                &[
                    ("loss/critic", acc.0 / n),
                    ("loss/actor", acc.1 / n),
                    ("q/mean", acc.2 / n),
                    ("perf/updates_per_s", ups as f64),
                    ("perf/env_steps_per_s", steps_per_s),
                    ("perf/updates", core.updates as f64),
                    ("replay/size", io.shared.replay_size.load(Ordering::Relaxed) as f64),
                    ("policy/lag_versions", staleness),
                ],
            );
            if let Some((succ, ret)) = recent {
                tb.scalars(steps, &[("train/success_rate", succ as f64), ("train/return", ret as f64)]);
            }
            if let Some(g) = core.gates() {
                tb.histogram(steps, "encoder/gate", &g);
            }
            acc = (0.0, 0.0, 0.0, 0);
        }
        io.shared.updates.store(core.updates, Ordering::Relaxed);
        io.shared.staleness_milli.store((staleness * 1000.0) as u64, Ordering::Relaxed);
        io.shared.env_steps.store(env_steps.load(Ordering::Relaxed), Ordering::Relaxed);
        let publish_now = if lockstep { core.updates % cfg.lockstep_updates == 0 } else { core.updates % cfg.publish_every.max(1) == 0 };
        if publish_now {
            if window.0.elapsed() > Duration::from_secs(2) {
                ups = ((core.updates - window.1) as f64 / window.0.elapsed().as_secs_f64()) as f32;
                window = (Instant::now(), core.updates);
            }
            let bundle = core.publish();
            if let Err(e) = bundle.verify() {
                // Nothing non-finite is published: back to the last good state.
                io.shared.rollbacks.store(roll_back(core, &good, &format!("weights not fit to publish ({e})")), Ordering::Relaxed);
                continue;
            }
            good = core.good_state();
            io.shared.version.store(core.version, Ordering::Relaxed);
            if lockstep {
                write_cut(core, cfg.cuts.as_ref());
            }
            let eval = io.shared.last_eval.lock().unwrap().as_ref().map(|r| (r.summary.success_rate, r.env_steps)).unwrap_or((0.0, 0));
            let ls = LearnerStats { updates: core.updates, version: core.version, updates_per_s: ups, critic_loss: st.critic_loss, actor_loss: st.actor_loss, q_mean: st.q_mean, eval_success: eval.0, eval_env_steps: eval.1, rollbacks: io.shared.rollbacks.load(Ordering::Relaxed), presence: Default::default() };
            if weights.blocking_send((bundle, Some(ls))).is_err() {
                break;
            }
            round.store(core.version, Ordering::Relaxed);
        }
        if core.updates % cfg.checkpoint_every.max(1) == 0 {
            save_checkpoint(core, &io.run_dir, cfg.checkpoint_keep)?;
        }
        let steps = env_steps.load(Ordering::Relaxed);
        let episodes = io.shared.episodes.load(Ordering::Relaxed);
        let due = if every_ep > 0 { episodes >= next_eval_ep } else { cfg.eval_every_env_steps > 0 && steps >= next_eval };
        if due && !(io.test_scenarios.is_empty() && io.val_scenarios.is_empty()) {
            next_eval = (steps / cfg.eval_every_env_steps.max(1)).saturating_add(1).saturating_mul(cfg.eval_every_env_steps.max(1));
            next_eval_ep = (episodes / every_ep.max(1)).saturating_add(1).saturating_mul(every_ep.max(1));
            // One export serves the evaluation and, on validation, the selector.
            let bundle = core.policy_bundle();
            let policy = navrl_policy::Policy::from_bundle(&bundle, Some(&core.arch)).context("exporting the policy for evaluation")?;
            for (split, scenarios) in [("val", &io.val_scenarios), ("test", &io.test_scenarios)] {
                if scenarios.is_empty() {
                    continue;
                }
                let eps = evaluate_policy(policy.clone(), scenarios, &io.env);
                let row = EvalRow { split: split.into(), env_steps: steps, episodes, updates: core.updates, version: core.version, wall_s: t0.elapsed().as_secs_f64(), summary: Summary::of(&eps) };
                std::fs::OpenOptions::new().append(true).open(&eval_csv).and_then(|mut f| f.write_all(csv_row(&row).as_bytes())).with_context(|| format!("appending {}", eval_csv.display()))?;
                let sm = &row.summary;
                tb.scalars(steps, &[(&format!("{split}/success_rate"), sm.success_rate as f64), (&format!("{split}/collision_rate"), sm.collision_rate as f64), (&format!("{split}/timeout_rate"), sm.timeout_rate as f64), (&format!("{split}/spl"), sm.spl.mean as f64)]);
                tracing::info!("{split} at {} env steps: success {:.1}% collision {:.1}% timeout {:.1}%", steps, 100.0 * row.summary.success_rate, 100.0 * row.summary.collision_rate, 100.0 * row.summary.timeout_rate);
                if split == "val" {
                    let e = Evaluated { version: core.version, updates: core.updates, env_steps: steps, bundle: bundle.clone(), policy: policy.clone() };
                    let mut best = io.shared.best.lock().unwrap();
                    if let Some((score, val, e)) = selector.offer(row.summary.clone(), e).filter(|(s, ..)| best.as_ref().is_none_or(|b| b.beats(*s))) {
                        let b = BestPolicy::new(val, e, score);
                        write_atomic(&best_policy_path(&io.run_dir), &b.to_bundle().to_safetensors())?;
                        *best = Some(b);
                        animate_best(&e.policy, io, &mut gif);
                    }
                } else {
                    *io.shared.last_eval.lock().unwrap() = Some(row);
                }
            }
        }
        if cfg.max_updates > 0 && core.updates >= cfg.max_updates {
            break;
        }
    }
    save_checkpoint(core, &io.run_dir, cfg.checkpoint_keep)?;
    if let Some(h) = gif {
        let _ = h.join();
    }
    Ok(())
}

/// Lockstep: the learner's part of the cut at round `core.version` (it has just
/// published that version), when one is due. One that cannot be written is logged.
fn write_cut(core: &LearnerCore, cuts: Option<&Cuts>) {
    let Some(cuts) = cuts.filter(|c| c.due(core.version)) else { return };
    let path = cuts.learner_file(core.version);
    if let Err(e) = checkpoint_bytes(core).and_then(|b| Ok(write_atomic(&path, &b)?)) {
        tracing::error!("learner: lockstep cut at round {} not written to {}: {e:#}", core.version, path.display());
    }
}

/// The learner's state as a checkpoint file, refused when anything in it is not finite.
fn checkpoint_bytes(core: &LearnerCore) -> anyhow::Result<Vec<u8>> {
    let b = core.checkpoint(&[]);
    b.verify().with_context(|| format!("refusing to checkpoint update {}", core.updates))?;
    Ok(b.to_safetensors())
}

pub fn best_policy_path(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints").join("best_policy.safetensors")
}

/// The `ckpt-<updates>.safetensors` files of a run, oldest first.
fn checkpoints(dir: &Path) -> Vec<(u64, PathBuf)> {
    let mut v: Vec<(u64, PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| Some((e.file_name().to_str()?.strip_prefix("ckpt-")?.strip_suffix(".safetensors")?.parse().ok()?, e.path())))
        .collect();
    v.sort();
    v
}

/// Writes `checkpoints/ckpt-<updates>.safetensors`, then points `latest.safetensors`
/// at the same state (both by atomic rename), and keeps the newest `keep` ckpt files.
/// A state with anything non-finite in it is never written.
pub fn save_checkpoint(core: &LearnerCore, run_dir: &Path, keep: usize) -> anyhow::Result<PathBuf> {
    let dir = run_dir.join("checkpoints");
    std::fs::create_dir_all(&dir)?;
    let bytes = checkpoint_bytes(core)?;
    let ckpt = dir.join(format!("ckpt-{}.safetensors", core.updates));
    write_atomic(&ckpt, &bytes).with_context(|| format!("writing {}", ckpt.display()))?;
    let latest = latest_checkpoint(run_dir);
    write_atomic(&latest, &bytes).with_context(|| format!("writing {}", latest.display()))?;
    let all = checkpoints(&dir);
    for (_, p) in all.iter().take(all.len().saturating_sub(keep.max(1))) {
        let _ = std::fs::remove_file(p);
    }
    Ok(latest)
}

/// Loads a learner from one checkpoint file.
pub fn load_checkpoint(p: &Path, arch: &Arch) -> anyhow::Result<LearnerCore> {
    let b = navrl_policy::weights::read_file(p)?;
    LearnerCore::restore(&b, arch).with_context(|| format!("restoring from {}", p.display()))
}

/// Loads a learner from `run_dir`'s latest checkpoint, or, when that one is damaged,
/// from the newest `ckpt-<updates>` that loads.
pub fn resume(run_dir: &Path, arch: &Arch) -> anyhow::Result<LearnerCore> {
    let load = |p: &Path| load_checkpoint(p, arch);
    let latest = latest_checkpoint(run_dir);
    match load(&latest) {
        Ok(c) => Ok(c),
        Err(e) => {
            for (_, p) in checkpoints(&run_dir.join("checkpoints")).iter().rev() {
                if let Ok(c) = load(p) {
                    tracing::error!("learner: {e:#}; resumed from {} instead", p.display());
                    return Ok(c);
                }
            }
            Err(e)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::mean_lag;

    #[test]
    fn steps_taken_without_weights_are_not_counted_as_lag() {
        assert_eq!(mean_lag(100, &[0, 0, 90, 98]), Some(6.0));
        assert_eq!(mean_lag(100, &[0, 0]), None);
        assert_eq!(mean_lag(100, &[]), None);
        // Weights newer than the learner's own (a restart) lag by nothing, not by wrapping.
        assert_eq!(mean_lag(5, &[7]), Some(0.0));
    }
}
