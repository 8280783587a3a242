//! The batch-1 decision, laid out once per policy: the robot's hot path.
//!
//! The networks' forward passes work on column batches through `DMatrix` buffers. At
//! batch 1 their bookkeeping (shape checks, copies, one product per weight matrix,
//! scalar loops) cost as much as the arithmetic: the encoder took 0.85 us for 7 k
//! multiply-adds. This plan holds the same parameters arranged for one state:
//! - the encoder's three products on e (eq. 9-11) are one product with the stacked
//!   matrix [W_r 0; W_g; W_e 0] on [e; a_{t-1}];
//! - the actor's correction W_a (eq. 12) rides as extra rows on its first layer,
//!   which both read z^;
//! - every buffer is sized here, so a decision allocates nothing.
//!
//! `Policy` builds it from its networks and never changes them afterwards; the tests
//! hold the plan to the networks' own forward pass for every variant.

use crate::actor::Actor;
use crate::encoder::Encoder;
use crate::kernels;
use crate::nn::{Act, Mlp};

#[derive(Clone, Debug)]
struct Layer {
    /// rows x cols, column-major (rows padded to a multiple of 16 with zeros).
    w: Vec<f32>,
    rows: usize,
    b: Vec<f32>,
    act: Act,
}

#[derive(Clone, Debug)]
struct EncoderPlan {
    /// (2 or 3) latent x (zdim + adim): projection, gate (when gated), residual.
    w: Vec<f32>,
    b_proj: Vec<f32>,
    b_gate: Option<Vec<f32>>,
    latent: usize,
    alpha: f32,
    gamma: Vec<f32>,
    beta: Vec<f32>,
    eps: f32,
}

#[derive(Clone, Debug)]
pub struct Decision {
    enc: Option<EncoderPlan>,
    layers: Vec<Layer>,
    /// Output size, and the rows of the first layer that hold W_a (0 without it).
    adim: usize,
    corr: usize,
    beta: f32,
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    t: Vec<f32>,
}

fn pad16(n: usize) -> usize {
    n.div_ceil(16) * 16
}

/// Column-major `rows x cols` with the blocks (row offset, matrix) copied in.
fn stack(rows: usize, cols: usize, blocks: &[(usize, &nalgebra::DMatrix<f32>)]) -> Vec<f32> {
    let mut w = vec![0.0; rows * cols];
    for (r0, m) in blocks {
        for c in 0..m.ncols() {
            for r in 0..m.nrows() {
                w[c * rows + r0 + r] = m[(r, c)];
            }
        }
    }
    w
}

impl Decision {
    pub fn new(encoder: Option<&Encoder<f32>>, body: &Mlp<f32>, actor: Option<&Actor<f32>>, zdim: usize, adim: usize) -> Decision {
        let enc = encoder.map(|e| {
            let l = e.latent();
            let parts = 2 + e.gate.is_some() as usize;
            let mut blocks = vec![(0, &e.proj.w.value)];
            if let Some(g) = &e.gate {
                blocks.push((l, &g.w.value));
            }
            blocks.push(((parts - 1) * l, &e.res.w.value));
            EncoderPlan {
                w: stack(parts * l, zdim + adim, &blocks),
                b_proj: e.proj.b.as_ref().map_or(vec![0.0; l], |b| b.value.as_slice().to_vec()),
                b_gate: e.gate.as_ref().map(|g| g.b.as_ref().map_or(vec![0.0; l], |b| b.value.as_slice().to_vec())),
                latent: l,
                alpha: e.alpha,
                gamma: e.norm.gamma.value.as_slice().to_vec(),
                beta: e.norm.beta.value.as_slice().to_vec(),
                eps: e.norm.eps,
            }
        });
        let corr = actor.and_then(|a| a.corr.as_ref());
        let n = body.layers.len();
        let layers: Vec<Layer> = body
            .layers
            .iter()
            .enumerate()
            .map(|(i, l)| {
                let out = l.outputs();
                let extra = if i == 0 { corr.map_or(0, |c| c.outputs()) } else { 0 };
                let rows = if out + extra >= 16 { pad16(out + extra) } else { out + extra };
                let mut blocks = vec![(0, &l.w.value)];
                if let (0, Some(c)) = (i, corr) {
                    blocks.push((out, &c.w.value));
                }
                Layer {
                    w: stack(rows, l.inputs(), &blocks),
                    rows,
                    b: l.b.as_ref().map_or(vec![0.0; out], |b| b.value.as_slice().to_vec()),
                    act: if i + 1 == n { body.out_act } else { Act::Relu },
                }
            })
            .collect();
        let widest = layers.iter().map(|l| l.rows).chain(enc.as_ref().map(|e| e.w.len() / (zdim + adim))).max().unwrap_or(0);
        let latent = enc.as_ref().map_or(zdim, |e| e.latent);
        Decision {
            enc,
            adim,
            corr: corr.map_or(0, |c| c.outputs()),
            beta: actor.map_or(0.0, |a| a.beta),
            x: vec![0.0; zdim + adim],
            y: vec![0.0; widest],
            z: vec![0.0; latent.max(widest)],
            t: vec![0.0; adim],
            layers,
        }
    }

