//! `navrl train`: the embedded default. Replay server, learner and rollout workers in
//! one process, each with its own Zenoh session, talking over TCP loopback exactly as
//! they would across machines. Writes everything to `runs/<name>/`.

use super::common::{close_session, free_port, now_epoch, open_session, runtime, shutdown_signal};
use super::config::NavrlConfig;
use super::report;
use anyhow::Context;
use clap::Args;
use navrl_learner::core::LearnerCore;
use navrl_learner::LearnerShared;
use navrl_proto::{decode, Dims, Keys, NetConfig, Stats, WorkerStats};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Args, Clone)]
pub struct TrainArgs {
    /// Configuration file (the built-in defaults of configs/default.toml when absent).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Run name: outputs go to runs/<name>/ (a free name is picked if taken).
    #[arg(long)]
    pub name: Option<String>,
    /// Wall-clock budget in minutes (0: until Ctrl-C).
    #[arg(long)]
    pub minutes: Option<f64>,
    /// Rollout workers in the process.
    #[arg(long)]
    pub workers: Option<usize>,
    /// full, no-dr, no-gate, no-smooth or ppo.
    #[arg(long)]
    pub variant: Option<String>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Deterministic rounds: same seed, same weights, bit for bit.
    #[arg(long)]
    pub lockstep: bool,
    /// Stop after this many updates.
    #[arg(long)]
    pub max_updates: Option<u64>,
    /// Continue a run from its directory (its config, checkpoint and replay data).
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Directory holding runs.
    #[arg(long, default_value = "runs")]
    pub runs_dir: PathBuf,
    /// No progress bar (logs only).
    #[arg(long)]
    pub quiet: bool,
    /// Roles this process runs: any of replay, learner, workers (all by default).
    /// The others are expected elsewhere, reached through --listen / --connect.
    #[arg(long, value_delimiter = ',', default_value = "replay,learner,workers")]
    pub roles: Vec<String>,
    /// Endpoint the replay server listens on (a free loopback port by default).
    #[arg(long)]
    pub listen: Option<String>,
    /// Endpoint of a replay server elsewhere (when this process runs no replay role).
    #[arg(long)]
    pub connect: Option<String>,
    /// Test scenarios in the final evaluation (0 skips it).
    #[arg(long)]
    pub final_eval_scenarios: Option<usize>,
}

/// Which roles run here.
#[derive(Clone, Copy, Debug)]
pub struct Roles {
    pub replay: bool,
    pub learner: bool,
    pub workers: bool,
}

impl Roles {
    fn parse(list: &[String]) -> anyhow::Result<Roles> {
        let mut r = Roles { replay: false, learner: false, workers: false };
        for x in list {
            match x.as_str() {
                "replay" => r.replay = true,
                "learner" => r.learner = true,
                "workers" => r.workers = true,
                other => anyhow::bail!("unknown role `{other}` (replay, learner, workers)"),
            }
        }
        Ok(r)
    }
}

fn pick_run_dir(runs: &Path, name: &str) -> PathBuf {
    let first = runs.join(name);
    if !first.exists() {
        return first;
    }
    (2..).map(|k| runs.join(format!("{name}-{k}"))).find(|p| !p.exists()).unwrap()
}

