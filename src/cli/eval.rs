//! `navrl eval`: any number of policies, DWA and the difficulty-floor baselines on
//! identical episodes (same seeds, same starts), on a split and on world files.

use super::report::{episode_rows, EPISODE_CSV_HEADER};
use super::sim::parse_split;
use anyhow::Context;
use clap::Args;
use navrl_learner::eval::PolicyController;
use navrl_policy::Policy;
use navrl_sim::controllers::{CarrotFollower, Controller, Dwa, RandomActions, StraightToGoal};
use navrl_sim::eval::{evaluate_reps, field_test, split_scenarios};
use navrl_sim::shield::{ShieldConfig, Shielded};
use navrl_sim::{EnvConfig, EpisodeMetrics, Scenario, Summary};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

#[derive(Args)]
pub struct EvalArgs {
    /// A policy (`policy.safetensors`) or checkpoint exported by navrl; repeatable, and
    /// takes several (`--weights runs/*/policy.safetensors`).
    #[arg(long, num_args = 1..)]
    pub weights: Vec<PathBuf>,
    /// Also drive DWA.
    #[arg(long)]
    pub dwa: bool,
    /// Also drive the difficulty floor: carrot follower, straight to target, random.
    #[arg(long)]
    pub floor: bool,
    /// A split of the generator (test, val, train), or `none` with --world only.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Scenarios of the split (12 legs each).
    #[arg(long, default_value_t = 20)]
    pub scenarios: usize,
    /// A world file (YAML, possibly over a ROS map), or a ROS map_server YAML alone
    /// (12 legs drawn from its free space, the same every time); repeatable, and
    /// takes several (`--world worlds/suite/*.yaml`).
    #[arg(long, num_args = 1..)]
    pub world: Vec<PathBuf>,
    /// Run every leg this many times (repetition 0 has the seeds of a training run's
    /// final evaluation).
    #[arg(long, default_value_t = 1)]
    pub seeds: usize,
    /// Also run the field-test route of section 4.4 (20 rounds at 20 Hz).
    #[arg(long)]
    pub field: bool,
    /// Write every episode here as CSV.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Drive every episode at this control period (s) instead of its scenario's, keeping
    /// its time limit: e.g. 0.1 runs the field route at training's 10 Hz.
    #[arg(long)]
    pub period: Option<f32>,
    /// Every episode's speed limit (m/s) instead of its scenario's.
    #[arg(long)]
    pub v_max: Option<f32>,
    /// Every episode's reverse limit (m/s, 0 or less) instead of its scenario's: 0 drives
    /// without reverse, as `navrl robot` does by default.
    #[arg(long, allow_hyphen_values = true)]
    pub v_min: Option<f32>,
    /// Also drive every policy behind the safety shield (`navrl_sim::shield`): a
    /// separate controller, reported as its own row `<name>+shield`.
    #[arg(long)]
    pub shield: bool,
    /// The shield's clearance from every return (m); 0.05 unless given.
    #[arg(long)]
    pub shield_margin: Option<f32>,
    /// The speed (m/s) at which the shield assumes a return may come closer; 0 unless
    /// given.
    #[arg(long)]
    pub shield_unseen_speed: Option<f32>,
}

impl EvalArgs {
    /// The settings that replace every scenario's own, as a fixed draw of `Randomise`.
    fn overrides(&self) -> anyhow::Result<navrl_sim::Randomise> {
        let fixed = |v: Option<f32>| v.map(|x| [x, x]);
        let r = navrl_sim::Randomise { control_period: fixed(self.period), v_max: fixed(self.v_max), v_min: fixed(self.v_min), unit_speed: None };
        r.validate().map_err(|e| anyhow::anyhow!("{}", e.replace("randomise.control_period", "--period").replace("randomise.v_max", "--v-max").replace("randomise.v_min", "--v-min")))?;
        Ok(r)
    }

    /// The shield's settings: the defaults, with what the flags give.
    fn shield_config(&self) -> anyhow::Result<ShieldConfig> {
        let d = ShieldConfig::default();
        let cfg = ShieldConfig { margin: self.shield_margin.unwrap_or(d.margin), unseen_speed: self.shield_unseen_speed.unwrap_or(d.unseen_speed), ..d };
        cfg.validate_as(|field| format!("--shield-{}", field.replace('_', "-"))).map_err(anyhow::Error::msg)?;
        Ok(cfg)
    }

    /// What the overrides make of the field route's 20 Hz, for its table's title.
    fn field_title(&self, rounds: usize) -> String {
        let hz = 1.0 / self.period.unwrap_or(0.05);
        let mut t = format!("field test (section 4.4): {rounds} rounds of the 52 m route at {hz:.0} Hz");
        if let Some(v) = self.v_max {
            t += &format!(", v_max {v} m/s");
        }
        if let Some(v) = self.v_min {
            t += &format!(", v_min {v} m/s");
        }
        t
    }
}

