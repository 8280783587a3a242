//! The learning state of a learner, free of any networking: the algorithm (DDPG
//! variants or PPO), the weights version, the RNG that seeds sample requests, and
//! conversions between wire messages and the policy crate.

use navrl_policy::{Arch, Batch, Bundle, Ddpg, DdpgConfig, Policy, Ppo, PpoConfig, WeightsError};
use navrl_proto::{NamedTensor, SampleBatch, Weights, F32s};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

#[derive(Clone)]
pub enum Algo {
    Ddpg(Box<Ddpg<f32>>),
    Ppo(Box<Ppo<f32>>),
}

/// What one training step reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrainStats {
    pub critic_loss: f32,
    pub actor_loss: f32,
    pub q_mean: f32,
}

impl TrainStats {
    pub fn finite(&self) -> bool {
        self.critic_loss.is_finite() && self.actor_loss.is_finite() && self.q_mean.is_finite()
    }
}

/// The learning state at a known-good point, to roll back to.
#[derive(Clone)]
pub struct GoodState {
    algo: Algo,
    rng: Pcg64Mcg,
    updates: u64,
}

/// Versions of a learner incarnation start here: its start time in milliseconds,
/// shifted past 2^20 versions of any earlier incarnation (a run publishing more spills
/// into later milliseconds, still increasing). A learner restarted with or without
/// `--resume` thus publishes versions every consumer takes as newer.
pub fn version_floor(unix_ms: u64) -> u64 {
    unix_ms << 20
}

pub struct LearnerCore {
    pub arch: Arch,
    pub algo: Algo,
    /// Version of the last weights produced; strictly increasing.
    pub version: u64,
    /// Seeds sample requests (so that lockstep runs are reproducible).
    pub rng: Pcg64Mcg,
    pub updates: u64,
}

/// Importance weights (N P(i))^-beta, divided by the batch's largest (Schaul et al.
/// 2016; Acme's DQN): an item drawn more often than uniformly counts for less. Empty
/// when the batch has no probabilities (a uniform table).
pub fn importance_weights(probability: &[f32], table_size: u64, beta: f64) -> Vec<f32> {
    let n = table_size.max(1) as f64;
    let w: Vec<f64> = probability.iter().map(|p| (n * f64::from(*p)).powf(-beta)).collect();
    let max = w.iter().copied().fold(0.0f64, f64::max);
    w.iter().map(|x| if max > 0.0 && max.is_finite() { (x / max) as f32 } else { 1.0 }).collect()
}

/// The actor's importance weights: the same (N P(i))^-beta, divided by the batch's
/// mean instead of its largest, so that the actor's step keeps the size of an
/// unweighted one. Empty where beta is 0 or the batch has no probabilities: every
/// sample then weighs 1, bit for bit as without the correction.
pub fn actor_importance_weights(probability: &[f32], table_size: u64, beta: f64) -> Vec<f32> {
    if beta == 0.0 || probability.is_empty() {
        return vec![];
    }
    let w = importance_weights(probability, table_size, beta);
    let mean = w.iter().map(|x| f64::from(*x)).sum::<f64>() / w.len() as f64;
    w.iter().map(|x| if mean > 0.0 && mean.is_finite() { (f64::from(*x) / mean) as f32 } else { 1.0 }).collect()
}

/// A sample batch as the policy crate's batch (moves the arrays, no copy), with the
/// critic's importance weights of exponent `beta` and the actor's of `actor_beta` if
/// it came from a prioritised table.
pub fn to_batch(s: SampleBatch, beta: f64, actor_beta: f64) -> Batch {
    Batch {
        weight: importance_weights(&s.probability.0, s.table_size, beta),
        actor_weight: actor_importance_weights(&s.probability.0, s.table_size, actor_beta),
        obs_dim: s.obs_dim as usize,
        act_dim: s.act_dim as usize,
        obs: s.obs.0,
        next_obs: s.next_obs.0,
        action: s.action.0,
        prev_action: s.prev_action.0,
        reward: s.reward.0,
        done: s.done.iter().map(|d| *d as f32).collect(),
        truncated: s.truncated.iter().map(|d| *d as f32).collect(),
        logp: s.logp.0,
        stream: s.stream,
        seq: s.step.iter().map(|x| *x as u64).collect(),
        horizon: s.horizon,
        last_action: s.last_action.0,
    }
}

