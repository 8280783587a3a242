//! One role per process, for lab machines and docker-compose:
//! `navrl replay-server`, `navrl learner`, `navrl worker`.

use super::common::{close_session, now_epoch, open_session, runtime, shutdown_signal};
use super::config::NavrlConfig;
use anyhow::Context;
use clap::Args;
use navrl_learner::LearnerShared;
use navrl_proto::{Dims, Keys};
use std::path::PathBuf;
use std::sync::Arc;

/// Flags every role takes.
#[derive(Args, Clone)]
pub struct RoleArgs {
    /// Configuration file (built-in defaults when absent).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Endpoints to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(long)]
    pub listen: Vec<String>,
    /// Endpoints to connect to, e.g. tcp/replay-host:7447 (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// A Zenoh JSON5 config used as the base (TLS, user/password, access control).
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// peer, client or router.
    #[arg(long)]
    pub mode: Option<String>,
    /// Role id (key-expression safe).
    #[arg(long)]
    pub id: Option<String>,
    /// Run name (overrides `run.name`): every role of one run must share it, since it is
    /// the second segment of every key expression.
    #[arg(long)]
    pub run: Option<String>,
    /// Workers and robots: the key weights must be signed with (64 hex characters, or
    /// a file holding them, e.g. the learner's `weights.key.pub`).
    #[arg(long)]
    pub weights_public_key: Option<String>,
    /// The learner: its signing key file (made if missing; default <run dir>/weights.key).
    #[arg(long)]
    pub weights_key: Option<PathBuf>,
    /// Accept unsigned weights, and weights signed by anyone.
    #[arg(long)]
    pub insecure: bool,
}

impl RoleArgs {
    pub fn config(&self) -> anyhow::Result<NavrlConfig> {
        let mut c = match &self.config {
            Some(p) => NavrlConfig::load(p)?,
            None => NavrlConfig::default(),
        };
        if !self.listen.is_empty() {
            c.net.listen = self.listen.clone();
        }
        if !self.connect.is_empty() {
            c.net.connect = self.connect.clone();
        }
        if self.zenoh_config.is_some() {
            c.net.zenoh_config = self.zenoh_config.clone();
        }
        if self.mode.is_some() {
            c.net.mode = self.mode.clone();
        }
        if let Some(r) = &self.run {
            c.run.name = r.clone();
        }
        if self.weights_public_key.is_some() {
            c.net.weights_public_key = self.weights_public_key.clone();
        }
        if self.weights_key.is_some() {
            c.net.weights_key = self.weights_key.clone();
        }
        c.net.insecure |= self.insecure;
        c.validate().map_err(anyhow::Error::msg)?;
        Ok(c)
    }
}

#[derive(Args)]
pub struct ReplayArgs {
    #[command(flatten)]
    pub role: RoleArgs,
    /// Snapshot and log directory (none: memory only).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
}

#[derive(Args)]
pub struct LearnerArgs {
    #[command(flatten)]
    pub role: RoleArgs,
    /// Checkpoints and metrics go here.
    #[arg(long, default_value = "runs/learner")]
    pub run_dir: PathBuf,
    /// Continue from run_dir's latest checkpoint.
    #[arg(long)]
    pub resume: bool,
}

#[derive(Args)]
pub struct WorkerArgs {
    #[command(flatten)]
    pub role: RoleArgs,
    /// This worker's share of the training layouts: index and count (by default a hash
    /// of the id picks one of 1024 shards, so that scaled-out workers see different layouts).
    #[arg(long)]
    pub shard: Option<u64>,
    #[arg(long, default_value_t = 1024)]
    pub shards: u64,
    /// Stop after this many environment steps (0: until stopped).
    #[arg(long)]
    pub max_env_steps: Option<u64>,
}

