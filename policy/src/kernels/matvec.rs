//! Matrix-vector products and the narrow products of the output layers: the batch-1
//! decision's kernels (`gemv`) and the learner's products with 1 to 8 output rows,
//! which a 64-row GEMM tile would mostly pad.

use crate::real::Real;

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

/// y = alpha y + beta A x, column-major A (rows x x.len()), f32 on AVX-512.
///
/// Rows are taken in tiles of up to 10 vectors (160 rows) held in registers across
/// all columns, so that A is read once and y touched once per tile (the batch-1
/// decision is this product, and A streams from L2); columns whose x is 0 are skipped. Loads are aligned to the 64-byte line:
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
        return super::narrow::narrow_gemv(y, alpha, a, rows, x, beta);
    }
    let ap = a.as_ptr();
    let yp = y.as_mut_ptr();
    let (va, vb) = (_mm512_set1_ps(alpha), _mm512_set1_ps(beta));
    // Lane l of vector j holds row 16 j - shift + l.
    let shift = if rows.is_multiple_of(16) { (ap as usize / 4) % 16 } else { 0 };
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

/// N vectors of rows, starting at vector j, summed over all columns of A and
/// handed to `finish`. Narrow tiles keep S sets of partial sums over interleaved
/// columns: one chain of dependent FMAs per register would be latency-bound (the
/// encoder's 32-row products).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
#[allow(clippy::too_many_arguments)]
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
}
