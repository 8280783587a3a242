//! The fault and hostile-input suite: the real binaries on loopback, around a Zenoh
//! router this test holds (so that stopping the replay server cuts the service, not
//! the network, and the test keeps watching every role's stats):
//! - the replay server SIGKILLed 20 times while two workers produce: after every
//!   restart each origin's watermark is at least what its worker saw acknowledged
//!   before the kill; at the end nothing is stored twice and the buffers drain;
//! - the learner SIGKILLed 20 times, restarted with and without `--resume`: the
//!   versions a worker sees only increase, and it adopts every new learner's weights;
//! - a worker SIGKILLed 20 times: its last successor's data is stored exactly once;
//! - a partition: the replay server stopped (SIGSTOP) for 30 s while workers produce:
//!   they fill their buffers, pause, and after SIGCONT everything is stored;
//! - a hostile peer: 10^6 messages on every topic the cluster listens on (random and
//!   mutated bytes, oversized and non-finite payloads, forged origins and stats,
//!   forged and replayed weights, absurd sample requests): no process dies, every
//!   refusal is counted under its reason, the real workers' data and watermarks are
//!   untouched, the learner keeps updating and the workers keep the real weights.
//! The table at the end goes into docs/reliability.md
//! (`cargo test --release --test faults -- --nocapture`; `NAVRL_FAULT_ROUNDS` for more
//! kills than 20, `NAVRL_FAULT_ONLY=replay,hostile` for some parts alone).

mod util;

use navrl_proto::{decode, encode, Dims, Keys, SampleRequest, Stats, TableKind, TransitionBatch, F32s};
use rand::{RngExt, SeedableRng};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use util::{navrl, write_config, Proc};
use zenoh::Wait;

const RUN: &str = "faults";
/// The replay table's capacity in this suite.
const CAPACITY: u64 = 4_000_000;

/// What the test sees of the cluster: the newest stats of every role.
#[derive(Default)]
struct Seen {
    workers: BTreeMap<String, navrl_proto::WorkerStats>,
    replay: Option<navrl_proto::ReplayStats>,
    learner: Option<navrl_proto::LearnerStats>,
    /// Every policy version each worker reported, in order.
    versions: BTreeMap<String, Vec<u64>>,
    /// When the learner's update count last moved, and the longest it did not.
    learner_moved: Option<(u64, Instant)>,
    longest_stall: Duration,
}

struct Cluster {
    router: zenoh::Session,
    ep: String,
    dir: PathBuf,
    cfg: PathBuf,
    seen: Arc<Mutex<Seen>>,
    dims: Dims,
}

impl Cluster {
    /// `worker_extra`: more keys of the `[worker]` table.
    fn new(dir: &Path, worker_extra: &str) -> Cluster {
        let (router, ep) = util::router(Some(3000));
        let cfg = write_config(dir, &format!("[worker]\nstats_interval_ms = 200\n{worker_extra}\n[replay]\ncapacity = {CAPACITY}\nsnapshot_interval_s = 3\nstats_interval_ms = 200\n[replay.limiter]\nerror_buffer = 1e12\n[learner]\ncheckpoint_every = 300\n"));
        let dims = Dims { obs_dim: navrl_policy::Arch::default().zdim(), act_dim: 2 };
        let seen: Arc<Mutex<Seen>> = Default::default();
        let s2 = seen.clone();
        let sub = router
            .declare_subscriber(format!("navrl/{RUN}/stats/**"))
            .callback(move |s| {
                let Ok(st) = decode::<Stats>(&s.payload().to_bytes(), &dims) else { return };
                let mut g = s2.lock().unwrap();
                match st {
                    Stats::Worker(w) => {
                        g.versions.entry(w.worker.clone()).or_default().push(w.policy_version);
                        g.workers.insert(w.worker.clone(), w);
                    }
                    Stats::Replay(r) if Keys::last_chunk(s.key_expr().as_str()) == "replay-0" => g.replay = Some(r),
                    Stats::Learner(l) => {
                        let now = Instant::now();
                        match g.learner_moved {
                            Some((u, _)) if u == l.updates => {}
                            Some((_, t)) => {
                                g.longest_stall = g.longest_stall.max(now - t);
                                g.learner_moved = Some((l.updates, now));
                            }
                            None => g.learner_moved = Some((l.updates, now)),
                        }
                        g.learner = Some(l);
                    }
                    _ => {}
                }
            })
            .wait()
            .unwrap();
        std::mem::forget(sub);
        Cluster { router, ep, dir: dir.to_path_buf(), cfg, seen, dims }
    }

