//! Matrix products behind nalgebra types.
//!
//! Activations are `DMatrix` with one column per sample (column-major: each sample is
//! contiguous). Products go to the `gemm` crate (faer's kernels, AVX-512 on this
//! machine class) rather than nalgebra's built-in `matrixmultiply` path: on the learner
//! benchmark's shapes it is measurably faster (see docs/policy.md for the figures,
//! `navrl bench learner --gemm nalgebra` reproduces the comparison). Both stay
//! selectable at run time, and both are single-threaded.

use crate::real::Real;
use nalgebra::DMatrix;
use std::sync::atomic::{AtomicU8, Ordering};

/// Which kernel computes products.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    Gemm = 0,
    Nalgebra = 1,
}

static KERNEL: AtomicU8 = AtomicU8::new(Kernel::Gemm as u8);

/// Selects the product kernel for the whole process (benchmarks compare both).
pub fn set_kernel(k: Kernel) {
    KERNEL.store(k as u8, Ordering::Relaxed);
}

pub fn kernel() -> Kernel {
    if KERNEL.load(Ordering::Relaxed) == Kernel::Nalgebra as u8 { Kernel::Nalgebra } else { Kernel::Gemm }
}

/// `dst = alpha * dst + beta * op(a) * op(b)`, where op transposes when asked.
/// With `alpha == 0` the old contents of `dst` are ignored (they may be garbage).
pub fn matmul<T: Real>(dst: &mut DMatrix<T>, alpha: T, a: &DMatrix<T>, ta: bool, b: &DMatrix<T>, tb: bool, beta: T) {
    matmul_with(kernel(), dst, alpha, a, ta, b, tb, beta)
}

