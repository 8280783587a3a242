//! Layer normalisation over the features of each sample (each column).

use super::{Param, Params};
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
        let nf = T::f(n as f64);
        let (g, be) = (self.gamma.value.as_slice(), self.beta.value.as_slice());
        let cols = x.as_slice().chunks_exact(n).zip(self.xhat.as_mut_slice().chunks_exact_mut(n)).zip(y.as_mut_slice().chunks_exact_mut(n));
        for (j, ((xc, xh), yc)) in cols.enumerate() {
            let mean = xc.iter().copied().sum::<T>() / nf;
            let var = xc.iter().map(|v| (*v - mean) * (*v - mean)).sum::<T>() / nf;
            let inv = T::one() / (var + self.eps).sqrt();
            self.inv_std[j] = inv;
            for i in 0..n {
                xh[i] = (xc[i] - mean) * inv;
                yc[i] = g[i] * xh[i] + be[i];
            }
        }
    }

    /// Writes dgamma, dbeta and dL/dx.
    pub fn backward(&mut self, dy: &DMatrix<T>, dx: &mut DMatrix<T>) {
        let (n, b) = (dy.nrows(), dy.ncols());
        self.gamma.grad.as_mut_slice().fill(T::zero());
        self.beta.grad.as_mut_slice().fill(T::zero());
        ensure(dx, n, b);
        let nf = T::f(n as f64);
        let g = self.gamma.value.as_slice();
        let (gg, gb) = (self.gamma.grad.as_mut_slice(), self.beta.grad.as_mut_slice());
        let cols = dy.as_slice().chunks_exact(n).zip(self.xhat.as_slice().chunks_exact(n)).zip(dx.as_mut_slice().chunks_exact_mut(n));
        for (j, ((d, xh), o)) in cols.enumerate() {
            let (mut s1, mut s2) = (T::zero(), T::zero());
            for i in 0..n {
                gg[i] += d[i] * xh[i];
                gb[i] += d[i];
                let dxh = d[i] * g[i];
                s1 += dxh;
                s2 += dxh * xh[i];
            }
            let k = self.inv_std[j] / nf;
            for i in 0..n {
                o[i] = k * (nf * d[i] * g[i] - s1 - xh[i] * s2);
            }
        }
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
