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
                _ => col.iter_mut().zip(b).for_each(|(v, bb)| *v = act.apply(*v + *bb)),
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

/// Multiply-add, fused where the CPU has FMA (chosen per compiled copy: a fused
/// multiply-add without hardware support would be a slow libm call).
pub trait Madd {
    fn madd<T: Real>(a: T, b: T, c: T) -> T;
}
pub struct Fused;
pub struct Unfused;
impl Madd for Fused {
    #[inline(always)]
    fn madd<T: Real>(a: T, b: T, c: T) -> T {
        a.mul_add(b, c)
    }
}
impl Madd for Unfused {
    #[inline(always)]
    fn madd<T: Real>(a: T, b: T, c: T) -> T {
        a * b + c
    }
}

/// y = alpha y + beta op(A) x for a column-major A with `rows` rows: axpy over A's
/// columns (eight per pass over y), or (transposed) dot products with them with 64
/// partial sums. Both walk contiguous memory.
#[inline]
pub fn gemv<T: Real>(y: &mut [T], alpha: T, a: &[T], rows: usize, ta: bool, x: &[T], beta: T) {
    #[cfg(target_arch = "x86_64")]
    {
        if !ta && std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>() && std::is_x86_feature_detected!("avx512f") && y.len() == rows && a.len() == rows * x.len() {
            // SAFETY: T is f32 (checked above), so the casts only rename the type; the
            // CPU has AVX-512F; the shape checks above are what the kernel relies on.
            unsafe {
                let y = std::slice::from_raw_parts_mut(y.as_mut_ptr() as *mut f32, y.len());
                let a = std::slice::from_raw_parts(a.as_ptr() as *const f32, a.len());
                let x = std::slice::from_raw_parts(x.as_ptr() as *const f32, x.len());
                let (alpha, beta) = (*(&alpha as *const T as *const f32), *(&beta as *const T as *const f32));
                avx512_gemv_f32(y, alpha, a, rows, x, beta);
            }
            return;
        }
        #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
        unsafe fn v4<T: Real>(y: &mut [T], alpha: T, a: &[T], rows: usize, ta: bool, x: &[T], beta: T) {
            gemv_imp::<T, Fused>(y, alpha, a, rows, ta, x, beta)
        }
        #[target_feature(enable = "avx2,fma")]
        unsafe fn v3<T: Real>(y: &mut [T], alpha: T, a: &[T], rows: usize, ta: bool, x: &[T], beta: T) {
            gemv_imp::<T, Fused>(y, alpha, a, rows, ta, x, beta)
        }
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports the features v4 is compiled for.
            return unsafe { v4(y, alpha, a, rows, ta, x, beta) };
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: as above, for v3.
            return unsafe { v3(y, alpha, a, rows, ta, x, beta) };
        }
    }
    gemv_imp::<T, Unfused>(y, alpha, a, rows, ta, x, beta)
}

/// y = alpha y + beta A x, column-major A (rows x x.len()), f32 on AVX-512: rows are
/// taken in tiles of 128 held in eight registers across all columns, so that A is
/// read once and y touched once per tile (the batch-1 decision is this product).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn avx512_gemv_f32(y: &mut [f32], alpha: f32, a: &[f32], rows: usize, x: &[f32], beta: f32) {
    use std::arch::x86_64::*;
    let cols = x.len();
    let ap = a.as_ptr();
    let yp = y.as_mut_ptr();
    let (va, vb) = (_mm512_set1_ps(alpha), _mm512_set1_ps(beta));
    let finish = |acc: __m512, at: usize| {
        // SAFETY: callers pass tiles inside y.
        unsafe {
            let old = if alpha == 0.0 { _mm512_setzero_ps() } else { _mm512_mul_ps(va, _mm512_loadu_ps(yp.add(at))) };
            _mm512_storeu_ps(yp.add(at), _mm512_fmadd_ps(acc, vb, old));
        }
    };
    let mut r = 0;
    while r + 128 <= rows {
        let mut acc = [_mm512_setzero_ps(); 8];
        for (k, xk) in x.iter().enumerate() {
            let xv = _mm512_set1_ps(*xk);
            let p = ap.add(k * rows + r);
            for (t, acc_t) in acc.iter_mut().enumerate() {
                *acc_t = _mm512_fmadd_ps(_mm512_loadu_ps(p.add(16 * t)), xv, *acc_t);
            }
        }
        for (t, acc_t) in acc.iter().enumerate() {
            finish(*acc_t, r + 16 * t);
        }
        r += 128;
    }
    while r + 16 <= rows {
        let mut acc = _mm512_setzero_ps();
        for (k, xk) in x.iter().enumerate() {
            acc = _mm512_fmadd_ps(_mm512_loadu_ps(ap.add(k * rows + r)), _mm512_set1_ps(*xk), acc);
        }
        finish(acc, r);
        r += 16;
    }
    for i in r..rows {
        let mut s = 0.0f32;
        for k in 0..cols {
            s = (*ap.add(k * rows + i)).mul_add(x[k], s);
        }
        *yp.add(i) = if alpha == 0.0 { beta * s } else { alpha * *yp.add(i) + beta * s };
    }
}

