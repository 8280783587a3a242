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
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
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

/// SplitMix64's finaliser: a well-mixed 64-bit hash of `x`.
pub fn splitmix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// A standard normal draw that is a pure function of `key` (Box-Muller on two hashed
/// uniforms): noise that needs no RNG state to be reproduced.
pub fn hashed_normal(key: u64) -> f64 {
    let h1 = splitmix(key);
    let h2 = splitmix(h1);
    let u1 = 1.0 - (h1 >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
    let u2 = (h2 >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn hashed_normal_is_standard() {
        let xs: Vec<f64> = (0..200_000u64).map(hashed_normal).collect();
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        assert!(mean.abs() < 0.01 && (var - 1.0).abs() < 0.02, "mean {mean} var {var}");
        assert!(xs.iter().all(|x| x.is_finite()));
        assert_eq!(hashed_normal(42), hashed_normal(42));
    }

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