/// `matmul` with an explicit kernel.
#[allow(clippy::too_many_arguments)]
pub fn matmul_with<T: Real>(kern: Kernel, dst: &mut DMatrix<T>, alpha: T, a: &DMatrix<T>, ta: bool, b: &DMatrix<T>, tb: bool, beta: T) {
    let (m, k) = if ta { (a.ncols(), a.nrows()) } else { (a.nrows(), a.ncols()) };
    let (k2, n) = if tb { (b.ncols(), b.nrows()) } else { (b.nrows(), b.ncols()) };
    assert_eq!(k, k2, "inner dimensions");
    assert_eq!((dst.nrows(), dst.ncols()), (m, n), "output shape");
    if m == 0 || n == 0 {
        return;
    }
    if n == 1 && !tb {
        // Matrix-vector product (batch-1 inference): two tight loops over contiguous
        // columns beat any GEMM's packing at this size.
        gemv(dst, alpha, a, ta, b, beta);
        return;
    }
    if kern == Kernel::Gemm {
        // Products with 1 to 8 output rows (the output layers) waste most of a 64-row
        // GEMM tile: dot products instead.
        if !ta && !tb && crate::kernels::narrow_columns(dst.as_mut_slice(), alpha, a.as_slice(), m, b.as_slice(), k, beta) {
            return;
        }
        if m == 1 && !ta && tb {
            // dW of a one-output layer: (dy x^T)^T = x dy, a matrix-vector product.
            crate::kernels::gemv(dst.as_mut_slice(), alpha, b.as_slice(), b.nrows(), false, a.as_slice(), beta);
            return;
        }
    }
    if kern == Kernel::Nalgebra {
        // nalgebra's gemm: dst = beta' * dst + alpha' * op(a) * op(b).
        if alpha == T::zero() {
            dst.fill(T::zero());
        }
        match (ta, tb) {
            (false, false) => dst.gemm(beta, a, b, alpha),
            (true, false) => dst.gemm_tr(beta, a, b, alpha),
            (false, true) => dst.gemm(beta, a, &b.transpose(), alpha),
            (true, true) => dst.gemm_tr(beta, a, &b.transpose(), alpha),
        }
        return;
    }
    // Column-major: element (i, j) sits at i + j * nrows.
    let (a_rs, a_cs) = if ta { (a.nrows() as isize, 1) } else { (1, a.nrows() as isize) };
    let (b_rs, b_cs) = if tb { (b.nrows() as isize, 1) } else { (1, b.nrows() as isize) };
    let dst_cs = dst.nrows() as isize;
    // SAFETY: shapes and strides above describe exactly the three buffers, which do
    // not alias (dst is borrowed mutably, a and b immutably).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            dst_cs,
            1,
            alpha != T::zero(),
            a.as_ptr(),
            a_cs,
            a_rs,
            b.as_ptr(),
            b_cs,
            b_rs,
            alpha,
            beta,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// `dst = a[:, c0 .. c0 + m]^T b` with m = dst's rows: the gradient of a slice of a
/// layer's inputs, without the rest.
pub fn matmul_t_cols<T: Real>(dst: &mut DMatrix<T>, a: &DMatrix<T>, c0: usize, b: &DMatrix<T>) {
    let (m, n, k) = (dst.nrows(), dst.ncols(), a.nrows());
    assert!(c0 + m <= a.ncols() && b.nrows() == k && b.ncols() == n, "matmul_t_cols shapes");
    if m == 0 || n == 0 {
        return;
    }
    if kernel() == Kernel::Gemm && crate::kernels::narrow_t_cols(dst.as_mut_slice(), a.as_slice(), k, c0, m, b.as_slice()) {
        return;
    }
    if kernel() == Kernel::Nalgebra {
        dst.fill(T::zero());
        dst.gemm_tr(T::one(), &a.columns(c0, m), b, T::zero());
        return;
    }
    // SAFETY: columns c0 .. c0 + m of a are k x m contiguous floats from the offset;
    // op(a) is their transpose (row stride k, column stride 1); b and dst are whole
    // column-major matrices of the asserted shapes; dst does not alias a or b.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            m as isize,
            1,
            false,
            a.as_ptr().add(c0 * k),
            1,
            k as isize,
            b.as_ptr(),
            k as isize,
            1,
            T::zero(),
            T::one(),
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// `dst = alpha dst + beta op(a) b` for a single column `b`.
fn gemv<T: Real>(dst: &mut DMatrix<T>, alpha: T, a: &DMatrix<T>, ta: bool, b: &DMatrix<T>, beta: T) {
    let rows = a.nrows();
    crate::kernels::gemv(dst.as_mut_slice(), alpha, a.as_slice(), rows, ta, b.as_slice(), beta);
}

/// Reshapes `m` to `(r, c)`, zeroed, only when its shape differs, keeping its
/// allocation: when the backward passes shared two buffers between layer shapes, a
/// fresh 256 KB allocation per reshape page-faulted in again, a fifth of an update.
#[inline]
pub fn ensure<T: Real>(m: &mut DMatrix<T>, r: usize, c: usize) {
    if m.nrows() != r || m.ncols() != c {
        let mut v: Vec<T> = std::mem::replace(m, DMatrix::zeros(0, 0)).data.into();
        v.clear();
        v.resize(r * c, T::zero());
        *m = DMatrix::from_vec(r, c, v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_kernels_agree_with_naive() {
        let a = DMatrix::<f64>::from_fn(5, 7, |i, j| (i * 7 + j) as f64 * 0.1 - 1.0);
        let b = DMatrix::<f64>::from_fn(7, 3, |i, j| ((i + 2 * j) % 5) as f64 - 2.0);
        let want = &a * &b;
        for k in [Kernel::Gemm, Kernel::Nalgebra] {
            let mut d = DMatrix::from_element(5, 3, 99.0);
            matmul_with(k, &mut d, 0.0, &a, false, &b, false, 1.0);
            assert!((&d - &want).abs().max() < 1e-12, "{k:?}");
            let at = a.transpose();
            let bt = b.transpose();
            let mut d2 = DMatrix::from_element(5, 3, 1.0);
            matmul_with(k, &mut d2, 1.0, &at, true, &bt, true, 2.0);
            let want2 = want.map(|x| 1.0 + 2.0 * x);
            assert!((&d2 - &want2).abs().max() < 1e-12, "{k:?} transposed");
            // Single column: the matrix-vector path.
            let x = DMatrix::from_column_slice(7, 1, b.column(1).as_slice());
            let mut y = DMatrix::from_element(5, 1, 3.0);
            matmul_with(k, &mut y, 0.5, &a, false, &x, false, 2.0);
            let want3 = (&a * &x).map(|v| 1.5 + 2.0 * v);
            assert!((&y - &want3).abs().max() < 1e-12);
            let mut yt = DMatrix::from_element(5, 1, 0.0);
            matmul_with(k, &mut yt, 0.0, &at, true, &x, false, 1.0);
            assert!((&yt - &a * &x).abs().max() < 1e-12);
        }
    }
}
