//! `navrl chaos`: probes of a running cluster, and fuzzing of every decoder ([`super::fuzz`]).
//!
//! `navrl chaos acl` joins a secure cluster (deploy/zenoh/acl.json5) with the
//! credentials it is given and tries what each role must not do, with a positive
//! control beside each refusal so that a silent network does not pass as a refusal:
//! - no credentials, and a wrong password: the router must refuse the session;
//! - a worker's credentials: must not put weights, replay stats, priorities or sample replies, nor
//!   read another worker's transitions, nor write transitions or stats under another
//!   worker's id; must be able to write its own transitions (seen in the replay server's
//!   stats) and stats, and read weights;
//! - the learner's credentials: must be able to publish weights and priorities, ask for
//!   samples and read the workers' stats.
//!
//! It prints one JSON line, its last: every check, what was expected and what happened;
//! it exits 1 if any differs.

use super::common::{close_session, runtime};
use anyhow::Context;
use clap::{Args, Subcommand};
use navrl_proto::{decode, encode, Dims, Keys, NetConfig, Stats, TransitionBatch, F32s};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::Wait;

#[derive(Args)]
pub struct ChaosArgs {
    #[command(subcommand)]
    what: What,
}

#[derive(Subcommand)]
enum What {
    /// What a secure cluster's access control refuses.
    Acl(AclArgs),
    /// Mutational fuzzing of every decoder (stable toolchain, in process).
    Fuzz(super::fuzz::FuzzArgs),
}

#[derive(Args)]
struct AclArgs {
    /// The secure router, e.g. tls/replay-host:7447.
    #[arg(long)]
    connect: String,
    /// The clients' Zenoh config (TLS), e.g. deploy/zenoh/client.json5.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    #[arg(long, default_value = "default")]
    run: String,
    /// A worker's credentials and id: `w1:password`.
    #[arg(long)]
    worker: String,
    /// Another worker's credentials: `w2:password`.
    #[arg(long)]
    other: String,
    /// The learner's credentials: `learner:password`.
    #[arg(long)]
    learner: String,
}

fn creds(s: &str) -> anyhow::Result<(String, String)> {
    let (u, p) = s.split_once(':').with_context(|| format!("credentials `{s}`: expected user:password"))?;
    Ok((u.to_string(), p.to_string()))
}

/// Every sample a subscription sees, for a later look.
fn collect(s: &zenoh::Session, key: &str) -> anyhow::Result<(Arc<Mutex<Vec<Vec<u8>>>>, zenoh::pubsub::Subscriber<()>)> {
    let seen: Arc<Mutex<Vec<Vec<u8>>>> = Default::default();
    let w = seen.clone();
    let sub = s.declare_subscriber(key.to_string()).callback(move |x| w.lock().unwrap().push(x.payload().to_bytes().into_owned())).wait().map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
    Ok((seen, sub))
}

pub fn run(a: ChaosArgs) -> anyhow::Result<()> {
    match a.what {
        What::Acl(a) => runtime()?.block_on(acl(a)),
        What::Fuzz(a) => super::fuzz::run(a),
    }
}