/// One controller to evaluate, built afresh for every job.
#[derive(Clone)]
pub enum Contender {
    Policy(String, Policy),
    /// A policy behind the shield.
    Shielded(String, Policy, ShieldConfig),
    Dwa,
    Carrot,
    Straight,
    Random,
}

impl Contender {
    pub fn name(&self) -> String {
        match self {
            Contender::Policy(n, _) => n.clone(),
            Contender::Shielded(n, _, _) => format!("{n}+shield"),
            Contender::Dwa => "dwa".into(),
            Contender::Carrot => "carrot-follower".into(),
            Contender::Straight => "straight-to-target".into(),
            Contender::Random => "random".into(),
        }
    }

    pub fn controller(&self) -> Box<dyn Controller> {
        match self {
            Contender::Policy(_, p) => Box::new(PolicyController::new(p.clone())),
            Contender::Shielded(_, p, cfg) => Box::new(Shielded::new(Box::new(PolicyController::new(p.clone())), cfg.clone())),
            Contender::Dwa => Box::new(Dwa::default()),
            Contender::Carrot => Box::new(CarrotFollower),
            Contender::Straight => Box::new(StraightToGoal),
            Contender::Random => Box::new(RandomActions::new(1)),
        }
    }

    pub fn floor() -> [Contender; 3] {
        [Contender::Carrot, Contender::Straight, Contender::Random]
    }
}

/// A named set of legs.
pub struct LegSet {
    pub name: String,
    pub scenarios: Vec<Arc<Scenario>>,
}

/// The field test as a leg set's name.
pub const FIELD: &str = "field";

/// Every episode of one contender on one set.
pub struct Cell {
    pub contender: String,
    pub set: String,
    pub episodes: Vec<EpisodeMetrics>,
    /// A shielded contender's replaced actions and all its actions.
    pub replaced: Option<[u64; 2]>,
}

/// Runs every contender on every set (and the field test when asked), on up to
/// `threads` threads. Results are in (set, contender) order whatever the threads did.
pub fn run_all(contenders: &[Contender], sets: &[LegSet], env: &EnvConfig, seeds: usize, field: bool, threads: usize) -> anyhow::Result<Vec<Cell>> {
    let mut jobs: Vec<(Option<usize>, usize)> = vec![];
    for s in 0..sets.len() {
        jobs.extend((0..contenders.len()).map(|c| (Some(s), c)));
    }
    if field {
        jobs.extend((0..contenders.len()).map(|c| (None, c)));
    }
    let next = AtomicUsize::new(0);
    type Job = anyhow::Result<(Vec<EpisodeMetrics>, Option<[u64; 2]>)>;
    let out: Mutex<Vec<Option<Job>>> = Mutex::new((0..jobs.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads.clamp(1, jobs.len().max(1)) {
            scope.spawn(|| loop {
                let j = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(set, c)) = jobs.get(j) else { break };
                let mut ctrl = contenders[c].controller();
                let r = match set {
                    Some(s) => Ok(evaluate_reps(&sets[s].scenarios, ctrl.as_mut(), env, seeds)),
                    None => field_test(ctrl.as_mut(), &EnvConfig { record: false, ..env.clone() }, navrl_sim::scenario::field::ROUNDS).map_err(anyhow::Error::from),
                }
                .map(|e| (e, ctrl.replaced()));
                out.lock().unwrap_or_else(|e| e.into_inner())[j] = Some(r);
            });
        }
    });
    let results = out.into_inner().unwrap_or_else(|e| e.into_inner());
    jobs.iter()
        .zip(results)
        .map(|(&(set, c), r)| {
            let (episodes, replaced) = r.context("an evaluation job did not finish")??;
            Ok(Cell { contender: contenders[c].name(), set: set.map(|s| sets[s].name.clone()).unwrap_or_else(|| FIELD.into()), episodes, replaced })
        })
        .collect()
}

/// Loads a policy file, named for the table.
pub fn load_policy(path: &std::path::Path) -> anyhow::Result<Policy> {
    let bundle = navrl_policy::weights::read_file(path)?;
    Policy::from_bundle(&bundle, None).with_context(|| format!("loading {}", path.display()))
}

