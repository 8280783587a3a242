//! Pieces every role command shares: sessions, signals, ports, overrides.

use anyhow::Context;
use navrl_proto::NetConfig;
use std::time::Duration;

/// Opens a Zenoh session; the error names the endpoints.
pub async fn open_session(net: &NetConfig) -> anyhow::Result<zenoh::Session> {
    let cfg = net.clone().with_env()?.to_zenoh()?;
    zenoh::open(cfg).await.map_err(|e| anyhow::anyhow!("opening a zenoh session (listen {:?}, connect {:?}): {e}", net.listen, net.connect))
}

/// Closes a session, bounded: Zenoh's close has been seen to block behind Docker networking.
pub async fn close_session(s: zenoh::Session) {
    let _ = tokio::time::timeout(Duration::from_secs(3), s.close()).await;
}

/// Resolves on Ctrl-C or SIGTERM. The handlers are installed by this call, not when
/// the future is first polled: a service polls it only once it is running, and a
/// signal before that would kill it with the default action (the faults test's
/// learner, stopped just after it had published). Call it inside the runtime, first.
pub fn shutdown_signal() -> impl std::future::Future<Output = ()> {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        let mut term = signal(SignalKind::terminate()).expect("installing a SIGTERM handler");
        let mut int = signal(SignalKind::interrupt()).expect("installing a SIGINT handler");
        async move {
            tokio::select! {
                _ = int.recv() => {}
                _ = term.recv() => {}
            }
        }
    }
    #[cfg(not(unix))]
    {
        async {
            let _ = tokio::signal::ctrl_c().await;
        }
    }
}

/// A TCP port free on loopback right now.
pub fn free_port() -> anyhow::Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free loopback port")?;
    Ok(l.local_addr()?.port())
}

/// The multi-thread runtime every command uses (Zenoh needs multi-thread; two
/// workers suffice: the heavy loops run on their own threads).
pub fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("starting the async runtime")
}

/// Milliseconds since the epoch: a worker's epoch, strictly increasing across restarts.
pub fn now_epoch() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis() as u64).unwrap_or(0)
}

/// The learner's core (fresh, or resumed from `run_dir`) and its I/O: the validation and
/// test scenarios it evaluates on (none when evaluation is off). Shared by `navrl train`
/// and `navrl learner`.
pub fn learner_parts(cfg: &super::config::NavrlConfig, run_dir: &std::path::Path, resume: bool, shared: std::sync::Arc<navrl_learner::service::LearnerShared>) -> anyhow::Result<(navrl_learner::core::LearnerCore, navrl_learner::service::LearnerIo)> {
    let core = if let Some(p) = &cfg.learner.restore {
        navrl_learner::service::load_checkpoint(p, &cfg.arch)?
    } else if resume {
        navrl_learner::service::resume(run_dir, &cfg.arch)?
    } else { navrl_learner::core::LearnerCore::new(cfg.arch.clone(), cfg.ddpg.clone(), cfg.ppo.clone(), cfg.run.seed) };
    if resume {
        // The best policy so far, and its score: a resumed run keeps it unless it does better.
        let best = navrl_learner::select::BestPolicy::load(&navrl_learner::service::best_policy_path(run_dir))?;
        if let Some(b) = &best {
            tracing::info!("learner: resumed with the best policy so far (validation success {:.1}% at {} updates)", 100.0 * b.val.success_rate, b.updates);
        }
        *shared.best.lock().unwrap() = best;
    }
    let scenarios = |split: navrl_sim::Split| -> anyhow::Result<Vec<_>> {
        if cfg.learner.eval_every_env_steps == 0 && cfg.learner.eval_every_episodes == 0 {
            return Ok(vec![]);
        }
        navrl_sim::eval::split_scenarios(split, cfg.learner.eval_scenarios).with_context(|| format!("generating the {} scenarios", split.name()))
    };
    let key_path = cfg.net.weights_key.clone().unwrap_or_else(|| run_dir.join("weights.key"));
    let signer = navrl_proto::auth::signing_key(&key_path)?;
    tracing::info!("learner: weights signed with key {} (public key in {})", navrl_proto::auth::hex(signer.verifying_key().as_bytes()), navrl_proto::auth::public_path(&key_path).display());
    let io = navrl_learner::service::LearnerIo { run_dir: run_dir.to_path_buf(), test_scenarios: scenarios(navrl_sim::Split::Test)?, val_scenarios: scenarios(navrl_sim::Split::Val)?, env: cfg.env.clone(), shared, signer: Some(signer), config_text: cfg.to_toml() };
    Ok((core, io))
}

/// An origin's counters in the summary JSON every replay server prints when it stops.
pub fn origin_json(o: &navrl_proto::OriginStats) -> serde_json::Value {
    serde_json::json!({"worker": o.worker, "epoch": o.epoch, "inserted": o.inserted, "watermark": o.watermark, "duplicates": o.duplicates, "gaps": o.gaps, "refused": o.refused, "lost": o.lost})
}
