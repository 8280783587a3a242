//! `navrl experiment`: trains every row of a preset over seeds, evaluates each run
//! the same way, and writes `report.md` with the tables, figures and significance.
//!
//! Every run is a `navrl train` child process with its own config, in
//! `<out>/runs/<row>-s<seed>/`. A run whose `experiment.json` exists with the same
//! budget is finished and skipped: an interrupted experiment, or one given more
//! seeds, picks up where it stopped. A finished run whose config is not the one its
//! row gives now (a default changed since) is refused, not reused.

mod preset;
mod report;
pub mod stats;

use super::config::NavrlConfig;
use anyhow::Context;
use clap::Args;
use navrl_sim::controllers::Controller;
use navrl_sim::eval::{field_seed, run_episode};
use navrl_sim::{Env, EnvConfig, EpisodeMetrics, Summary};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args)]
pub struct ExperimentArgs {
    /// `paper` (Tables 5 and 6 and navrl's departures), `robot` (the sim-to-robot gap: training-rate and speed randomisation), `safety` (the reward's collision and clearance terms, a longer warm-up), `warmup` (the longer warm-up beside `full`, for more seeds), `capacity`, `noise`, `replay`, `delay`, `sectors`, `ratio`, `nstep`, `horizon`, `curriculum`, `critic`, `prioritized`, `prioritized-variants`, `collisions`, `frames`, `history`, `braking`, `braking-late`, `smoothing`, `foresight`, `units`, `units-smooth`, `reward-smooth`, `pillars`, `carrot-smooth` and `carrot` (departures beside `full`: docs/training.md), `default` (the default config beside DWA) or `tiny` (two rows, for tests).
    #[arg(long, default_value = "paper")]
    pub preset: String,
    /// Seeds per learned row (1, 2, ... N).
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// Wall-clock budget per run, minutes.
    #[arg(long, conflicts_with_all = ["episodes", "budget"])]
    pub minutes: Option<f64>,
    /// Episode budget per run, counted on the workers.
    #[arg(long, conflicts_with = "budget")]
    pub episodes: Option<u64>,
    /// `paper`: 1,200 episodes of at most 300 steps, validation every 20 episodes.
    #[arg(long)]
    pub budget: Option<String>,
    /// Held-out test scenarios of each run's final evaluation (12 legs each).
    #[arg(long, default_value_t = 20)]
    pub test_scenarios: usize,
    /// Evaluate during training every this many env steps (wall-clock and episode
    /// budgets without `--budget paper`).
    #[arg(long, default_value_t = 250_000)]
    pub eval_every_env_steps: u64,
    /// Scenarios per evaluation during training (12 legs each, validation and test).
    #[arg(long, default_value_t = 20)]
    pub eval_scenarios: usize,
    #[arg(long, default_value = "experiments/paper")]
    pub out: PathBuf,
    /// Only write the report from the runs already finished.
    #[arg(long)]
    pub report_only: bool,
}

/// The budget of every run, as recorded beside it (a run is reused only under the same).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Budget {
    pub minutes: f64,
    pub episodes: u64,
    pub eval_every_env_steps: u64,
    pub eval_every_episodes: u64,
    pub eval_scenarios: usize,
    pub test_scenarios: usize,
}

impl Budget {
    fn of(a: &ExperimentArgs) -> anyhow::Result<Budget> {
        let mut b = Budget { minutes: 0.0, episodes: 0, eval_every_env_steps: a.eval_every_env_steps, eval_every_episodes: 0, eval_scenarios: a.eval_scenarios, test_scenarios: a.test_scenarios };
        match (a.minutes, a.episodes, a.budget.as_deref()) {
            (Some(m), None, None) if m.is_finite() && m > 0.0 => b.minutes = m,
            (None, Some(e), None) if e > 0 => b.episodes = e,
            (None, None, Some("paper")) => {
                b.episodes = 1200;
                b.eval_every_episodes = 20;
            }
            (None, None, Some(other)) => anyhow::bail!("unknown budget `{other}` (paper)"),
            (None, None, None) => anyhow::bail!("give a budget: --minutes M, --episodes E or --budget paper"),
            _ => anyhow::bail!("the budget must be positive: --minutes M > 0 or --episodes E > 0"),
        }
        Ok(b)
    }

