//! Weight initialisations.

use crate::real::Real;
use nalgebra::DMatrix;
use rand::{Rng, RngExt};

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    /// U(-1/sqrt(fan_in), 1/sqrt(fan_in)): PyTorch's default for `nn.Linear`.
    FanIn,
    /// Glorot/Xavier uniform: U(-sqrt(6 / (fan_in + fan_out)), +).
    Xavier,
    /// He/Kaiming uniform for ReLU: U(-sqrt(6 / fan_in), +).
    He,
    /// U(-a, a), as DDPG's last layers (a = 3e-3).
    Uniform(f64),
    Zeros,
}

impl Init {
    pub fn limit(self, fan_in: usize, fan_out: usize) -> f64 {
        match self {
            Init::FanIn => 1.0 / (fan_in as f64).sqrt(),
            Init::Xavier => (6.0 / (fan_in + fan_out) as f64).sqrt(),
            Init::He => (6.0 / fan_in as f64).sqrt(),
            Init::Uniform(a) => a,
            Init::Zeros => 0.0,
        }
    }

    pub fn matrix<T: Real, R: Rng + ?Sized>(self, rows: usize, cols: usize, fan_in: usize, rng: &mut R) -> DMatrix<T> {
        let a = self.limit(fan_in, rows);
        if a == 0.0 {
            return DMatrix::zeros(rows, cols);
        }
        DMatrix::from_fn(rows, cols, |_, _| T::f(rng.random_range(-a..a)))
    }
}
