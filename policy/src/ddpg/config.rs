//! DDPG hyper-parameters; defaults from Table 4 where the paper gives them.

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DdpgConfig {
    /// Table 4: 0.0001.
    pub actor_lr: f64,
    /// Table 4: 0.001 (the encoder trains with the critic and uses this rate too).
    pub critic_lr: f64,
    /// Table 4: 0.99.
    pub gamma: f64,
    /// Table 4: 0.005.
    pub tau: f64,
    /// Table 4: 256.
    pub batch: usize,
    /// lambda1 of eq. 13: L1 sparsity of z^.
    pub lambda1: f64,
    /// lambda2 of eq. 13: squared change between consecutive actions.
    pub lambda2: f64,
    /// Global gradient-norm clip per optimiser (none when absent).
    pub grad_clip: Option<f64>,
    /// Act, evaluate and deploy with the target encoder and actor: the Polyak average
    /// (tau) of the online ones. DDPG's online actor swings from update to update; its
    /// average is the same policy with the swings smoothed out.
    pub deploy_target: bool,
    /// With `deploy_target`: when above 0, the deployed encoder and actor are a third,
    /// slower Polyak average of the online ones at this rate, instead of the target
    /// networks themselves. tau = 0.005 averages over about 200 updates, while DDPG's
    /// success rate swings over thousands; 2e-4 averages over about 5,000.
    pub deploy_tau: f64,
    /// Clipped double-Q (Fujimoto et al., 2018): a second critic trained on the same
    /// target, and the TD target of eq. 6 takes the smaller of the two target critics.
    /// A single critic's overestimation is what the actor climbs; on the navigation
    /// task it made the policy freeze (success to 0 %) every few million steps.
    /// `false` is eq. 6 exactly.
    pub twin_critic: bool,
    /// Target policy smoothing: clipped Gaussian noise (this scale, in normalised
    /// action units) on the target action of eq. 6, so that the critic cannot keep a
    /// narrow peak for the actor to exploit. 0 is eq. 6 exactly.
    pub target_noise: f64,
    /// The clip of that noise.
    pub target_noise_clip: f64,
    /// The whole of eq. 13 trains the encoder: the actor's part (-Q + lambda2
    /// smoothness) reaches it through the actor and through the critic's z^ input,
    /// summed with the TD loss and the L1 term in the critic optimiser's step.
    /// `false` (the default): the actor's part trains the actor alone, on a detached
    /// z^ (`ddpg::learner` says why).
    pub actor_trains_encoder: bool,
    /// TD3's delayed policy updates (Fujimoto et al., 2018): the actor and every
    /// Polyak average (targets and the deployed one) step on one update in this many;
    /// the critics (and encoder) on every update. 1 is the paper's DDPG.
    pub policy_delay: u32,
    /// Environment steps per transition: the workers sum this many discounted rewards
    /// and the TD target bootstraps gamma^n ahead (n-step returns; 1: eq. 6, the
    /// paper's; 3 by default, docs/training.md).
    pub n_step: u8,
    /// A LayerNorm before each hidden ReLU of the critics (and their targets): the
    /// last hidden layer's output is then bounded whatever the input, and so is Q,
    /// however far from the data the actor asks (Ball et al., 2023, RLPD).
    /// `false` is the paper's critic.
    pub critic_norm: bool,
    /// beta of the importance weights (N P(i))^-beta / max_j, with which a
    /// prioritised table's samples weigh the critic's loss (`replay.table =
    /// "prioritized"`; 0.2, Acme's DQN). Batches without probabilities weigh 1 each.
    pub importance_exponent: f64,
    /// beta of the importance weights of the actor's loss on a prioritised table's
    /// samples, self-normalised to a mean of 1 so that the actor's step size stays
    /// the uniform one. 0 (the default): the actor weighs every sample alike, so it
    /// trains mostly on the transitions of large TD error; 1: in expectation it
    /// trains on the uniform distribution, as Saglam et al. (2022, LA3P) argue an
    /// actor should, from the same batch.
    pub actor_importance_exponent: f64,
}

