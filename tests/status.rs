//! `navrl status` against the two-process cluster (replay server and learner in one
//! process, a worker in another): `--json` names every role alive with its host and
//! uptime and the figures of each, and the live view in a tmux pane shows them.

mod util;

use std::process::Command;
use std::time::{Duration, Instant};
use util::{navrl, write_config, Proc};

fn status_json(endpoint: &str) -> serde_json::Value {
    let out = navrl().args(["status", "--connect", endpoint, "--run", "stat", "--json", "--seconds", "3"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(stdout.lines().last().unwrap_or("")).unwrap_or_else(|e| panic!("not JSON ({e}): {stdout}"))
}

#[test]
fn status_shows_every_role_of_a_running_cluster() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(dir.path(), "");
    let (mut server, endpoint, public) = util::replay_and_learner(dir.path(), &cfg, "stat");
    let mut w = navrl();
    w.args(["worker", "--id", "w0", "--run", "stat"]).arg("--config").arg(&cfg).arg("--connect").arg(&endpoint).arg("--weights-public-key").arg(&public);
    let mut worker = Proc::start(w);
    server.wait_for(&["\"joined\"", "\"worker\"", "\"w0\""], Duration::from_secs(30));
    std::thread::sleep(Duration::from_secs(5));

    let j = status_json(&endpoint);
    let roles = j["roles"].as_array().unwrap();
    for (role, id) in [("replay", "replay-0"), ("learner", "learner-0"), ("worker", "w0")] {
        let r = roles.iter().find(|r| r["role"] == role && r["id"] == id).unwrap_or_else(|| panic!("no {role} {id}: {j}"));
        assert_eq!(r["alive"], true, "{r}");
        assert!(r["host"].as_str().is_some_and(|h| !h.is_empty()) && r["uptime_s"].as_f64().unwrap() > 0.0, "{r}");
    }
    let w = &j["workers"][0];
    assert!(w["env_steps_per_s"].as_f64().unwrap() > 0.0 && w["sent"].as_u64().unwrap() > 0 && w["policy_version"].as_u64().unwrap() > 0, "{w}");
    let r = &j["replay"][0];
    assert!(r["inserted"].as_u64().unwrap() > 0 && r["inserts_per_s"].as_f64().is_some() && r["size"].as_u64().unwrap() > 0, "{r}");
    assert_eq!(r["gaps"], 0, "{r}");
    let l = &j["learner"][0];
    assert!(l["updates"].as_u64().unwrap() > 0 && l["updates_per_s"].as_f64().unwrap() > 0.0 && l["version"].as_u64().unwrap() > 0, "{l}");

    // The live view, on a terminal.
    let socket = format!("navrl-status-{}", std::process::id());
    let tmux = |args: &[&str]| {
        let out = Command::new("tmux").arg("-L").arg(&socket).args(args).output().expect("tmux is needed (.ci/run installs it)");
        assert!(out.status.success(), "tmux {args:?}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let cmd = format!("{} status --connect {endpoint} --run stat --interval 0.5; sleep 600", env!("CARGO_BIN_EXE_navrl"));
    tmux(&["new-session", "-d", "-s", "status", "-x", "160", "-y", "40", &cmd]);
    let t = Instant::now();
    let mut pane = String::new();
    while t.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(500));
        pane = tmux(&["capture-pane", "-p", "-t", "status"]);
        if pane.contains("w0") && pane.contains("learner-0") && pane.contains("replay-0") && t.elapsed() > Duration::from_secs(3) {
            break;
        }
    }
    let _ = std::fs::write(concat!(env!("CARGO_MANIFEST_DIR"), "/target/status-pane.txt"), &pane);
    let _ = Command::new("tmux").arg("-L").arg(&socket).arg("kill-server").output();
    for needle in ["navrl status: run stat", "WORKERS", "REPLAY", "LEARNER", "w0", "learner-0", "replay-0", "steps/s", "upd/s"] {
        assert!(pane.contains(needle), "the live view lacks `{needle}`:\n{pane}");
    }
    // Figures, not only headings: the worker's row has a rate.
    let row = pane.lines().find(|l| l.trim_start().starts_with("w0") && !l.contains("yes")).unwrap_or_else(|| panic!("no worker row:\n{pane}"));
    assert!(row.split_whitespace().nth(1).is_some_and(|x| x != "-" && x != "0"), "{row}");

    worker.signal(libc::SIGTERM);
    assert!(worker.finish(Duration::from_secs(30)).success());
    server.signal(libc::SIGTERM);
    assert!(server.finish(Duration::from_secs(60)).success());
}