    /// The action for one normalised stacked state `e` and the previous action.
    pub fn decide(&mut self, e: &[f32], aprev: &[f32], out: &mut [f32]) {
        let zd = self.x.len() - self.adim;
        self.x[..zd].copy_from_slice(e);
        self.x[zd..].copy_from_slice(aprev);
        let mut width = zd;
        if let Some(enc) = &self.enc {
            let l = enc.latent;
            let rows = enc.w.len() / self.x.len();
            kernels::gemv(&mut self.y[..rows], 0.0, &enc.w, rows, false, &self.x, 1.0);
            let (h, rest) = self.y[..rows].split_at_mut(l);
            kernels::bias_act(h, l, &enc.b_proj, Act::Relu);
            let (g, r) = rest.split_at_mut(rest.len() - l);
            // The same expressions as the batch path (kernels::gate_mix), in the same order.
            let u = &mut self.z[..l];
            match &enc.b_gate {
                Some(bg) => {
                    kernels::bias_act(g, l, bg, Act::Sigmoid);
                    kernels::gate_mix(u, g, h, r, enc.alpha);
                }
                None => u.iter_mut().zip(h.iter().zip(r.iter())).for_each(|(u, (h, r))| *u = *h + enc.alpha * *r),
            }
            let nf = l as f32;
            let mean = u.iter().copied().sum::<f32>() / nf;
            let var = u.iter().map(|v| (*v - mean) * (*v - mean)).sum::<f32>() / nf;
            let inv = 1.0 / (var + enc.eps).sqrt();
            for ((v, g), b) in u.iter_mut().zip(&enc.gamma).zip(&enc.beta) {
                *v = *g * ((*v - mean) * inv) + *b;
            }
            width = l;
        } else {
            self.z[..zd].copy_from_slice(e);
        }
        for (i, layer) in self.layers.iter().enumerate() {
            let y = &mut self.y[..layer.rows];
            kernels::gemv(y, 0.0, &layer.w, layer.rows, false, &self.z[..width], 1.0);
            let out = layer.b.len();
            if i == 0 && self.corr > 0 {
                self.t.copy_from_slice(&y[out..out + self.corr]);
                self.t.iter_mut().for_each(|v| *v = Act::Tanh.apply(*v));
            }
            kernels::bias_act(&mut y[..out], out, &layer.b, layer.act);
            self.z[..out].copy_from_slice(&y[..out]);
            width = out;
        }
        let scale = 1.0 / (1.0 + self.beta);
        for (k, o) in out.iter_mut().enumerate().take(self.adim) {
            let mut v = self.z[k];
            if self.corr > 0 {
                v += self.beta * self.t[k];
            }
            *o = v * scale;
        }
    }
}
