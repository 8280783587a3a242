//! DDPG with the gated encoder (section 3.2): target networks, soft updates, the TD
//! target of eq. 6 with done masking, the critic loss of eq. 7, the actor gradient of
//! eq. 8 and the joint loss of eq. 13.
//!
//! - `config`: hyper-parameters (Table 4 defaults).
//! - `learner`: the networks and `update`, top to bottom.

pub mod config;
pub mod learner;

pub use config::{DdpgConfig, MAX_N_STEP};
pub use learner::{Ddpg, UpdateStats};
pub mod persist;
