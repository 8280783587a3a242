//! Elementwise activations. Backward passes take the forward *output*, which is all
//! that ReLU, sigmoid and tanh need.

use crate::real::Real;
use nalgebra::DMatrix;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Act {
    Identity,
    Relu,
    Sigmoid,
    Tanh,
}

impl Act {
    #[inline(always)]
    pub fn apply<T: Real>(self, x: T) -> T {
        match self {
            Act::Identity => x,
            Act::Relu => x.max(T::zero()),
            Act::Sigmoid => T::one() / (T::one() + (-x).exp_fast()),
            // 1 - 2 / (e^{2x} + 1): exact limits at both ends, vectorisable.
            Act::Tanh => T::one() - T::f(2.0) / ((x + x).exp_fast() + T::one()),
        }
    }

    /// Derivative expressed through the output y.
    #[inline]
    pub fn grad_from_output<T: Real>(self, y: T) -> T {
        match self {
            Act::Identity => T::one(),
            Act::Relu => {
                if y > T::zero() {
                    T::one()
                } else {
                    T::zero()
                }
            }
            Act::Sigmoid => y * (T::one() - y),
            Act::Tanh => T::one() - y * y,
        }
    }

    pub fn forward_inplace<T: Real>(self, m: &mut DMatrix<T>) {
        match self {
            Act::Identity => {}
            Act::Relu => m.as_mut_slice().iter_mut().for_each(|v| *v = v.max(T::zero())),
            _ => m.as_mut_slice().iter_mut().for_each(|v| *v = self.apply(*v)),
        }
    }

    /// `d *= f'(y)` elementwise.
    pub fn backward_inplace<T: Real>(self, y: &DMatrix<T>, d: &mut DMatrix<T>) {
        crate::kernels::act_backward(y.as_slice(), d.as_mut_slice(), self);
    }
}
