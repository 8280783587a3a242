//! Elementwise loops of the update, compiled three times (AVX-512, AVX2+FMA, baseline)
//! and chosen at run time, so that one binary runs everywhere and still uses the
//! vector units of the machine it lands on. Each loop is plain slice code that the
//! compiler vectorises; `dispatch!` only adds the target-feature wrappers.

use crate::nn::Act;
use crate::real::Real;

/// Sets flush-to-zero and denormals-are-zero for the calling thread. Adam's moments of
/// parameters with long-zero gradients (dead ReLU units) decay into subnormal floats,
/// which x86 handles a hundred times slower: the update then crawls. Every update
/// and decision calls this first; it costs a few cycles.
#[inline]
pub fn flush_denormals() {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: reads and writes MXCSR of this thread only; FTZ (bit 15) and DAZ (bit 6)
    // change how subnormal results and inputs are treated, nothing else.
    unsafe {
        let mut csr: u32 = 0;
        std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack));
        let want = csr | (1 << 15) | (1 << 6);
        if want != csr {
            std::arch::asm!("ldmxcsr [{}]", in(reg) &want, options(nostack, readonly));
        }
    }
}

macro_rules! dispatch {
    ($(#[$m:meta])* pub fn $name:ident<$t:ident>($($arg:ident : $ty:ty),* $(,)?) $body:block) => {
        $(#[$m])*
        #[inline]
        pub fn $name<$t: Real>($($arg: $ty),*) {
            #[inline(always)]
            fn imp<$t: Real>($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
                unsafe fn v4<$t: Real>($($arg: $ty),*) { imp($($arg),*) }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn v3<$t: Real>($($arg: $ty),*) { imp($($arg),*) }
                if std::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU supports the features v4 is compiled for.
                    return unsafe { v4($($arg),*) };
                }
                if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                    // SAFETY: as above, for v3.
                    return unsafe { v3($($arg),*) };
                }
            }
            imp($($arg),*)
        }
    };
}

dispatch! {
    /// y[:, j] = act(y[:, j] + b) for a column-major (rows x cols) y.
    pub fn bias_act<T>(y: &mut [T], rows: usize, b: &[T], act: Act) {
        for col in y.chunks_exact_mut(rows) {
            match act {
                Act::Relu => col.iter_mut().zip(b).for_each(|(v, bb)| *v = (*v + *bb).max(T::zero())),
                Act::Identity => col.iter_mut().zip(b).for_each(|(v, bb)| *v += *bb),
                // One arm per function: through `act.apply` the loop kept its match and
                // was left scalar.
                Act::Sigmoid => col.iter_mut().zip(b).for_each(|(v, bb)| *v = Act::Sigmoid.apply(*v + *bb)),
                Act::Tanh => col.iter_mut().zip(b).for_each(|(v, bb)| *v = Act::Tanh.apply(*v + *bb)),
            }
        }
    }
}

dispatch! {
    /// d *= act'(y), with the derivative written through the output y.
    pub fn act_backward<T>(y: &[T], d: &mut [T], act: Act) {
        match act {
            Act::Identity => {}
            Act::Relu => d.iter_mut().zip(y).for_each(|(g, o)| if *o <= T::zero() { *g = T::zero() }),
            Act::Tanh => d.iter_mut().zip(y).for_each(|(g, o)| *g *= T::one() - *o * *o),
            Act::Sigmoid => d.iter_mut().zip(y).for_each(|(g, o)| *g *= *o * (T::one() - *o)),
        }
    }
}

dispatch! {
    /// g[i] += sum over columns of d[i, :] (bias gradients).
    pub fn row_sums_add<T>(d: &[T], rows: usize, g: &mut [T]) {
        for col in d.chunks_exact(rows) {
            g.iter_mut().zip(col).for_each(|(a, b)| *a += *b);
        }
    }
}

dispatch! {
    /// t = (1 - tau) t + tau s.
    pub fn lerp<T>(t: &mut [T], s: &[T], tau: T) {
        let keep = T::one() - tau;
        t.iter_mut().zip(s).for_each(|(a, b)| *a = keep * *a + tau * *b);
    }
}

dispatch! {
    /// One Adam step over a tensor; `step` and `eps` already carry the bias corrections.
    pub fn adam<T>(w: &mut [T], g: &[T], m: &mut [T], v: &mut [T], scale: T, b1: T, b2: T, step: T, eps: T) {
        let (c1, c2) = (T::one() - b1, T::one() - b2);
        for (((w, g), m), v) in w.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
            let g = *g * scale;
            *m = b1 * *m + c1 * g;
            *v = b2 * *v + c2 * g * g;
            *w -= step * *m / (v.sqrt() + eps);
        }
    }
}

dispatch! {
    /// out[i] += a[i] * b[i] ... fused forms used by the encoder.
    /// u = g * h + alpha * r.
    pub fn gate_mix<T>(u: &mut [T], g: &[T], h: &[T], r: &[T], alpha: T) {
        for (((u, g), h), r) in u.iter_mut().zip(g).zip(h).zip(r) {
            *u = *g * *h + alpha * *r;
        }
    }
}

dispatch! {
    /// d = s u.
    pub fn scale_into<T>(d: &mut [T], u: &[T], s: T) {
        d.iter_mut().zip(u).for_each(|(d, u)| *d = s * *u);
    }
}

dispatch! {
    /// The encoder's gated product backwards, from du = dL/d(g h + alpha r):
    /// dh = g du through the ReLU of h, and dg = h du through the sigmoid of g.
    pub fn gate_backward<T>(dh: &mut [T], dg: &mut [T], du: &[T], g: &[T], h: &[T]) {
        for ((dh, dg), ((u, g), h)) in dh.iter_mut().zip(dg.iter_mut()).zip(du.iter().zip(g).zip(h)) {
            *dh = if *h > T::zero() { *u * *g } else { T::zero() };
            *dg = *u * *h * *g * (T::one() - *g);
        }
    }
}

dispatch! {
    /// dh = du through the ReLU of h (the encoder without its gate).
    pub fn relu_through<T>(dh: &mut [T], du: &[T], h: &[T]) {
        for (dh, (u, h)) in dh.iter_mut().zip(du.iter().zip(h)) {
            *dh = if *h > T::zero() { *u } else { T::zero() };
        }
    }
}

/// Sum of f(x) over x, in eight lanes: one running sum is a chain of dependent adds
/// that does not vectorise.
#[inline(always)]
fn sum8<T: Real>(x: &[T], f: impl Fn(T) -> T) -> T {
    let mut acc = [T::zero(); 8];
    let chunks = x.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for l in 0..8 {
            acc[l] += f(c[l]);
        }
    }
    acc.iter().copied().sum::<T>() + rest.iter().map(|v| f(*v)).sum::<T>()
}

/// Sum of squares (gradient norms).
#[inline]
pub fn sum_sq<T: Real>(x: &[T]) -> T {
    sum8(x, |v| v * v)
}

mod matvec;
mod narrow;
mod norm;
pub use matvec::gemv;
pub use narrow::{narrow_columns, narrow_t_cols};
pub use norm::{layer_norm, layer_norm_backward, layer_norm_param_grads};
