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

/// Runs one episode to its end.
pub fn run_episode(env: &mut Env, ctrl: &mut dyn Controller, leg: usize, seed: u64) -> EpisodeMetrics {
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
    let mut out = Vec::new();
    for (i, sc) in scenarios.iter().enumerate() {
        let mut env = Env::new(sc.clone(), cfg.clone());
        for leg in 0..sc.legs.len() {
            out.push(run_episode(&mut env, ctrl, leg, episode_seed(i, leg)));
        }
    }
    out
}

/// The first `n` scenarios of a split.
pub fn split_scenarios(split: Split, n: usize) -> crate::error::Result<Vec<Arc<Scenario>>> {
    (0..n as u64).map(|i| generate(split, i).map(Arc::new)).collect()
}