#[inline(always)]
fn gemv_imp<T: Real, M: Madd>(y: &mut [T], alpha: T, a: &[T], rows: usize, ta: bool, x: &[T], beta: T) {
    if alpha == T::zero() {
        y.iter_mut().for_each(|v| *v = T::zero());
    } else if alpha != T::one() {
        y.iter_mut().for_each(|v| *v *= alpha);
    }
    if ta {
        for (i, yi) in y.iter_mut().enumerate() {
            let col = &a[i * rows..(i + 1) * rows];
            let mut acc = [T::zero(); 64];
            let chunks = col.chunks_exact(64);
            let rest = chunks.remainder();
            for (c, xs) in chunks.zip(x.chunks_exact(64)) {
                for l in 0..64 {
                    acc[l] = M::madd(c[l], xs[l], acc[l]);
                }
            }
            let mut s = acc.iter().copied().sum::<T>();
            for (c, xv) in rest.iter().zip(&x[rows - rest.len()..]) {
                s += *c * *xv;
            }
            *yi += beta * s;
        }
        return;
    }
    let cols = x.len();
    let col = |k: usize| &a[k * rows..(k + 1) * rows];
    let mut k = 0;
    while k + 8 <= cols {
        let s: [T; 8] = std::array::from_fn(|j| beta * x[k + j]);
        // Equal-length slices let the compiler drop the bounds checks and vectorise.
        let n = rows.min(y.len());
        let yv = &mut y[..n];
        let (c0, c1, c2, c3) = (&col(k)[..n], &col(k + 1)[..n], &col(k + 2)[..n], &col(k + 3)[..n]);
        let (c4, c5, c6, c7) = (&col(k + 4)[..n], &col(k + 5)[..n], &col(k + 6)[..n], &col(k + 7)[..n]);
        for i in 0..n {
            let mut v = yv[i];
            v = M::madd(s[0], c0[i], v);
            v = M::madd(s[1], c1[i], v);
            v = M::madd(s[2], c2[i], v);
            v = M::madd(s[3], c3[i], v);
            v = M::madd(s[4], c4[i], v);
            v = M::madd(s[5], c5[i], v);
            v = M::madd(s[6], c6[i], v);
            v = M::madd(s[7], c7[i], v);
            yv[i] = v;
        }
        k += 8;
    }
    for k in k..cols {
        let sk = beta * x[k];
        y.iter_mut().zip(col(k)).for_each(|(yi, c)| *yi = M::madd(sk, *c, *yi));
    }
}

/// Sum of squares (gradient norms).
#[inline]
pub fn sum_sq<T: Real>(x: &[T]) -> T {
    let mut acc = [T::zero(); 8];
    let chunks = x.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for l in 0..8 {
            acc[l] += c[l] * c[l];
        }
    }
    acc.iter().copied().sum::<T>() + rest.iter().map(|v| *v * *v).sum::<T>()
}
