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

/// Y = alpha Y + beta A B for f32 on AVX-512 when A (rows x k) has 1, 2, 4 or 8 rows
/// (the output layers): each Y entry is a dot product of a row of A with a column
/// of B (k x n), as `dots_f32` computes them. A 64-row GEMM tile would be mostly
/// padding. Returns false, doing nothing, when it does not apply.
pub fn narrow_columns<T: Real>(y: &mut [T], alpha: T, a: &[T], rows: usize, b: &[T], k: usize, beta: T) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        const ROOM: usize = 2048;
        if matches!(rows, 1 | 2 | 4 | 8) && k > 0 && rows * k <= ROOM && std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>() && std::is_x86_feature_detected!("avx512f") && a.len() == rows * k && y.len() * k == b.len() * rows {
            // SAFETY: T is f32 (checked above), so the casts only rename the type; the
            // CPU has AVX-512F; the shapes are checked above.
            unsafe {
                let y = std::slice::from_raw_parts_mut(y.as_mut_ptr() as *mut f32, y.len());
                let a = std::slice::from_raw_parts(a.as_ptr() as *const f32, a.len());
                let b = std::slice::from_raw_parts(b.as_ptr() as *const f32, b.len());
                let (alpha, beta) = (*(&alpha as *const T as *const f32), *(&beta as *const T as *const f32));
                // A's rows, made contiguous (A is column-major).
                let mut w = [0.0f32; ROOM];
                for (c, col) in a.chunks_exact(rows).enumerate() {
                    for (r, v) in col.iter().enumerate() {
                        w[r * k + c] = *v;
                    }
                }
                dots_f32(y, rows, alpha, beta, &w[..rows * k], k, b);
            }
            return true;
        }
    }
    let _ = (y, alpha, a, rows, b, k, beta);
    false
}

/// Y = A[:, c0 .. c0 + m]^T B for f32 on AVX-512 and m of 1, 2, 4 or 8 (the critic's
/// gradient in its action inputs): A's columns are already contiguous rows of the
/// transpose. Returns false, doing nothing, when it does not apply.
pub fn narrow_t_cols<T: Real>(y: &mut [T], a: &[T], k: usize, c0: usize, m: usize, b: &[T]) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        if matches!(m, 1 | 2 | 4 | 8) && k > 0 && std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>() && std::is_x86_feature_detected!("avx512f") && (c0 + m) * k <= a.len() && y.len() * k == b.len() * m {
            // SAFETY: as in `narrow_columns`.
            unsafe {
                let y = std::slice::from_raw_parts_mut(y.as_mut_ptr() as *mut f32, y.len());
                let a = std::slice::from_raw_parts(a.as_ptr() as *const f32, a.len());
                let b = std::slice::from_raw_parts(b.as_ptr() as *const f32, b.len());
                dots_f32(y, m, 0.0, 1.0, &a[c0 * k..(c0 + m) * k], k, b);
            }
            return true;
        }
    }
    let _ = (y, a, k, c0, m, b);
    false
}

