//! The scalar type of the networks: f32 for training and inference, f64 for the
//! finite-difference gradient checks, through one generic code path.

use nalgebra::RealField;

pub trait Real: RealField + Copy + Default + std::iter::Sum + 'static {
    fn f(x: f64) -> Self;
    fn to_f64(self) -> f64;
    fn to_f32(self) -> f32;
    fn of_f32(x: f32) -> Self;
    /// e^x; for f32 a branch-free polynomial (max relative error about 2e-7) that the
    /// compiler can vectorise, for f64 the exact libm value (gradient checks).
    fn exp_fast(self) -> Self;
}

impl Real for f32 {
    #[inline(always)]
    fn exp_fast(self) -> Self {
        exp_f32(self)
    }
    #[inline]
    fn f(x: f64) -> Self {
        x as f32
    }
    #[inline]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline]
    fn to_f32(self) -> f32 {
        self
    }
    #[inline]
    fn of_f32(x: f32) -> Self {
        x
    }
}

impl Real for f64 {
    #[inline(always)]
    fn exp_fast(self) -> Self {
        self.exp()
    }
    #[inline]
    fn f(x: f64) -> Self {
        x
    }
    #[inline]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline]
    fn to_f32(self) -> f32 {
        self as f32
    }
    #[inline]
    fn of_f32(x: f32) -> Self {
        x as f64
    }
}

/// exp(x) = 2^n e^r with n = round(x / ln 2), |r| <= ln 2 / 2, e^r by a degree-6
/// Taylor polynomial (Horner), 2^n by building the float's exponent bits.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    // Round to nearest even by adding and removing 1.5 * 2^23 (exact for |y| < 2^22):
    // `round_ties_even` is a call to libm's rintf on the x86-64 baseline (no SSE4.1),
    // which kept this loop from vectorising and cost 11 % of an update at H = 64.
    const SHIFT: f32 = 12_582_912.0;
    let n = (x * std::f32::consts::LOG2_E + SHIFT) - SHIFT;
    // Cody-Waite split of ln 2 keeps r accurate.
    let r = x - n * 0.693_145_75 - n * 1.428_606_8e-6;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    let bits = ((n as i32 + 127) as u32) << 23;
    p * f32::from_bits(bits)
}

#[cfg(test)]
mod tests {
    #[test]
    fn fast_exp_is_accurate() {
        let mut worst = 0.0f64;
        let mut x = -80.0f32;
        while x < 80.0 {
            let e = (super::exp_f32(x) as f64 - (x as f64).exp()).abs() / (x as f64).exp();
            worst = worst.max(e);
            x += 0.0137;
        }
        assert!(worst < 5e-7, "relative error {worst}");
        for y in [-126.5f32, -2.5, -1.5, -0.5, 0.49999997, 0.5, 1.5, 2.5, 127.5] {
            let n = (y + 12_582_912.0) - 12_582_912.0;
            assert_eq!(n, y.round_ties_even(), "{y}");
        }
    }
}
