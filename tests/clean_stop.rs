//! The embedded cluster, run past warm-up and several weights versions, then stopped:
//! every batch a worker published was stored (nothing refused, no gaps), what each
//! worker counts as acknowledged is what the replay server inserted for it, and the
//! stop logs no ERROR. Once with PPO (on-policy batches carry log-probs) and once
//! with the default method. And a SIGTERM at the moment the learner publishes its first
//! weights, which once killed it, stops it cleanly.

mod util;

use std::io::{BufRead, BufReader};
use std::process::Stdio;
use std::time::Duration;
use util::{navrl, write_config, Proc};

/// The two trainings of `run` take turns: side by side on 2 cores an acknowledgement
/// can come later than the worker's 4 s resend, and the resent batches are counted as
/// duplicates, which a clean stop must not have.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn run(variant: &str, extra: &str) {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(dir.path(), extra);
    let mut cmd = navrl();
    // Stopped by its time budget, as a user's run is.
    cmd.args(["train", "--quiet", "--variant", variant, "--minutes", "0.35", "--final-eval-scenarios", "0", "--name", "stop"]);
    cmd.arg("--config").arg(&cfg).arg("--runs-dir").arg(dir.path());
    let mut child = cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let err = child.stderr.take().unwrap();
    let errors = std::thread::spawn(move || BufReader::new(err).lines().map_while(Result::ok).collect::<Vec<_>>());
    let out = child.stdout.take().unwrap();
    let lines: Vec<String> = BufReader::new(out).lines().map_while(Result::ok).collect();
    let st = child.wait().unwrap();
    let log = errors.join().unwrap();
    assert!(st.success(), "{variant}: navrl train failed: {log:#?}");
    let bad: Vec<&String> = log.iter().filter(|l| l.contains("ERROR")).collect();
    assert!(bad.is_empty(), "{variant}: a clean stop logged errors: {bad:#?}");
    let refusals: Vec<&String> = log.iter().filter(|l| l.contains("refused")).collect();
    assert!(refusals.is_empty(), "{variant}: refusals logged: {refusals:#?}");
    let stopped: serde_json::Value = lines.iter().rev().find_map(|l| serde_json::from_str::<serde_json::Value>(l).ok().filter(|v| v["event"] == "stopped")).expect("a stopped line");
    assert_eq!(stopped["stopped_by"], "time budget", "{stopped}");
    let replay = &stopped["replay"];
    assert_eq!(replay["refused"], 0, "{variant}: {stopped}");
    assert_eq!(replay["gaps"], 0, "{variant}: {stopped}");
    assert_eq!(replay["duplicates"], 0, "{variant}: {stopped}");
    assert!(stopped["policy_version"].as_u64().unwrap() >= 4, "{variant}: several weights versions: {stopped}");
    for w in stopped["workers"].as_array().unwrap() {
        let o = replay["origins"].as_array().unwrap().iter().find(|o| o["worker"] == w["worker"] && o["epoch"] == w["epoch"]).unwrap_or_else(|| panic!("{variant}: no origin for {w}"));
        assert_eq!(w["refused"], 0, "{variant}: {w}");
        assert_eq!(w["acknowledged"], o["inserted"], "{variant}: acknowledged is what was stored: {w} {o}");
        assert_eq!(w["produced"], o["inserted"], "{variant}: everything produced was stored: {w} {o}");
        assert!(w["policy_version"].as_u64().unwrap() >= 2, "{variant}: the worker switched from its first policy: {w}");
    }
    let inserted: u64 = replay["origins"].as_array().unwrap().iter().map(|o| o["inserted"].as_u64().unwrap()).sum();
    assert_eq!(replay["inserted"].as_u64().unwrap(), inserted);
    // Past warm-up: more transitions than the warm-up's 200 steps per worker.
    assert!(inserted > 2_000, "{variant}: {stopped}");
}

#[test]
fn ppo_batches_are_consistent_and_the_stop_is_clean() {
    // Small rollouts: a weights version every 10 updates of 512 transitions.
    run("ppo", "[ppo]\nrollout = 512\n");
}

#[test]
fn full_batches_are_consistent_and_the_stop_is_clean() {
    run("full", "");
}

/// Every role installs its SIGTERM handler before it opens its session (9d06ea7).
/// Before, the learner installed it only when its main loop first polled its stop,
/// after the first weights were out, and a SIGTERM in between killed it with no final
/// checkpoint. Here the SIGTERM goes out as the test's own session receives those
/// first weights, then the worker and the replay server are stopped the same way.
#[test]
fn a_sigterm_at_the_learners_first_weights_stops_it_cleanly() {
    use zenoh::Wait;
    let dir = tempfile::tempdir().unwrap();
    let (router, ep) = util::router(None);
    let cfg = write_config(dir.path(), "");
    let run = "sigterm";
    let key = dir.path().join("weights.key");
    navrl_proto::auth::signing_key(&key).unwrap();
    let (tx, first_weights) = std::sync::mpsc::channel();
    let keys = navrl_proto::Keys::new(run).unwrap();
    let _sub = router
        .declare_subscriber(keys.weights())
        .callback(move |_| {
            let _ = tx.send(());
        })
        .wait()
        .unwrap();
    let cmd = |args: &[&str]| {
        let mut c = navrl();
        c.args(args).args(["--run", run, "--connect", &ep]).arg("--config").arg(&cfg);
        c
    };
    let mut replay = cmd(&["replay-server", "--mode", "peer", "--listen", "tcp/127.0.0.1:0", "--id", "replay-0"]);
    replay.arg("--data-dir").arg(dir.path().join("replay"));
    let mut replay = Proc::start(replay);
    let mut learner = cmd(&["learner", "--id", "learner-0"]);
    learner.arg("--run-dir").arg(dir.path().join("learner")).arg("--weights-key").arg(&key);
    let mut learner = Proc::start(learner);
    let mut worker = cmd(&["worker", "--id", "w1"]);
    worker.arg("--weights-public-key").arg(navrl_proto::auth::public_path(&key));
    let mut worker = Proc::start(worker);
    first_weights.recv_timeout(Duration::from_secs(120)).expect("the learner published weights");
    learner.signal(libc::SIGTERM);
    let st = learner.finish(Duration::from_secs(60));
    assert!(st.success(), "the learner was killed, not stopped: {st:?}");
    // The summary line is printed only on the clean path, after the final checkpoint.
    learner.json("role", "learner");
    for (name, p) in [("worker", &mut worker), ("replay", &mut replay)] {
        p.signal(libc::SIGTERM);
        assert!(p.finish(Duration::from_secs(60)).success(), "the {name} was killed, not stopped");
        p.json("role", name);
    }
}