pub fn run(a: TrainArgs) -> anyhow::Result<()> {
    let (mut cfg, run_dir) = match &a.resume {
        Some(dir) => {
            let c = NavrlConfig::load_written(&dir.join("config.toml")).with_context(|| format!("resuming {}", dir.display()))?;
            (c, dir.clone())
        }
        None => {
            let c = match &a.config {
                Some(p) => NavrlConfig::load(p)?,
                None => NavrlConfig::default(),
            };
            (c, PathBuf::new())
        }
    };
    if let Some(v) = &a.variant {
        cfg.arch.variant = navrl_policy::Variant::parse(v).with_context(|| format!("unknown variant `{v}` (full, no-dr, no-gate, no-smooth, ppo)"))?;
        cfg = cfg.for_variant();
    }
    if let Some(m) = a.minutes {
        cfg.run.minutes = m;
    }
    if let Some(w) = a.workers {
        cfg.run.workers = w;
    }
    if let Some(s) = a.seed {
        cfg.run.seed = s;
    }
    if a.lockstep {
        cfg.run.lockstep = true;
    }
    if let Some(u) = a.max_updates {
        cfg.learner.max_updates = u;
    }
    if let Some(n) = a.final_eval_scenarios {
        cfg.run.final_eval_scenarios = n;
    }
    let roles = Roles::parse(&a.roles)?;
    if !roles.replay && a.connect.is_none() {
        anyhow::bail!("without the replay role, --connect must name the replay server's endpoint");
    }
    if let Some(e) = a.listen.iter().chain(&a.connect).next() {
        NetConfig::check_endpoint(e)?;
    }
    let run_dir = if a.resume.is_some() {
        run_dir
    } else {
        let name = a.name.clone().unwrap_or_else(|| cfg.run.name.clone());
        let dir = pick_run_dir(&a.runs_dir, &name);
        cfg.run.name = dir.file_name().unwrap().to_string_lossy().into_owned();
        dir
    };
    cfg.validate().map_err(anyhow::Error::msg)?;
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    std::fs::write(run_dir.join("config.toml"), cfg.to_toml()).context("writing the resolved config")?;
    let events = run_dir.join("events.jsonl");
    super::progress::events_to(&events).with_context(|| format!("opening {}", events.display()))?;
    let rt = runtime()?;
    let out = rt.block_on(embedded(cfg.clone(), run_dir.clone(), a.resume.is_some(), a.quiet, roles, a.listen.clone(), a.connect.clone()))?;
    super::progress::event(&serde_json::json!({
        "event": "stopped",
        "stopped_by": out.stopped_by,
        "updates": out.core.as_ref().map(|c| c.updates),
        "policy_version": out.core.as_ref().map(|c| c.version),
        "replay": out.replay.as_ref().map(|r| serde_json::json!({"inserted": r.inserted, "duplicates": r.duplicates, "gaps": r.gaps, "refused": r.refused, "origins": r.origins.iter().map(super::common::origin_json).collect::<Vec<_>>()})),
        "workers": out.workers.iter().map(|w| serde_json::json!({"worker": w.stats.worker, "epoch": w.stats.epoch, "produced": w.produced, "sent": w.stats.sent, "acknowledged": w.acknowledged, "refused": w.refused, "policy_version": w.stats.policy_version})).collect::<Vec<_>>(),
    }));
    if out.core.is_some() && cfg.run.final_eval_scenarios > 0 {
        report::write_outputs(&cfg, &run_dir, &out)?;
    } else if let Some(core) = &out.core {
        std::fs::write(run_dir.join("policy.safetensors"), core.policy_bundle().to_safetensors())?;
    }
    Ok(())
}

/// What the embedded run hands to the report.
pub struct TrainOutcome {
    pub core: Option<LearnerCore>,
    /// The policy that did best on the validation split (None without evaluations).
    pub best: Option<navrl_learner::select::BestPolicy>,
    pub wall_s: f64,
    pub env_steps: u64,
    pub workers: Vec<navrl_worker::WorkerSummary>,
    pub replay: Option<navrl_proto::ReplayStats>,
    pub stopped_by: String,
}

/// Lockstep arithmetic: transitions and updates per round.
pub fn lockstep_plan(cfg: &NavrlConfig) -> (u64, u64) {
    let transitions = cfg.run.workers as u64 * cfg.rollout.envs as u64 * cfg.run.lockstep_steps;
    let batch = if cfg.arch.variant.is_ppo() { cfg.ppo.rollout } else { cfg.ddpg.batch } as f64;
    let updates = ((transitions as f64 * cfg.replay.limiter.samples_per_insert / batch).round() as u64).max(1);
    (transitions, if cfg.arch.variant.is_ppo() { (transitions / cfg.ppo.rollout as u64).max(1) } else { updates })
}

