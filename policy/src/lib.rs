//! navrl's policy crate: the paper's method itself (section 3.2), the baselines,
//! and everything the learner, the rollout workers and the robot share.
//!
//! # Layout
//! - [`real`], [`linalg`], [`kernels`]: the scalar trait, matrix products (gemm behind
//!   nalgebra), runtime-dispatched elementwise loops, the matrix-vector and narrow
//!   products of the decision and the output layers.
//! - [`nn`]: layers with hand-written backward passes; [`gradcheck`] verifies them.
//! - [`optim`]: Adam.
//! - [`obs`]: raw state (eq. 1), normalisation (eq. 2), stacking (eq. 3).
//! - [`encoder`], [`actor`], [`critic`]: eq. 9-11, eq. 12, Q(z^, a).
//! - [`arch`]: architecture and the variants of Table 6 as visible diffs.
//! - [`ddpg`]: the learner of eq. 4-8 and 13.
//! - [`ppo`]: the on-policy baseline.
//! - [`noise`]: exploration of eq. 5.
//! - [`batch`]: what the learner consumes.
//! - [`weights`]: safetensors bundles with metadata and checksums.
//! - [`policy`]: the acting policy, batch-1 without allocation; [`decision`]: its
//!   batch-1 forward pass, laid out once per policy.

pub mod actor;
pub mod arch;
pub mod batch;
pub mod critic;
pub mod decision;
pub mod ddpg;
pub mod encoder;
pub mod gradcheck;
pub mod kernels;
pub mod linalg;
pub mod nn;
pub mod noise;
pub mod obs;
pub mod optim;
pub mod policy;
pub mod ppo;
pub mod real;
pub mod weights;

pub use arch::{Arch, Variant};
pub use batch::Batch;
pub use ddpg::{Ddpg, DdpgConfig};
pub use policy::Policy;
pub use ppo::{Ppo, PpoConfig};
pub use weights::{Bundle, WeightsError};