    pub fn describe(&self) -> String {
        let eval = if self.eval_every_episodes > 0 { format!("validation every {} episodes", self.eval_every_episodes) } else { format!("evaluation every {} env steps", self.eval_every_env_steps) };
        let what = if self.episodes > 0 { format!("{} episodes per run (of at most 300 steps), counted on the workers", self.episodes) } else { format!("{} minutes of wall time per run", self.minutes) };
        format!("{what}; {eval} on {} validation and {} test scenarios; final evaluation on {} held-out test scenarios ({} legs)", self.eval_scenarios, self.eval_scenarios, self.test_scenarios, 12 * self.test_scenarios)
    }
}

/// What one run produced, written as `experiment.json` beside it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunResult {
    pub row: String,
    pub seed: u64,
    pub budget: Budget,
    /// The final evaluation on the held-out test split.
    pub test: Summary,
    /// The field test (section 4.4), 20 rounds.
    pub field: Summary,
    /// Controller decision time (features, stack, network) per step in rounds 2-20 of
    /// the field test (round 1 is recorded for the figure), us.
    pub decide_p50_us: f64,
    pub decide_p99_us: f64,
    /// Decision plus one simulator step, us.
    pub step_p50_us: f64,
    /// The first evaluation after which validation success stays within 5 points of
    /// its plateau (the mean of the last three); None without three evaluations.
    pub convergence: Option<Convergence>,
    pub wall_s: f64,
    pub env_steps: u64,
    pub episodes: u64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Convergence {
    pub episodes: u64,
    pub env_steps: u64,
    pub wall_s: f64,
    pub plateau: f64,
}

/// One evaluation during training, from `eval.csv`.
#[derive(Clone, Debug)]
pub struct CurvePoint {
    pub split: String,
    pub env_steps: f64,
    pub episodes: f64,
    pub wall_s: f64,
    pub success: f64,
    pub ret: f64,
}

pub fn read_curve(run_dir: &Path) -> Vec<CurvePoint> {
    let Ok(text) = std::fs::read_to_string(run_dir.join("eval.csv")) else { return vec![] };
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n);
    let (Some(sp), Some(st), Some(ep), Some(w), Some(su), Some(re)) = (col("split"), col("env_steps"), col("episodes"), col("wall_s"), col("success_rate"), col("return")) else { return vec![] };
    lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|r| r.len() == header.len())
        .map(|r| {
            let f = |i: usize| r[i].parse::<f64>().unwrap_or(f64::NAN);
            CurvePoint { split: r[sp].to_string(), env_steps: f(st), episodes: f(ep), wall_s: f(w), success: f(su), ret: f(re) }
        })
        .collect()
}

/// The convergence rule of `RunResult::convergence`, on the validation curve.
pub fn convergence(curve: &[CurvePoint]) -> Option<Convergence> {
    let val: Vec<&CurvePoint> = curve.iter().filter(|p| p.split == "val").collect();
    if val.len() < 3 {
        return None;
    }
    let plateau = val[val.len() - 3..].iter().map(|p| p.success).sum::<f64>() / 3.0;
    let first = (0..val.len()).find(|&i| val[i..].iter().all(|p| (p.success - plateau).abs() <= 0.05))?;
    let p = val[first];
    Some(Convergence { episodes: p.episodes as u64, env_steps: p.env_steps as u64, wall_s: p.wall_s, plateau })
}

/// Times the controller's decisions and the whole step in the field test, and keeps
/// round 0's recording for the trajectory figure.
fn field_test_timed(ctrl: &mut dyn Controller, picture: &Path, title: &str) -> anyhow::Result<(Vec<EpisodeMetrics>, f64, f64, f64)> {
    let sc = std::sync::Arc::new(navrl_sim::scenario::field::field_scenario()?);
    let (mut decide, mut step) = (vec![], vec![]);
    let mut eps = vec![];
    for k in 0..navrl_sim::scenario::field::ROUNDS {
        let mut env = Env::new(sc.clone(), EnvConfig { record: k == 0, ..EnvConfig::default() });
        if k == 0 {
            let m = run_episode(&mut env, ctrl, 0, field_seed(0));
            let svg = navrl_sim::render::render_episode(&sc, 0, &sc.legs[0].guide.points, env.recording().context("round 0 was recorded")?, Some(&m), title);
            super::sim::write_picture(picture, &svg)?;
            eps.push(m);
            continue;
        }
        let seed = field_seed(k);
        env.reset(0, seed);
        ctrl.reset(seed);
        while env.outcome().is_none() {
            let t0 = Instant::now();
            let a = ctrl.act(&env);
            let t1 = Instant::now();
            env.step(a);
            decide.push((t1 - t0).as_nanos() as f64 / 1e3);
            step.push(t0.elapsed().as_nanos() as f64 / 1e3);
        }
        eps.push(env.metrics());
    }
    let q = |v: &mut Vec<f64>, p: f64| {
        v.sort_by(f64::total_cmp);
        v.get(((v.len() as f64 * p) as usize).min(v.len().saturating_sub(1))).copied().unwrap_or(f64::NAN)
    };
    let (d50, d99, s50) = (q(&mut decide, 0.5), q(&mut decide, 0.99), q(&mut step, 0.5));
    Ok((eps, d50, d99, s50))
}

