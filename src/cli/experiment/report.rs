//! `report.md`, its CSVs and figures, from the finished runs.

use super::preset::Row;
use super::stats::{mean_std, welch};
use super::{read_curve, Budget, RunResult};
use anyhow::Context;
use navrl_sim::render::{bar_chart, chart::palette, line_chart, BarGroup, Series};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One figure of a run, and which way is better.
pub struct Metric {
    pub key: &'static str,
    pub label: &'static str,
    pub get: fn(&RunResult) -> f64,
    pub higher_is_better: bool,
    pub digits: usize,
}

fn pct(x: f32) -> f64 {
    100.0 * x as f64
}

/// A mean over successful episodes: none when nothing succeeded.
fn on_successes(s: &navrl_sim::metrics::Stat) -> f64 {
    if s.n == 0 { f64::NAN } else { s.mean as f64 }
}

pub const METRICS: &[Metric] = &[
    Metric { key: "success_pct", label: "success %", get: |r| pct(r.test.success_rate), higher_is_better: true, digits: 1 },
    Metric { key: "collision_pct", label: "collision %", get: |r| pct(r.test.collision_rate), higher_is_better: false, digits: 1 },
    Metric { key: "timeout_pct", label: "timeout %", get: |r| pct(r.test.timeout_rate), higher_is_better: false, digits: 1 },
    Metric { key: "path_length_m", label: "path length m (succ.)", get: |r| on_successes(&r.test.path_length), higher_is_better: false, digits: 2 },
    Metric { key: "spl", label: "SPL (succ.)", get: |r| on_successes(&r.test.spl), higher_is_better: true, digits: 3 },
    Metric { key: "path_cost", label: "path cost (succ.)", get: |r| on_successes(&r.test.path_cost), higher_is_better: false, digits: 2 },
    Metric { key: "jitter", label: "jitter", get: |r| r.test.jitter.mean as f64, higher_is_better: false, digits: 3 },
    Metric { key: "turning_rad", label: "turning rad", get: |r| r.test.turning.mean as f64, higher_is_better: false, digits: 2 },
    Metric { key: "pauses", label: "pauses", get: |r| r.test.pauses.mean as f64, higher_is_better: false, digits: 2 },
    Metric { key: "curvature", label: "curvature 1/m", get: |r| r.test.curvature.mean as f64, higher_is_better: false, digits: 3 },
    Metric { key: "jerk", label: "jerk m/s3", get: |r| r.test.jerk.mean as f64, higher_is_better: false, digits: 2 },
    Metric { key: "decide_p50_us", label: "decision p50 us", get: |r| r.decide_p50_us, higher_is_better: false, digits: 1 },
    Metric { key: "step_p50_us", label: "step p50 us", get: |r| r.step_p50_us, higher_is_better: false, digits: 1 },
    Metric { key: "convergence_episode", label: "convergence episode", get: |r| r.convergence.as_ref().map(|c| c.episodes as f64).unwrap_or(f64::NAN), higher_is_better: false, digits: 0 },
    Metric { key: "field_success", label: "field rounds reached /20", get: |r| (r.field.success_rate * r.field.episodes as f32).round() as f64, higher_is_better: true, digits: 1 },
    Metric { key: "field_path_m", label: "field path m (succ.)", get: |r| on_successes(&r.field.path_length), higher_is_better: false, digits: 1 },
    Metric { key: "field_turning_rad", label: "field turning rad", get: |r| r.field.turning.mean as f64, higher_is_better: false, digits: 1 },
    Metric { key: "field_pauses", label: "field pauses", get: |r| r.field.pauses.mean as f64, higher_is_better: false, digits: 2 },
];

fn metric(key: &str) -> &'static Metric {
    METRICS.iter().find(|m| m.key == key).expect("a known metric")
}