impl Default for DdpgConfig {
    fn default() -> Self {
        DdpgConfig { actor_lr: 1e-4, critic_lr: 1e-3, gamma: 0.99, tau: 0.005, batch: 256, lambda1: 1e-4, lambda2: 0.05, grad_clip: Some(10.0), deploy_target: true, deploy_tau: 2e-4, twin_critic: true, target_noise: 0.2, target_noise_clip: 0.5, actor_trains_encoder: false, policy_delay: 1, n_step: 3, critic_norm: false, importance_exponent: 0.2, actor_importance_exponent: 0.0 }
    }
}

/// Longest n-step return: the wire's `MAX_HORIZON` (the worker's tests hold them equal).
pub const MAX_N_STEP: u8 = 16;

impl DdpgConfig {
    /// Every value the update relies on, checked once where a config enters (a config
    /// file, a checkpoint): the error names the key as `ddpg.<field>`. A negative noise
    /// clip, say, would otherwise panic inside `clamp` at the first update.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |k: &str, v: f64| if v.is_finite() && v > 0.0 { Ok(()) } else { Err(format!("`ddpg.{k}` must be positive, got {v}")) };
        let nonneg = |k: &str, v: f64| if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(format!("`ddpg.{k}` must be >= 0, got {v}")) };
        pos("actor_lr", self.actor_lr)?;
        pos("critic_lr", self.critic_lr)?;
        pos("tau", self.tau)?;
        if !(0.0..=1.0).contains(&self.deploy_tau) {
            return Err(format!("`ddpg.deploy_tau` must be in [0, 1], got {}", self.deploy_tau));
        }
        if !(0.0..1.0).contains(&self.gamma) {
            return Err(format!("`ddpg.gamma` must be in [0, 1), got {}", self.gamma));
        }
        if self.batch == 0 || self.batch > 65_536 {
            return Err(format!("`ddpg.batch` must be in 1..=65536, got {}", self.batch));
        }
        nonneg("lambda1", self.lambda1)?;
        nonneg("lambda2", self.lambda2)?;
        if let Some(c) = self.grad_clip {
            pos("grad_clip", c)?;
        }
        nonneg("target_noise", self.target_noise)?;
        nonneg("target_noise_clip", self.target_noise_clip)?;
        if !(1..=1000).contains(&self.policy_delay) {
            return Err(format!("`ddpg.policy_delay` must be in 1..=1000, got {}", self.policy_delay));
        }
        if !(1..=MAX_N_STEP).contains(&self.n_step) {
            return Err(format!("`ddpg.n_step` must be in 1..={MAX_N_STEP}, got {}", self.n_step));
        }
        if !(0.0..=1.0).contains(&self.importance_exponent) {
            return Err(format!("`ddpg.importance_exponent` must be in [0, 1], got {}", self.importance_exponent));
        }
        if !(0.0..=1.0).contains(&self.actor_importance_exponent) {
            return Err(format!("`ddpg.actor_importance_exponent` must be in [0, 1], got {}", self.actor_importance_exponent));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validate_names_the_bad_key() {
        assert_eq!(DdpgConfig::default().validate(), Ok(()));
        let bad = [
            (DdpgConfig { target_noise_clip: -0.5, ..Default::default() }, "ddpg.target_noise_clip"),
            (DdpgConfig { target_noise: f64::NAN, ..Default::default() }, "ddpg.target_noise"),
            (DdpgConfig { deploy_tau: 2.0, ..Default::default() }, "ddpg.deploy_tau"),
            (DdpgConfig { grad_clip: Some(0.0), ..Default::default() }, "ddpg.grad_clip"),
            (DdpgConfig { batch: 0, ..Default::default() }, "ddpg.batch"),
            (DdpgConfig { policy_delay: 0, ..Default::default() }, "ddpg.policy_delay"),
            (DdpgConfig { n_step: 0, ..Default::default() }, "ddpg.n_step"),
            (DdpgConfig { importance_exponent: f64::NAN, ..Default::default() }, "ddpg.importance_exponent"),
            (DdpgConfig { actor_importance_exponent: 1.5, ..Default::default() }, "ddpg.actor_importance_exponent"),
            (DdpgConfig { n_step: MAX_N_STEP + 1, ..Default::default() }, "ddpg.n_step"),
        ];
        for (c, key) in bad {
            let e = c.validate().unwrap_err();
            assert!(e.contains(key), "{key}: {e}");
        }
    }
}