/// y[r, j] = alpha y[r, j] + beta w_r . x_j: m rows of w (row-major, k each) against the
/// columns of x (k x n); y is m x n column-major. 8 / m columns at a time, so that
/// eight independent sums hide the FMA latency and each x vector serves every row.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn dots_f32(y: &mut [f32], m: usize, alpha: f32, beta: f32, w: &[f32], k: usize, x: &[f32]) {
    match m {
        1 => dots_tile::<1, 8>(y, alpha, beta, w, k, x),
        2 => dots_tile::<2, 4>(y, alpha, beta, w, k, x),
        4 => dots_tile::<4, 2>(y, alpha, beta, w, k, x),
        _ => dots_tile::<8, 1>(y, alpha, beta, w, k, x),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn dots_tile<const M: usize, const C: usize>(y: &mut [f32], alpha: f32, beta: f32, w: &[f32], k: usize, x: &[f32]) {
    use std::arch::x86_64::*;
    let n = x.len() / k;
    let kv = k - k % 16;
    let tail = ((1u32 << (k % 16)) - 1) as __mmask16;
    let (wp, xp) = (w.as_ptr(), x.as_ptr());
    let store = |y: &mut [f32], at: usize, acc: __m512| {
        let d = _mm512_reduce_add_ps(acc);
        y[at] = if alpha == 0.0 { beta * d } else { alpha * y[at] + beta * d };
    };
    let mut j = 0;
    while j + C <= n {
        let mut acc = [[_mm512_setzero_ps(); C]; M];
        let mut kk = 0;
        while kk < k {
            let full = kk < kv;
            // SAFETY: kk < k, and past kv the tail mask keeps the loads inside each
            // row of w and column of x.
            let load = |p: *const f32| unsafe { if full { _mm512_loadu_ps(p) } else { _mm512_maskz_loadu_ps(tail, p) } };
            let xv: [__m512; C] = std::array::from_fn(|c| load(xp.add((j + c) * k + kk)));
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let wv = load(wp.add(r * k + kk));
                for (c, acc_rc) in acc_r.iter_mut().enumerate() {
                    *acc_rc = _mm512_fmadd_ps(wv, xv[c], *acc_rc);
                }
            }
            kk += 16;
        }
        for (r, acc_r) in acc.iter().enumerate() {
            for (c, acc_rc) in acc_r.iter().enumerate() {
                store(y, (j + c) * M + r, *acc_rc);
            }
        }
        j += C;
    }
    for j in j..n {
        for r in 0..M {
            let mut acc = _mm512_setzero_ps();
            let mut kk = 0;
            while kk < k {
                let mk = if kk < kv { 0xffff } else { tail };
                acc = _mm512_fmadd_ps(_mm512_maskz_loadu_ps(mk, wp.add(r * k + kk)), _mm512_maskz_loadu_ps(mk, xp.add(j * k + kk)), acc);
                kk += 16;
            }
            store(y, j * M + r, acc);
        }
    }
}

