//! The observation pipeline the simulator and the robot share:
//! sensors -> raw state s_t (eq. 1, Table 2) -> stacked raw [s_t, s_{t-1}] (eq. 3; `frames`
//! deepens it)
//! -> normalised z_t (eq. 2, with the model's statistics).
//!
//! - `features`: the raw state and its exact feature definitions.
//! - `stack`: stacking (two steps, or `frames`) and what happens at the first step.
//! - `normalizer`: running mean and variance, frozen at evaluation.

pub mod features;
pub mod normalizer;
pub mod stack;

pub use features::{raw_state, GoalInput, ObsConfig, ObsInput, ScanView, BASE_FEATURES};
pub use normalizer::Normalizer;
pub use stack::FrameStack;
