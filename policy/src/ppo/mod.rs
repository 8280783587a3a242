//! PPO, the on-policy baseline (Schulman et al., 2017): Gaussian policy with a learned
//! log-std, GAE, the clipped surrogate, a value loss, an entropy bonus, epochs x
//! minibatches, advantage normalisation; the gated encoder optional.
//!
//! - `config`: hyper-parameters.
//! - `gaussian`: the policy head and its log-density.
//! - `gae`: trajectories from keyed transitions, advantages and returns.
//! - `learner`: the networks and `update`.

pub mod config;
pub mod gae;
pub mod gaussian;
pub mod learner;
pub mod persist;

pub use config::PpoConfig;
pub use gaussian::GaussianPolicy;
pub use learner::{Ppo, PpoStats};
