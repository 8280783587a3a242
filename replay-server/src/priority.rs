//! Priorities of a prioritised table: a sum tree over the table's slots.
//!
//! Sampling follows Reverb's `Prioritized` selector: an item is drawn with
//! probability p_i^alpha / sum_j p_j^alpha, with replacement. A new item gets the
//! largest priority seen so far (Schaul et al. 2016), so it is sampled at least once
//! soon. Each node holds the sum of its children, recomputed from them on every
//! change (no running additions), so the sums never drift.

use rand::{Rng, RngExt};

#[derive(Clone, Debug)]
pub struct SumTree {
    /// Leaves start at `leaves`; node i has children 2i and 2i + 1; the root is 1.
    nodes: Vec<f64>,
    leaves: usize,
    /// priority^alpha is what the tree holds.
    alpha: f64,
    /// The largest priority set so far (before the exponent); new items get it.
    max_priority: f64,
}

/// Priorities are floored here so that no item ever becomes unreachable.
pub const MIN_PRIORITY: f64 = 1e-6;

impl SumTree {
    pub fn new(capacity: usize, alpha: f64) -> SumTree {
        let leaves = capacity.max(1).next_power_of_two();
        SumTree { nodes: vec![0.0; 2 * leaves], leaves, alpha, max_priority: 1.0 }
    }

    /// Sets slot `s` to `priority` (before the exponent).
    pub fn set(&mut self, s: usize, priority: f64) {
        let p = priority.max(MIN_PRIORITY);
        self.max_priority = self.max_priority.max(p);
        let mut i = self.leaves + s;
        self.nodes[i] = p.powf(self.alpha);
        while i > 1 {
            i /= 2;
            self.nodes[i] = self.nodes[2 * i] + self.nodes[2 * i + 1];
        }
    }

    /// A newly written slot: the largest priority so far.
    pub fn set_new(&mut self, s: usize) {
        self.set(s, self.max_priority);
    }

    pub fn total(&self) -> f64 {
        self.nodes[1]
    }

    /// priority^alpha of slot `s`.
    pub fn weight(&self, s: usize) -> f64 {
        self.nodes[self.leaves + s]
    }

    /// One slot, drawn in proportion to its weight, and its probability; None when
    /// every weight is 0 (an empty table).
    pub fn draw<R: Rng + ?Sized>(&self, rng: &mut R) -> Option<(usize, f64)> {
        let total = self.total();
        if total <= 0.0 {
            return None;
        }
        let mut u = rng.random::<f64>() * total;
        let mut i = 1;
        while i < self.leaves {
            let left = self.nodes[2 * i];
            // A right child of weight 0 is never taken, whatever the rounding of u.
            if u < left || self.nodes[2 * i + 1] <= 0.0 {
                i *= 2;
            } else {
                u -= left;
                i = 2 * i + 1;
            }
        }
        let s = i - self.leaves;
        Some((s, self.weight(s) / total))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn draws_in_proportion_to_priority_to_the_alpha() {
        let mut t = SumTree::new(5, 0.5);
        // Weights 1, 2, 3, 0 (never set), 4 after the square root.
        for (s, p) in [(0, 1.0), (1, 4.0), (2, 9.0), (4, 16.0)] {
            t.set(s, p);
        }
        assert_eq!(t.total(), 10.0);
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
        let mut counts = [0usize; 5];
        let n = 200_000;
        for _ in 0..n {
            let (s, p) = t.draw(&mut rng).unwrap();
            assert!((p - t.weight(s) / 10.0).abs() < 1e-12);
            counts[s] += 1;
        }
        assert_eq!(counts[3], 0, "a slot never set is never drawn");
        for (s, w) in [(0, 1.0), (1, 2.0), (2, 3.0), (4, 4.0)] {
            let f = counts[s] as f64 / n as f64;
            assert!((f - w / 10.0).abs() < 0.005, "slot {s}: drawn {f}, expected {}", w / 10.0);
        }
    }

    #[test]
    fn new_slots_get_the_largest_priority_and_sums_follow_changes() {
        let mut t = SumTree::new(3, 1.0);
        t.set(0, 5.0);
        t.set_new(1);
        assert_eq!(t.weight(1), 5.0);
        t.set(0, 0.0);
        assert_eq!(t.weight(0), MIN_PRIORITY);
        assert!((t.total() - (5.0 + MIN_PRIORITY)).abs() < 1e-12);
        assert!(SumTree::new(4, 0.6).draw(&mut rand_pcg::Pcg64Mcg::seed_from_u64(1)).is_none());
    }
}