/// The finite values of a metric for one row, one per seed.
fn values(results: &[RunResult], row: &str, m: &Metric) -> Vec<f64> {
    results.iter().filter(|r| r.row == row).map(m.get).filter(|v| v.is_finite()).collect()
}

fn cell(v: &[f64], digits: usize) -> String {
    match v.len() {
        0 => "n/a".into(),
        1 => format!("{:.*}", digits, v[0]),
        n => {
            let (m, s) = mean_std(v);
            format!("{m:.digits$} ± {s:.digits$} (n={n})")
        }
    }
}

fn p_cell(a: &[f64], b: &[f64]) -> String {
    match welch(a, b) {
        Some((_, _, p)) if p < 0.001 => "< 0.001".into(),
        Some((_, _, p)) => format!("{p:.3}"),
        None => "n/a".into(),
    }
}

/// A paper's claim: `better` beats `worse` on `metric`.
struct Claim {
    text: &'static str,
    better: &'static str,
    worse: &'static str,
    metric: &'static str,
}

const CLAIMS: &[Claim] = &[
    Claim { text: "The proposed method succeeds more often than DDPG (Table 5)", better: "full", worse: "ddpg", metric: "success_pct" },
    Claim { text: "The proposed method succeeds more often than PPO (Table 5)", better: "full", worse: "ppo", metric: "success_pct" },
    Claim { text: "The proposed method's paths are shorter than DDPG's (Table 5)", better: "full", worse: "ddpg", metric: "path_length_m" },
    Claim { text: "The proposed method jitters less than DDPG (Table 5)", better: "full", worse: "ddpg", metric: "jitter" },
    Claim { text: "Dimension reduction raises success (Table 6: 96.7 vs 91.8)", better: "full", worse: "no-dr", metric: "success_pct" },
    Claim { text: "Dimension reduction lowers path cost (Table 6)", better: "full", worse: "no-dr", metric: "path_cost" },
    Claim { text: "Dimension reduction lowers decision latency (Table 6: 0.041 vs 0.049 s)", better: "full", worse: "no-dr", metric: "decide_p50_us" },
    Claim { text: "Dimension reduction converges earlier (section 4.3: 420 vs 560 episodes)", better: "full", worse: "no-dr", metric: "convergence_episode" },
    Claim { text: "The gate raises success (Table 6: 96.7 vs 92.6)", better: "full", worse: "no-gate", metric: "success_pct" },
    Claim { text: "The gate lowers jitter (Table 6: 0.22 vs 0.31)", better: "full", worse: "no-gate", metric: "jitter" },
    Claim { text: "The gate converges earlier (section 4.3: 420 vs 610 episodes)", better: "full", worse: "no-gate", metric: "convergence_episode" },
    Claim { text: "Smoothing lowers jitter (Table 6: 0.22 vs 0.29)", better: "full", worse: "no-smooth", metric: "jitter" },
    Claim { text: "Smoothing lowers turning (section 4.3)", better: "full", worse: "no-smooth", metric: "turning_rad" },
    Claim { text: "On the field route the proposed method's path is shorter than DDPG's (section 4.4: 13.6 %)", better: "full", worse: "ddpg", metric: "field_path_m" },
    Claim { text: "On the field route the proposed method turns less than DDPG (section 4.4: 11.2 %)", better: "full", worse: "ddpg", metric: "field_turning_rad" },
    Claim { text: "On the field route the proposed method pauses less than DDPG (section 4.4: 2.4 vs 1.1)", better: "full", worse: "ddpg", metric: "field_pauses" },
];

/// holds / does not hold / inconclusive, at the 5 % level (two-sided Welch).
fn verdict(better: &[f64], worse: &[f64], m: &Metric) -> (String, String) {
    let Some((_, _, p)) = welch(better, worse) else { return ("inconclusive (too few seeds or no spread)".into(), "n/a".into()) };
    let (mb, mw) = (mean_std(better).0, mean_std(worse).0);
    let right_way = if m.higher_is_better { mb > mw } else { mb < mw };
    let v = if p >= 0.05 {
        "inconclusive"
    } else if right_way {
        "holds"
    } else {
        "does not hold (the opposite is significant)"
    };
    (v.into(), if p < 0.001 { "< 0.001".into() } else { format!("{p:.3}") })
}

