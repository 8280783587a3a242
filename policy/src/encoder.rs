//! The gated dimension-reduction encoder (eq. 9-11):
//!
//! h = ReLU(W_r e + b_r)                  projection            (eq. 9)
//! g = sigmoid(W_g [e; a_{t-1}] + b_g)    feature gate          (eq. 10)
//! z^ = LayerNorm(g (.) h + alpha W_e e)  gated + residual, W_e projects e to the latent size (eq. 11)
//!
//! `gated = false` gives the `no-gate` ablation (g = 1).

use crate::linalg::ensure;
use crate::nn::{Init, LayerNorm, Linear, Param, Params};
use crate::real::Real;
use nalgebra::DMatrix;
use rand::Rng;

#[derive(Clone, Debug, PartialEq)]
pub struct Encoder<T: Real> {
    pub proj: Linear<T>,
    pub gate: Option<Linear<T>>,
    pub res: Linear<T>,
    pub norm: LayerNorm<T>,
    pub alpha: T,
    // Caches of the last forward pass.
    e: DMatrix<T>,
    ea: DMatrix<T>,
    h: DMatrix<T>,
    g: DMatrix<T>,
    r: DMatrix<T>,
    u: DMatrix<T>,
    z: DMatrix<T>,
    du: DMatrix<T>,
    d1: DMatrix<T>,
    d2: DMatrix<T>,
}

impl<T: Real> Encoder<T> {
    pub fn new<R: Rng + ?Sized>(zdim: usize, adim: usize, latent: usize, gated: bool, alpha: f64, rng: &mut R) -> Self {
        let e0 = || DMatrix::zeros(0, 0);
        Encoder {
            proj: Linear::new("enc.proj", zdim, latent, true, Init::FanIn, rng),
            gate: gated.then(|| Linear::new("enc.gate", zdim + adim, latent, true, Init::FanIn, rng)),
            res: Linear::new("enc.res", zdim, latent, false, Init::FanIn, rng),
            norm: LayerNorm::new("enc.norm", latent),
            alpha: T::f(alpha),
            e: e0(),
            ea: e0(),
            h: e0(),
            g: e0(),
            r: e0(),
            u: e0(),
            z: e0(),
            du: e0(),
            d1: e0(),
            d2: e0(),
        }
    }

    pub fn latent(&self) -> usize {
        self.proj.outputs()
    }

    pub fn inputs(&self) -> usize {
        self.proj.inputs()
    }

    /// The gate activations g of the last forward pass (latent x B), if gated.
    pub fn gates(&self) -> Option<&[T]> {
        self.gate.as_ref().map(|_| self.g.as_slice()).filter(|g| !g.is_empty())
    }

    /// Encodes `e` (zdim x B) given the previous actions `a_prev` (adim x B).
    pub fn forward(&mut self, e: &DMatrix<T>, a_prev: &DMatrix<T>) -> &DMatrix<T> {
        let b = e.ncols();
        let l = self.latent();
        ensure(&mut self.e, e.nrows(), b);
        self.e.copy_from(e);
        self.proj.forward_act(e, &mut self.h, crate::nn::Act::Relu);
        self.res.forward(e, &mut self.r);
        ensure(&mut self.u, l, b);
        if let Some(gate) = &self.gate {
            let (zd, ad) = (e.nrows(), a_prev.nrows());
            ensure(&mut self.ea, zd + ad, b);
            self.ea.view_mut((0, 0), (zd, b)).copy_from(e);
            self.ea.view_mut((zd, 0), (ad, b)).copy_from(a_prev);
            gate.forward_act(&self.ea, &mut self.g, crate::nn::Act::Sigmoid);
            crate::kernels::gate_mix(self.u.as_mut_slice(), self.g.as_slice(), self.h.as_slice(), self.r.as_slice(), self.alpha);
        } else {
            for (u, (h, r)) in self.u.as_mut_slice().iter_mut().zip(self.h.as_slice().iter().zip(self.r.as_slice().iter())) {
                *u = *h + self.alpha * *r;
            }
        }
        self.norm.forward(&self.u, &mut self.z);
        &self.z
    }