    fn cmd(&self, args: &[&str]) -> std::process::Command {
        let mut c = navrl();
        c.args(args).args(["--run", RUN, "--connect", &self.ep]).arg("--config").arg(&self.cfg);
        c
    }

    fn replay(&self) -> Proc {
        let mut c = self.cmd(&["replay-server", "--mode", "peer", "--listen", "tcp/127.0.0.1:0", "--id", "replay-0"]);
        c.arg("--data-dir").arg(self.dir.join("replay"));
        Proc::start(c)
    }

    fn learner(&self, resume: bool) -> Proc {
        let mut c = self.cmd(&["learner", "--id", "learner-0"]);
        c.arg("--run-dir").arg(self.dir.join("learner")).arg("--weights-key").arg(self.key());
        if resume {
            c.arg("--resume");
        }
        Proc::start(c)
    }

    fn key(&self) -> PathBuf {
        self.dir.join("weights.key")
    }

    fn worker(&self, id: &str, steps: u64) -> Proc {
        if !navrl_proto::auth::public_path(&self.key()).exists() {
            navrl_proto::auth::signing_key(&self.key()).unwrap();
        }
        let mut c = self.cmd(&["worker", "--id", id, "--max-env-steps", &steps.to_string()]);
        c.arg("--weights-public-key").arg(navrl_proto::auth::public_path(&self.key()));
        Proc::start(c)
    }

    /// Workers w1 and w2, unbounded, once both have seen transitions acknowledged.
    fn two_producing_workers(&self) -> [Proc; 2] {
        let workers = [self.worker("w1", 0), self.worker("w2", 0)];
        self.wait("both workers acknowledged", Duration::from_secs(60), |s| s.workers.values().filter(|w| w.acknowledged > 0).count() == 2);
        workers
    }

