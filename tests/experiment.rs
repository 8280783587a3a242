//! `navrl experiment` end to end on the tiny preset: two rows, two seeds, seconds of
//! training each. The report, its figures and CSVs are written, and a second
//! invocation skips every finished run.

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
