//! Layers with hand-written backward passes.
//!
//! Why by hand: the networks are small (two hidden layers, batch 256), the update runs
//! tens of thousands of times, and a tape-based autodiff would spend more time in
//! bookkeeping than in the products. Every layer and every loss is checked against
//! central finite differences in f64 (`gradcheck` and the tests at the bottom of each file).
//!
//! - `param`: a tensor with its gradient.
//! - `linear`: y = W x + b.
//! - `act`: ReLU, sigmoid, tanh.
//! - `layernorm`: per-sample normalisation with gain and bias.
//! - `mlp`: Linear-ReLU stacks with an optional tanh output.
//! - `init`: initialisations.

pub mod act;
pub mod init;
pub mod layernorm;
pub mod linear;
pub mod mlp;
pub mod param;

pub use act::Act;
pub use init::Init;
pub use layernorm::LayerNorm;
pub use linear::Linear;
pub use mlp::Mlp;
pub use param::{Param, Params};
