//! Products with 1 to 8 output rows, which a 64-row GEMM tile would mostly pad: the
//! output layers' forward products and the critic's gradient in its action inputs
//! (`narrow_columns`, `narrow_t_cols`, both dot products), and the batch-1 product of
//! an output layer (`narrow_gemv`).

use crate::real::Real;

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

/// The same product for 1, 2, 4 or 8 rows (the actor's output layers): A is read
/// as one flat run of 16-float vectors, each covering 16 / rows whole columns, and
/// multiplied by x spread to match (lane l takes x[l / rows]); lanes l and l + rows
/// belong to the same row and are added at the end. Per-column vectors would load
/// mostly masked-off lanes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn narrow_gemv(y: &mut [f32], alpha: f32, a: &[f32], rows: usize, x: &[f32], beta: f32) {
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

#[cfg(test)]
mod tests {
    use super::*;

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
