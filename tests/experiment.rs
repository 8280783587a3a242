//! `navrl experiment` end to end on the tiny preset: two rows, two seeds, seconds of
//! training each. The report, its figures and CSVs are written, and a second
//! invocation skips every finished run. A killed experiment stops its training run.

mod util;

use util::navrl;

#[test]
fn tiny_experiment_writes_the_report_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    let args = ["experiment", "--preset", "tiny", "--seeds", "2", "--minutes", "0.1", "--test-scenarios", "1", "--eval-every-env-steps", "10000", "--eval-scenarios", "1", "--out", out.to_str().unwrap()];
    let run = || {
        let o = navrl().args(args).output().unwrap();
        let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
        assert!(o.status.success(), "navrl experiment failed: {text}");
        text
    };
    let first = run();
    assert!(first.contains("report:"), "{first}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in ["## Table 5", "`full`", "`ddpg`", "(n=2)", "paper: success %", "## The paper's claims, tested here", "figures/fig5_success_episodes.png", "figures/fig6_rates.png", "figures/fig7_field_full.png"] {
        assert!(report.contains(needle), "report.md lacks {needle:?}:\n{report}");
    }
    for f in ["fig5_success_episodes", "fig5_success_wall", "fig5_return_episodes", "fig6_rates", "fig6_path", "fig7_field_full", "fig7_field_ddpg"] {
        let png = std::fs::read(out.join("figures").join(format!("{f}.png"))).unwrap();
        assert_eq!(&png[1..4], b"PNG", "{f}");
    }
    let runs = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    assert_eq!(runs.lines().count(), 1 + 4, "{runs}");
    for name in ["full-s1", "full-s2", "ddpg-s1", "ddpg-s2"] {
        assert!(runs.contains(&format!("{},{}", &name[..4], &name[6..])), "{name} missing: {runs}");
    }
    let rows = std::fs::read_to_string(out.join("rows.csv")).unwrap();
    assert!(rows.lines().any(|l| l.starts_with("ddpg,success_pct,2,")), "{rows}");
    // The paper's DDPG baseline is what it says: one critic, no encoder, eq. 6.
    let cfg = std::fs::read_to_string(out.join("configs/ddpg-s1.toml")).unwrap();
    for line in ["variant = \"no-dr\"", "twin_critic = false", "target_noise = 0.0", "lambda2 = 0.0", "deploy_target = false", "beta = 0.0"] {
        assert!(cfg.contains(line), "ddpg config lacks {line}");
    }
    let mtime = |n: &str| std::fs::metadata(out.join("runs").join(n).join("summary.json")).unwrap().modified().unwrap();
    let before: Vec<_> = ["full-s1", "ddpg-s2"].iter().map(|n| mtime(n)).collect();
    // Resumed: nothing is trained again.
    let second = run();
    assert_eq!(second.matches("finished before, skipped").count(), 4, "{second}");
    assert!(!second.contains("training ("), "{second}");
    assert_eq!(before, ["full-s1", "ddpg-s2"].iter().map(|n| mtime(n)).collect::<Vec<_>>());
    // Another budget into the same directory is refused, not mixed in.
    let o = navrl().args(["experiment", "--preset", "tiny", "--seeds", "1", "--minutes", "0.2", "--test-scenarios", "1", "--eval-every-env-steps", "10000", "--eval-scenarios", "1", "--out", out.to_str().unwrap()]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("another budget"), "{}", String::from_utf8_lossy(&o.stderr));
}

/// The parent pid of `pid` and its state letter, from /proc (None once it is reaped).
fn parent_and_state(pid: u32) -> Option<(u32, char)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // "pid (comm) S ppid ...": comm may hold spaces, so split after its last ')'.
    let rest = &stat[stat.rfind(')')? + 2..];
    let mut f = rest.split(' ');
    let state = f.next()?.chars().next()?;
    Some((f.next()?.parse().ok()?, state))
}

#[test]
fn a_killed_experiment_takes_its_training_run_with_it() {
    use std::time::{Duration, Instant};
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    let mut exp = navrl()
        .args(["experiment", "--preset", "tiny", "--seeds", "1", "--minutes", "5", "--test-scenarios", "1", "--eval-every-env-steps", "10000", "--eval-scenarios", "1", "--out", out.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let child = loop {
        let found = std::fs::read_dir("/proc").unwrap().filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok()).find(|p| parent_and_state(*p).is_some_and(|(pp, _)| pp == exp.id()));
        if let Some(p) = found {
            break p;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "navrl experiment started no training run");
        std::thread::sleep(Duration::from_millis(50));
    };
    // Training has begun once the child writes its run directory.
    while !out.join("runs/full-s1").exists() {
        assert!(t0.elapsed() < Duration::from_secs(60), "the training run wrote no directory");
        std::thread::sleep(Duration::from_millis(50));
    }
    exp.kill().unwrap();
    exp.wait().unwrap();
    let t1 = Instant::now();
    // Gone, or a zombie where nothing reaps orphans: either way no longer running.
    while parent_and_state(child).is_some_and(|(_, s)| s != 'Z') {
        assert!(t1.elapsed() < Duration::from_secs(120), "the training run {child} outlived its experiment by two minutes");
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(!out.join("runs/full-s1/budget.json").exists(), "a run stopped so must not look finished");
}
