//! The actor of eq. 12: a = mu_theta(z^) + beta tanh(W_a z^), mapped into the action
//! bounds by dividing by (1 + beta), so that every output lies in [-1, 1].
//! `beta = 0` drops the correction term (the `no-smooth` ablation).

use crate::linalg::ensure;
use crate::nn::{Act, Init, Linear, Mlp, Param, Params};
use crate::real::Real;
use nalgebra::DMatrix;
use rand::Rng;

#[derive(Clone, Debug, PartialEq)]
pub struct Actor<T: Real> {
    /// mu_theta: latent -> hidden -> hidden -> adim, tanh output.
    pub body: Mlp<T>,
    /// W_a of the bounded correction; absent when beta = 0.
    pub corr: Option<Linear<T>>,
    pub beta: T,
    t: DMatrix<T>,
    out: DMatrix<T>,
    dmu: DMatrix<T>,
    dc: DMatrix<T>,
    input: DMatrix<T>,
}

impl<T: Real> Actor<T> {
    pub fn new<R: Rng + ?Sized>(latent: usize, hidden: usize, adim: usize, beta: f64, rng: &mut R) -> Self {
        let body = Mlp::new("actor.mu", &[latent, hidden, hidden, adim], Act::Tanh, Init::FanIn, Init::Uniform(3e-3), rng);
        let corr = (beta > 0.0).then(|| Linear::new("actor.corr", latent, adim, false, Init::FanIn, rng));
        let e = || DMatrix::zeros(0, 0);
        Actor { body, corr, beta: T::f(beta), t: e(), out: e(), dmu: e(), dc: e(), input: e() }
    }

    pub fn forward(&mut self, z: &DMatrix<T>) -> &DMatrix<T> {
        let scale = T::one() / (T::one() + self.beta);
        let mu = self.body.forward(z);
        ensure(&mut self.out, mu.nrows(), mu.ncols());
        self.out.copy_from(mu);
        if let Some(c) = &self.corr {
            ensure(&mut self.input, z.nrows(), z.ncols());
            self.input.copy_from(z);
            c.forward(z, &mut self.t);
            Act::Tanh.forward_inplace(&mut self.t);
            for (o, t) in self.out.as_mut_slice().iter_mut().zip(self.t.as_slice().iter()) {
                *o += self.beta * *t;
            }
        }
        self.out.as_mut_slice().iter_mut().for_each(|o| *o *= scale);
        &self.out
    }

    pub fn output(&self) -> &DMatrix<T> {
        &self.out
    }

    /// Writes parameter gradients from dL/da (z^ is detached: no input gradient).
    pub fn backward(&mut self, da: &DMatrix<T>) {
        let scale = T::one() / (T::one() + self.beta);
        ensure(&mut self.dmu, da.nrows(), da.ncols());
        for (d, g) in self.dmu.as_mut_slice().iter_mut().zip(da.as_slice().iter()) {
            *d = *g * scale;
        }
        self.body.backward_with(&self.dmu, true, false);
        if let Some(c) = &mut self.corr {
            ensure(&mut self.dc, da.nrows(), da.ncols());
            for ((d, g), t) in self.dc.as_mut_slice().iter_mut().zip(da.as_slice().iter()).zip(self.t.as_slice().iter()) {
                *d = *g * scale * self.beta * (T::one() - *t * *t);
            }
            c.backward(&self.input, &self.dc, None, true);
        }
    }
}

impl<T: Real> Actor<T> {
    /// dL/dz^ (latent x B) from dL/da, after `forward` on that z^; no weight gradients.
    /// Allocates: only the joint-loss option (`ddpg.actor_trains_encoder`) needs it.
    pub fn input_grad(&mut self, da: &DMatrix<T>) -> DMatrix<T> {
        let scale = T::one() / (T::one() + self.beta);
        ensure(&mut self.dmu, da.nrows(), da.ncols());
        for (d, g) in self.dmu.as_mut_slice().iter_mut().zip(da.as_slice().iter()) {
            *d = *g * scale;
        }
        let mut dz = self.body.backward_with(&self.dmu, false, true).clone();
        if let Some(c) = &mut self.corr {
            ensure(&mut self.dc, da.nrows(), da.ncols());
            for ((d, g), t) in self.dc.as_mut_slice().iter_mut().zip(da.as_slice().iter()).zip(self.t.as_slice().iter()) {
                *d = *g * scale * self.beta * (T::one() - *t * *t);
            }
            let mut dx = DMatrix::zeros(0, 0);
            c.backward(&self.input, &self.dc, Some(&mut dx), false);
            dz += dx;
        }
        dz
    }
}

impl<T: Real> Params<T> for Actor<T> {
    fn params(&self) -> Vec<&Param<T>> {
        let mut v = self.body.params();
        if let Some(c) = &self.corr {
            v.extend(c.params());
        }
        v
    }
    fn params_mut(&mut self) -> Vec<&mut Param<T>> {
        let mut v = self.body.params_mut();
        if let Some(c) = &mut self.corr {
            v.extend(c.params_mut());
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::check_params;
    use rand::{RngExt, SeedableRng};

    #[test]
    fn actor_gradients_and_bounds() {
        for beta in [0.1, 0.0] {
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(5);
            let mut actor = Actor::<f64>::new(4, 8, 2, beta, &mut rng);
            // Larger last layer so that tanh is not linear around 0.
            for v in actor.body.layers[2].w.value.iter_mut() {
                *v *= 300.0;
            }
            let z = DMatrix::from_fn(4, 6, |_, _| rng.random_range(-2.0..2.0));
            let w = DMatrix::from_fn(2, 6, |_, _| rng.random_range(-1.0..1.0));
            let (err, at) = check_params(&actor, 1e-6, |m| m.forward(&z).component_mul(&w).sum(), |m| {
                m.forward(&z);
                m.backward(&w);
            });
            assert!(err < 1e-5, "beta {beta}: {err} at {at}");
            let big = DMatrix::from_element(4, 1, 1e3);
            assert!(actor.forward(&big).iter().all(|a| a.abs() <= 1.0));
        }
    }
}