fn paper_cell(v: Option<f64>) -> String {
    v.map(|x| format!("{x}")).unwrap_or_else(|| "-".into())
}

/// Mean and spread of a curve over seeds, aligned by evaluation index.
fn mean_curve(results: &[RunResult], out: &Path, row: &str, split: &str, x: fn(&super::CurvePoint) -> f64, y: fn(&super::CurvePoint) -> f64) -> (Vec<(f64, f64)>, Vec<(f64, f64, f64)>) {
    let curves: Vec<Vec<super::CurvePoint>> = results.iter().filter(|r| r.row == row).map(|r| read_curve(&out.join("runs").join(format!("{}-s{}", r.row, r.seed))).into_iter().filter(|p| p.split == split).collect()).filter(|c: &Vec<_>| !c.is_empty()).collect();
    let n = curves.iter().map(|c| c.len()).min().unwrap_or(0);
    let (mut line, mut band) = (vec![], vec![]);
    for k in 0..n {
        let xs: Vec<f64> = curves.iter().map(|c| x(&c[k])).collect();
        let ys: Vec<f64> = curves.iter().map(|c| y(&c[k])).collect();
        let (mx, (my, sy)) = (mean_std(&xs).0, mean_std(&ys));
        line.push((mx, my));
        band.push((mx, my - sy, my + sy));
    }
    (line, band)
}

fn figures(out: &Path, rows: &[&Row], results: &[RunResult]) -> anyhow::Result<Vec<(String, String)>> {
    let dir = out.join("figures");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut made = vec![];
    let learned: Vec<&&Row> = rows.iter().filter(|r| r.apply.is_some()).collect();
    type Axis = (&'static str, &'static str, fn(&super::CurvePoint) -> f64);
    let xs: [Axis; 2] = [("episodes", "episodes finished by the workers", |p| p.episodes), ("wall", "wall time (s)", |p| p.wall_s)];
    let ys: [(&str, &str, fn(&super::CurvePoint) -> f64, Option<(f64, f64)>); 2] = [("success", "validation success rate", |p| p.success, Some((0.0, 1.0))), ("return", "validation mean return", |p| p.ret, None)];
    for (xk, xl, xf) in xs {
        for (yk, yl, yf, range) in ys {
            let series: Vec<Series> = learned
                .iter()
                .enumerate()
                .map(|(i, r)| {
                    let (points, band) = mean_curve(results, out, r.name, "val", xf, yf);
                    Series { name: r.name.to_string(), points, colour: palette(i), band }
                })
                .filter(|s| !s.points.is_empty())
                .collect();
            let name = format!("fig5_{yk}_{xk}");
            let svg = line_chart(&format!("Fig. 5: {yl} (mean, band: ± 1 std over seeds)"), xl, yl, &series, range);
            super::super::sim::write_picture(&dir.join(&name), &svg)?;
            made.push((name.clone(), format!("Fig. 5: {yl} against {xl}")));
        }
    }
    let groups = |keys: &[&str]| -> Vec<BarGroup> {
        rows.iter()
            .map(|r| BarGroup {
                name: r.name.to_string(),
                values: keys
                    .iter()
                    .map(|k| {
                        let v = values(results, r.name, metric(k));
                        let (m, s) = mean_std(&v);
                        (m, if v.len() > 1 { s } else { 0.0 })
                    })
                    .collect(),
            })
            .collect()
    };
    for (name, title, y, keys) in [
        ("fig6_rates", "Fig. 6: test success and collision rates", "%", &["success_pct", "collision_pct"][..]),
        ("fig6_path", "Fig. 6: path length and path cost on successes", "m / cost", &["path_length_m", "path_cost"][..]),
        ("fig6_smoothness", "Fig. 6: jitter and curvature", "jitter / (1/m)", &["jitter", "curvature"][..]),
        ("fig6_latency", "Fig. 6: decision and step latency", "us", &["decide_p50_us", "step_p50_us"][..]),
    ] {
        let labels: Vec<&str> = keys.iter().map(|k| metric(k).label).collect();
        let svg = bar_chart(title, y, &labels, &groups(keys));
        super::super::sim::write_picture(&dir.join(name), &svg)?;
        made.push((name.to_string(), title.to_string()));
    }
    // Fig. 7: the field-test trajectories of seed 1 of `full` and `ddpg`, and DWA's.
    for (row, run) in [("full", "full-s1"), ("ddpg", "ddpg-s1"), ("dwa", "dwa")] {
        let src = out.join("runs").join(run).join("field.png");
        if src.exists() {
            let name = format!("fig7_field_{row}");
            std::fs::copy(&src, dir.join(format!("{name}.png"))).with_context(|| format!("copying {}", src.display()))?;
            made.push((name, format!("Fig. 7: {row} on the 52 m field-test route (round 1{})", if row == "dwa" { "" } else { ", seed 1" })));
        }
    }
    Ok(made)
}

