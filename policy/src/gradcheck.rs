//! Central finite differences in f64, used by the tests of every layer and loss.

use crate::nn::Params;
use nalgebra::DMatrix;

/// Numerical gradient of `f` at `x`: (f(x + h e_i) - f(x - h e_i)) / 2h for every entry.
pub fn numeric(x: &DMatrix<f64>, h: f64, mut f: impl FnMut(&DMatrix<f64>) -> f64) -> DMatrix<f64> {
    let mut xp = x.clone();
    let mut g = DMatrix::zeros(x.nrows(), x.ncols());
    for i in 0..x.len() {
        let v = xp[i];
        xp[i] = v + h;
        let fp = f(&xp);
        xp[i] = v - h;
        let fm = f(&xp);
        xp[i] = v;
        g[i] = (fp - fm) / (2.0 * h);
    }
    g
}

/// Largest relative error between two gradients, with an absolute floor.
pub fn max_rel_err(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    assert_eq!(a.shape(), b.shape());
    a.iter().zip(b.iter()).map(|(x, y)| (x - y).abs() / (x.abs() + y.abs()).max(1e-4)).fold(0.0, f64::max)
}

/// Checks every parameter of `model`: `analytic` must leave dL/dp in the params'
/// `grad`; `loss` evaluates L. Returns the worst relative error and where.
pub fn check_params<M: Params<f64> + Clone>(
    model: &M,
    h: f64,
    mut loss: impl FnMut(&mut M) -> f64,
    analytic: impl FnOnce(&mut M),
) -> (f64, String) {
    let mut m = model.clone();
    m.zero_grad();
    analytic(&mut m);
    let grads: Vec<(String, DMatrix<f64>)> = m.params().iter().map(|p| (p.name.clone(), p.grad.clone())).collect();
    let mut worst = (0.0, String::new());
    for (k, (name, g)) in grads.iter().enumerate() {
        let base = model.params()[k].value.clone();
        let num = numeric(&base, h, |v| {
            let mut mm = model.clone();
            mm.params_mut()[k].value.copy_from(v);
            loss(&mut mm)
        });
        let e = max_rel_err(g, &num);
        if e > worst.0 {
            worst = (e, name.clone());
        }
    }
    worst
}