/// y = alpha y + beta A x, column-major A (rows x x.len()), f32 on AVX-512.
///
/// Rows are taken in tiles of 8 vectors (128 rows) held in registers across all
/// columns, so that A is read once and y touched once per tile (the batch-1 decision
/// is this product, and A streams from L2). Loads are aligned to the 64-byte line:
/// a weight matrix from the allocator is usually 16 bytes off, and split-line loads
/// made the 256 x 256 layer 1.8x slower (3.7 vs 2.05 us). When `rows` is a multiple
/// of 16 every column has the same misalignment `m`, so the vectors are shifted by
/// `m` rows, with the first and last masked. Within a lane the sum still runs over
/// the columns in order: the result does not depend on the alignment.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn avx512_gemv_f32(y: &mut [f32], alpha: f32, a: &[f32], rows: usize, x: &[f32], beta: f32) {
    use std::arch::x86_64::*;
    if rows == 0 {
        return;
    }
    if matches!(rows, 1 | 2 | 4 | 8) {
        return narrow_gemv(y, alpha, a, rows, x, beta);
    }
    let ap = a.as_ptr();
    let yp = y.as_mut_ptr();
    let (va, vb) = (_mm512_set1_ps(alpha), _mm512_set1_ps(beta));
    // Lane l of vector j holds row 16 j - shift + l.
    let shift = if rows % 16 == 0 { (ap as usize / 4) % 16 } else { 0 };
    let full = rows - rows % 16;
    let nvec = full / 16 + (shift > 0) as usize;
    let mask = |j: usize| -> __mmask16 {
        let mut k: u32 = 0xffff;
        if j == 0 {
            k &= 0xffff << shift;
        }
        if shift > 0 && j == nvec - 1 {
            k &= (1 << shift) - 1;
        }
        k as __mmask16
    };
    // Row offset of vector j (one before the rows when shifted: only masked lanes).
    let at = |j: usize| (16 * j) as isize - shift as isize;
    let finish = |acc: __m512, j: usize| {
        let (k, p) = (mask(j), yp.wrapping_offset(at(j)));
        // SAFETY: the mask keeps every touched lane inside y.
        unsafe {
            let old = if alpha == 0.0 { _mm512_setzero_ps() } else { _mm512_mul_ps(va, _mm512_maskz_loadu_ps(k, p)) };
            _mm512_mask_storeu_ps(p, k, _mm512_fmadd_ps(acc, vb, old));
        }
    };
    // Columns with x[k] = 0 add nothing (the weights are finite): after a ReLU about
    // half the hidden units are 0, and skipping their columns skips that share of
    // the weights streamed from L2. The list is built without branches.
    let mut idx = [0u32; 512];
    let ks = (x.len() <= idx.len()).then(|| {
        let mut n = 0;
        for (k, v) in x.iter().enumerate() {
            idx[n] = k as u32;
            n += (*v != 0.0) as usize;
        }
        &idx[..n]
    });
    // Tiles of at most 10 vectors, evened out (17 shifted vectors go 9 + 8: a lone
    // last vector would be one FMA chain, latency-bound).
    let tiles = nvec.div_ceil(10);
    let mut j = 0;
    for t in 0..tiles {
        let n = nvec / tiles + (t < nvec % tiles) as usize;
        match n {
            1 => tile::<1, 4>(ap, rows, x, ks, j, &mask, &at, &finish),
            2 => tile::<2, 4>(ap, rows, x, ks, j, &mask, &at, &finish),
            3 => tile::<3, 4>(ap, rows, x, ks, j, &mask, &at, &finish),
            4 => tile::<4, 2>(ap, rows, x, ks, j, &mask, &at, &finish),
            5 => tile::<5, 2>(ap, rows, x, ks, j, &mask, &at, &finish),
            6 => tile::<6, 2>(ap, rows, x, ks, j, &mask, &at, &finish),
            7 => tile::<7, 2>(ap, rows, x, ks, j, &mask, &at, &finish),
            8 => tile::<8, 1>(ap, rows, x, ks, j, &mask, &at, &finish),
            9 => tile::<9, 1>(ap, rows, x, ks, j, &mask, &at, &finish),
            _ => tile::<10, 1>(ap, rows, x, ks, j, &mask, &at, &finish),
        }
        j += n;
    }
    let rest = rows - full;
    if rest > 0 {
        // The last rows % 16 rows (the 2-row output layer): one masked vector per
        // column, four partial sums over the columns to hide the FMA latency.
        let k = ((1u32 << rest) - 1) as __mmask16;
        let mut acc = [_mm512_setzero_ps(); 4];
        let col = |c: usize| _mm512_maskz_loadu_ps(k, ap.add(c * rows + full));
        let quads = x.chunks_exact(4);
        let tail = quads.remainder();
        for (q, xq) in quads.enumerate() {
            for (t, acc_t) in acc.iter_mut().enumerate() {
                *acc_t = _mm512_fmadd_ps(col(4 * q + t), _mm512_set1_ps(xq[t]), *acc_t);
            }
        }
        for (t, xc) in tail.iter().enumerate() {
            acc[t] = _mm512_fmadd_ps(col(x.len() - tail.len() + t), _mm512_set1_ps(*xc), acc[t]);
        }
        let s = _mm512_add_ps(_mm512_add_ps(acc[0], acc[1]), _mm512_add_ps(acc[2], acc[3]));
        let p = yp.add(full);
        let old = if alpha == 0.0 { _mm512_setzero_ps() } else { _mm512_mul_ps(va, _mm512_maskz_loadu_ps(k, p)) };
        _mm512_mask_storeu_ps(p, k, _mm512_fmadd_ps(s, vb, old));
    }
}

