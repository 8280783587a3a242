//! PPO hyper-parameters (common MuJoCo-style defaults).

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    pub lr: f64,
    pub gamma: f64,
    /// GAE lambda.
    pub lambda: f64,
    /// Surrogate clip range epsilon.
    pub clip: f64,
    pub epochs: usize,
    pub minibatches: usize,
    pub value_coef: f64,
    pub entropy_coef: f64,
    pub grad_clip: Option<f64>,
    /// Transitions per update (the FIFO queue hands each out once).
    pub rollout: usize,
    pub init_log_std: f64,
    pub normalize_advantages: bool,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            lr: 3e-4,
            gamma: 0.99,
            lambda: 0.95,
            clip: 0.2,
            epochs: 4,
            minibatches: 4,
            value_coef: 0.5,
            entropy_coef: 0.0,
            grad_clip: Some(0.5),
            rollout: 4096,
            init_log_std: -0.5,
            normalize_advantages: true,
        }
    }
}
