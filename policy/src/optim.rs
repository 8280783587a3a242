//! Adam (Kingma & Ba, 2015) with bias correction and optional global-norm clipping.

use crate::nn::Param;
use crate::real::Real;
use nalgebra::DMatrix;

#[derive(Clone, Debug, PartialEq)]
pub struct Adam<T: Real> {
    pub lr: T,
    pub beta1: T,
    pub beta2: T,
    pub eps: T,
    /// Clip the global gradient norm to this value before the step.
    pub clip: Option<T>,
    /// Steps taken.
    pub t: u64,
    pub m: Vec<DMatrix<T>>,
    pub v: Vec<DMatrix<T>>,
}

impl<T: Real> Adam<T> {
    pub fn new(lr: f64, clip: Option<f64>) -> Self {
        Adam { lr: T::f(lr), beta1: T::f(0.9), beta2: T::f(0.999), eps: T::f(1e-8), clip: clip.map(T::f), t: 0, m: vec![], v: vec![] }
    }

    /// One step over `params` (always passed in the same order). Returns the gradient
    /// norm before clipping.
    pub fn step(&mut self, params: Vec<&mut Param<T>>) -> T {
        if self.m.len() != params.len() {
            self.m = params.iter().map(|p| DMatrix::zeros(p.value.nrows(), p.value.ncols())).collect();
            self.v = self.m.clone();
        }
        let mut norm2 = T::zero();
        for p in &params {
            norm2 += crate::kernels::sum_sq(p.grad.as_slice());
        }
        let norm = norm2.sqrt();
        let scale = match self.clip {
            Some(c) if norm > c => c / norm,
            _ => T::one(),
        };
        self.t += 1;
        let t = self.t as i32;
        let bc1 = T::one() - self.beta1.powi(t);
        let bc2 = T::one() - self.beta2.powi(t);
        let step = self.lr * bc2.sqrt() / bc1;
        // Folding the bias corrections into the step size keeps the inner loop to
        // three multiply-adds; eps is scaled to match the textbook form exactly.
        let eps = self.eps * bc2.sqrt();
        for ((p, m), v) in params.into_iter().zip(self.m.iter_mut()).zip(self.v.iter_mut()) {
            let Param { value, grad, .. } = p;
            crate::kernels::adam(value.as_mut_slice(), grad.as_slice(), m.as_mut_slice(), v.as_mut_slice(), scale, self.beta1, self.beta2, step, eps);
        }
        norm
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_textbook_adam() {
        let mut p = Param::new("p", DMatrix::from_row_slice(2, 1, &[1.0f64, -2.0]));
        let mut opt = Adam::<f64>::new(0.1, None);
        let (mut m, mut v, mut w) = ([0.0f64; 2], [0.0f64; 2], [1.0f64, -2.0]);
        for t in 1..=5 {
            let g = [2.0 * w[0], 0.5 * w[1] + 1.0];
            p.grad.copy_from_slice(&g);
            opt.step(vec![&mut p]);
            for i in 0..2 {
                m[i] = 0.9 * m[i] + 0.1 * g[i];
                v[i] = 0.999 * v[i] + 0.001 * g[i] * g[i];
                let mh = m[i] / (1.0 - 0.9f64.powi(t));
                let vh = v[i] / (1.0 - 0.999f64.powi(t));
                w[i] -= 0.1 * mh / (vh.sqrt() + 1e-8);
            }
            assert!((p.value[0] - w[0]).abs() < 1e-12 && (p.value[1] - w[1]).abs() < 1e-12, "step {t}");
        }
    }

    #[test]
    fn clipping_bounds_the_step() {
        let mut p = Param::new("p", DMatrix::from_row_slice(1, 1, &[0.0f64]));
        p.grad[0] = 1e6;
        let mut opt = Adam::<f64>::new(0.1, Some(1.0));
        let n = opt.step(vec![&mut p]);
        assert_eq!(n, 1e6);
        assert!((opt.m[0][0] - 0.1).abs() < 1e-12, "clipped gradient is 1");
    }
}
