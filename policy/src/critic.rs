//! The critic Q_phi(z^, a): [z^; a] -> hidden -> hidden -> 1, optionally with a
//! LayerNorm before each hidden ReLU (`ddpg.critic_norm`).

use crate::nn::{Act, Init, Mlp, Param, Params};
use crate::real::Real;
use nalgebra::DMatrix;
use rand::Rng;

#[derive(Clone, Debug, PartialEq)]
pub struct Critic<T: Real> {
    pub body: Mlp<T>,
    pub latent: usize,
    pub adim: usize,
}

impl<T: Real> Critic<T> {
    /// A critic whose parameters are named `<name>.*` (the twin is `critic2`); `norm`
    /// adds the LayerNorms, which draw no random numbers.
    pub fn named<R: Rng + ?Sized>(name: &str, latent: usize, adim: usize, hidden: usize, norm: bool, rng: &mut R) -> Self {
        let body = Mlp::new(name, &[latent + adim, hidden, hidden, 1], Act::Identity, Init::FanIn, Init::Uniform(3e-3), rng);
        let body = if norm { body.with_norm(name) } else { body };
        Critic { body, latent, adim }
    }

    /// Q for each column of (z, a).
    pub fn forward(&mut self, z: &DMatrix<T>, a: &DMatrix<T>) -> &DMatrix<T> {
        let b = z.ncols();
        let inp = self.body.input_mut(b);
        inp.view_mut((0, 0), (self.latent, b)).copy_from(z);
        inp.view_mut((self.latent, 0), (self.adim, b)).copy_from(a);
        self.body.forward_cached()
    }

    /// dL/d[z; a] from dL/dQ; weight gradients only when asked (the actor's step
    /// differentiates through the critic without training it).
    pub fn backward(&mut self, dq: &DMatrix<T>, weight_grads: bool) -> &DMatrix<T> {
        self.body.backward(dq, weight_grads)
    }

    /// dL/da alone (adim x B), no weight gradients: the actor's step.
    pub fn action_grad(&mut self, dq: &DMatrix<T>) -> &DMatrix<T> {
        self.body.backward_rows(dq, false, self.latent, self.adim)
    }

    /// dL/d[z^; a] ((latent + adim) x B), no weight gradients: the joint loss's path
    /// from Q into the encoder.
    pub fn input_grads(&mut self, dq: &DMatrix<T>) -> &DMatrix<T> {
        self.body.backward_rows(dq, false, 0, self.latent + self.adim)
    }

    /// Weight gradients, and dL/dz^ (latent x B) when `latent_grad`: the critic's step
    /// (without an encoder z is data, and needs none).
    pub fn backward_latent(&mut self, dq: &DMatrix<T>, latent_grad: bool) -> &DMatrix<T> {
        let rows = if latent_grad { self.latent } else { 0 };
        self.body.backward_rows(dq, true, 0, rows)
    }
}

impl<T: Real> Params<T> for Critic<T> {
    fn params(&self) -> Vec<&Param<T>> {
        self.body.params()
    }
    fn params_mut(&mut self) -> Vec<&mut Param<T>> {
        self.body.params_mut()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::{check_params, max_rel_err, numeric};
    use rand::{RngExt, SeedableRng};

    #[test]
    fn critic_parameter_and_input_gradients() {
        check_critic(false);
    }

    #[test]
    fn layer_normed_critic_parameter_and_input_gradients() {
        check_critic(true);
    }

    #[test]
    fn a_layer_normed_critic_normalises_each_hidden_layer_and_keeps_the_plain_ones_weights() {
        let plain = Critic::<f64>::named("critic", 3, 2, 7, false, &mut rand_pcg::Pcg64Mcg::seed_from_u64(4));
        let mut normed = Critic::<f64>::named("critic", 3, 2, 7, true, &mut rand_pcg::Pcg64Mcg::seed_from_u64(4));
        assert_eq!(plain.body.layers, normed.body.layers);
        let names: Vec<_> = normed.params().iter().skip(plain.params().len()).map(|p| p.name.clone()).collect();
        assert_eq!(names, ["critic.n0.gamma", "critic.n0.beta", "critic.n1.gamma", "critic.n1.beta"]);
        // With unit gain and zero bias, each hidden Linear's output is centred and
        // scaled to unit variance before the ReLU: its output's rows then sum to the
        // positive half of a zero-mean vector.
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(5);
        let z = DMatrix::from_fn(3, 4, |_, _| rng.random_range(-50.0..50.0));
        let a = DMatrix::from_fn(2, 4, |_, _| rng.random_range(-1.0..1.0));
        normed.forward(&z, &a);
        let h = &normed.body.norms[0];
        let pre = {
            let l = &normed.body.layers[0];
            &l.w.value * normed.body.input() + l.b.as_ref().unwrap().value.column(0) * nalgebra::RowDVector::from_element(4, 1.0)
        };
        for (j, col) in pre.column_iter().enumerate() {
            let m = col.mean();
            let sd = (col.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / 7.0 + h.eps).sqrt();
            let want: Vec<f64> = col.iter().map(|v| ((v - m) / sd).max(0.0)).collect();
            let got = normed.body.hidden_output(0).column(j);
            for (w, g) in want.iter().zip(got.iter()) {
                assert!((w - g).abs() < 1e-12, "column {j}: {w} against {g}");
            }
        }
    }

    fn check_critic(norm: bool) {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(9);
        let mut c = Critic::<f64>::named("critic", 3, 2, 7, norm, &mut rng);
        for v in c.body.layers[2].w.value.iter_mut() {
            *v *= 100.0;
        }
        for n in c.body.norms.iter_mut() {
            n.gamma.value.iter_mut().for_each(|g| *g = rng.random_range(0.5..1.5));
            n.beta.value.iter_mut().for_each(|b| *b = rng.random_range(-0.2..0.2));
        }
        let z = DMatrix::from_fn(3, 5, |_, _| rng.random_range(-1.0..1.0));
        let a = DMatrix::from_fn(2, 5, |_, _| rng.random_range(-1.0..1.0));
        let w = DMatrix::from_fn(1, 5, |_, _| rng.random_range(-1.0..1.0));
        let (err, at) = check_params(&c, 1e-6, |m| m.forward(&z, &a).component_mul(&w).sum(), |m| {
            m.forward(&z, &a);
            m.backward(&w, true);
        });
        assert!(err < 1e-5, "{err} at {at}");
        c.forward(&z, &a);
        let dx = c.backward(&w, false).clone();
        let mut cc = c.clone();
        let num_a = numeric(&a, 1e-6, |aa| cc.forward(&z, aa).component_mul(&w).sum());
        assert!(max_rel_err(&dx.rows(3, 2).into_owned(), &num_a) < 1e-5);
        assert!(max_rel_err(c.action_grad(&w), &dx.rows(3, 2).into_owned()) < 1e-12);
        let mut whole = c.clone();
        whole.backward(&w, true);
        assert!(max_rel_err(c.backward_latent(&w, true), &dx.rows(0, 3).into_owned()) < 1e-12);
        for (p, q) in c.params().iter().zip(whole.params()) {
            assert_eq!(p.grad, q.grad, "{}", p.name);
        }
        let num_z = numeric(&z, 1e-6, |zz| cc.forward(zz, &a).component_mul(&w).sum());
        assert!(max_rel_err(&dx.rows(0, 3).into_owned(), &num_z) < 1e-5);
    }
}
