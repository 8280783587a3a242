//! The learning state of a learner, free of any networking: the algorithm (DDPG
//! variants or PPO), the weights version, the RNG that seeds sample requests, and
//! conversions between wire messages and the policy crate.

use navrl_policy::{Arch, Batch, Bundle, Ddpg, DdpgConfig, Policy, Ppo, PpoConfig, WeightsError};
use navrl_proto::{NamedTensor, SampleBatch, Weights, F32s};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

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

pub struct LearnerCore {
    pub arch: Arch,
    pub algo: Algo,
    /// Version of the last weights produced; strictly increasing.
    pub version: u64,
    /// Seeds sample requests (so that lockstep runs are reproducible).
    pub rng: Pcg64Mcg,
    pub updates: u64,
}

/// A sample batch as the policy crate's batch (moves the arrays, no copy).
pub fn to_batch(s: SampleBatch) -> Batch {
    Batch {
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
        let b = to_batch(s);
        self.updates += 1;
        match &mut self.algo {
            Algo::Ddpg(d) => {
                let st = d.update(&b);
                TrainStats { critic_loss: st.critic_loss, actor_loss: st.actor_loss, q_mean: st.q_mean }
            }
            Algo::Ppo(p) => {
                let st = p.update(&b);
                TrainStats { critic_loss: st.value_loss, actor_loss: st.policy_loss, q_mean: st.entropy }
            }
        }
    }

    /// The acting policy at the current state, stamped with a new version.
    pub fn publish(&mut self) -> Bundle {
        self.version += 1;
        self.policy_bundle()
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
