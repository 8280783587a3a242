//! LayerNorm over each column of a column-major matrix. A column's sums run in eight
//! lanes (`sum8`): with one running sum an update with a normed critic was a third
//! slower.

use super::sum8;
use crate::real::Real;

/// (sum d g, sum d g h), in eight lanes.
#[inline(always)]
fn sums_dg<T: Real>(d: &[T], g: &[T], h: &[T]) -> (T, T) {
    let (mut a1, mut a2) = ([T::zero(); 8], [T::zero(); 8]);
    let (dc, gc, hc) = (d.chunks_exact(8), g.chunks_exact(8), h.chunks_exact(8));
    let (dr, gr, hr) = (dc.remainder(), gc.remainder(), hc.remainder());
    for ((d, g), h) in dc.zip(gc).zip(hc) {
        for l in 0..8 {
            let e = d[l] * g[l];
            a1[l] += e;
            a2[l] += e * h[l];
        }
    }
    let (mut s1, mut s2) = (a1.iter().copied().sum::<T>(), a2.iter().copied().sum::<T>());
    for ((d, g), h) in dr.iter().zip(gr).zip(hr) {
        s1 += *d * *g;
        s2 += *d * *g * *h;
    }
    (s1, s2)
}

dispatch! {
    /// y = g * xh + b with xh = (x - mean) / sqrt(var + eps) per column of n = g.len();
    /// keeps xh and each column's 1 / sqrt(var + eps) for the backward pass.
    pub fn layer_norm<T>(x: &[T], xh: &mut [T], y: &mut [T], inv_std: &mut [T], g: &[T], b: &[T], eps: T) {
        let n = g.len();
        let nf = T::f(n as f64);
        for ((xc, (hc, yc)), inv) in x.chunks_exact(n).zip(xh.chunks_exact_mut(n).zip(y.chunks_exact_mut(n))).zip(inv_std.iter_mut()) {
            let mean = sum8(xc, |v| v) / nf;
            let var = sum8(xc, |v| (v - mean) * (v - mean)) / nf;
            let k = T::one() / (var + eps).sqrt();
            *inv = k;
            for (((h, o), v), (gg, bb)) in hc.iter_mut().zip(yc.iter_mut()).zip(xc).zip(g.iter().zip(b)) {
                *h = (*v - mean) * k;
                *o = *gg * *h + *bb;
            }
        }
    }
}

dispatch! {
    /// dL/dx from dL/dy, through the statistics `layer_norm` kept.
    pub fn layer_norm_backward<T>(dy: &[T], xh: &[T], dx: &mut [T], inv_std: &[T], g: &[T]) {
        let n = g.len();
        let nf = T::f(n as f64);
        for (((d, h), o), inv) in dy.chunks_exact(n).zip(xh.chunks_exact(n)).zip(dx.chunks_exact_mut(n)).zip(inv_std) {
            let (s1, s2) = sums_dg(d, g, h);
            let k = *inv / nf;
            for (((o, d), h), gg) in o.iter_mut().zip(d).zip(h).zip(g) {
                *o = k * (nf * *d * *gg - s1 - *h * s2);
            }
        }
    }
}

dispatch! {
    /// dL/dgamma = sum over columns of dy xh, dL/dbeta = sum of dy (overwritten).
    pub fn layer_norm_param_grads<T>(dy: &[T], xh: &[T], gg: &mut [T], gb: &mut [T]) {
        let n = gg.len();
        gg.fill(T::zero());
        gb.fill(T::zero());
        for (d, h) in dy.chunks_exact(n).zip(xh.chunks_exact(n)) {
            for (((a, b), d), h) in gg.iter_mut().zip(gb.iter_mut()).zip(d).zip(h) {
                *a += *d * *h;
                *b += *d;
            }
        }
    }
}
