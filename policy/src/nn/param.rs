//! Trainable tensors.

use crate::real::Real;
use nalgebra::DMatrix;

/// A weight tensor (matrices as out x in, vectors as n x 1) and its gradient.
#[derive(Clone, Debug, PartialEq)]
pub struct Param<T: Real> {
    pub name: String,
    pub value: DMatrix<T>,
    pub grad: DMatrix<T>,
}

impl<T: Real> Param<T> {
    pub fn new(name: impl Into<String>, value: DMatrix<T>) -> Self {
        let grad = DMatrix::zeros(value.nrows(), value.ncols());
        Param { name: name.into(), value, grad }
    }

    pub fn zero_grad(&mut self) {
        self.grad.as_mut_slice().fill(T::zero());
    }

    pub fn len(&self) -> usize {
        self.value.len()
    }

    pub fn is_empty(&self) -> bool {
        self.value.is_empty()
    }
}

/// Anything holding parameters, visited in a fixed order (the export order).
pub trait Params<T: Real> {
    fn params(&self) -> Vec<&Param<T>>;
    fn params_mut(&mut self) -> Vec<&mut Param<T>>;

    fn zero_grad(&mut self) {
        for p in self.params_mut() {
            p.zero_grad();
        }
    }

    fn param_count(&self) -> usize {
        self.params().iter().map(|p| p.len()).sum()
    }

    /// Polyak averaging into `self` (a target network): p' = (1 - tau) p' + tau p.
    fn soft_update_from(&mut self, online: &dyn Params<T>, tau: T) {
        let src = online.params();
        for (t, s) in self.params_mut().into_iter().zip(src) {
            debug_assert_eq!(t.name, s.name);
            crate::kernels::lerp(t.value.as_mut_slice(), s.value.as_slice(), tau);
        }
    }

    /// Exact copy of every value from `online`.
    fn copy_from(&mut self, online: &dyn Params<T>) {
        let src = online.params();
        for (t, s) in self.params_mut().into_iter().zip(src) {
            t.value.copy_from(&s.value);
        }
    }

    fn grad_norm(&self) -> T {
        let mut s = T::zero();
        for p in self.params() {
            for g in p.grad.as_slice() {
                s += *g * *g;
            }
        }
        s.sqrt()
    }

    fn all_finite(&self) -> bool {
        self.params().iter().all(|p| p.value.iter().all(|v| v.is_finite()))
    }
}
