//! Layer normalisation over the features of each sample (each column).

use super::{Param, Params};
use crate::kernels;
use crate::linalg::ensure;
use crate::real::Real;
use nalgebra::DMatrix;

#[derive(Clone, Debug, PartialEq)]
pub struct LayerNorm<T: Real> {
    pub gamma: Param<T>,
    pub beta: Param<T>,
    pub eps: T,
    xhat: DMatrix<T>,
    inv_std: Vec<T>,
}

impl<T: Real> LayerNorm<T> {
    pub fn new(name: &str, n: usize) -> Self {
        LayerNorm {
            gamma: Param::new(format!("{name}.gamma"), DMatrix::from_element(n, 1, T::one())),
            beta: Param::new(format!("{name}.beta"), DMatrix::zeros(n, 1)),
            eps: T::f(1e-5),
            xhat: DMatrix::zeros(0, 0),
            inv_std: Vec::new(),
        }
    }

    pub fn forward(&mut self, x: &DMatrix<T>, y: &mut DMatrix<T>) {
        let (n, b) = (x.nrows(), x.ncols());
        ensure(y, n, b);
        ensure(&mut self.xhat, n, b);
        self.inv_std.resize(b, T::zero());
        let (g, be) = (self.gamma.value.as_slice(), self.beta.value.as_slice());
        kernels::layer_norm(x.as_slice(), self.xhat.as_mut_slice(), y.as_mut_slice(), &mut self.inv_std, g, be, self.eps);
    }

    /// Writes dL/dx, and dgamma and dbeta when `weight_grads` (overwritten, as
    /// `Linear::backward` does; left alone otherwise, so that differentiating through
    /// a network without training it keeps its gradients).
    pub fn backward(&mut self, dy: &DMatrix<T>, dx: &mut DMatrix<T>, weight_grads: bool) {
        ensure(dx, dy.nrows(), dy.ncols());
        if weight_grads {
            kernels::layer_norm_param_grads(dy.as_slice(), self.xhat.as_slice(), self.gamma.grad.as_mut_slice(), self.beta.grad.as_mut_slice());
        }
        kernels::layer_norm_backward(dy.as_slice(), self.xhat.as_slice(), dx.as_mut_slice(), &self.inv_std, self.gamma.value.as_slice());
    }
}

impl<T: Real> Params<T> for LayerNorm<T> {
    fn params(&self) -> Vec<&Param<T>> {
        vec![&self.gamma, &self.beta]
    }
    fn params_mut(&mut self) -> Vec<&mut Param<T>> {
        vec![&mut self.gamma, &mut self.beta]
    }
}