fn run_name(row: &str, seed: u64) -> String {
    format!("{row}-s{seed}")
}

/// The config a row's run trains with: the defaults, the row's change, the budget.
fn row_config(apply: fn(&mut NavrlConfig), name: &str, seed: u64, budget: &Budget) -> NavrlConfig {
    let mut cfg = NavrlConfig::default();
    apply(&mut cfg);
    cfg.run.name = name.to_string();
    cfg.run.seed = seed;
    cfg.run.minutes = budget.minutes;
    cfg.run.max_episodes = budget.episodes;
    cfg.run.final_eval_scenarios = budget.test_scenarios;
    cfg.learner.eval_every_env_steps = budget.eval_every_env_steps;
    cfg.learner.eval_every_episodes = budget.eval_every_episodes;
    cfg.learner.eval_scenarios = budget.eval_scenarios;
    cfg
}

/// A run trained before is reused only with the config its row gives now: after a
/// default changes, `full` in an old directory is no longer `full`.
fn same_config(out: &Path, name: &str, cfg: &NavrlConfig) -> anyhow::Result<()> {
    let path = config_path(out, name);
    let Ok(text) = std::fs::read_to_string(&path) else { return Ok(()) };
    let now = cfg.to_toml();
    let before = NavrlConfig::parse_written(&text, &path.display().to_string()).map(|c| c.to_toml()).unwrap_or(text);
    if before != now {
        let diff: Vec<String> = before.lines().zip(now.lines()).filter(|(b, n)| b != n).take(3).map(|(b, n)| format!("`{}` then, `{}` now", b.trim(), n.trim())).collect();
        anyhow::bail!("{name} in {} was trained with another config than its row gives now ({}); give another --out", out.display(), diff.join("; "));
    }
    Ok(())
}

/// Where a run's config is kept, as its row gave it.
fn config_path(out: &Path, name: &str) -> PathBuf {
    out.join("configs").join(format!("{name}.toml"))
}

fn load_result(dir: &Path, budget: &Budget) -> Option<RunResult> {
    let r: RunResult = serde_json::from_str(&std::fs::read_to_string(dir.join("experiment.json")).ok()?).ok()?;
    (r.budget == *budget).then_some(r)
}

/// Trains one run in a `navrl train` child process.
fn train(out: &Path, name: &str, cfg: &NavrlConfig) -> anyhow::Result<()> {
    let dir = out.join("runs").join(name);
    if dir.exists() {
        // A run without its summary was interrupted: start it again from nothing.
        std::fs::remove_dir_all(&dir).with_context(|| format!("removing the unfinished run {}", dir.display()))?;
    }
    for d in ["configs", "logs", "runs"] {
        std::fs::create_dir_all(out.join(d)).with_context(|| format!("creating {}", out.join(d).display()))?;
    }
    let cfg_path = config_path(out, name);
    std::fs::write(&cfg_path, cfg.to_toml()).with_context(|| format!("writing {}", cfg_path.display()))?;
    let log_path = out.join("logs").join(format!("{name}.log"));
    let log = std::fs::File::create(&log_path).with_context(|| format!("creating {}", log_path.display()))?;
    let exe = std::env::current_exe().context("finding the navrl executable")?;
    let mut cmd = std::process::Command::new(exe);
    stop_with_parent(&mut cmd);
    let status = cmd
        .args(["train", "--quiet", "--name", name, "--config"])
        .arg(&cfg_path)
        .arg("--runs-dir")
        .arg(out.join("runs"))
        .stdout(log.try_clone()?)
        .stderr(log)
        .status()
        .context("starting navrl train")?;
    anyhow::ensure!(status.success(), "navrl train for {name} failed ({status}); its log is {}", log_path.display());
    anyhow::ensure!(dir.join("summary.json").exists(), "navrl train for {name} wrote no summary.json; its log is {}", log_path.display());
    Ok(())
}

