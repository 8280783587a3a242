//! What the learner hears from the rollout workers' stats.
//!
//! - Their finished episodes, which `eval_every_episodes` counts: a learner on its own
//!   machine has no other way to know them.
//! - The training episodes' recent success and return, for train.csv and TensorBoard:
//!   beside the evaluations, they show how the exploring policy (and the curriculum's
//!   easier goals) is doing.
//!
//! Stats are not signed, so a report is kept only if it is self-consistent, and the
//! number of workers remembered is bounded: a peer that invents ids evicts only the
//! longest silent ones.

use navrl_proto::WorkerStats;
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Workers remembered at most.
pub const MAX_WORKERS: usize = 4096;
/// More episodes than any worker could finish: with [`MAX_WORKERS`], their sum cannot
/// saturate, which would make every episode cadence due at once.
pub const MAX_EPISODES: u64 = 1 << 40;
/// A worker silent for longer no longer counts towards the recent success.
pub const FRESH: Duration = Duration::from_secs(10);

struct Heard {
    at: Instant,
    episodes: u64,
    success: f32,
    ret: f32,
}

#[derive(Default)]
pub struct WorkerTally {
    heard: HashMap<String, Heard>,
}

impl WorkerTally {
    /// Takes a worker's report, or says why it is not plausible (nothing is changed then).
    pub fn hear(&mut self, w: &WorkerStats, now: Instant) -> Result<(), String> {
        if !(0.0..=1.0).contains(&w.success_rate) {
            return Err(format!("worker {}: success rate {} is not in [0, 1]", w.worker, w.success_rate));
        }
        if !w.mean_return.is_finite() {
            return Err(format!("worker {}: mean return {} is not finite", w.worker, w.mean_return));
        }
        if w.episodes > w.env_steps || w.episodes > MAX_EPISODES {
            return Err(format!("worker {}: {} episodes in {} env steps", w.worker, w.episodes, w.env_steps));
        }
        if !self.heard.contains_key(&w.worker) && self.heard.len() >= MAX_WORKERS {
            if let Some(stalest) = self.heard.iter().min_by_key(|(_, h)| h.at).map(|(id, _)| id.clone()) {
                self.heard.remove(&stalest);
            }
        }
        self.heard.insert(w.worker.clone(), Heard { at: now, episodes: w.episodes, success: w.success_rate, ret: w.mean_return });
        Ok(())
    }

    /// Episodes finished, summed over the workers remembered.
    pub fn episodes(&self) -> u64 {
        self.heard.values().fold(0u64, |s, h| s.saturating_add(h.episodes))
    }

    /// Mean recent success and return over the workers heard within [`FRESH`] that have
    /// finished an episode; `None` if there are none.
    pub fn recent(&self, now: Instant) -> Option<(f32, f32)> {
        let live: Vec<&Heard> = self.heard.values().filter(|h| h.episodes > 0 && now.saturating_duration_since(h.at) <= FRESH).collect();
        let n = live.len() as f32;
        (!live.is_empty()).then(|| (live.iter().map(|h| h.success).sum::<f32>() / n, live.iter().map(|h| h.ret).sum::<f32>() / n))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(id: &str, env_steps: u64, episodes: u64, success: f32, ret: f32) -> WorkerStats {
        WorkerStats { worker: id.into(), env_steps, episodes, success_rate: success, mean_return: ret, ..Default::default() }
    }

    #[test]
    fn sums_episodes_and_averages_the_fresh_workers_success() {
        let t0 = Instant::now();
        let mut t = WorkerTally::default();
        assert_eq!(t.recent(t0), None);
        t.hear(&stats("a", 1000, 10, 0.5, 2.0), t0).unwrap();
        t.hear(&stats("b", 1000, 0, 0.0, 0.0), t0).unwrap();
        assert_eq!(t.recent(t0), Some((0.5, 2.0)), "a worker with no episode yet has no success rate");
        t.hear(&stats("b", 2000, 30, 1.0, 4.0), t0 + Duration::from_secs(5)).unwrap();
        assert_eq!(t.episodes(), 40);
        assert_eq!(t.recent(t0 + Duration::from_secs(5)), Some((0.75, 3.0)));
        // a falls silent: its episodes still count, its success no longer does.
        assert_eq!(t.recent(t0 + Duration::from_secs(12)), Some((1.0, 4.0)));
        assert_eq!(t.episodes(), 40);
    }

    #[test]
    fn an_implausible_report_is_refused_and_changes_nothing() {
        let t0 = Instant::now();
        let mut t = WorkerTally::default();
        t.hear(&stats("a", 1000, 10, 0.5, 2.0), t0).unwrap();
        for bad in [stats("a", 1000, 10, f32::NAN, 2.0), stats("a", 1000, 10, 1.5, 2.0), stats("a", 1000, 10, 0.5, f32::INFINITY), stats("a", 10, 11, 0.5, 2.0), stats("a", u64::MAX, u64::MAX, 0.5, 2.0)] {
            let e = t.hear(&bad, t0).unwrap_err();
            assert!(e.starts_with("worker a: "), "{e}");
        }
        assert_eq!((t.episodes(), t.recent(t0)), (10, Some((0.5, 2.0))));
    }

    #[test]
    fn invented_ids_evict_only_the_longest_silent_worker() {
        let t0 = Instant::now();
        let mut t = WorkerTally::default();
        t.hear(&stats("old", 100, 1, 0.0, 0.0), t0).unwrap();
        for i in 1..MAX_WORKERS {
            t.hear(&stats(&format!("w{i}"), 100, 1, 1.0, 0.0), t0 + Duration::from_millis(1)).unwrap();
        }
        assert_eq!(t.episodes(), MAX_WORKERS as u64);
        t.hear(&stats("new", 100, 5, 1.0, 0.0), t0 + Duration::from_millis(2)).unwrap();
        assert_eq!(t.heard.len(), MAX_WORKERS);
        assert!(!t.heard.contains_key("old") && t.heard.contains_key("new") && t.heard.contains_key("w1"));
    }
}
