//! Runs controllers through fixed episodes and collects their metrics. Every
//! controller sees the same episodes: the seed of (scenario, leg) is fixed.

use crate::controllers::Controller;
use crate::env::{Env, EnvConfig};
use crate::metrics::EpisodeMetrics;
use crate::scenario::generator::{generate, splitmix, Split};
use crate::scenario::Scenario;
use std::sync::Arc;

/// Seed of an evaluation episode.
pub fn episode_seed(scenario: usize, leg: usize) -> u64 {
    splitmix(0xe7a1_0000 ^ ((scenario as u64) << 20) ^ leg as u64)
}

/// Seed of repetition `rep` of an evaluation episode; repetition 0 is `episode_seed`.
pub fn episode_seed_rep(scenario: usize, leg: usize, rep: usize) -> u64 {
    match rep {
        0 => episode_seed(scenario, leg),
        r => splitmix(episode_seed(scenario, leg) ^ (r as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)),
    }
}

/// Runs one episode to its end.
pub fn run_episode(env: &mut Env, ctrl: &mut dyn Controller, leg: usize, seed: u64) -> EpisodeMetrics {
    env.record_goal_of(ctrl.goal_spec());
    env.reset(leg, seed);
    ctrl.reset(seed);
    while env.outcome().is_none() {
        let a = ctrl.act(env);
        env.step(a);
    }
    env.metrics()
}

/// Every leg of every scenario, in order.
pub fn evaluate(scenarios: &[Arc<Scenario>], ctrl: &mut dyn Controller, cfg: &EnvConfig) -> Vec<EpisodeMetrics> {
    evaluate_reps(scenarios, ctrl, cfg, 1)
}

/// Every leg of every scenario, `reps` times each (repetition-major), with the seeds
/// of `episode_seed_rep`.
pub fn evaluate_reps(scenarios: &[Arc<Scenario>], ctrl: &mut dyn Controller, cfg: &EnvConfig, reps: usize) -> Vec<EpisodeMetrics> {
    let mut out = Vec::new();
    for rep in 0..reps {
        for (i, sc) in scenarios.iter().enumerate() {
            let mut env = Env::new(sc.clone(), cfg.clone());
            for leg in 0..sc.legs.len() {
                out.push(run_episode(&mut env, ctrl, leg, episode_seed_rep(i, leg, rep)));
            }
        }
    }
    out
}

/// The first `n` scenarios of a split.
pub fn split_scenarios(split: Split, n: usize) -> crate::error::Result<Vec<Arc<Scenario>>> {
    (0..n as u64).map(|i| generate(split, i).map(Arc::new)).collect()
}

/// Seed of round `k` of the field test (its one leg).
pub fn field_seed(round: usize) -> u64 {
    episode_seed(1000 + round, 0)
}

/// The field-test route of section 4.4, `rounds` rounds of its one leg.
pub fn field_test(ctrl: &mut dyn Controller, cfg: &EnvConfig, rounds: usize) -> crate::error::Result<Vec<EpisodeMetrics>> {
    let sc = Arc::new(crate::scenario::field::field_scenario()?);
    let mut env = Env::new(sc, cfg.clone());
    Ok((0..rounds).map(|k| run_episode(&mut env, ctrl, 0, field_seed(k))).collect())
}