/// The same product for 1, 2, 4 or 8 rows (the actor's output layers): A is read
/// as one flat run of 16-float vectors, each covering 16 / rows whole columns, and
/// multiplied by x spread to match (lane l takes x[l / rows]); lanes l and l + rows
/// belong to the same row and are added at the end. Per-column vectors would load
/// mostly masked-off lanes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn narrow_gemv(y: &mut [f32], alpha: f32, a: &[f32], rows: usize, x: &[f32], beta: f32) {
    use std::arch::x86_64::*;
    let per = 16 / rows;
    let iota = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    let idx = _mm512_srlv_epi32(iota, _mm512_set1_epi32(rows.trailing_zeros() as i32));
    let lanes = |n: usize| ((1u32 << n.min(16)) - 1) as __mmask16;
    let chunk = |c: usize| {
        // SAFETY: the masks keep the loads inside A (rows * cols floats) and x.
        unsafe {
            let col = c * per;
            let xs = _mm512_maskz_loadu_ps(lanes(x.len() - col), x.as_ptr().add(col));
            let av = _mm512_maskz_loadu_ps(lanes(a.len() - 16 * c), a.as_ptr().add(16 * c));
            (av, _mm512_permutexvar_ps(idx, xs))
        }
    };
    let chunks = a.len().div_ceil(16);
    let mut acc = [_mm512_setzero_ps(); 4];
    let whole = chunks - chunks % 4;
    for c in (0..whole).step_by(4) {
        for (t, acc_t) in acc.iter_mut().enumerate() {
            let (av, xv) = chunk(c + t);
            *acc_t = _mm512_fmadd_ps(av, xv, *acc_t);
        }
    }
    for (t, c) in (whole..chunks).enumerate() {
        let (av, xv) = chunk(c);
        acc[t] = _mm512_fmadd_ps(av, xv, acc[t]);
    }
    let mut lanes_out = [0.0f32; 16];
    _mm512_storeu_ps(lanes_out.as_mut_ptr(), _mm512_add_ps(_mm512_add_ps(acc[0], acc[1]), _mm512_add_ps(acc[2], acc[3])));
    for (i, yi) in y.iter_mut().enumerate().take(rows) {
        let dot: f32 = lanes_out.iter().skip(i).step_by(rows).sum();
        *yi = if alpha == 0.0 { beta * dot } else { alpha * *yi + beta * dot };
    }
}