/// A policy bundle on the wire (unsigned; see `navrl_proto::auth::sign`).
pub fn bundle_to_weights(run: &str, b: &Bundle) -> Weights {
    Weights {
        run: run.to_string(),
        version: b.version(),
        meta: b.meta.iter().map(|(k, v)| (k.clone(), v.clone())).collect(),
        tensors: b.tensors.iter().map(|t| NamedTensor { name: t.name.clone(), shape: t.shape.iter().map(|d| *d as u32).collect(), data: F32s(t.data.clone()) }).collect(),
        signature: vec![],
    }
}

impl LearnerCore {
    pub fn new(arch: Arch, ddpg: DdpgConfig, ppo: PpoConfig, seed: u64) -> LearnerCore {
        let algo = if arch.variant.is_ppo() { Algo::Ppo(Box::new(Ppo::new(arch.clone(), ppo, seed))) } else { Algo::Ddpg(Box::new(Ddpg::new(arch.clone(), ddpg, seed))) };
        LearnerCore { arch, algo, version: 0, rng: Pcg64Mcg::seed_from_u64(seed ^ 0x6c65_6172), updates: 0 }
    }

    pub fn is_ppo(&self) -> bool {
        matches!(self.algo, Algo::Ppo(_))
    }

    /// A fresh sampling seed.
    pub fn next_seed(&mut self) -> u64 {
        self.rng.random()
    }

    pub fn train(&mut self, s: SampleBatch) -> TrainStats {
        self.updates += 1;
        match &mut self.algo {
            Algo::Ddpg(d) => {
                let b = to_batch(s, d.cfg.importance_exponent, d.cfg.actor_importance_exponent);
                let st = d.update(&b);
                TrainStats { critic_loss: st.critic_loss, actor_loss: st.actor_loss, q_mean: st.q_mean }
            }
            Algo::Ppo(p) => {
                let st = p.update(&to_batch(s, 0.0, 0.0));
                TrainStats { critic_loss: st.value_loss, actor_loss: st.policy_loss, q_mean: st.entropy }
            }
        }
    }

    /// |TD error| per transition of the last DDPG update: the new priorities of a
    /// prioritised table's items (empty for PPO).
    pub fn td_abs(&self) -> &[f32] {
        match &self.algo {
            Algo::Ddpg(d) => d.td_abs(),
            Algo::Ppo(_) => &[],
        }
    }

    /// A copy of the learning state to roll back to.
    pub fn good_state(&self) -> GoodState {
        GoodState { algo: self.algo.clone(), rng: self.rng.clone(), updates: self.updates }
    }

    /// Back to `g` (after a non-finite update). The version does not go back: the
    /// next weights published are newer than any published before.
    pub fn roll_back(&mut self, g: &GoodState) {
        self.algo = g.algo.clone();
        self.rng = g.rng.clone();
        self.updates = g.updates;
    }

    /// The acting policy at the current state, stamped with a new version.
    pub fn publish(&mut self) -> Bundle {
        self.version += 1;
        self.policy_bundle()
    }

    /// The encoder's gate activations in the last update's batch (DDPG variants with a
    /// gate; PPO's encoder is not looked into).
    pub fn gates(&self) -> Option<Vec<f64>> {
        match &self.algo {
            Algo::Ddpg(d) => d.encoder.as_ref()?.gates().map(|g| g.iter().map(|x| *x as f64).collect()),
            Algo::Ppo(_) => None,
        }
    }

    pub fn policy_bundle(&self) -> Bundle {
        match &self.algo {
            Algo::Ddpg(d) => d.export_policy(self.version),
            Algo::Ppo(p) => p.export_policy(self.version),
        }
    }

    pub fn policy(&self) -> Result<Policy, WeightsError> {
        Policy::from_bundle(&self.policy_bundle(), Some(&self.arch))
    }

    /// Everything needed to continue bit for bit, plus the service's `extra` state.
    pub fn checkpoint(&self, extra: &[(&str, String)]) -> Bundle {
        let mut ex: Vec<(&str, String)> = extra.to_vec();
        ex.push(("learner_rng", serde_json::to_string(&self.rng).expect("rng serialises")));
        ex.push(("learner_updates", self.updates.to_string()));
        match &self.algo {
            Algo::Ddpg(d) => d.export_checkpoint(self.version, &ex),
            Algo::Ppo(p) => p.export_checkpoint(self.version, &ex),
        }
    }