/// The child gets a SIGTERM when this process dies, however it dies: an orphaned run
/// would go on using the CPU and writing into the run directory that the next
/// invocation clears and trains again (a run stopped so has no budget.json, so it is
/// retrained, not reused). Linux sends it when the forking thread ends: `run` trains
/// on the main thread.
fn stop_with_parent(cmd: &mut std::process::Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: getpid is called before the fork; the closure runs in the child between
    // fork and exec, where prctl, getppid and _exit are async-signal-safe, and it
    // allocates nothing.
    let parent = unsafe { libc::getpid() };
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The parent died before the prctl: the signal will never come.
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            Ok(())
        });
    }
}

/// Evaluates a finished run (its `policy.safetensors`, chosen on validation).
fn evaluate_run(dir: &Path, row: &str, seed: u64, budget: &Budget) -> anyhow::Result<RunResult> {
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json"))?).with_context(|| format!("reading {}", dir.join("summary.json").display()))?;
    let test: Summary = serde_json::from_value(summary["test"].clone()).context("summary.json has no test summary")?;
    let policy = super::eval::load_policy(&dir.join("policy.safetensors"))?;
    let mut ctrl = navrl_learner::eval::PolicyController::new(policy);
    let (field, d50, d99, s50) = field_test_timed(&mut ctrl, &dir.join("field"), &format!("{row} (seed {seed}) on the field-test route, round 1"))?;
    let curve = read_curve(dir);
    Ok(RunResult {
        row: row.into(),
        seed,
        budget: budget.clone(),
        test,
        field: Summary::of(&field),
        decide_p50_us: d50,
        decide_p99_us: d99,
        step_p50_us: s50,
        convergence: convergence(&curve),
        wall_s: summary["wall_s"].as_f64().unwrap_or(f64::NAN),
        env_steps: summary["env_steps"].as_u64().unwrap_or(0),
        episodes: curve.iter().map(|p| p.episodes as u64).max().unwrap_or(0),
    })
}

/// DWA on the same test episodes and field test (deterministic: one run).
fn evaluate_dwa(dir: &Path, budget: &Budget) -> anyhow::Result<RunResult> {
    std::fs::create_dir_all(dir)?;
    let sc = navrl_sim::eval::split_scenarios(navrl_sim::Split::Test, budget.test_scenarios)?;
    let test = Summary::of(&navrl_sim::eval::evaluate(&sc, &mut navrl_sim::controllers::Dwa::default(), &EnvConfig::default()));
    let (field, d50, d99, s50) = field_test_timed(&mut navrl_sim::controllers::Dwa::default(), &dir.join("field"), "dwa on the field-test route, round 1")?;
    Ok(RunResult { row: "dwa".into(), seed: 0, budget: budget.clone(), test, field: Summary::of(&field), decide_p50_us: d50, decide_p99_us: d99, step_p50_us: s50, convergence: None, wall_s: 0.0, env_steps: 0, episodes: 0 })
}

