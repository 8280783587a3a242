//! Exploration noise xi_t of eq. 5: Gaussian with a linearly decaying scale, or
//! Ornstein-Uhlenbeck (temporally correlated, as in the original DDPG) as an option.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseKind {
    Gaussian,
    OrnsteinUhlenbeck,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    pub kind: NoiseKind,
    /// Scale at the first step.
    pub sigma_start: f32,
    /// Scale after `decay_steps` environment steps (and from then on).
    pub sigma_end: f32,
    pub decay_steps: u64,
    /// OU mean-reversion rate per step.
    pub ou_theta: f32,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig { kind: NoiseKind::Gaussian, sigma_start: 0.3, sigma_end: 0.3, decay_steps: 1_000_000, ou_theta: 0.15 }
    }
}

impl NoiseConfig {
    /// sigma(t) = sigma_start + (sigma_end - sigma_start) min(1, t / decay_steps).
    pub fn sigma(&self, steps: u64) -> f32 {
        let f = if self.decay_steps == 0 { 1.0 } else { (steps as f64 / self.decay_steps as f64).min(1.0) as f32 };
        self.sigma_start + (self.sigma_end - self.sigma_start) * f
    }
}

/// Noise state of one environment.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NoiseState {
    ou: [f32; 2],
}

impl NoiseState {
    pub fn reset(&mut self) {
        self.ou = [0.0; 2];
    }

    pub fn sample<R: Rng + ?Sized>(&mut self, cfg: &NoiseConfig, steps: u64, rng: &mut R) -> [f32; 2] {
        let s = cfg.sigma(steps);
        let mut e = [0.0f32; 2];
        for (i, v) in e.iter_mut().enumerate() {
            let n: f32 = StandardNormal.sample(rng);
            *v = match cfg.kind {
                NoiseKind::Gaussian => s * n,
                NoiseKind::OrnsteinUhlenbeck => {
                    self.ou[i] += -cfg.ou_theta * self.ou[i] + s * n;
                    self.ou[i]
                }
            };
        }
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn schedule_and_ou_correlation() {
        let cfg = NoiseConfig { sigma_start: 0.4, sigma_end: 0.1, decay_steps: 1_000_000, ..NoiseConfig::default() };
        assert_eq!(cfg.sigma(0), 0.4);
        assert!((cfg.sigma(500_000) - 0.25).abs() < 1e-6);
        assert!((cfg.sigma(5_000_000) - 0.1).abs() < 1e-6);
        let ou = NoiseConfig { kind: NoiseKind::OrnsteinUhlenbeck, ..cfg };
        let mut st = NoiseState::default();
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0);
        let xs: Vec<f32> = (0..5000).map(|_| st.sample(&ou, 0, &mut rng)[0]).collect();
        let lag1 = xs.windows(2).map(|w| w[0] * w[1]).sum::<f32>() / xs.iter().map(|x| x * x).sum::<f32>();
        assert!((lag1 - 0.85).abs() < 0.05, "OU lag-1 autocorrelation {lag1}");
    }
}
