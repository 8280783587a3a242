//! Fully connected layer, y = W x + b, on column batches.

use super::{Act, Init, Param, Params};
use crate::kernels;
use crate::linalg::{ensure, matmul, matmul_t_cols};
use crate::real::Real;
use nalgebra::DMatrix;
use rand::Rng;

#[derive(Clone, Debug, PartialEq)]
pub struct Linear<T: Real> {
    pub w: Param<T>,
    pub b: Option<Param<T>>,
}

impl<T: Real> Linear<T> {
    pub fn new<R: Rng + ?Sized>(name: &str, inp: usize, out: usize, bias: bool, init: Init, rng: &mut R) -> Self {
        let w = Param::new(format!("{name}.w"), init.matrix(out, inp, inp, rng));
        let b = bias.then(|| {
            let bi = if matches!(init, Init::Uniform(_)) { init } else { Init::FanIn };
            Param::new(format!("{name}.b"), bi.matrix(out, 1, inp, rng))
        });
        Linear { w, b }
    }

    pub fn inputs(&self) -> usize {
        self.w.value.ncols()
    }

    pub fn outputs(&self) -> usize {
        self.w.value.nrows()
    }

    /// y = W x + b.
    pub fn forward(&self, x: &DMatrix<T>, y: &mut DMatrix<T>) {
        self.forward_act(x, y, Act::Identity);
    }

    /// y = act(W x + b), the bias and the activation in one pass.
    pub fn forward_act(&self, x: &DMatrix<T>, y: &mut DMatrix<T>, act: Act) {
        ensure(y, self.outputs(), x.ncols());
        matmul(y, T::zero(), &self.w.value, false, x, false, T::one());
        match &self.b {
            Some(b) => kernels::bias_act(y.as_mut_slice(), self.outputs(), b.value.as_slice(), act),
            None => act.forward_inplace(y),
        }
    }

    /// Given dL/dy: writes dL/dW and dL/db (if `weight_grads`; they are overwritten,
    /// not accumulated: every layer appears once in each graph navrl differentiates),
    /// and dL/dx into `dx` when given.
    pub fn backward(&mut self, x: &DMatrix<T>, dy: &DMatrix<T>, dx: Option<&mut DMatrix<T>>, weight_grads: bool) {
        if weight_grads {
            matmul(&mut self.w.grad, T::zero(), dy, false, x, true, T::one());
            if let Some(b) = &mut self.b {
                b.grad.as_mut_slice().fill(T::zero());
                kernels::row_sums_add(dy.as_slice(), dy.nrows(), b.grad.as_mut_slice());
            }
        }
        if let Some(dx) = dx {
            ensure(dx, self.inputs(), dy.ncols());
            matmul(dx, T::zero(), &self.w.value, true, dy, false, T::one());
        }
    }

    /// dL/dx for input rows r0 .. r0 + len only, into `dx` (len x batch).
    pub fn input_grad_rows(&self, dy: &DMatrix<T>, r0: usize, len: usize, dx: &mut DMatrix<T>) {
        ensure(dx, len, dy.ncols());
        matmul_t_cols(dx, &self.w.value, r0, dy);
    }
}

impl<T: Real> Params<T> for Linear<T> {
    fn params(&self) -> Vec<&Param<T>> {
        let mut v = vec![&self.w];
        if let Some(b) = &self.b {
            v.push(b);
        }
        v
    }
    fn params_mut(&mut self) -> Vec<&mut Param<T>> {
        let mut v = vec![&mut self.w];
        if let Some(b) = &mut self.b {
            v.push(b);
        }
        v
    }
}
