//! Reverb's `SampleToInsertRatio` rate limiter (Cassirer et al., 2021).
//!
//! With `diff = inserts * spi - samples`, an insert is allowed while
//! `diff + spi <= min_size * spi + error_buffer` (or the table is still filling), and
//! a sample while `size >= min_size` and `diff - 1 >= min_size * spi - error_buffer`.
//! Whatever is not allowed waits: the server holds it back, it never drops it.

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimiterConfig {
    /// Samples per insert: how often each transition is replayed on average.
    pub samples_per_insert: f64,
    /// No sampling before the table holds this many items.
    pub min_size: u64,
    /// Slack, in samples, around the target ratio.
    pub error_buffer: f64,
}

impl Default for LimiterConfig {
    fn default() -> Self {
        LimiterConfig { samples_per_insert: 8.0, min_size: 5_000, error_buffer: 256.0 * 400.0 }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RateLimiter {
    pub cfg: LimiterConfig,
    pub inserts: u64,
    pub samples: u64,
}

impl RateLimiter {
    pub fn new(cfg: LimiterConfig) -> Self {
        RateLimiter { cfg, inserts: 0, samples: 0 }
    }

    fn diff(&self) -> f64 {
        self.inserts as f64 * self.cfg.samples_per_insert - self.samples as f64
    }

    fn max_diff(&self) -> f64 {
        self.cfg.min_size as f64 * self.cfg.samples_per_insert + self.cfg.error_buffer
    }

    fn min_diff(&self) -> f64 {
        self.cfg.min_size as f64 * self.cfg.samples_per_insert - self.cfg.error_buffer
    }

    /// Whether `n` more inserts may go in now, given the table size.
    pub fn can_insert(&self, n: u64, size: u64) -> bool {
        size < self.cfg.min_size || self.diff() + n as f64 * self.cfg.samples_per_insert <= self.max_diff()
    }

    /// Whether `n` samples may be drawn now.
    pub fn can_sample(&self, n: u64, size: u64) -> bool {
        size >= self.cfg.min_size && size > 0 && self.diff() - n as f64 >= self.min_diff()
    }

    pub fn inserted(&mut self, n: u64) {
        self.inserts += n;
    }

    pub fn sampled(&mut self, n: u64) {
        self.samples += n;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holds_the_ratio_within_the_buffer() {
        let mut l = RateLimiter::new(LimiterConfig { samples_per_insert: 4.0, min_size: 10, error_buffer: 8.0 });
        assert!(!l.can_sample(1, 0));
        l.inserted(10);
        // diff = 40; min_diff = 32: eight samples allowed, the ninth must wait.
        assert!(l.can_sample(8, 10));
        assert!(!l.can_sample(9, 10));
        l.sampled(8);
        // diff = 32; max_diff = 48: four inserts allowed (32 + 16 = 48), a fifth waits.
        assert!(l.can_insert(4, 10));
        assert!(!l.can_insert(5, 10));
        // Long run: the realised ratio stays within the buffer of the target.
        for _ in 0..1000 {
            if l.can_insert(1, 100) {
                l.inserted(1);
            }
            while l.can_sample(1, 100) {
                l.sampled(1);
            }
        }
        let ratio = l.samples as f64 / l.inserts as f64;
        assert!((ratio - 4.0).abs() < 0.1, "{ratio}");
    }
}
