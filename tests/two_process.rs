//! The two-process test: replay server and learner in one OS process, a rollout
//! worker in another, the real binaries over TCP loopback, multicast off, ports
//! unique to the test. It checks exact delivery, learning, weights reaching the worker,
//! liveliness on death, and a restarted worker rejoining.

mod util;

use std::time::{Duration, Instant};
use util::{navrl, write_config, Proc};

fn origin<'a>(stopped: &'a serde_json::Value, epoch: u64) -> &'a serde_json::Value {
    stopped["replay"]["origins"].as_array().unwrap().iter().find(|o| o["epoch"] == epoch).unwrap_or_else(|| panic!("no origin with epoch {epoch}: {stopped}"))
}

#[test]
fn replay_and_learner_with_workers_in_another_process() {
    let t0 = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(dir.path(), "");
    let (mut server, endpoint, public) = util::replay_and_learner(dir.path(), &cfg, "twoproc");
    let worker = |steps: &str| {
        let mut w = navrl();
        w.args(["worker", "--id", "w0", "--run", "twoproc", "--max-env-steps", steps]).arg("--config").arg(&cfg).arg("--connect").arg(&endpoint).arg("--weights-public-key").arg(&public);
        Proc::start(w)
    };

    // First worker: runs a while, then dies hard.
    let mut first = worker("1000000");
    server.wait_for(&["\"joined\"", "\"worker\"", "\"w0\""], Duration::from_secs(30));
    std::thread::sleep(Duration::from_secs(6));
    first.signal(libc::SIGKILL);
    first.finish(Duration::from_secs(10));
    // Its death is seen through liveliness.
    server.wait_for(&["\"left\"", "\"worker\"", "\"w0\""], Duration::from_secs(20));

    // A restarted worker (new epoch) rejoins, runs to its step budget and exits cleanly.
    let mut second = worker("3000");
    let st = second.finish(Duration::from_secs(90));
    assert!(st.success(), "second worker failed");
    let w = second.json("role", "worker");
    // The restarted worker rejoined: a second join of w0 (panics if it never comes).
    server.wait_for_nth(&["\"joined\"", "\"worker\"", "\"w0\""], 2, Duration::from_secs(20));

    server.signal(libc::SIGTERM);
    assert!(server.finish(Duration::from_secs(60)).success(), "server failed");
    let stopped = server.json("event", "stopped");

    // Exact delivery for the clean worker: produced = sent = acknowledged = stored.
    let epoch = w["epoch"].as_u64().unwrap();
    let produced = w["produced"].as_u64().unwrap();
    assert_eq!(produced, 3000, "{w}");
    assert_eq!(w["sent"].as_u64().unwrap(), produced, "every transition sent once (first sends): {w}");
    assert_eq!(w["acknowledged"].as_u64().unwrap(), produced, "{w}");
    let o = origin(&stopped, epoch);
    assert_eq!(o["inserted"].as_u64().unwrap(), produced, "stored exactly once: {o}");
    assert_eq!(o["watermark"].as_u64().unwrap(), produced, "{o}");
    assert_eq!(o["gaps"].as_u64().unwrap(), 0, "{o}");
    // The killed worker's transitions: stored once each, contiguous from 0, no gaps.
    let killed = stopped["replay"]["origins"].as_array().unwrap().iter().find(|o| o["epoch"].as_u64().unwrap() != epoch).expect("killed worker's origin");
    assert!(killed["inserted"].as_u64().unwrap() > 0);
    assert_eq!(killed["inserted"], killed["watermark"], "{killed}");
    assert_eq!(killed["gaps"].as_u64().unwrap(), 0);
    let total: u64 = stopped["replay"]["origins"].as_array().unwrap().iter().map(|o| o["inserted"].as_u64().unwrap()).sum();
    assert_eq!(stopped["replay"]["inserted"].as_u64().unwrap(), total, "no transition stored twice");
    // The learner updated, and its weights reached the worker, whose version advanced.
    assert!(stopped["updates"].as_u64().unwrap() > 0, "{stopped}");
    assert!(w["policy_version"].as_u64().unwrap() > 1, "{w}");
    eprintln!("two-process test took {:.1} s", t0.elapsed().as_secs_f64());
    assert!(t0.elapsed() < Duration::from_secs(180));
}
