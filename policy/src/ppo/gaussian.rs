//! Diagonal Gaussian policy: mean = tanh MLP(features), state-independent log-std.
//!
//! log pi(a) = sum_i [ -(a_i - mu_i)^2 / (2 sigma_i^2) - log sigma_i - log(2 pi) / 2 ]
//! entropy   = sum_i [ log sigma_i + (1 + log(2 pi)) / 2 ]

use crate::nn::{Act, Init, Mlp, Param, Params};
use crate::real::Real;
use nalgebra::DMatrix;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

pub const HALF_LOG_2PI: f64 = 0.918_938_533_204_672_8;

#[derive(Clone, Debug, PartialEq)]
pub struct GaussianPolicy<T: Real> {
    pub mean: Mlp<T>,
    pub log_std: Param<T>,
}

impl<T: Real> GaussianPolicy<T> {
    pub fn new<R: Rng + ?Sized>(features: usize, hidden: usize, adim: usize, init_log_std: f64, rng: &mut R) -> Self {
        GaussianPolicy {
            mean: Mlp::new("ppo.mean", &[features, hidden, hidden, adim], Act::Tanh, Init::FanIn, Init::Uniform(1e-2), rng),
            log_std: Param::new("ppo.log_std", DMatrix::from_element(adim, 1, T::f(init_log_std))),
        }
    }

    /// log pi(a | mean) for one sample (column slices).
    pub fn log_prob(&self, a: &[T], mean: &[T]) -> T {
        let mut lp = T::zero();
        for i in 0..a.len() {
            let ls = self.log_std.value[i];
            let z = (a[i] - mean[i]) / ls.exp();
            lp += -T::f(0.5) * z * z - ls - T::f(HALF_LOG_2PI);
        }
        lp
    }

    pub fn entropy(&self) -> T {
        self.log_std.value.iter().map(|ls| *ls + T::f(0.5 + HALF_LOG_2PI)).sum()
    }

    /// Draws a ~ N(mean, sigma^2); returns the log-probability.
    pub fn sample<R: Rng + ?Sized>(&self, mean: &[T], out: &mut [T], rng: &mut R) -> T {
        for i in 0..mean.len() {
            let n: f64 = StandardNormal.sample(rng);
            out[i] = mean[i] + self.log_std.value[i].exp() * T::f(n);
        }
        self.log_prob(out, mean)
    }
}

impl<T: Real> Params<T> for GaussianPolicy<T> {
    fn params(&self) -> Vec<&Param<T>> {
        let mut v = self.mean.params();
        v.push(&self.log_std);
        v
    }
    fn params_mut(&mut self) -> Vec<&mut Param<T>> {
        let mut v = self.mean.params_mut();
        v.push(&mut self.log_std);
        v
    }
}