    pub fn restore(b: &Bundle, arch: &Arch) -> Result<LearnerCore, WeightsError> {
        let algo = if arch.variant.is_ppo() { Algo::Ppo(Box::new(Ppo::from_checkpoint(b, arch)?)) } else { Algo::Ddpg(Box::new(Ddpg::from_checkpoint(b, arch)?)) };
        let extra = |k: &str| b.meta.get(&format!("navrl.extra.{k}")).cloned();
        let rng = serde_json::from_str(&extra("learner_rng").ok_or(WeightsError::MissingMeta("navrl.extra.learner_rng"))?)
            .map_err(|e| WeightsError::Format(format!("learner rng: {e}")))?;
        let updates = extra("learner_updates").and_then(|v| v.parse().ok()).ok_or(WeightsError::MissingMeta("navrl.extra.learner_updates"))?;
        Ok(LearnerCore { arch: arch.clone(), algo, version: b.version(), rng, updates })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(arch: &Arch, n: usize, reward: f32) -> SampleBatch {
        let (z, a) = (arch.zdim(), arch.adim);
        let f = |k: usize| F32s((0..k).map(|i| ((i * 7) % 13) as f32 * 0.1).collect());
        SampleBatch { obs_dim: z as u32, act_dim: a as u32, obs: f(n * z), next_obs: f(n * z), action: f(n * a), prev_action: f(n * a), reward: F32s(vec![reward; n]), done: vec![0; n], truncated: vec![0; n], policy_version: vec![1; n], stream: vec![1; n], step: (0..n as u32).collect(), ..Default::default() }
    }

    #[test]
    fn a_diverged_update_rolls_back_to_the_last_good_state() {
        let arch = Arch { hidden: 16, latent: 8, ..Arch::default() };
        let mut c = LearnerCore::new(arch.clone(), DdpgConfig { batch: 8, ..Default::default() }, PpoConfig::default(), 1);
        assert!(c.train(batch(&arch, 8, 0.5)).finite());
        let good = c.good_state();
        let before = c.checkpoint(&[]);
        // A reward of 3e38 overflows the TD target: non-finite losses.
        let st = c.train(batch(&arch, 8, 3e38));
        assert!(!st.finite(), "{st:?}");
        c.roll_back(&good);
        assert_eq!(c.checkpoint(&[]).tensors, before.tensors, "every tensor as it was");
        assert_eq!(c.updates, 1);
        assert!(c.train(batch(&arch, 8, 0.5)).finite(), "and learning goes on");
    }

    #[test]
    fn importance_weights_favour_the_rarely_drawn_and_peak_at_one() {
        // A table of 4: shares 0.1, 0.2, 0.3, 0.4; beta 1 gives 1 / (4 p), over its max.
        let w = importance_weights(&[0.1, 0.2, 0.3, 0.4], 4, 1.0);
        let want = [1.0, 0.5, 1.0 / 3.0, 0.25];
        for (g, e) in w.iter().zip(want) {
            assert!((g - e).abs() < 1e-6, "{w:?}");
        }
        assert_eq!(importance_weights(&[0.25; 4], 4, 0.4), vec![1.0; 4], "uniform shares weigh 1");
        assert!(importance_weights(&[], 4, 0.4).is_empty());
        assert_eq!(importance_weights(&[0.5, 0.5], 2, 0.0), vec![1.0, 1.0], "beta 0: no correction");
    }

    #[test]
    fn actor_importance_weights_average_one_and_undo_the_priorities_at_beta_one() {
        let p = [0.1f32, 0.2, 0.3, 0.4];
        let w = actor_importance_weights(&p, 4, 1.0);
        let mean = w.iter().sum::<f32>() / 4.0;
        assert!((mean - 1.0).abs() < 1e-6, "mean {mean}");
        // At beta 1, w_i P(i) is one constant: the weighted expectation is the uniform one.
        let wp: Vec<f32> = w.iter().zip(&p).map(|(w, p)| w * p).collect();
        assert!(wp.iter().all(|x| (x - wp[0]).abs() < 1e-6), "{wp:?}");
        assert!(actor_importance_weights(&p, 4, 0.0).is_empty(), "beta 0: no weights at all");
        assert!(actor_importance_weights(&[], 4, 1.0).is_empty(), "a uniform table's batch: no weights");
    }

    #[test]
    fn incarnations_publish_newer_versions() {
        // A learner started a millisecond later publishes versions above 2^20 of the first's.
        assert!(version_floor(1_800_000_000_001) > version_floor(1_800_000_000_000) + (1 << 20) - 1);
        assert!(version_floor(4_102_444_800_000) < u64::MAX >> 1, "room until 2100");
    }
}
