//! What `navrl robot` measures about itself: latencies over a window of recent
//! decisions (and their maxima over the whole run), stops by reason, refusals.

use std::collections::{BTreeMap, VecDeque};

/// Recent samples for percentiles, plus the run's maximum.
#[derive(Clone, Debug, Default)]
pub struct Window {
    recent: VecDeque<f32>,
    max: f32,
    count: u64,
}

const WINDOW: usize = 4096;

impl Window {
    pub fn push(&mut self, x: f32) {
        if self.recent.len() == WINDOW {
            self.recent.pop_front();
        }
        self.recent.push_back(x);
        self.max = self.max.max(x);
        self.count += 1;
    }

    /// p50, p99 of the window and the run's max (0 when empty).
    pub fn summary(&self) -> (f32, f32, f32) {
        if self.recent.is_empty() {
            return (0.0, 0.0, 0.0);
        }
        let mut v: Vec<f32> = self.recent.iter().copied().collect();
        v.sort_by(f32::total_cmp);
        let q = |p: f64| v[((v.len() as f64 * p) as usize).min(v.len() - 1)];
        (q(0.5), q(0.99), self.max)
    }

    pub fn count(&self) -> u64 {
        self.count
    }
}

/// Counters the control loop, the watchdog and the installer share (behind a mutex).
#[derive(Clone, Debug, Default)]
pub struct RobotCounters {
    pub loop_us: Window,
    pub decide_us: Window,
    pub commands: u64,
    pub stops: BTreeMap<&'static str, u64>,
    /// Decisions whose action the shield replaced.
    pub shield_replaced: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_and_max() {
        let mut w = Window::default();
        assert_eq!(w.summary(), (0.0, 0.0, 0.0));
        for i in 0..10_000 {
            w.push((i % 100) as f32);
        }
        w.push(1e6);
        let (p50, p99, max) = w.summary();
        assert!((45.0..=55.0).contains(&p50) && p99 >= 98.0 && max == 1e6, "{p50} {p99} {max}");
        assert_eq!(w.count(), 10_001);
    }
}
