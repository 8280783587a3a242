//! `navrl eval`: the metric table of a weights file on a split, beside DWA's.

use super::report::{episode_rows, final_eval, EPISODE_CSV_HEADER};
use super::sim::parse_split;
use anyhow::Context;
use clap::Args;
use navrl_policy::Policy;
use navrl_sim::controllers::Dwa;
use navrl_sim::eval::{evaluate, split_scenarios};
use navrl_sim::{EnvConfig, Summary};
use std::path::PathBuf;

#[derive(Args)]
pub struct EvalArgs {
    /// A policy (`policy.safetensors`) or checkpoint exported by navrl.
    #[arg(long)]
    pub weights: PathBuf,
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Scenarios (12 legs each).
    #[arg(long, default_value_t = 20)]
    pub scenarios: usize,
    /// Also run the field-test route of section 4.4 (20 rounds).
    #[arg(long)]
    pub field: bool,
    /// Write every episode here as CSV.
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    let bundle = navrl_policy::weights::read_file(&a.weights)?;
    let policy = Policy::from_bundle(&bundle, None).with_context(|| format!("loading {}", a.weights.display()))?;
    let split = parse_split(&a.split)?;
    let env = EnvConfig::default();
    let name = format!("navrl-{} v{}", policy.arch.variant.name(), policy.version);
    let (learned, dwa) = if split == navrl_sim::Split::Test {
        let (l, d, _) = final_eval(&env, policy.clone(), a.scenarios)?;
        (l, d)
    } else {
        let sc = split_scenarios(split, a.scenarios)?;
        let mut pc = navrl_learner::eval::PolicyController::new(policy.clone());
        (evaluate(&sc, &mut pc, &env), evaluate(&sc, &mut Dwa::default(), &env))
    };
    let (sl, sd) = (Summary::of(&learned), Summary::of(&dwa));
    println!("{} split, {} scenarios x 12 legs, the same episodes for both:\n", split.name(), a.scenarios);
    println!("{}", Summary::table(&[(&name, &sl), ("dwa", &sd)]));
    let mut field = serde_json::Value::Null;
    if a.field {
        let sc = std::sync::Arc::new(navrl_sim::scenario::field::field_scenario()?);
        let rounds: Vec<_> = (0..navrl_sim::scenario::field::ROUNDS)
            .map(|k| {
                let mut env = navrl_sim::Env::new(sc.clone(), EnvConfig::default());
                let mut pc = navrl_learner::eval::PolicyController::new(policy.clone());
                navrl_sim::eval::run_episode(&mut env, &mut pc, 0, navrl_sim::eval::episode_seed(1000 + k, 0))
            })
            .collect();
        let fs = Summary::of(&rounds);
        println!("field test (section 4.4), {} rounds of the 52 m route at 20 Hz:\n\n{}", rounds.len(), Summary::table(&[(&name, &fs)]));
        field = serde_json::to_value(&fs)?;
    }
    if let Some(p) = &a.csv {
        let mut csv = EPISODE_CSV_HEADER.to_string();
        episode_rows(&name, &learned, &mut csv);
        episode_rows("dwa", &dwa, &mut csv);
        std::fs::write(p, csv).with_context(|| format!("writing {}", p.display()))?;
    }
    println!("{}", serde_json::json!({"policy": sl, "dwa": sd, "field": field}));
    Ok(())
}