#[allow(clippy::too_many_arguments)]
async fn embedded(mut cfg: NavrlConfig, run_dir: PathBuf, resume: bool, quiet: bool, roles: Roles, listen: Option<String>, connect: Option<String>) -> anyhow::Result<TrainOutcome> {
    // First: a Ctrl-C while the cluster starts stops it cleanly (shutdown_signal).
    let signal = shutdown_signal();
    let keys = Keys::new(&cfg.run.name).map_err(anyhow::Error::msg)?;
    let arch = cfg.arch.clone();
    let dims = Dims { obs_dim: arch.zdim(), act_dim: arch.adim };
    let endpoint = match (&listen, &connect) {
        (Some(l), _) => l.clone(),
        (None, Some(c)) => c.clone(),
        (None, None) => format!("tcp/127.0.0.1:{}", free_port()?),
    };
    let base = NetConfig { multicast_scouting: false, ..cfg.net.clone() };
    let replay_net = NetConfig { mode: Some("peer".into()), listen: vec![endpoint.clone()], connect: vec![], ..base.clone() };
    let peer_net = NetConfig { mode: Some("peer".into()), listen: vec!["tcp/127.0.0.1:0".into()], connect: vec![endpoint.clone()], ..base };
    if cfg.run.lockstep {
        let (t, u) = lockstep_plan(&cfg);
        // PPO trains on whole rollouts: a round must hold a whole number of them.
        if cfg.arch.variant.is_ppo() && t % cfg.ppo.rollout as u64 != 0 {
            anyhow::bail!("lockstep PPO: a round's {t} transitions (workers {} x rollout.envs {} x run.lockstep_steps {}) are not a whole number of ppo.rollout = {} (set ppo.rollout to a divisor of {t})", cfg.run.workers, cfg.rollout.envs, cfg.run.lockstep_steps, cfg.ppo.rollout);
        }
        cfg.replay.lockstep = true;
        cfg.worker.lockstep_steps = cfg.run.lockstep_steps;
        cfg.learner.lockstep_transitions = t;
        cfg.learner.lockstep_updates = u;
        cfg.replay.lockstep_transitions = t;
        tracing::info!("lockstep: {t} transitions and {u} updates per round");
    }
    cfg.replay.data_dir = Some(run_dir.join("replay"));
    let worker_ids: Vec<String> = (0..cfg.run.workers).map(|w| format!("w{w}")).collect();
    let cuts = cfg.run.lockstep.then(|| navrl_proto::cuts::Cuts { dir: run_dir.join("lockstep"), every: cfg.run.lockstep_cut_every });
    if let Some(c) = &cuts {
        (cfg.replay.cuts, cfg.learner.cuts, cfg.worker.cuts) = (Some(c.clone()), Some(c.clone()), Some(c.clone()));
    }
    let mut worker_restore: Vec<Option<PathBuf>> = vec![None; cfg.run.workers];
    if let (true, Some(c)) = (resume, &cuts) {
        anyhow::ensure!(roles.replay && roles.learner && roles.workers, "a lockstep run resumes with every role in this process");
        let (k, skipped) = super::cut::newest_sound(c, &worker_ids, &arch)?;
        super::progress::event(&serde_json::json!({"event": "resumed", "round": k, "damaged_cuts_skipped": skipped}));
        // What the replay server stored after the cut is redone, bit for bit, from it.
        let data = run_dir.join("replay");
        if data.exists() {
            std::fs::remove_dir_all(&data).with_context(|| format!("clearing {} (the cut holds the table)", data.display()))?;
        }
        std::fs::create_dir_all(&data)?;
        std::fs::copy(c.replay_dir(k).join("snapshot.bin"), data.join("snapshot.bin")).with_context(|| format!("restoring the replay table of round {k}"))?;
        cfg.learner.restore = Some(c.learner_file(k));
        worker_restore = worker_ids.iter().map(|w| Some(c.worker_file(k, w))).collect();
        tracing::info!("lockstep: resuming from the cut at round {k} in {}", c.round_dir(k).display());
    }

    // The monitor session sees every role come and go (liveliness) and their stats.
    let monitor = open_session(if roles.replay { &replay_net } else { &peer_net }).await.context("opening the first session")?;

    let (stats_tx, stats_rx) = tokio::sync::watch::channel(navrl_proto::ReplayStats::default());
    let (stop_replay_tx, stop_replay_rx) = tokio::sync::oneshot::channel::<()>();
    let replay = if roles.replay {
        Some(tokio::spawn(navrl_replay::run(monitor.clone(), cfg.replay.clone(), dims, keys.clone(), "replay-0".into(), cfg.run.seed ^ 0x7265, Some(stats_tx), async move {
            let _ = stop_replay_rx.await;
        })))
    } else {
        None
    };

    let shared = Arc::new(LearnerShared::default());
    let (stop_learner_tx, stop_learner_rx) = tokio::sync::oneshot::channel::<()>();
    let mut sessions = vec![];
    // The workers here trust the learner here; workers alone trust the configured key.
    let mut trust = if roles.learner { navrl_proto::Trust::Anyone } else { cfg.net.trust()? };
    let learner = if roles.learner {
        let (core, io) = super::common::learner_parts(&cfg, &run_dir, resume, shared.clone())?;
        if let Some(k) = &io.signer {
            trust = navrl_proto::Trust::Key(k.verifying_key());
        }
        let s = open_session(&peer_net).await.context("learner session")?;
        sessions.push(s.clone());
        Some(tokio::spawn(navrl_learner::run(s, cfg.learner(), core, keys.clone(), "learner-0".into(), io, async move {
            let _ = stop_learner_rx.await;
        })))
    } else {
        None
    };

    let epoch = now_epoch();
    let mut workers = vec![];
    let mut worker_stops = vec![];
    if roles.workers {
        for w in 0..cfg.run.workers {
            let s = open_session(&peer_net).await.with_context(|| format!("worker {w} session"))?;
            sessions.push(s.clone());
            let (tx, rx) = tokio::sync::oneshot::channel::<()>();
            worker_stops.push(tx);
            let id = worker_ids[w].clone();
            let wcfg = navrl_worker::WorkerConfig { restore: worker_restore[w].clone(), ..cfg.worker.clone() };
            let seed = navrl_sim::scenario::generator::splitmix(cfg.run.seed ^ ((w as u64) << 32) ^ if cfg.run.lockstep { 0 } else { epoch });
            workers.push(tokio::spawn(navrl_worker::run(s, wcfg, cfg.worker_rollout(), cfg.env.clone(), arch.clone(), keys.clone(), id, epoch, seed, (w as u64, cfg.run.workers as u64), trust.clone(), async move {
                let _ = rx.await;
            })));
        }
    }

    // Progress and events: worker stats, and who joins or leaves (liveliness).
    let worker_stats: Arc<Mutex<BTreeMap<String, WorkerStats>>> = Default::default();
    let ws = worker_stats.clone();
    let z = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
    let stats_sub = monitor.declare_subscriber(format!("navrl/{}/stats/worker/*", keys.run())).with(zenoh::handlers::RingChannel::new(16)).await.map_err(z)?;
    let stats_task = tokio::spawn(async move {
        while let Ok(s) = stats_sub.recv_async().await {
            if let Ok(Stats::Worker(w)) = decode::<Stats>(&s.payload().to_bytes(), &dims) {
                ws.lock().unwrap().insert(w.worker.clone(), w);
            }
        }
    });
    let alive = monitor.liveliness().declare_subscriber(format!("navrl/{}/alive/**", keys.run())).history(true).await.map_err(z)?;
    // Set once this process stops its own roles: their departures are expected then.
    let stopping = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stopping_seen = stopping.clone();
    let alive_task = tokio::spawn(async move {
        while let Ok(s) = alive.recv_async().await {
            let joined = s.kind() == zenoh::sample::SampleKind::Put;
            let key = s.key_expr().as_str().to_string();
            let parts: Vec<&str> = key.split('/').collect();
            let (role, id) = (parts.get(3).copied().unwrap_or("?"), parts.get(4).copied().unwrap_or("?"));
            if joined {
                tracing::info!("{role} {id} joined");
            } else if stopping_seen.load(Ordering::Relaxed) {
                tracing::info!("{role} {id} stopped");
            } else {
                tracing::warn!("{role} {id} left (liveliness token gone)");
            }
            super::progress::event(&serde_json::json!({"event": if joined { "joined" } else { "left" }, "role": role, "id": id}));
        }
    });
    let bar = super::progress::bar(quiet, cfg.run.minutes);
    let t0 = Instant::now();
    let budget = if cfg.run.minutes > 0.0 { Some(Duration::from_secs_f64(cfg.run.minutes * 60.0)) } else { None };
    tokio::pin!(signal);
    let mut tick = tokio::time::interval(Duration::from_millis(500));
    let stopped_by = loop {
        tokio::select! {
            _ = &mut signal => break "signal".to_string(),
            _ = tick.tick() => {}
        }
        if budget.is_some_and(|b| t0.elapsed() >= b) {
            break "time budget".to_string();
        }
        if let Some(c) = &cuts {
            c.prune(&worker_ids, 2);
        }
        if learner.as_ref().is_some_and(|l| l.is_finished()) {
            break "learner finished".to_string();
        }
        if roles.workers && !roles.learner && workers.iter().all(|w| w.is_finished()) {
            break "workers finished".to_string();
        }
        let (env_steps, episodes): (u64, u64) = worker_stats.lock().unwrap().values().fold((0, 0), |(s, e), w| (s + w.env_steps, e + w.episodes));
        if cfg.run.max_episodes > 0 && episodes >= cfg.run.max_episodes {
            break format!("episode budget ({episodes} episodes)");
        }
        let lag = shared.staleness_milli.load(Ordering::Relaxed) as f64 / 1000.0;
        let eval = shared.last_eval.lock().unwrap().as_ref().map(|r| r.summary.success_rate);
        let train_succ = {
            let w = worker_stats.lock().unwrap();
            if w.is_empty() { 0.0 } else { w.values().map(|s| s.success_rate).sum::<f32>() / w.len() as f32 }
        };
        super::progress::update(&bar, t0.elapsed(), shared.updates.load(Ordering::Relaxed), env_steps, train_succ, eval, lag, stats_rx.borrow().size);
    };
    tracing::info!("stopping ({stopped_by}) after {:.0} s", t0.elapsed().as_secs_f64());
    bar.finish_and_clear();

    // Orderly stop: workers flush, the learner checkpoints, the replay server snapshots.
    stopping.store(true, Ordering::Relaxed);
    for tx in worker_stops {
        let _ = tx.send(());
    }
    let mut summaries = vec![];
    for w in workers {
        match w.await {
            Ok(Ok(s)) => summaries.push(s),
            Ok(Err(e)) => tracing::error!("worker: {e:#}"),
            Err(e) => tracing::error!("worker task: {e}"),
        }
    }
    shared.stop.store(true, Ordering::Relaxed);
    let _ = stop_learner_tx.send(());
    let core = match learner {
        Some(l) => Some(l.await.context("learner task")?.context("learner")?),
        None => None,
    };
    let _ = stop_replay_tx.send(());
    let replay_stats = match replay {
        Some(r) => Some(r.await.context("replay task")?.context("replay server")?),
        None => None,
    };
    stats_task.abort();
    alive_task.abort();
    for s in sessions {
        close_session(s).await;
    }
    close_session(monitor).await;
    let env_steps = summaries.iter().map(|s| s.stats.env_steps).sum();
    let best = shared.best.lock().unwrap().clone();
    Ok(TrainOutcome { core, best, wall_s: t0.elapsed().as_secs_f64(), env_steps, workers: summaries, replay: replay_stats, stopped_by })
}
