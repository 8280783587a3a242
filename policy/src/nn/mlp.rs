//! Stacks of Linear + ReLU with a chosen output activation; caches its activations
//! so that `backward` can follow `forward`.

use super::{Act, Init, Linear, Param, Params};
use crate::linalg::ensure;
use crate::real::Real;
use nalgebra::DMatrix;
use rand::Rng;

#[derive(Clone, Debug, PartialEq)]
pub struct Mlp<T: Real> {
    pub layers: Vec<Linear<T>>,
    pub out_act: Act,
    /// acts[0] is the input, acts[i + 1] the output of layer i after its activation.
    acts: Vec<DMatrix<T>>,
    grad: [DMatrix<T>; 2],
}

impl<T: Real> Mlp<T> {
    /// `sizes` = [input, hidden..., output]. Hidden layers use `init`, the last `last`.
    pub fn new<R: Rng + ?Sized>(name: &str, sizes: &[usize], out_act: Act, init: Init, last: Init, rng: &mut R) -> Self {
        let n = sizes.len() - 1;
        let layers = (0..n)
            .map(|i| Linear::new(&format!("{name}.l{i}"), sizes[i], sizes[i + 1], true, if i + 1 == n { last } else { init }, rng))
            .collect();
        Mlp { layers, out_act, acts: vec![DMatrix::zeros(0, 0); n + 1], grad: [DMatrix::zeros(0, 0), DMatrix::zeros(0, 0)] }
    }

    pub fn inputs(&self) -> usize {
        self.layers[0].inputs()
    }

    pub fn outputs(&self) -> usize {
        self.layers.last().unwrap().outputs()
    }

    /// Writable input buffer of shape (inputs, batch); fill it, then `forward_cached`.
    pub fn input_mut(&mut self, batch: usize) -> &mut DMatrix<T> {
        let n = self.inputs();
        ensure(&mut self.acts[0], n, batch);
        &mut self.acts[0]
    }

    pub fn forward(&mut self, x: &DMatrix<T>) -> &DMatrix<T> {
        let inp = self.input_mut(x.ncols());
        inp.copy_from(x);
        self.forward_cached()
    }

    /// Runs on the input already in `input_mut`.
    pub fn forward_cached(&mut self) -> &DMatrix<T> {
        let n = self.layers.len();
        for i in 0..n {
            let (head, tail) = self.acts.split_at_mut(i + 1);
            let act = if i + 1 == n { self.out_act } else { Act::Relu };
            self.layers[i].forward_act(&head[i], &mut tail[0], act);
        }
        &self.acts[n]
    }

    pub fn output(&self) -> &DMatrix<T> {
        self.acts.last().unwrap()
    }

    pub fn input(&self) -> &DMatrix<T> {
        &self.acts[0]
    }

    /// Given dL/d(output): writes weight gradients (if asked) and returns dL/d(input).
    pub fn backward(&mut self, dout: &DMatrix<T>, weight_grads: bool) -> &DMatrix<T> {
        self.backward_with(dout, weight_grads, true)
    }

    /// As `backward`; without `input_grad` the first layer's input gradient is skipped
    /// (for inputs that are data or detached) and the returned matrix is meaningless.
    pub fn backward_with(&mut self, dout: &DMatrix<T>, weight_grads: bool, input_grad: bool) -> &DMatrix<T> {
        let n = self.layers.len();
        let [ga, gb] = &mut self.grad;
        ensure(ga, dout.nrows(), dout.ncols());
        ga.copy_from(dout);
        self.out_act.backward_inplace(&self.acts[n], ga);
        let (mut cur, mut next) = (ga, gb);
        for i in (0..n).rev() {
            let dx = if i > 0 || input_grad { Some(&mut *next) } else { None };
            self.layers[i].backward(&self.acts[i], cur, dx, weight_grads);
            if i > 0 {
                Act::Relu.backward_inplace(&self.acts[i], next);
            }
            std::mem::swap(&mut cur, &mut next);
        }
        // After the last swap `cur` holds dL/d(input).
        cur
    }
}

impl<T: Real> Params<T> for Mlp<T> {
    fn params(&self) -> Vec<&Param<T>> {
        self.layers.iter().flat_map(|l| l.params()).collect()
    }
    fn params_mut(&mut self) -> Vec<&mut Param<T>> {
        self.layers.iter_mut().flat_map(|l| l.params_mut()).collect()
    }
}