pub fn run(a: ExperimentArgs) -> anyhow::Result<()> {
    let rows = preset::rows(&a.preset)?;
    let budget = Budget::of(&a)?;
    anyhow::ensure!(a.seeds >= 1, "--seeds must be at least 1");
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let jobs: Vec<(&preset::Row, u64)> = rows.iter().flat_map(|r| if r.apply.is_some() { (1..=a.seeds).collect::<Vec<_>>() } else { vec![0] }.into_iter().map(move |s| (r, s))).collect();
    let bar = indicatif::ProgressBar::new(jobs.len() as u64);
    bar.set_style(indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} runs, eta {eta}  {msg}").map_err(|e| anyhow::anyhow!("{e}"))?);
    let mut results = vec![];
    let t0 = Instant::now();
    let commit = report::commit();
    for (row, seed) in jobs {
        let name = if row.apply.is_some() { run_name(row.name, seed) } else { row.name.to_string() };
        let dir = a.out.join("runs").join(&name);
        bar.set_message(name.clone());
        let cfg = row.apply.map(|apply| row_config(apply, &name, seed, &budget));
        let recorded = std::fs::read_to_string(dir.join("budget.json")).ok().and_then(|s| serde_json::from_str::<Budget>(&s).ok());
        // A run trained with another budget is refused below, by name; one of this budget
        // with another config here. A run never finished is trained again anyway.
        if let (Some(cfg), Some(true)) = (&cfg, recorded.as_ref().map(|b| *b == budget)) {
            same_config(&a.out, &name, cfg)?;
        }
        if let Some(r) = load_result(&dir, &budget) {
            tracing::info!("{name}: finished before, skipped");
            results.push(r);
            bar.inc(1);
            continue;
        }
        if a.report_only {
            bar.inc(1);
            continue;
        }
        let t = Instant::now();
        let r = match cfg {
            Some(cfg) => {
                if let Some(other) = recorded.as_ref().filter(|b| **b != budget) {
                    anyhow::bail!("{} was trained with another budget ({}); give another --out for this one", dir.display(), other.describe());
                }
                if !(recorded.is_some() && dir.join("summary.json").exists()) {
                    cfg.validate().map_err(|e| anyhow::anyhow!("row {}: {e}", row.name))?;
                    bar.suspend(|| tracing::info!("{name}: training ({})", budget.describe()));
                    train(&a.out, &name, &cfg)?;
                    std::fs::write(dir.join("budget.json"), serde_json::to_string(&budget)?)?;
                }
                evaluate_run(&dir, row.name, seed, &budget)?
            }
            None => evaluate_dwa(&dir, &budget)?,
        };
        std::fs::write(dir.join("experiment.json"), serde_json::to_string_pretty(&r)?).with_context(|| format!("writing {}", dir.join("experiment.json").display()))?;
        bar.suspend(|| tracing::info!("{name}: test success {:.1}%, collisions {:.1}%, field {}/{} ({:.0} s)", 100.0 * r.test.success_rate, 100.0 * r.test.collision_rate, (r.field.success_rate * r.field.episodes as f32).round(), r.field.episodes, t.elapsed().as_secs_f64()));
        results.push(r);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let path = report::write(&a.out, &rows, &results, &budget, &command, &commit, t0.elapsed().as_secs_f64())?;
    println!("report: {}", path.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// After a default changes, an old `full` run is refused by name and key, not reused.
    #[test]
    fn a_run_of_another_config_is_refused_not_reused() {
        let out = tempfile::tempdir().unwrap();
        #[derive(clap::Parser)]
        struct Cmd {
            #[command(flatten)]
            a: ExperimentArgs,
        }
        let cmd = <Cmd as clap::Parser>::parse_from(["experiment", "--preset", "replay", "--minutes", "1", "--out", "x"]);
        let budget = Budget::of(&cmd.a).unwrap();
        let now = row_config(|_| {}, "full-s1", 1, &budget);
        assert!(same_config(out.path(), "full-s1", &now).is_ok(), "no run yet");
        std::fs::create_dir_all(out.path().join("configs")).unwrap();
        std::fs::write(out.path().join("configs/full-s1.toml"), now.to_toml()).unwrap();
        assert!(same_config(out.path(), "full-s1", &now).is_ok(), "the same config");
        let mut old = now.clone();
        old.replay.capacity = 100_000;
        std::fs::write(out.path().join("configs/full-s1.toml"), old.to_toml()).unwrap();
        let e = same_config(out.path(), "full-s1", &now).unwrap_err().to_string();
        assert!(e.contains("full-s1") && e.contains("capacity = 100000") && e.contains("capacity = 1000000"), "{e}");
        // Written before the braking keys existed: it trained without the cost, so it
        // is not today's `full`, though their missing keys would read as today's.
        let text = now.to_toml().lines().filter(|l| !l.starts_with("braking")).collect::<Vec<_>>().join("\n");
        assert!(!text.contains("braking ="), "both keys removed");
        std::fs::write(out.path().join("configs/full-s1.toml"), &text).unwrap();
        let e = same_config(out.path(), "full-s1", &now).unwrap_err().to_string();
        assert!(e.contains("braking = 0.0") && e.contains("braking = 2.0"), "{e}");
        let mut paper = now.clone();
        (paper.env.reward.braking, paper.rollout.braking_after) = (0.0, 0);
        assert!(same_config(out.path(), "full-s1", &paper).is_ok(), "the old run is the paper's reward");
    }
}
