//! Reward of section 3.2.2, with the constants in config.
//!
//! r_t = k_p (D_{t-1} - D_t)                       target approach
//!     + R_arrive [arrived]  +  R_collide [collided] arrival bonus, collision penalty
//!     - k_s ||a_t - a_{t-1}||^2                     smooth control
//!     - k_c max(0, (m - c_t) / m)                   clearance penalty (optional)
//!     - k_t                                         time cost (optional)
//!     - k_b [a_t refused]                           braking cost (navrl's; 0: the paper's)
//!
//! D_t is the distance to the target along the guide path (arc length left plus the
//! lateral offset), so that approaching through walls earns nothing; a_t is the
//! normalised action in [-1, 1]^2; c_t is the clearance of the robot's body (m).
//! a_t is refused when the safety shield (`crate::shield`, its default settings) would
//! replace it: braking from it would bring the body within 5 cm of a return of the scan
//! the action was chosen on, a margin that grows by `braking_unseen_speed` times the
//! time into the braking (0 by default: the returns are taken to stand still). Unlike
//! the clearance term it tells actions apart in one state, which is what the critic
//! needs to prefer the one that can still stop.

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// k_p: reward per metre of progress along the guide path.
    pub progress: f32,
    /// R_arrive: bonus on reaching the target.
    pub arrival: f32,
    /// R_collide: added on collision (negative).
    pub collision: f32,
    /// k_s: weight of the squared action change.
    pub smooth: f32,
    /// k_c: weight of the clearance penalty (0 disables it).
    pub clearance: f32,
    /// m: clearance margin (m) below which the penalty applies.
    pub clearance_margin: f32,
    /// k_t: cost per step (0 disables it).
    pub time: f32,
    /// k_b: cost of a step whose action the shield would refuse. 2 by default, a
    /// departure from the paper (0 disables it, the paper's reward); the rollout
    /// charges it only from `rollout.braking_after` on (docs/training.md).
    pub braking: f32,
    /// The braking check's `unseen_speed` (m/s): a return is taken to come closer at
    /// this speed while the robot brakes, as a unit may. 0 by default (the shield's).
    pub braking_unseen_speed: f32,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig { progress: 1.0, arrival: 10.0, collision: -20.0, smooth: 0.05, clearance: 0.3, clearance_margin: 0.4, time: 0.01, braking: 2.0, braking_unseen_speed: 0.0 }
    }
}

/// The parts of one step's reward, kept apart for logging.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RewardTerms {
    pub progress: f32,
    pub terminal: f32,
    pub smooth: f32,
    pub clearance: f32,
    pub time: f32,
    pub braking: f32,
}

impl RewardTerms {
    pub fn total(&self) -> f32 {
        self.progress + self.terminal - self.smooth - self.clearance - self.time - self.braking
    }
}

impl RewardConfig {
    pub fn terms(&self, progress_m: f32, arrived: bool, collided: bool, da: [f32; 2], clearance: f32, refused: bool) -> RewardTerms {
        let m = self.clearance_margin.max(1e-6);
        RewardTerms {
            progress: self.progress * progress_m,
            terminal: if arrived { self.arrival } else { 0.0 } + if collided { self.collision } else { 0.0 },
            smooth: self.smooth * (da[0] * da[0] + da[1] * da[1]),
            clearance: self.clearance * ((m - clearance) / m).clamp(0.0, 1.0),
            time: self.time,
            braking: if refused { self.braking } else { 0.0 },
        }
    }
}