/// A short label for a weights file: its run directory for `runs/<name>/policy.safetensors`
/// and `runs/<name>/checkpoints/best_policy.safetensors`.
fn label(path: &std::path::Path) -> String {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let mut dir = path.parent();
    if dir.and_then(|d| d.file_name()).is_some_and(|n| n == "checkpoints") {
        dir = dir.and_then(|d| d.parent());
    }
    match (stem.as_str(), dir.and_then(|p| p.file_name())) {
        ("policy" | "best_policy" | "last_policy" | "latest", Some(dir)) => format!("{}/{}", dir.to_string_lossy(), stem),
        _ => stem,
    }
}

pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    let shield = a.shield.then(|| a.shield_config()).transpose()?;
    let mut contenders = vec![];
    for w in &a.weights {
        let p = load_policy(w)?;
        let mut name = label(w);
        if contenders.iter().any(|c: &Contender| c.name() == name) {
            name = w.display().to_string();
        }
        contenders.push(Contender::Policy(name.clone(), p.clone()));
        if let Some(cfg) = &shield {
            contenders.push(Contender::Shielded(name, p, cfg.clone()));
        }
    }
    if a.dwa {
        contenders.push(Contender::Dwa);
    }
    if a.floor {
        contenders.extend(Contender::floor());
    }
    anyhow::ensure!(!contenders.is_empty(), "nothing to evaluate: give --weights FILE (repeatable), --dwa or --floor");
    anyhow::ensure!(a.seeds >= 1, "--seeds must be at least 1");
    let mut sets = vec![];
    if a.split != "none" {
        let split = parse_split(&a.split)?;
        sets.push(LegSet { name: split.name().into(), scenarios: split_scenarios(split, a.scenarios)? });
    }
    for w in &a.world {
        let sc = Scenario::load(w).with_context(|| format!("loading world {}", w.display()))?;
        sets.push(LegSet { name: sc.name.clone(), scenarios: vec![Arc::new(sc)] });
    }
    anyhow::ensure!(!sets.is_empty() || a.field, "no legs: give --split, --world or --field");
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let env = EnvConfig { randomise: a.overrides()?, ..EnvConfig::default() };
    if !env.randomise.is_off() {
        tracing::info!("every episode at {:?}", env.randomise);
    }
    let cells = run_all(&contenders, &sets, &env, a.seeds, a.field, threads)?;
    let mut json = serde_json::Map::new();
    let mut shield_json = serde_json::Map::new();
    let mut csv = EPISODE_CSV_HEADER.to_string();
    let names: Vec<String> = sets.iter().map(|s| s.name.clone()).chain(a.field.then(|| FIELD.to_string())).collect();
    for set in &names {
        let row: Vec<&Cell> = cells.iter().filter(|c| &c.set == set).collect();
        let sums: Vec<(String, Summary)> = row.iter().map(|c| (c.contender.clone(), Summary::of(&c.episodes))).collect();
        let legs = row.first().map(|c| c.episodes.len()).unwrap_or(0);
        let what = if set == FIELD { a.field_title(legs) } else { format!("{set}: {legs} episodes ({} per leg), identical for every controller", a.seeds) };
        let table: Vec<(&str, &Summary)> = sums.iter().map(|(n, s)| (n.as_str(), s)).collect();
        println!("{what}\n\n{}", Summary::table(&table));
        let mut replaced = serde_json::Map::new();
        for c in &row {
            if let Some([r, n]) = c.replaced {
                println!("{}: the shield replaced {r} of {n} actions ({:.1} %)", c.contender, 100.0 * r as f64 / n.max(1) as f64);
                replaced.insert(c.contender.clone(), serde_json::json!({"replaced": r, "actions": n}));
            }
        }
        if !replaced.is_empty() {
            println!();
            shield_json.insert(set.clone(), serde_json::Value::Object(replaced));
        }
        json.insert(set.clone(), serde_json::Value::Object(sums.iter().map(|(n, s)| (n.clone(), serde_json::to_value(s).unwrap_or_default())).collect()));
        for c in row {
            episode_rows(&c.contender, set, &c.episodes, &mut csv);
        }
    }
    if let Some(p) = &a.csv {
        std::fs::write(p, csv).with_context(|| format!("writing {}", p.display()))?;
        println!("every episode in {}", p.display());
    }
    let mut out = serde_json::json!({"seeds": a.seeds, "sets": json});
    if let Some(cfg) = &shield {
        out["shield"] = serde_json::json!({"config": cfg, "replaced": shield_json});
    }
    println!("{out}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::label;
    use std::path::Path;

    #[test]
    fn labels_name_the_run() {
        assert_eq!(label(Path::new("runs/a/policy.safetensors")), "a/policy");
        assert_eq!(label(Path::new("x/runs/full-s2/checkpoints/best_policy.safetensors")), "full-s2/best_policy");
        assert_eq!(label(Path::new("w/mine.safetensors")), "mine");
    }
}
