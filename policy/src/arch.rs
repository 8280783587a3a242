//! The architecture a set of weights belongs to, and the variants of Table 6.
//!
//! Each ablation is a visible diff of the full method (`Design::of`):
//! - `full`: gated encoder, bounded correction (beta), smoothness loss (lambda2);
//! - `no-dr`: no encoder: z goes straight to actor and critic (the rest of `full`'s
//!   update stays: beta, lambda2, twin critics; the paper's DDPG baseline is the
//!   `ddpg` row of `navrl experiment`);
//! - `no-gate`: the gate fixed at g = 1;
//! - `no-smooth`: lambda2 = 0 and beta = 0 (the reward's action-change term is
//!   `env.reward.smooth`, set apart);
//! - `ppo`: the on-policy baseline (encoder optional).

use crate::obs::ObsConfig;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Variant {
    #[serde(rename = "full")]
    Full,
    #[serde(rename = "no-dr")]
    NoDr,
    #[serde(rename = "no-gate")]
    NoGate,
    #[serde(rename = "no-smooth")]
    NoSmooth,
    #[serde(rename = "ppo")]
    Ppo,
}

impl Variant {
    pub const ALL: [Variant; 5] = [Variant::Full, Variant::NoDr, Variant::NoGate, Variant::NoSmooth, Variant::Ppo];

    pub fn name(self) -> &'static str {
        match self {
            Variant::Full => "full",
            Variant::NoDr => "no-dr",
            Variant::NoGate => "no-gate",
            Variant::NoSmooth => "no-smooth",
            Variant::Ppo => "ppo",
        }
    }

    pub fn parse(s: &str) -> Option<Variant> {
        Variant::ALL.into_iter().find(|v| v.name() == s)
    }

    pub fn is_ppo(self) -> bool {
        self == Variant::Ppo
    }
}

/// Network sizes and constants; travels with the weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Arch {
    pub variant: Variant,
    pub obs: ObsConfig,
    pub adim: usize,
    /// Encoder output size (the reduced dimension).
    pub latent: usize,
    /// Width of the two hidden layers of actor and critic.
    pub hidden: usize,
    /// alpha of eq. 11 (residual weight).
    pub alpha: f64,
    /// beta of eq. 12 (bounded correction weight).
    pub beta: f64,
    /// PPO only: put the gated encoder in front of the policy and value networks.
    pub ppo_encoder: bool,
}

impl Arch {
    /// Sizes a consumer accepts from a file or the wire, and finite mixing weights; a
    /// config is held to the same, so a run never trains weights its consumers refuse.
    /// Errors name the config's key.
    pub fn check_bounds(&self) -> Result<(), String> {
        if self.adim != 2 {
            return Err(format!("`arch.adim` must be 2 (navrl acts in dv and domega), got {}", self.adim));
        }
        if self.latent == 0 || self.latent > 4096 || self.hidden == 0 || self.hidden > 16384 || self.obs.sectors > 4096 {
            return Err(format!("`arch.latent` {}, `arch.hidden` {} and `arch.obs.sectors` {} must be in 1..=4096, 1..=16384 and 0..=4096", self.latent, self.hidden, self.obs.sectors));
        }
        if !crate::obs::features::FRAMES.contains(&self.obs.frames) {
            return Err(format!("`arch.obs.frames` must be in {:?}, got {}", crate::obs::features::FRAMES, self.obs.frames));
        }
        if !crate::obs::features::CARROT_MARGINS.contains(&self.obs.carrot_margin) {
            return Err(format!("`arch.obs.carrot_margin` must be in {:?} m, got {}", crate::obs::features::CARROT_MARGINS, self.obs.carrot_margin));
        }
        if !(self.alpha.is_finite() && self.beta.is_finite() && self.beta >= 0.0) {
            return Err(format!("`arch.alpha` {} and `arch.beta` {} must be finite, beta >= 0", self.alpha, self.beta));
        }
        Ok(())
    }
}

impl Default for Arch {
    fn default() -> Self {
        Arch { variant: Variant::Full, obs: ObsConfig::default(), adim: 2, latent: 32, hidden: 128, alpha: 0.5, beta: 0.1, ppo_encoder: false }
    }
}

impl Arch {
    /// Size of the stacked state z.
    pub fn zdim(&self) -> usize {
        self.obs.stacked_dim()
    }
}

/// What a variant switches on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Design {
    pub encoder: bool,
    pub gated: bool,
    pub beta: f64,
    /// Multiplies lambda2 (the smoothness loss).
    pub smooth: bool,
}

impl Design {
    pub fn of(a: &Arch) -> Design {
        let full = Design { encoder: true, gated: true, beta: a.beta, smooth: true };
        match a.variant {
            Variant::Full => full,
            Variant::NoDr => Design { encoder: false, ..full },
            Variant::NoGate => Design { gated: false, ..full },
            Variant::NoSmooth => Design { beta: 0.0, smooth: false, ..full },
            Variant::Ppo => Design { encoder: a.ppo_encoder, beta: 0.0, smooth: false, ..full },
        }
    }

    /// Size of what actor and critic read: the latent, or z itself without the encoder.
    pub fn feature_dim(&self, a: &Arch) -> usize {
        if self.encoder { a.latent } else { a.zdim() }
    }
}
