//! Stacks of Linear + ReLU with a chosen output activation, optionally with a
//! LayerNorm between each hidden Linear and its ReLU; caches its activations so that
//! `backward` can follow `forward`.

use super::{Act, Init, LayerNorm, Linear, Param, Params};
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
    /// grads[i] = dL/d(acts[i]), one buffer per shape.
    grads: Vec<DMatrix<T>>,
    /// The partial input gradient of `backward_rows`.
    part: DMatrix<T>,
    /// One per hidden layer, or none: Linear -> LayerNorm -> ReLU (`with_norm`).
    pub norms: Vec<LayerNorm<T>>,
    /// With norms: each hidden Linear's output before its norm, and the gradient
    /// there.
    pre: Vec<DMatrix<T>>,
    dpre: DMatrix<T>,
}

impl<T: Real> Mlp<T> {
    /// `sizes` = [input, hidden..., output]. Hidden layers use `init`, the last `last`.
    pub fn new<R: Rng + ?Sized>(name: &str, sizes: &[usize], out_act: Act, init: Init, last: Init, rng: &mut R) -> Self {
        let n = sizes.len() - 1;
        let layers = (0..n)
            .map(|i| Linear::new(&format!("{name}.l{i}"), sizes[i], sizes[i + 1], true, if i + 1 == n { last } else { init }, rng))
            .collect();
        Mlp { layers, out_act, acts: vec![DMatrix::zeros(0, 0); n + 1], grads: vec![DMatrix::zeros(0, 0); n + 1], part: DMatrix::zeros(0, 0), norms: Vec::new(), pre: Vec::new(), dpre: DMatrix::zeros(0, 0) }
    }

    /// A LayerNorm (named `<name>.n<i>`) after each hidden Linear, before its ReLU.
    pub fn with_norm(mut self, name: &str) -> Self {
        let hidden = self.layers.len() - 1;
        self.norms = (0..hidden).map(|i| LayerNorm::new(&format!("{name}.n{i}"), self.layers[i].outputs())).collect();
        self.pre = vec![DMatrix::zeros(0, 0); hidden];
        self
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
            if i + 1 < n && !self.norms.is_empty() {
                self.layers[i].forward(&head[i], &mut self.pre[i]);
                self.norms[i].forward(&self.pre[i], &mut tail[0]);
                Act::Relu.forward_inplace(&mut tail[0]);
                continue;
            }
            let act = if i + 1 == n { self.out_act } else { Act::Relu };
            self.layers[i].forward_act(&head[i], &mut tail[0], act);
        }
        &self.acts[n]
    }

    pub fn output(&self) -> &DMatrix<T> {
        self.acts.last().unwrap()
    }

    /// Hidden layer i's output, after its ReLU.
    pub fn hidden_output(&self, i: usize) -> &DMatrix<T> {
        &self.acts[i + 1]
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
        self.backward_hidden(dout, weight_grads);
        if input_grad {
            let (below, above) = self.grads.split_at_mut(1);
            self.layers[0].backward(&self.acts[0], &above[0], Some(&mut below[0]), weight_grads);
        } else {
            self.layers[0].backward(&self.acts[0], &self.grads[1], None, weight_grads);
        }
        &self.grads[0]
    }

    /// As `backward`, with dL/d(input rows r0 .. r0 + len) only: the actor's step needs
    /// the critic's gradient in its action inputs alone, the critic's step the one in
    /// its latent inputs (none without an encoder).
    pub fn backward_rows(&mut self, dout: &DMatrix<T>, weight_grads: bool, r0: usize, len: usize) -> &DMatrix<T> {
        self.backward_hidden(dout, weight_grads);
        if len > 0 {
            self.layers[0].input_grad_rows(&self.grads[1], r0, len, &mut self.part);
        }
        self.layers[0].backward(&self.acts[0], &self.grads[1], None, weight_grads);
        &self.part
    }

    /// Backwards through every layer but the first: leaves dL/d(output of layer 0's
    /// Linear) in grads[1].
    fn backward_hidden(&mut self, dout: &DMatrix<T>, weight_grads: bool) {
        let n = self.layers.len();
        let top = &mut self.grads[n];
        ensure(top, dout.nrows(), dout.ncols());
        top.copy_from(dout);
        self.out_act.backward_inplace(&self.acts[n], top);
        for i in (1..n).rev() {
            let (below, above) = self.grads.split_at_mut(i + 1);
            self.layers[i].backward(&self.acts[i], &above[0], Some(&mut below[i]), weight_grads);
            Act::Relu.backward_inplace(&self.acts[i], &mut below[i]);
            if let Some(norm) = self.norms.get_mut(i - 1) {
                norm.backward(&below[i], &mut self.dpre, weight_grads);
                std::mem::swap(&mut below[i], &mut self.dpre);
            }
        }
    }
}

/// Layers first, then the norms, so that a stack without norms keeps its order.
impl<T: Real> Params<T> for Mlp<T> {
    fn params(&self) -> Vec<&Param<T>> {
        let norms = self.norms.iter().flat_map(|l| l.params());
        self.layers.iter().flat_map(|l| l.params()).chain(norms).collect()
    }
    fn params_mut(&mut self) -> Vec<&mut Param<T>> {
        let norms = self.norms.iter_mut().flat_map(|l| l.params_mut());
        self.layers.iter_mut().flat_map(|l| l.params_mut()).chain(norms).collect()
    }
}