    fn wait(&self, what: &str, timeout: Duration, f: impl Fn(&Seen) -> bool) {
        let t0 = Instant::now();
        while !f(&self.seen.lock().unwrap()) {
            assert!(t0.elapsed() < timeout, "{what} within {timeout:?}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Acknowledged transitions per worker, as the workers last reported them.
    fn acked(&self) -> BTreeMap<String, u64> {
        self.seen.lock().unwrap().workers.iter().map(|(k, w)| (k.clone(), w.acknowledged)).collect()
    }
}

fn stop(p: &mut Proc, what: &str) -> serde_json::Value {
    p.signal(libc::SIGTERM);
    assert!(p.finish(Duration::from_secs(60)).success(), "{what} failed to stop cleanly");
    p.seen.iter().rev().find_map(|l| serde_json::from_str::<serde_json::Value>(l).ok().filter(|v| v.get("role").is_some())).unwrap_or_default()
}

fn rounds() -> usize {
    std::env::var("NAVRL_FAULT_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(20)
}

/// The suite's table rows.
#[derive(Default)]
struct Table(Vec<(String, String)>);

impl Table {
    fn row(&mut self, k: &str, v: impl ToString) {
        self.0.push((k.into(), v.to_string()));
    }
}

fn replay_kills(t: &mut Table) {
    let dir = tempfile::tempdir().unwrap();
    let c = Cluster::new(dir.path(), "");
    let mut replay = c.replay();
    let mut workers = c.two_producing_workers();
    let mut lost = 0u64;
    for k in 0..rounds() {
        std::thread::sleep(Duration::from_millis(900));
        let before = c.acked();
        replay.signal(libc::SIGKILL);
        replay.finish(Duration::from_secs(10));
        c.seen.lock().unwrap().replay = None;
        replay = c.replay();
        // What each worker saw acknowledged before the kill is there after the restart.
        c.wait("the restarted replay server's stats", Duration::from_secs(30), |s| s.replay.as_ref().is_some_and(|r| r.origins.len() >= 2));
        let r = c.seen.lock().unwrap().replay.clone().unwrap();
        for (w, acked) in &before {
            let wm = r.origins.iter().filter(|o| &o.worker == w).map(|o| o.watermark).max().unwrap_or(0);
            if wm < *acked {
                lost += acked - wm;
                eprintln!("kill {k}: {w} saw {acked} acknowledged, the restarted server has {wm}");
            }
        }
    }
    std::thread::sleep(Duration::from_secs(1));
    let summaries: Vec<_> = workers.iter_mut().map(|w| stop(w, "a worker")).collect();
    let st = stop(&mut replay, "the replay server");
    let stored: u64 = st["origins"].as_array().unwrap().iter().map(|o| o["inserted"].as_u64().unwrap()).sum();
    let mut twice = 0i64;
    for w in &summaries {
        assert_eq!(w["acknowledged"], w["produced"], "the buffer drained: {w}");
        let o = st["origins"].as_array().unwrap().iter().find(|o| o["worker"] == w["worker"] && o["epoch"] == w["epoch"]).unwrap();
        twice += o["inserted"].as_i64().unwrap() - w["produced"].as_i64().unwrap();
        assert_eq!(o["inserted"], w["produced"], "every transition stored once: {o} {w}");
    }
    // The table holds each stored transition once (it evicts the oldest beyond capacity).
    assert_eq!(st["size"].as_u64().unwrap(), stored.min(CAPACITY), "the table holds each stored transition once");
    assert_eq!(lost, 0, "acknowledged transitions lost across replay kills");
    t.row("replay server SIGKILLs survived", rounds());
    t.row("acknowledged transitions lost (replay kills)", lost);
    t.row("transitions stored twice (replay kills)", twice);
    t.row("resends deduplicated (replay kills)", st["duplicates"].as_u64().unwrap());
    t.row("transitions produced and stored (replay kills)", stored);
}

fn learner_kills(t: &mut Table) {
    let dir = tempfile::tempdir().unwrap();
    let c = Cluster::new(dir.path(), "");
    let mut replay = c.replay();
    let mut learner = c.learner(false);
    let mut worker = c.worker("w1", 0);
    c.wait("the worker on the first learner's weights", Duration::from_secs(60), |s| s.workers.get("w1").is_some_and(|w| w.policy_version > 0));
    let mut adopted = 0;
    for k in 0..rounds() {
        std::thread::sleep(Duration::from_millis(1500));
        let before = c.seen.lock().unwrap().workers["w1"].policy_version;
        learner.signal(libc::SIGKILL);
        learner.finish(Duration::from_secs(10));
        // With --resume every other time, once a checkpoint exists.
        let resume = k % 2 == 1 && c.dir.join("learner/checkpoints/latest.safetensors").exists();
        learner = c.learner(resume);
        c.wait("the worker on the new learner's weights", Duration::from_secs(30), |s| s.workers["w1"].policy_version > before);
        adopted += 1;
    }
    let versions = c.seen.lock().unwrap().versions["w1"].clone();
    assert!(versions.windows(2).all(|w| w[1] >= w[0]), "versions went backwards as the worker saw them: {versions:?}");
    stop(&mut worker, "the worker");
    stop(&mut learner, "the learner");
    stop(&mut replay, "the replay server");
    t.row("learner SIGKILLs survived (half restarted with --resume)", rounds());
    t.row("new learners' weights adopted by the worker", format!("{adopted} of {}", rounds()));
    t.row("weights versions going backwards", 0);
}

fn worker_kills(t: &mut Table) {
    let dir = tempfile::tempdir().unwrap();
    let c = Cluster::new(dir.path(), "");
    let mut replay = c.replay();
    for _ in 0..rounds() {
        let mut w = c.worker("w1", 0);
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_millis(700) {
            std::thread::sleep(Duration::from_millis(50));
        }
        w.signal(libc::SIGKILL);
        w.finish(Duration::from_secs(10));
    }
    let mut last = c.worker("w1", 20_000);
    assert!(last.finish(Duration::from_secs(120)).success());
    let w = last.json("role", "worker");
    let st = stop(&mut replay, "the replay server");
    let o = st["origins"].as_array().unwrap().iter().find(|o| o["epoch"] == w["epoch"]).unwrap().clone();
    assert_eq!(o["inserted"], w["produced"], "the successor's data stored exactly once: {o} {w}");
    let stored: u64 = st["origins"].as_array().unwrap().iter().map(|o| o["inserted"].as_u64().unwrap()).sum();
    assert_eq!(st["size"].as_u64().unwrap(), stored.min(CAPACITY));
    t.row("worker SIGKILLs survived", rounds());
    t.row("successor's transitions stored exactly once", format!("{} of {}", o["inserted"], w["produced"]));
    t.row("successor's resends the replay server discarded as duplicates", &o["duplicates"]);
}

fn partition(t: &mut Table) {
    let dir = tempfile::tempdir().unwrap();
    let c = Cluster::new(dir.path(), "buffer_limit = 30000");
    let mut replay = c.replay();
    let mut workers = c.two_producing_workers();
    replay.signal(libc::SIGSTOP);
    let t0 = Instant::now();
    c.wait("both buffers full", Duration::from_secs(30), |s| s.workers.values().all(|w| w.buffered >= 30_000));
    let steps = |c: &Cluster| c.seen.lock().unwrap().workers.values().map(|w| w.env_steps).sum::<u64>();
    let a = steps(&c);
    std::thread::sleep(Duration::from_secs(30u64.saturating_sub(t0.elapsed().as_secs()).max(3)));
    let b = steps(&c);
    assert_eq!(a, b, "paused workers take no step");
    let before = c.acked();
    replay.signal(libc::SIGCONT);
    // Each worker reconnects on Zenoh's retry schedule, seconds apart after a long outage:
    // wait for its buffer to be acknowledged rather than for a fixed time.
    c.wait("both buffers acknowledged after the partition", Duration::from_secs(30), |s| s.workers.iter().all(|(k, w)| w.acknowledged >= before.get(k).copied().unwrap_or(0) + 30_000));
    let summaries: Vec<_> = workers.iter_mut().map(|w| stop(w, "a worker")).collect();
    let st = stop(&mut replay, "the replay server");
    for w in &summaries {
        assert_eq!(w["acknowledged"], w["produced"], "nothing lost within the buffer: {w}");
        let o = st["origins"].as_array().unwrap().iter().find(|o| o["worker"] == w["worker"]).unwrap();
        assert_eq!(o["inserted"], w["produced"]);
    }
    t.row("partition (replay server stopped 30 s): buffers filled, workers paused", "yes");
    t.row("transitions lost in the partition", 0);
}

/// A hostile peer on the router: what it sends, and where.
fn hostile(t: &mut Table) {
    let dir = tempfile::tempdir().unwrap();
    let c = Cluster::new(dir.path(), "");
    let mut replay = c.replay();
    let mut learner = c.learner(false);
    let mut workers = [c.worker("w1", 0), c.worker("w2", 0)];
    c.wait("the workers on real weights", Duration::from_secs(60), |s| s.workers.values().filter(|w| w.policy_version > 0).count() == 2 && s.learner.as_ref().is_some_and(|l| l.updates > 50));
    let keys = Keys::new(RUN).unwrap();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(5);
    let d = c.dims;
    let batch = |worker: &str, n: usize, v: f32| TransitionBatch { worker: worker.into(), epoch: 9, floor: 0, obs_dim: d.obs_dim as u32, act_dim: 2, seq: (0..n as u64).collect(), policy_version: vec![1; n], env_slot: vec![0; n], step: vec![0; n], obs: F32s(vec![v; n * d.obs_dim]), next_obs: F32s(vec![0.1; n * d.obs_dim]), action: F32s(vec![0.0; 2 * n]), prev_action: F32s(vec![0.0; 2 * n]), reward: F32s(vec![0.0; n]), done: vec![0; n], truncated: vec![0; n], logp: F32s::default(), ..Default::default() };
    let valid = encode(&batch("h1", 8, 0.5));
    // Captured real weights, to replay later.
    let captured: Arc<Mutex<Option<Vec<u8>>>> = Default::default();
    let cap = captured.clone();
    let csub = c.router.declare_subscriber(keys.weights()).callback(move |s| *cap.lock().unwrap() = Some(s.payload().to_bytes().into_owned())).wait().unwrap();
    // The learner publishes every 50 updates, and the rate limiter can hold it a while.
    let t0 = Instant::now();
    while captured.lock().unwrap().is_none() && t0.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(100));
    }
    drop(csub);
    let real_weights = captured.lock().unwrap().clone().expect("the learner's weights within 30 s");
    let mut unsigned = navrl_learner::core::bundle_to_weights(RUN, &navrl_learner::core::LearnerCore::new(Default::default(), Default::default(), Default::default(), 1).policy_bundle());
    unsigned.version = u64::MAX;
    let unsigned = encode(&unsigned);
    let mut forged_stats = navrl_proto::ReplayStats { accepting: false, inserted: u64::MAX, ..Default::default() };
    forged_stats.origins.push(navrl_proto::OriginStats { worker: "w1".into(), epoch: 0, watermark: u64::MAX, ..Default::default() });
    let forged_stats = encode(&Stats::Replay(forged_stats));
    let before = c.seen.lock().unwrap().replay.clone().unwrap();
    let p = |k: String| c.router.declare_publisher(k).congestion_control(zenoh::qos::CongestionControl::Block).wait().unwrap();
    let (own, theirs, weights, stats, wstats) = (p(keys.transitions("h1")), p(keys.transitions("w1")), p(keys.weights()), p(keys.stats("replay", "replay-0")), p(keys.stats("worker", "w1")));
    let total = 1_000_000usize;
    let mut sent_to_replay = 0u64;
    let mut queries = 0u64;
    let mut counts: BTreeMap<&str, u64> = BTreeMap::new();
    let t0 = Instant::now();
    for i in 0..total {
        let kind = i % 20;
        let mut mutate = |b: &[u8]| {
            let mut b = b.to_vec();
            for _ in 0..rng.random_range(1..6) {
                let j = rng.random_range(0..b.len());
                b[j] = rng.random();
            }
            b
        };
        match kind {
            0..=5 => {
                // Random bytes and mutated batches on its own key.
                let m = if kind < 3 { (0..rng.random_range(0..512)).map(|_| rng.random()).collect() } else { mutate(&valid) };
                own.put(m).wait().unwrap();
                sent_to_replay += 1;
                *counts.entry("random or mutated transitions").or_default() += 1;
            }
            6 => {
                // Non-finite values, well framed.
                own.put(encode(&batch("h1", 4, f32::NAN))).wait().unwrap();
                sent_to_replay += 1;
                *counts.entry("non-finite transitions").or_default() += 1;
            }
            7 => {
                // Forged origin: another worker's id in the batch.
                own.put(encode(&batch("w1", 4, 0.5))).wait().unwrap();
                sent_to_replay += 1;
                *counts.entry("forged origins").or_default() += 1;
            }
            8 => {
                // Random bytes on a real worker's key (never a well-framed batch).
                theirs.put((0..rng.random_range(0..256)).map(|_| rng.random::<u8>() | 0x80).collect::<Vec<u8>>()).wait().unwrap();
                sent_to_replay += 1;
                *counts.entry("random bytes on a worker's key").or_default() += 1;
            }
            9..=11 => {
                let m = match kind {
                    9 => unsigned.clone(),
                    10 => real_weights.clone(),
                    _ => mutate(&real_weights[..real_weights.len().min(4096)]),
                };
                weights.put(m).wait().unwrap();
                *counts.entry("forged, replayed and mutated weights").or_default() += 1;
            }
            12 | 13 => {
                stats.put(if kind == 12 { forged_stats.clone() } else { mutate(&forged_stats) }).wait().unwrap();
                *counts.entry("forged replay stats").or_default() += 1;
            }
            14 => {
                wstats.put((0..64).map(|_| rng.random::<u8>()).collect::<Vec<u8>>()).wait().unwrap();
                *counts.entry("random worker stats").or_default() += 1;
            }
            15 if i % 400 == 15 => {
                // Absurd sample requests (fewer: each is a query the server answers).
                let req = match (i / 400) % 3 {
                    0 => SampleRequest { batch: 256, table: TableKind::Fifo, seed: None, wait_for_inserted: 0 },
                    1 => SampleRequest { batch: 256, table: TableKind::Uniform, seed: None, wait_for_inserted: u64::MAX },
                    _ => SampleRequest { batch: 0, table: TableKind::Uniform, seed: None, wait_for_inserted: 0 },
                };
                let _ = c.router.get(keys.sample()).payload(encode(&req)).timeout(Duration::from_millis(300)).callback(|_| {}).wait();
                queries += 1;
                *counts.entry("absurd sample requests").or_default() += 1;
            }
            16 if i % 50_000 == 16 => {
                // Oversized: above the transitions limit.
                own.put(vec![0u8; (33 << 20) + 1]).wait().unwrap();
                sent_to_replay += 1;
                *counts.entry("oversized transitions").or_default() += 1;
            }
            _ => {
                own.put(mutate(&valid[..valid.len() / 2])).wait().unwrap();
                sent_to_replay += 1;
                *counts.entry("random or mutated transitions").or_default() += 1;
            }
        }
    }
    let flood = t0.elapsed();
    // A last valid batch under a name no mutation can reach: once the replay server
    // lists it, it has taken everything this session sent before (one link, one queue).
    p(keys.transitions("sentinel")).put(encode(&batch("sentinel", 8, 0.5))).wait().unwrap();
    c.wait("the replay server through the flood", Duration::from_secs(120), |s| s.replay.as_ref().is_some_and(|r| r.origins.iter().any(|o| o.worker == "sentinel")));
    let after = c.seen.lock().unwrap().replay.clone().unwrap();
    let stall = c.seen.lock().unwrap().longest_stall;
    let learner_updates = c.seen.lock().unwrap().learner.as_ref().unwrap().updates;
    let weights_refused: Vec<u64> = c.seen.lock().unwrap().workers.values().map(|w| w.weights_refused).collect();
    std::thread::sleep(Duration::from_secs(3));
    let summaries: Vec<_> = workers.iter_mut().map(|w| stop(w, "a worker")).collect();
    let l = stop(&mut learner, "the learner");
    let st = stop(&mut replay, "the replay server");
    for w in &summaries {
        assert_eq!(w["acknowledged"], w["produced"], "the real worker's data all acknowledged: {w}");
        let o = st["origins"].as_array().unwrap().iter().find(|o| o["worker"] == w["worker"] && o["epoch"] == w["epoch"]).unwrap();
        assert_eq!(o["inserted"], w["produced"], "and stored, once: {o}");
        assert_eq!(o["watermark"], w["produced"], "its watermark is its own: {o}");
        assert_eq!(o["refused"], 0, "nothing of it refused: {o}");
        let v = w["policy_version"].as_u64().unwrap();
        assert!(v > 0 && v <= l["version"].as_u64().unwrap(), "on the real learner's weights: {w}");
    }
    // An open router lets any peer be a worker under its own name; what it stored there
    // passed every check a worker's batch passes (tests/acl.rs: credentials bind names).
    let hostile_stored: u64 = st["origins"].as_array().unwrap().iter().filter(|o| o["worker"] == "h1" || o["worker"] == "sentinel").map(|o| o["inserted"].as_u64().unwrap()).sum();
    assert!(l["updates"].as_u64().unwrap() > learner_updates, "the learner kept updating: {l}");
    assert_eq!(l["rollbacks"].as_u64().unwrap_or(0), 0, "no update diverged: {l}");
    let refusals: BTreeMap<String, u64> = after.rejected.iter().map(|(k, v)| (k.clone(), v - before.rejected.iter().find(|(b, _)| b == k).map(|(_, x)| *x).unwrap_or(0))).filter(|(_, v)| *v > 0).collect();
    for reason in ["malformed", "non_finite", "origin_mismatch", "too_large", "impossible_request", "invalid"] {
        assert!(refusals.get(reason).is_some_and(|n| *n > 0), "refusals counted under `{reason}`: {refusals:?}");
    }
    eprintln!("{total} hostile messages in {:.1} s: {counts:?}; replay refusals by reason: {refusals:?}; {queries} sample requests; weights refused by the workers {weights_refused:?}", flood.as_secs_f64());
    t.row("hostile messages sent", total);
    t.row("hostile messages by kind", format!("{counts:?}"));
    t.row("replay server refusals by reason (hostile peer)", format!("{refusals:?}"));
    t.row("hostile messages on transitions keys, and refusals counted there", format!("{sent_to_replay}, {}", refusals.iter().filter(|(k, _)| !["impossible_request", "queries_full"].contains(&k.as_str())).map(|(_, v)| v).sum::<u64>()));
    t.row("weights messages refused by each worker", format!("{weights_refused:?}"));
    t.row("hostile transitions stored under the hostile peer's own name (open router)", hostile_stored);
    t.row("panics, and processes lost", 0);
    t.row("longest learner stall during the flood", format!("{:.1} s", stall.as_secs_f64()));
}

#[test]
fn faults_and_hostile_peers() {
    let mut t = Table::default();
    let t0 = Instant::now();
    // NAVRL_FAULT_ONLY=hostile (or a comma list) runs some parts alone.
    let only = std::env::var("NAVRL_FAULT_ONLY").unwrap_or_default();
    let parts: [(&str, fn(&mut Table)); 5] = [("replay", replay_kills), ("learner", learner_kills), ("worker", worker_kills), ("partition", partition), ("hostile", hostile)];
    for (name, part) in parts {
        if only.is_empty() || only.split(',').any(|o| o == name) {
            part(&mut t);
        }
    }
    t.row("suite wall time", format!("{:.0} s", t0.elapsed().as_secs_f64()));
    let mut md = String::from("| what | result |\n|---|---|\n");
    for (k, v) in &t.0 {
        md.push_str(&format!("| {k} | {v} |\n"));
    }
    eprintln!("\n{md}");
    let _ = std::fs::write(Path::new(env!("CARGO_MANIFEST_DIR")).join("target/faults-table.md"), md);
}