fn csvs(out: &Path, rows: &[&Row], results: &[RunResult]) -> anyhow::Result<()> {
    let mut runs = format!("row,seed,wall_s,env_steps,episodes,{}\n", METRICS.iter().map(|m| m.key).collect::<Vec<_>>().join(","));
    for r in results {
        let _ = writeln!(runs, "{},{},{:.1},{},{},{}", r.row, r.seed, r.wall_s, r.env_steps, r.episodes, METRICS.iter().map(|m| format!("{:.6}", (m.get)(r))).collect::<Vec<_>>().join(","));
    }
    std::fs::write(out.join("runs.csv"), runs)?;
    let mut agg = String::from("row,metric,n,mean,std,p_vs_full\n");
    for row in rows {
        for m in METRICS {
            let v = values(results, row.name, m);
            let (mean, std) = mean_std(&v);
            let p = if row.name == "full" { None } else { welch(&values(results, "full", m), &v).map(|x| x.2) };
            let _ = writeln!(agg, "{},{},{},{mean:.6},{std:.6},{}", row.name, m.key, v.len(), p.map(|p| format!("{p:.6}")).unwrap_or_default());
        }
    }
    std::fs::write(out.join("rows.csv"), agg)?;
    Ok(())
}

/// The checkout's commit, and whether its tracked files differ from it: taken when an
/// invocation starts, since the tree may move on while its runs train.
pub fn commit() -> String {
    let git = |args: &[&str]| std::process::Command::new("git").args(args).output().ok().filter(|o| o.status.success()).map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
    match (git(&["rev-parse", "--short=12", "HEAD"]), git(&["status", "--porcelain", "--untracked-files=no"])) {
        (Some(c), Some(changes)) if !changes.is_empty() => format!("`{c}` with uncommitted changes"),
        (Some(c), _) => format!("`{c}`"),
        (None, _) => "unknown".into(),
    }
}