async fn acl(a: AclArgs) -> anyhow::Result<()> {
    let net = |c: Option<(String, String)>| NetConfig { mode: Some("client".into()), connect: vec![a.connect.clone()], zenoh_config: a.zenoh_config.clone(), credentials: c, ..Default::default() };
    let keys = Keys::new(&a.run).map_err(anyhow::Error::msg)?;
    let (wc, oc, lc) = (creds(&a.worker)?, creds(&a.other)?, creds(&a.learner)?);
    let mut checks: Vec<(String, bool, bool)> = vec![];
    let mut check = |name: &str, expected: bool, got: bool| {
        eprintln!("{} {name}: expected {expected}, got {got}", if expected == got { "ok  " } else { "FAIL" });
        checks.push((name.to_string(), expected, got));
    };
    // Sessions are opened directly (not through NetConfig::with_env): the credentials
    // are the ones given here, not the environment's.
    let open = |n: NetConfig| async move { zenoh::open(n.to_zenoh()?).await.map_err(|e| anyhow::anyhow!("{e}")) };
    check("a client without credentials connects", false, open(net(None)).await.is_ok());
    check("a client with a wrong password connects", false, open(net(Some((wc.0.clone(), "wrong".into())))).await.is_ok());
    let worker = open(net(Some(wc.clone()))).await.context("the worker's session")?;
    let other = open(net(Some(oc.clone()))).await.context("the other worker's session")?;
    let learner = open(net(Some(lc.clone()))).await.context("the learner's session")?;
    // Declarations and samples need a moment to cross the router; a loaded machine needs
    // more, so the positive controls below wait until they hold (or 10 s).
    let settle = || tokio::time::sleep(Duration::from_millis(1500));
    let (at_learner_weights, _s1) = collect(&learner, &keys.weights())?;
    let (at_learner_stats, _s2) = collect(&learner, &keys.stats("replay", "*"))?;
    let (at_worker_weights, _s3) = collect(&worker, &keys.weights())?;
    let (at_worker_theirs, _s4) = collect(&worker, &keys.transitions(&oc.0))?;
    let (at_worker_stats, _s5) = collect(&worker, &keys.stats("replay", "*"))?;
    let (at_learner_worker_stats, _s6) = collect(&learner, &keys.stats("worker", "*"))?;
    settle().await;
    let put = |s: &zenoh::Session, k: String, v: Vec<u8>| s.put(k, v).wait().map_err(|e| anyhow::anyhow!("zenoh: {e}"));
    put(&worker, keys.weights(), b"forged weights".to_vec())?;
    put(&worker, keys.stats("replay", "replay-0"), b"forged stats".to_vec())?;
    put(&worker, keys.stats("worker", &wc.0), b"a worker's own stats".to_vec())?;
    put(&worker, keys.stats("worker", &oc.0), b"stats under another id".to_vec())?;
    put(&other, keys.transitions(&oc.0), b"their transitions".to_vec())?;
    // A batch under the other worker's id, sent with this worker's credentials.
    let dims = Dims { obs_dim: navrl_policy::Arch::default().zdim(), act_dim: 2 };
    let batch = |id: &str| {
        let (o, ad) = (dims.obs_dim, dims.act_dim);
        encode(&TransitionBatch { worker: id.into(), epoch: 7, floor: 0, obs_dim: o as u32, act_dim: ad as u32, seq: vec![0], policy_version: vec![0], env_slot: vec![0], step: vec![0], obs: F32s(vec![0.5; o]), next_obs: F32s(vec![0.5; o]), action: F32s(vec![0.0; ad]), prev_action: F32s(vec![0.0; ad]), reward: F32s(vec![0.0]), done: vec![0], truncated: vec![0], logp: F32s::default(), ..Default::default() })
    };
    put(&worker, keys.transitions(&oc.0), batch(&oc.0))?;
    put(&worker, keys.transitions(&wc.0), batch(&wc.0))?;
    put(&learner, keys.weights(), b"the learner's weights".to_vec())?;
    let q = worker.declare_queryable(keys.sample()).callback(|q| {
        let _ = q.reply(q.key_expr().clone(), b"forged sample".to_vec()).wait();
    });
    let q = q.await.map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
    settle().await;
    // A positive control too: asked again until the replay server answers (its table
    // may still be empty at the first ask), every answer kept for the forged check.
    let mut answers = vec![];
    let t = std::time::Instant::now();
    while !answers.iter().any(|a: &Vec<u8>| a.as_slice() != b"forged sample") && t.elapsed() < Duration::from_secs(10) {
        let replies = learner.get(keys.sample()).payload(encode(&navrl_proto::SampleRequest { batch: 1, table: navrl_proto::TableKind::Uniform, seed: None, wait_for_inserted: 0 })).timeout(Duration::from_secs(3)).await.map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
        while let Ok(r) = replies.recv_async().await {
            answers.push(match r.result() {
                Ok(s) => s.payload().to_bytes().into_owned(),
                Err(e) => e.payload().to_bytes().into_owned(),
            });
        }
    }
    drop(q);
    settle().await;
    let has = |v: &Arc<Mutex<Vec<Vec<u8>>>>, m: &[u8]| v.lock().unwrap().iter().any(|x| x.as_slice() == m);
    let origins = |w: &str| {
        at_worker_stats.lock().unwrap().iter().filter_map(|b| decode::<Stats>(b, &dims).ok()).any(|s| matches!(s, Stats::Replay(r) if r.origins.iter().any(|o| o.worker == w && o.epoch == 7)))
    };
    let t = std::time::Instant::now();
    while !(has(&at_worker_weights, b"the learner's weights") && origins(&wc.0) && has(&at_learner_worker_stats, b"a worker's own stats")) && t.elapsed() < Duration::from_secs(10) {
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    // Priorities: the replay server (a uniform table here) counts every valid update
    // it receives as unused, so its stats show whose arrived. The worker's goes first.
    let unused = || at_worker_stats.lock().unwrap().iter().rev().find_map(|b| match decode::<Stats>(b, &dims) {
        Ok(Stats::Replay(r)) => Some(r.rejected.iter().find(|(k, _)| k == "priorities_unused").map_or(0, |(_, v)| *v)),
        _ => None,
    });
    let update = encode(&navrl_proto::PriorityUpdate { key: vec![0], priority: F32s(vec![1.0]) });
    put(&worker, keys.priorities(), update.clone())?;
    settle().await;
    let before = unused().unwrap_or(0);
    put(&learner, keys.priorities(), update)?;
    let t = std::time::Instant::now();
    while unused().unwrap_or(0) <= before && t.elapsed() < Duration::from_secs(10) {
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    check("a worker's priority update reaches the replay server", false, before > 0);
    check("the learner's priority update reaches the replay server", true, unused().unwrap_or(0) > before);
    check("a worker's weights reach the learner", false, has(&at_learner_weights, b"forged weights"));
    check("a worker's replay stats reach the learner", false, has(&at_learner_stats, b"forged stats"));
    check("a worker's own stats reach the learner", true, has(&at_learner_worker_stats, b"a worker's own stats"));
    check("a worker's stats under another worker's id reach the learner", false, has(&at_learner_worker_stats, b"stats under another id"));
    check("a worker's sample reply reaches the learner", false, answers.iter().any(|a| a.as_slice() == b"forged sample"));
    check("the replay server answers the learner's sample request", true, answers.iter().any(|a| a.as_slice() != b"forged sample"));
    // (Its own puts under that key reach its own subscriber inside its session.)
    check("another worker's transitions reach a worker", false, has(&at_worker_theirs, b"their transitions"));
    check("the learner's weights reach a worker", true, has(&at_worker_weights, b"the learner's weights"));
    check("a worker's own transitions are stored", true, origins(&wc.0));
    check("a worker's transitions under another worker's id are stored", false, origins(&oc.0));
    for s in [worker, other, learner] {
        close_session(s).await;
    }
    let ok = checks.iter().all(|(_, e, g)| e == g);
    println!("{}", serde_json::json!({"chaos": "acl", "passed": ok, "checks": checks.iter().map(|(n, e, g)| serde_json::json!({"check": n, "expected": e, "got": g})).collect::<Vec<_>>()}));
    if !ok {
        anyhow::bail!("the access control let through what it must refuse, or refused what it must let through");
    }
    Ok(())
}
