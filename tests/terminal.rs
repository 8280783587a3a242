//! `navrl train` on a real terminal (a tmux pane): log lines print above the progress
//! bar without leaving stale copies of it, JSON event lines stay off the screen and go
//! to the run's events.jsonl.

mod util;

use std::process::Command;
use std::time::{Duration, Instant};
use util::write_config;

struct Tmux {
    socket: String,
}

impl Tmux {
    fn run(&self, args: &[&str]) -> String {
        let out = Command::new("tmux").arg("-L").arg(&self.socket).args(args).output().expect("tmux is needed for the terminal test (.ci/run installs it)");
        assert!(out.status.success(), "tmux {args:?}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// The pane with its scrollback.
    fn screen(&self) -> String {
        self.run(&["capture-pane", "-p", "-t", "train", "-S", "-1000"])
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = Command::new("tmux").arg("-L").arg(&self.socket).arg("kill-server").output();
    }
}

fn bar_lines(screen: &str) -> usize {
    // The bar starts with the elapsed time, `00:00:07 [=====>   ]`.
    screen.lines().filter(|l| l.len() > 10 && l.as_bytes()[2] == b':' && l.as_bytes()[5] == b':' && l[8..].trim_start().starts_with('[')).count()
}

#[test]
fn train_on_a_terminal_shows_one_bar_and_no_json() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(dir.path(), "");
    let cmd = format!(
        "env NAVRL_LOG=info,zenoh=warn {} train --minutes 0.3 --final-eval-scenarios 0 --name term --config {} --runs-dir {}; echo NAVRL-EXIT=$?; sleep 600",
        env!("CARGO_BIN_EXE_navrl"),
        cfg.display(),
        dir.path().display()
    );
    let t = Tmux { socket: format!("navrl-test-{}", std::process::id()) };
    t.run(&["new-session", "-d", "-s", "train", "-x", "200", "-y", "50", &cmd]);
    // Mid-run: roles have joined (log lines printed) and the bar is up.
    let t0 = Instant::now();
    let mut mid = String::new();
    while t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(500));
        mid = t.screen();
        if mid.contains("joined") && t0.elapsed() > Duration::from_secs(8) {
            break;
        }
    }
    // The pane as a person saw it, for looking at after the test.
    let _ = std::fs::write(concat!(env!("CARGO_MANIFEST_DIR"), "/target/terminal-train.txt"), &mid);
    assert!(mid.contains("joined"), "no log line on the terminal: {mid}");
    assert_eq!(bar_lines(&mid), 1, "one progress bar, no stale copies:\n{mid}");
    let mut end = String::new();
    while t0.elapsed() < Duration::from_secs(180) && !end.contains("NAVRL-EXIT=") {
        std::thread::sleep(Duration::from_millis(500));
        end = t.screen();
    }
    assert!(end.contains("NAVRL-EXIT=0"), "navrl train did not finish well:\n{end}");
    assert!(!end.contains("{\""), "JSON on the terminal:\n{end}");
    assert!(bar_lines(&end) <= 1, "stale bars:\n{end}");
    let events = std::fs::read_to_string(dir.path().join("term/events.jsonl")).unwrap();
    let kinds: Vec<String> = events.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["event"].as_str().unwrap().to_string()).collect();
    assert!(kinds.iter().filter(|k| *k == "joined").count() >= 3 && kinds.last().map(String::as_str) == Some("stopped"), "{events}");
}