pub fn write(out: &Path, all_rows: &[Row], results: &[RunResult], budget: &Budget, command: &str, commit: &str, wall_s: f64) -> anyhow::Result<PathBuf> {
    let rows: Vec<&Row> = all_rows.iter().filter(|r| results.iter().any(|x| x.row == r.name)).collect();
    csvs(out, &rows, results)?;
    let figs = figures(out, &rows, results)?;
    let mut md = String::new();
    let _ = writeln!(md, "# navrl experiment\n\nCommand: `{command}` (this invocation: {:.1} min, started on commit {commit}).\n\nBudget: {}.\n", wall_s / 60.0, budget.describe());
    let _ = writeln!(md, "Every learned row is trained once per seed; figures are the mean ± sample standard deviation over seeds (n). The held-out test split is frozen (the same {} scenarios x 12 legs for every run and for DWA); the weights evaluated are those that did best on validation. p: Welch's two-sided t-test of the row against `full` on the per-seed figures. Path length, SPL and path cost are over successful episodes only, with the collision rate beside them. Decision latency is this CPU's time per `act` in the field test (features, stack, network; DWA's search); step latency adds one simulator step. The convergence episode is the first validation point after which validation success stays within 5 points of its plateau (the mean of the last three points), counted in episodes finished by the workers.\n", budget.test_scenarios);
    let _ = writeln!(md, "## Rows\n");
    for r in &rows {
        let _ = writeln!(md, "- `{}`: {}", r.name, r.what);
    }
    let table = |md: &mut String, title: &str, tab: &str, keys: &[&str], paper: &[(&str, fn(&super::preset::Paper) -> Option<f64>)]| {
        let sel: Vec<&&Row> = rows.iter().filter(|r| r.table == tab || (tab != "5" && r.name == "full")).collect();
        if !sel.iter().any(|r| r.table == tab && r.name != "full") {
            return;
        }
        let _ = writeln!(md, "\n## {title}\n");
        let mut head = vec!["row".to_string()];
        for k in keys {
            head.push(metric(k).label.to_string());
            head.push("p".into());
        }
        for (l, _) in paper {
            head.push(format!("paper: {l}"));
        }
        let _ = writeln!(md, "| {} |\n|{}", head.join(" | "), "---|".repeat(head.len()));
        for r in sel {
            let mut c = vec![format!("`{}`", r.name)];
            for k in keys {
                let m = metric(k);
                let v = values(results, r.name, m);
                c.push(cell(&v, m.digits));
                c.push(if r.name == "full" { "-".into() } else { p_cell(&values(results, "full", m), &v) });
            }
            for (_, f) in paper {
                c.push(paper_cell(f(&r.paper)));
            }
            let _ = writeln!(md, "| {} |", c.join(" | "));
        }
    };
    let paper_cols: &[(&str, fn(&super::preset::Paper) -> Option<f64>)] = &[("success %", |p| p.success_pct), ("path m", |p| p.path_length), ("path cost", |p| p.path_cost), ("latency s", |p| p.latency_s), ("jitter", |p| p.jitter), ("convergence ep.", |p| p.convergence_episode)];
    let main_keys = ["success_pct", "collision_pct", "timeout_pct", "path_length_m", "spl", "path_cost", "jitter", "turning_rad", "pauses", "decide_p50_us", "convergence_episode"];
    table(&mut md, "Table 5: the controllers", "5", &main_keys, paper_cols);
    table(&mut md, "Table 6: the ablations", "6", &main_keys, paper_cols);
    table(&mut md, "navrl's departures from the paper, each switched back alone", "d", &main_keys, &[]);
    let _ = writeln!(md, "\n## Smoothness, latency and the field test\n");
    let keys = ["curvature", "jerk", "decide_p50_us", "step_p50_us", "field_success", "field_path_m", "field_turning_rad", "field_pauses"];
    let _ = writeln!(md, "| row | {} |\n|{}", keys.iter().map(|k| metric(k).label).collect::<Vec<_>>().join(" | "), "---|".repeat(keys.len() + 1));
    for r in &rows {
        let _ = writeln!(md, "| `{}` | {} |", r.name, keys.iter().map(|k| cell(&values(results, r.name, metric(k)), metric(k).digits)).collect::<Vec<_>>().join(" | "));
    }
    let _ = writeln!(md, "\n## The paper's claims, tested here\n\nAt the 5 % level, two-sided Welch's t-test on the per-seed figures: *holds* (significant, the paper's way), *does not hold* (significant, the other way), or *inconclusive*.\n\n| claim | here (better row) | here (other row) | p | verdict |\n|---|---|---|---|---|");
    for c in CLAIMS {
        let m = metric(c.metric);
        let (b, w) = (values(results, c.better, m), values(results, c.worse, m));
        if b.is_empty() || w.is_empty() {
            continue;
        }
        let (v, p) = verdict(&b, &w, m);
        let _ = writeln!(md, "| {} | `{}` {} | `{}` {} | {p} | {v} |", c.text, c.better, cell(&b, m.digits), c.worse, cell(&w, m.digits));
    }
    let _ = writeln!(md, "\n## Figures\n");
    for (name, title) in &figs {
        let _ = writeln!(md, "![{title}](figures/{name}.png)\n");
    }
    let _ = writeln!(md, "## Files\n\n`runs.csv`: every run's figures. `rows.csv`: mean, std, n and p against `full` per row and metric. `runs/<row>-s<seed>/`: each run as `navrl train` left it (config, eval.csv, eval_final.csv with every test episode, summary.json) plus `experiment.json` (this harness's evaluation) and `field.png`. `configs/`, `logs/`: what each run was started with and printed.");
    let path = out.join("report.md");
    std::fs::write(&path, md).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(row: &str, seed: u64, success: f32) -> RunResult {
        let test = navrl_sim::Summary { success_rate: success, episodes: 240, ..Default::default() };
        let budget = Budget { minutes: 1.0, episodes: 0, eval_every_env_steps: 1, eval_every_episodes: 0, eval_scenarios: 1, test_scenarios: 1 };
        RunResult { row: row.into(), seed, budget, test, field: Default::default(), decide_p50_us: 1.0, decide_p99_us: 2.0, step_p50_us: 3.0, convergence: None, wall_s: 60.0, env_steps: 1, episodes: 1 }
    }

    #[test]
    fn rows_csv_on_known_inputs() {
        let dir = tempfile::tempdir().unwrap();
        let rows = super::super::preset::rows("tiny").unwrap();
        let rs: Vec<&Row> = rows.iter().collect();
        let results = [result("full", 1, 0.90), result("full", 2, 0.92), result("full", 3, 0.94), result("ddpg", 1, 0.80), result("ddpg", 2, 0.82), result("ddpg", 3, 0.84)];
        csvs(dir.path(), &rs, &results).unwrap();
        let text = std::fs::read_to_string(dir.path().join("rows.csv")).unwrap();
        let line = |row: &str| text.lines().find(|l| l.starts_with(&format!("{row},success_pct,"))).unwrap().split(',').map(str::to_string).collect::<Vec<_>>();
        let (full, ddpg) = (line("full"), line("ddpg"));
        // Means 92 and 82, sample std 2; t = 10 / sqrt(4/3 + 4/3) = 6.1237 on df = 4: p = 0.00361.
        assert_eq!(full[2], "3");
        assert!((full[3].parse::<f64>().unwrap() - 92.0).abs() < 1e-3 && (full[4].parse::<f64>().unwrap() - 2.0).abs() < 1e-3, "{full:?}");
        assert!((ddpg[3].parse::<f64>().unwrap() - 82.0).abs() < 1e-3, "{ddpg:?}");
        assert!((ddpg[5].parse::<f64>().unwrap() - 0.00361).abs() < 2e-5, "{ddpg:?}");
        assert_eq!(full[5], "", "no p for full against itself");
        let (v, p) = verdict(&values(&results, "full", metric("success_pct")), &values(&results, "ddpg", metric("success_pct")), metric("success_pct"));
        assert_eq!((v.as_str(), p.as_str()), ("holds", "0.004"));
        let (v, _) = verdict(&values(&results, "ddpg", metric("success_pct")), &values(&results, "full", metric("success_pct")), metric("success_pct"));
        assert!(v.starts_with("does not hold"), "{v}");
    }
}
