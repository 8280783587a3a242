//! Running normalisation of eq. 2: s^ = (s - mu) / (sigma + eps), per feature of s_t,
//! applied to both halves of the stacked state, then clipped to +-`clip`.
//!
//! Statistics are merged batch by batch (Chan et al.'s parallel variance), in f64.
//! The learner updates them from the states it trains on and ships them inside every
//! weights message; consumers (workers, evaluation, the robot) only apply them.

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    pub count: f64,
    pub mean: Vec<f64>,
    /// Sum of squared deviations.
    pub m2: Vec<f64>,
    pub eps: f32,
    pub clip: f32,
    /// Cached f32 mean and 1 / (sigma + eps), refreshed by every update.
    #[serde(skip)]
    cache: (Vec<f32>, Vec<f32>),
}

impl Normalizer {
    pub fn new(dim: usize) -> Self {
        let mut n = Normalizer { count: 0.0, mean: vec![0.0; dim], m2: vec![0.0; dim], eps: 1e-2, clip: 5.0, cache: (vec![], vec![]) };
        n.refresh();
        n
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Standard deviation of feature i (1 before any data).
    pub fn std(&self, i: usize) -> f64 {
        if self.count < 2.0 { 1.0 } else { (self.m2[i] / self.count).sqrt() }
    }

    /// Merges a batch of states, each `dim` long, laid end to end.
    pub fn update(&mut self, states: &[f32]) {
        let d = self.dim();
        let n = states.len() / d;
        if n == 0 {
            return;
        }
        // Two passes over contiguous rows: batch mean, then squared deviations.
        let mut bm = vec![0.0f64; d];
        for row in states.chunks_exact(d) {
            bm.iter_mut().zip(row).for_each(|(m, v)| *m += *v as f64);
        }
        bm.iter_mut().for_each(|m| *m /= n as f64);
        let mut s2 = vec![0.0f64; d];
        for row in states.chunks_exact(d) {
            s2.iter_mut().zip(row).zip(&bm).for_each(|((s, v), m)| {
                let e = *v as f64 - *m;
                *s += e * e;
            });
        }
        let (na, nb) = (self.count, n as f64);
        let tot = na + nb;
        for i in 0..d {
            let delta = bm[i] - self.mean[i];
            self.mean[i] += delta * nb / tot;
            self.m2[i] += s2[i] + delta * delta * na * nb / tot;
        }
        self.count = tot;
        self.refresh();
    }

    /// Rebuilds the f32 cache (after deserialising or editing the statistics).
    pub fn refresh(&mut self) {
        let d = self.dim();
        self.cache.0 = self.mean.iter().map(|m| *m as f32).collect();
        self.cache.1 = (0..d).map(|i| 1.0 / (self.std(i) as f32 + self.eps)).collect();
    }

    /// Normalises a stacked state (any whole number of s_t blocks). No allocation.
    pub fn apply(&self, x: &[f32], out: &mut [f32]) {
        let d = self.dim();
        let (mu, inv, c) = (&self.cache.0[..], &self.cache.1[..], self.clip);
        for (o, v) in out.chunks_exact_mut(d).zip(x.chunks_exact(d)) {
            for i in 0..d {
                o[i] = ((v[i] - mu[i]) * inv[i]).clamp(-c, c);
            }
        }
    }

    pub fn is_finite(&self) -> bool {
        self.count.is_finite() && self.mean.iter().chain(&self.m2).all(|v| v.is_finite()) && self.m2.iter().all(|v| *v >= 0.0)
    }

    /// Everything `apply` relies on: finite statistics, a count >= 0, and a positive,
    /// finite `eps` and `clip` (a negative clip would make the clamp panic).
    pub fn check(&self) -> Result<(), String> {
        if !self.is_finite() || self.count < 0.0 {
            return Err("statistics are not finite (or a negative count or variance)".into());
        }
        if !(self.eps.is_finite() && self.eps > 0.0) {
            return Err(format!("eps {} must be positive and finite", self.eps));
        }
        if !(self.clip.is_finite() && self.clip > 0.0) {
            return Err(format!("clip {} must be positive and finite", self.clip));
        }
        if self.m2.len() != self.mean.len() {
            return Err(format!("{} means but {} variances", self.mean.len(), self.m2.len()));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batched_merge_equals_two_pass() {
        let data: Vec<f32> = (0..300).map(|i| ((i * 37) % 101) as f32 * 0.1 + (i % 3) as f32).collect();
        let mut n = Normalizer::new(3);
        n.update(&data[..90]);
        n.update(&data[90..]);
        for i in 0..3 {
            let col: Vec<f64> = data.iter().skip(i).step_by(3).map(|v| *v as f64).collect();
            let m = col.iter().sum::<f64>() / col.len() as f64;
            let var = col.iter().map(|v| (v - m).powi(2)).sum::<f64>() / col.len() as f64;
            assert!((n.mean[i] - m).abs() < 1e-9 && (n.std(i) - var.sqrt()).abs() < 1e-9);
        }
        let mut out = vec![0.0; 6];
        n.apply(&data[..6], &mut out);
        let want = ((data[4] as f64 - n.mean[1]) / (n.std(1) + 1e-2)) as f32;
        assert!((out[4] - want).abs() < 1e-5);
    }
}
