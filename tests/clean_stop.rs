//! The embedded cluster, run past warm-up and several weights versions, then stopped:
//! every batch a worker published was stored (nothing refused, no gaps), what each
//! worker counts as acknowledged is what the replay server inserted for it, and the
//! stop logs no ERROR. Once with PPO (on-policy batches carry log-probs) and once
//! with the default method.

mod util;

use std::io::{BufRead, BufReader};
use std::process::Stdio;
use util::{navrl, write_config};

fn run(variant: &str, extra: &str) {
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