    pub fn output(&self) -> &DMatrix<T> {
        &self.z
    }

    /// Writes parameter gradients from dL/dz^ (no input gradient: e is data).
    pub fn backward(&mut self, dz: &DMatrix<T>) {
        self.norm.backward(dz, &mut self.du, true);
        // Residual branch: dr = alpha du.
        ensure(&mut self.d1, self.du.nrows(), self.du.ncols());
        crate::kernels::scale_into(self.d1.as_mut_slice(), self.du.as_slice(), self.alpha);
        self.res.backward(&self.e, &self.d1, None, true);
        // Projection branch: dh = g du (g = 1 without the gate), through ReLU; gate
        // branch: dg = h du, through the sigmoid.
        ensure(&mut self.d2, self.du.nrows(), self.du.ncols());
        if self.gate.is_some() {
            crate::kernels::gate_backward(self.d1.as_mut_slice(), self.d2.as_mut_slice(), self.du.as_slice(), self.g.as_slice(), self.h.as_slice());
        } else {
            crate::kernels::relu_through(self.d1.as_mut_slice(), self.du.as_slice(), self.h.as_slice());
        }
        self.proj.backward(&self.e, &self.d1, None, true);
        if let Some(gate) = &mut self.gate {
            gate.backward(&self.ea, &self.d2, None, true);
        }
    }
}

impl<T: Real> Params<T> for Encoder<T> {
    fn params(&self) -> Vec<&Param<T>> {
        let mut v = self.proj.params();
        if let Some(g) = &self.gate {
            v.extend(g.params());
        }
        v.extend(self.res.params());
        v.extend(self.norm.params());
        v
    }
    fn params_mut(&mut self) -> Vec<&mut Param<T>> {
        let mut v = self.proj.params_mut();
        if let Some(g) = &mut self.gate {
            v.extend(g.params_mut());
        }
        v.extend(self.res.params_mut());
        v.extend(self.norm.params_mut());
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::check_params;
    use rand::SeedableRng;

    fn data(rng: &mut rand_pcg::Pcg64Mcg) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        use rand::RngExt;
        let e = DMatrix::from_fn(6, 5, |_, _| rng.random_range(-2.0..2.0));
        let a = DMatrix::from_fn(2, 5, |_, _| rng.random_range(-1.0..1.0));
        let w = DMatrix::from_fn(4, 5, |_, _| rng.random_range(-1.0..1.0));
        (e, a, w)
    }

    #[test]
    fn encoder_gradients_match_finite_differences() {
        for gated in [true, false] {
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(11);
            let mut enc = Encoder::<f64>::new(6, 2, 4, gated, 0.5, &mut rng);
            // Non-trivial LayerNorm gain and bias.
            for (i, g) in enc.norm.gamma.value.iter_mut().enumerate() {
                *g = 0.5 + 0.3 * i as f64;
            }
            enc.norm.beta.value.fill(0.1);
            let (e, a, w) = data(&mut rng);
            let loss = |m: &mut Encoder<f64>| m.forward(&e, &a).component_mul(&w).sum();
            let (err, at) = check_params(&enc, 1e-6, loss, |m| {
                m.forward(&e, &a);
                m.backward(&w);
            });
            assert!(err < 1e-5, "gated={gated}: {err} at {at}");
        }
    }

    #[test]
    fn gate_reads_the_previous_action() {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(2);
        let mut enc = Encoder::<f64>::new(6, 2, 4, true, 0.5, &mut rng);
        let (e, a, _) = data(&mut rng);
        let z1 = enc.forward(&e, &a).clone();
        let z2 = enc.forward(&e, &(-&a)).clone();
        assert!((z1 - z2).abs().max() > 1e-6);
    }
}