/// N vectors of rows, starting at vector j, summed over all columns of A and
/// handed to `finish`. Narrow tiles keep S sets of partial sums over interleaved
/// columns: one chain of dependent FMAs per register would be latency-bound (the
/// encoder's 32-row products).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn tile<const N: usize, const S: usize>(
    ap: *const f32,
    rows: usize,
    x: &[f32],
    ks: Option<&[u32]>,
    j: usize,
    mask: &impl Fn(usize) -> std::arch::x86_64::__mmask16,
    at: &impl Fn(usize) -> isize,
    finish: &impl Fn(std::arch::x86_64::__m512, usize),
) {
    use std::arch::x86_64::*;
    // Only the column's first and last vectors are partial: two masks, so that the
    // compiler keeps them in mask registers.
    let (m0, m1) = (mask(j), mask(j + N - 1));
    let mut acc = [[_mm512_setzero_ps(); N]; S];
    let column = |acc: &mut [__m512; N], k: usize| {
        let xv = _mm512_set1_ps(x[k]);
        let p = ap.wrapping_add(k * rows).wrapping_offset(at(j));
        for (t, acc_t) in acc.iter_mut().enumerate() {
            let q = p.wrapping_add(16 * t);
            // SAFETY: the masks keep every loaded lane inside A (see the caller);
            // interior vectors lie wholly inside it.
            let v = unsafe {
                if t == 0 {
                    _mm512_maskz_loadu_ps(m0, q)
                } else if t == N - 1 {
                    _mm512_maskz_loadu_ps(m1, q)
                } else {
                    _mm512_loadu_ps(q)
                }
            };
            *acc_t = _mm512_fmadd_ps(v, xv, *acc_t);
        }
    };
    // The columns to sum: all, or the listed ones (those with x[k] != 0).
    let count = ks.map_or(x.len(), |ks| ks.len());
    let kth = |i: usize| ks.map_or(i, |ks| ks[i] as usize);
    let whole = count - count % S;
    for i in (0..whole).step_by(S) {
        for (s, acc_s) in acc.iter_mut().enumerate() {
            column(acc_s, kth(i + s));
        }
    }
    for (s, i) in (whole..count).enumerate() {
        column(&mut acc[s], kth(i));
    }
    for t in 0..N {
        let mut sum = acc[0][t];
        for acc_s in &acc[1..] {
            sum = _mm512_add_ps(sum, acc_s[t]);
        }
        finish(sum, j + t);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The f32 matrix-vector product at every misalignment, for the row counts the
    /// networks use and the awkward ones, against an f64 reference.
    #[test]
    fn gemv_f32_matches_reference_at_every_alignment() {
        for rows in [1usize, 2, 4, 5, 8, 16, 17, 32, 48, 130, 144, 256] {
            for cols in [1usize, 3, 8, 9, 72, 255, 256] {
                let big: Vec<f32> = (0..rows * cols + 16).map(|i| ((i * 37 % 101) as f32 - 50.0) * 0.01).collect();
                // Zeros at a third of the columns and more: the kernel skips them.
                let x: Vec<f32> = (0..cols).map(|i| if i % 3 == 1 { 0.0 } else { ((i * 13 % 7) as f32 - 3.0) * 0.25 }).collect();
                for off in 0..16 {
                    let a = &big[off..off + rows * cols];
                    for (alpha, beta) in [(0.0f32, 1.0f32), (1.0, 1.0), (0.5, -2.0)] {
                        let y0: Vec<f32> = (0..rows).map(|i| i as f32 * 0.5 - 1.0).collect();
                        let mut y = if alpha == 0.0 { vec![f32::NAN; rows] } else { y0.clone() };
                        gemv(&mut y, alpha, a, rows, false, &x, beta);
                        for i in 0..rows {
                            let dot: f64 = (0..cols).map(|k| a[k * rows + i] as f64 * x[k] as f64).sum();
                            let want = if alpha == 0.0 { beta as f64 * dot } else { alpha as f64 * y0[i] as f64 + beta as f64 * dot };
                            assert!((y[i] as f64 - want).abs() < 1e-4 * (1.0 + want.abs()), "rows {rows} cols {cols} off {off} alpha {alpha}: y[{i}] {} vs {want}", y[i]);
                        }
                    }
                }
            }
        }
    }

    /// The narrow products of the output layers against an f64 reference: Y = alpha Y
    /// + beta A B, and Y = A[:, c0..c0 + m]^T B.
    #[test]
    fn narrow_products_match_reference() {
        let detected = cfg!(target_arch = "x86_64") && std::is_x86_feature_detected!("avx512f");
        for rows in [1usize, 2, 3, 4, 8] {
            for k in [1usize, 5, 16, 33, 256] {
                for n in [1usize, 3, 9, 256] {
                    let a: Vec<f32> = (0..rows * k).map(|i| ((i * 31 % 17) as f32 - 8.0) * 0.1).collect();
                    let b: Vec<f32> = (0..k * n).map(|i| ((i * 7 % 23) as f32 - 11.0) * 0.05).collect();
                    let dot = |r: usize, j: usize| (0..k).map(|c| a[c * rows + r] as f64 * b[j * k + c] as f64).sum::<f64>();
                    for (alpha, beta) in [(0.0f32, 1.0f32), (0.5, -2.0)] {
                        let y0: Vec<f32> = (0..rows * n).map(|i| i as f32 * 0.01).collect();
                        let mut y = if alpha == 0.0 { vec![f32::NAN; rows * n] } else { y0.clone() };
                        let done = narrow_columns(&mut y, alpha, &a, rows, &b, k, beta);
                        assert_eq!(done, detected && rows != 3, "rows {rows}");
                        if !done {
                            continue;
                        }
                        for j in 0..n {
                            for r in 0..rows {
                                let want = if alpha == 0.0 { 0.0 } else { alpha as f64 * y0[j * rows + r] as f64 } + beta as f64 * dot(r, j);
                                let got = y[j * rows + r] as f64;
                                assert!((got - want).abs() < 1e-4 * (1.0 + want.abs()), "rows {rows} k {k} n {n}: {got} vs {want}");
                            }
                        }
                    }
                    // A as (k x cols) column-major; columns c0 .. c0 + m transposed.
                    let cols = rows + 2;
                    let at: Vec<f32> = (0..k * cols).map(|i| ((i * 13 % 19) as f32 - 9.0) * 0.1).collect();
                    let mut y = vec![f32::NAN; rows * n];
                    if narrow_t_cols(&mut y, &at, k, 1, rows, &b) {
                        for j in 0..n {
                            for r in 0..rows {
                                let want: f64 = (0..k).map(|c| at[(1 + r) * k + c] as f64 * b[j * k + c] as f64).sum();
                                assert!((y[j * rows + r] as f64 - want).abs() < 1e-4 * (1.0 + want.abs()));
                            }
                        }
                    } else {
                        assert!(!detected || rows == 3);
                    }
                }
            }
        }
    }
}