pub fn replay(a: ReplayArgs) -> anyhow::Result<()> {
    let mut cfg = a.role.config()?;
    if a.data_dir.is_some() {
        cfg.replay.data_dir = a.data_dir.clone();
    }
    if cfg.net.mode.is_none() {
        cfg.net.mode = Some("router".into());
    }
    if cfg.net.listen.is_empty() {
        cfg.net.listen = vec!["tcp/0.0.0.0:7447".into()];
    }
    let id = a.role.id.clone().unwrap_or_else(|| "replay-0".into());
    let keys = Keys::new(&cfg.run.name).map_err(anyhow::Error::msg)?;
    let dims = Dims { obs_dim: cfg.arch.zdim(), act_dim: cfg.arch.adim };
    runtime()?.block_on(async move {
        let stop = shutdown_signal();
        let s = open_session(&cfg.net).await?;
        let st = navrl_replay::run(s.clone(), cfg.replay.clone(), dims, keys, id, cfg.run.seed, None, stop).await?;
        println!("{}", serde_json::json!({"role": "replay", "inserted": st.inserted, "size": st.size, "duplicates": st.duplicates, "gaps": st.gaps, "refused": st.refused, "origins": st.origins.iter().map(super::common::origin_json).collect::<Vec<_>>()}));
        close_session(s).await;
        Ok(())
    })
}

pub fn learner(a: LearnerArgs) -> anyhow::Result<()> {
    let cfg = a.role.config()?;
    let id = a.role.id.clone().unwrap_or_else(|| "learner-0".into());
    let keys = Keys::new(&cfg.run.name).map_err(anyhow::Error::msg)?;
    std::fs::create_dir_all(&a.run_dir).with_context(|| format!("creating {}", a.run_dir.display()))?;
    std::fs::write(a.run_dir.join("config.toml"), cfg.to_toml())?;
    let shared = Arc::new(LearnerShared::default());
    let (core, io) = super::common::learner_parts(&cfg, &a.run_dir, a.resume, shared.clone())?;
    let counters = shared.clone();
    runtime()?.block_on(async move {
        let stop = shutdown_signal();
        let s = open_session(&cfg.net).await?;
        let core = navrl_learner::run(s.clone(), cfg.learner(), core, keys, id, io, async move {
            stop.await;
            shared.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        })
        .await?;
        println!("{}", serde_json::json!({"role": "learner", "updates": core.updates, "version": core.version, "rollbacks": counters.rollbacks.load(std::sync::atomic::Ordering::Relaxed), "episodes": counters.episodes.load(std::sync::atomic::Ordering::Relaxed), "worker_stats_refused": counters.stats_refused.load(std::sync::atomic::Ordering::Relaxed)}));
        close_session(s).await;
        Ok(())
    })
}

pub fn worker(a: WorkerArgs) -> anyhow::Result<()> {
    let mut cfg = a.role.config()?;
    if let Some(m) = a.max_env_steps {
        cfg.worker.max_env_steps = m;
    }
    let id = a.role.id.clone().unwrap_or_else(default_worker_id);
    let keys = Keys::new(&cfg.run.name).map_err(anyhow::Error::msg)?;
    let shards = a.shards.max(1);
    let shard = a.shard.unwrap_or_else(|| id.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3)) % shards);
    let epoch = now_epoch();
    let seed = navrl_sim::scenario::generator::splitmix(cfg.run.seed ^ epoch ^ (shard << 32));
    let trust = cfg.net.trust()?;
    runtime()?.block_on(async move {
        let stop = shutdown_signal();
        let s = open_session(&cfg.net).await?;
        let sum = navrl_worker::run(s.clone(), cfg.worker.clone(), cfg.worker_rollout(), cfg.env.clone(), cfg.arch.clone(), keys, id.clone(), epoch, seed, (shard, shards), trust, stop).await?;
        println!("{}", serde_json::json!({"role": "worker", "worker": id, "epoch": epoch, "produced": sum.produced, "sent": sum.stats.sent, "resent": sum.stats.resent, "acknowledged": sum.acknowledged, "refused": sum.refused, "env_steps": sum.stats.env_steps, "policy_version": sum.stats.policy_version, "episodes": sum.stats.episodes}));
        close_session(s).await;
        Ok(())
    })
}

/// `w-<hostname>`, reduced to key-expression-safe characters (one per container).
fn default_worker_id() -> String {
    host_id("w")
}

/// `<prefix>-<hostname>`, reduced to key-expression-safe characters.
pub fn host_id(prefix: &str) -> String {
    let host = std::fs::read_to_string("/etc/hostname").ok().or_else(|| std::env::var("HOSTNAME").ok()).unwrap_or_else(|| "local".into());
    let clean: String = host.trim().chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '-' }).take(60).collect();
    format!("{prefix}-{}", if clean.is_empty() { "local".to_string() } else { clean })
}
