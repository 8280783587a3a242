//! Replay tables, structure of arrays, preallocated to capacity.
//!
//! - `Uniform` (DDPG): a ring buffer; when full the oldest item is overwritten;
//!   samples are drawn uniformly with replacement.
//! - FIFO (PPO): the same storage read as a queue; each item is handed out once.
//! - Prioritised: the ring buffer with a sum tree over its slots (`crate::priority`);
//!   samples carry their keys and probabilities, and priority updates come by key.

use crate::priority::SumTree;
use navrl_proto::{F32s, PriorityUpdate, SampleBatch, TransitionBatch};
use rand::{Rng, RngExt};

/// Storage for transitions of one run's dimensions.
#[derive(Clone, Debug)]
pub struct Table {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub capacity: usize,
    fifo: bool,
    /// Items currently held.
    len: usize,
    /// Next slot to write.
    head: usize,
    /// Oldest unread slot (FIFO).
    tail: usize,
    /// Items inserted over the table's life.
    pub inserted: u64,
    pub sampled: u64,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    action: Vec<f32>,
    prev_action: Vec<f32>,
    reward: Vec<f32>,
    done: Vec<u8>,
    truncated: Vec<u8>,
    logp: Vec<f32>,
    version: Vec<u64>,
    stream: Vec<u64>,
    step: Vec<u32>,
    horizon: Vec<u8>,
    last_action: Vec<f32>,
    /// Prioritised tables only.
    prio: Option<SumTree>,
}

/// One item in and out of snapshots.
#[derive(Clone, Debug, PartialEq)]
pub struct Item<'a> {
    pub obs: &'a [f32],
    pub next_obs: &'a [f32],
    pub action: &'a [f32],
    pub prev_action: &'a [f32],
    pub reward: f32,
    pub done: u8,
    pub truncated: u8,
    pub logp: f32,
    pub version: u64,
    pub stream: u64,
    pub step: u32,
    /// Environment steps the transition spans (n-step returns; 1 in the paper).
    pub horizon: u8,
    /// The action just before `next_obs`.
    pub last_action: &'a [f32],
}

impl Table {
    pub fn new(obs_dim: usize, act_dim: usize, capacity: usize, fifo: bool) -> Table {
        let c = capacity.max(1);
        Table {
            obs_dim,
            act_dim,
            capacity: c,
            fifo,
            len: 0,
            head: 0,
            tail: 0,
            inserted: 0,
            sampled: 0,
            obs: vec![0.0; c * obs_dim],
            next_obs: vec![0.0; c * obs_dim],
            action: vec![0.0; c * act_dim],
            prev_action: vec![0.0; c * act_dim],
            reward: vec![0.0; c],
            done: vec![0; c],
            truncated: vec![0; c],
            logp: vec![0.0; c],
            version: vec![0; c],
            stream: vec![0; c],
            step: vec![0; c],
            horizon: vec![1; c],
            last_action: vec![0.0; c * act_dim],
            prio: None,
        }
    }

    /// The ring buffer as a prioritised table, with priority exponent `alpha`. Items
    /// already held (restored from a snapshot, which keeps no priorities) start at
    /// the same priority as new ones.
    pub fn prioritized(mut self, alpha: f64) -> Table {
        let mut t = SumTree::new(self.capacity, alpha);
        for i in 0..self.len {
            t.set_new(self.slot(i));
        }
        self.prio = Some(t);
        self
    }

    pub fn is_prioritized(&self) -> bool {
        self.prio.is_some()
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn is_fifo(&self) -> bool {
        self.fifo
    }

    /// Room left before a FIFO would have to overwrite unread items.
    pub fn free(&self) -> usize {
        self.capacity - self.len
    }

    /// Appends transition `k` of `b`, keyed to trajectory `stream`.
    pub fn push_from(&mut self, b: &TransitionBatch, k: usize, stream: u64) {
        let (o, a) = (self.obs_dim, self.act_dim);
        let item = Item {
            obs: &b.obs.0[k * o..(k + 1) * o],
            next_obs: &b.next_obs.0[k * o..(k + 1) * o],
            action: &b.action.0[k * a..(k + 1) * a],
            prev_action: &b.prev_action.0[k * a..(k + 1) * a],
            reward: b.reward.0[k],
            done: b.done[k],
            truncated: b.truncated[k],
            logp: b.logp.0.get(k).copied().unwrap_or(0.0),
            version: b.policy_version[k],
            stream,
            step: b.step[k],
            horizon: b.horizon.get(k).copied().unwrap_or(1),
            last_action: if b.last_action.is_empty() { &b.action.0[k * a..(k + 1) * a] } else { &b.last_action.0[k * a..(k + 1) * a] },
        };
        self.push(&item);
    }

    pub fn push(&mut self, it: &Item) {
        let (o, a, i) = (self.obs_dim, self.act_dim, self.head);
        self.obs[i * o..(i + 1) * o].copy_from_slice(it.obs);
        self.next_obs[i * o..(i + 1) * o].copy_from_slice(it.next_obs);
        self.action[i * a..(i + 1) * a].copy_from_slice(it.action);
        self.prev_action[i * a..(i + 1) * a].copy_from_slice(it.prev_action);
        self.reward[i] = it.reward;
        self.done[i] = it.done;
        self.truncated[i] = it.truncated;
        self.logp[i] = it.logp;
        self.version[i] = it.version;
        self.stream[i] = it.stream;
        self.step[i] = it.step;
        self.horizon[i] = it.horizon;
        self.last_action[i * a..(i + 1) * a].copy_from_slice(it.last_action);
        if let Some(t) = &mut self.prio {
            t.set_new(i);
        }
        self.head = (self.head + 1) % self.capacity;
        if self.len < self.capacity {
            self.len += 1;
        } else {
            // Full: the oldest item was overwritten (a FIFO never gets here, the rate
            // limiter holds its inserts back first).
            self.tail = self.head;
        }
        self.inserted += 1;
    }

    /// Slot of the i-th oldest item.
    fn slot(&self, i: usize) -> usize {
        (self.head + self.capacity - self.len + i) % self.capacity
    }

    pub fn item(&self, i: usize) -> Item<'_> {
        let s = self.slot(i);
        let (o, a) = (self.obs_dim, self.act_dim);
        Item {
            obs: &self.obs[s * o..(s + 1) * o],
            next_obs: &self.next_obs[s * o..(s + 1) * o],
            action: &self.action[s * a..(s + 1) * a],
            prev_action: &self.prev_action[s * a..(s + 1) * a],
            reward: self.reward[s],
            done: self.done[s],
            truncated: self.truncated[s],
            logp: self.logp[s],
            version: self.version[s],
            stream: self.stream[s],
            step: self.step[s],
            horizon: self.horizon[s],
            last_action: &self.last_action[s * a..(s + 1) * a],
        }
    }

    fn batch_with_capacity(&self, n: usize) -> SampleBatch {
        let (o, a) = (self.obs_dim, self.act_dim);
        SampleBatch {
            obs_dim: o as u32,
            act_dim: a as u32,
            table_size: self.len as u64,
            inserted: self.inserted,
            obs: F32s(Vec::with_capacity(n * o)),
            next_obs: F32s(Vec::with_capacity(n * o)),
            action: F32s(Vec::with_capacity(n * a)),
            prev_action: F32s(Vec::with_capacity(n * a)),
            reward: F32s(Vec::with_capacity(n)),
            done: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            logp: F32s(if self.fifo { Vec::with_capacity(n) } else { Vec::new() }),
            policy_version: Vec::with_capacity(n),
            stream: Vec::with_capacity(n),
            step: Vec::with_capacity(n),
            horizon: Vec::with_capacity(n),
            last_action: F32s(Vec::with_capacity(n * a)),
            key: Vec::new(),
            probability: F32s::default(),
        }
    }

    fn gather(&self, out: &mut SampleBatch, s: usize) {
        let (o, a) = (self.obs_dim, self.act_dim);
        out.obs.0.extend_from_slice(&self.obs[s * o..(s + 1) * o]);
        out.next_obs.0.extend_from_slice(&self.next_obs[s * o..(s + 1) * o]);
        out.action.0.extend_from_slice(&self.action[s * a..(s + 1) * a]);
        out.prev_action.0.extend_from_slice(&self.prev_action[s * a..(s + 1) * a]);
        out.reward.0.push(self.reward[s]);
        out.done.push(self.done[s]);
        out.truncated.push(self.truncated[s]);
        if self.fifo {
            out.logp.0.push(self.logp[s]);
        }
        out.policy_version.push(self.version[s]);
        out.stream.push(self.stream[s]);
        out.step.push(self.step[s]);
        out.horizon.push(self.horizon[s]);
        out.last_action.0.extend_from_slice(&self.last_action[s * a..(s + 1) * a]);
    }

    /// `n` items drawn uniformly with replacement.
    pub fn sample<R: Rng + ?Sized>(&mut self, n: usize, rng: &mut R) -> SampleBatch {
        let mut out = self.batch_with_capacity(n);
        if self.len == 0 {
            return out;
        }
        for _ in 0..n {
            let i = rng.random_range(0..self.len);
            self.gather(&mut out, self.slot(i));
        }
        self.sampled += n as u64;
        out
    }

    /// The key (insert number) of the item in slot `s`: the oldest held item's key
    /// plus how old it is.
    fn key_of(&self, s: usize) -> u64 {
        let i = (s + self.capacity - self.slot(0)) % self.capacity;
        self.inserted - self.len as u64 + i as u64
    }

    /// The slot of the item with key `key`, if it is still held.
    fn slot_of(&self, key: u64) -> Option<usize> {
        let i = key.checked_sub(self.inserted - self.len as u64)?;
        (i < self.len as u64).then(|| self.slot(i as usize))
    }

    /// `n` items drawn with replacement in proportion to priority^alpha, with their
    /// keys and probabilities (empty if the table is not prioritised or is empty).
    pub fn sample_prioritized<R: Rng + ?Sized>(&mut self, n: usize, rng: &mut R) -> SampleBatch {
        let mut out = self.batch_with_capacity(n);
        let Some(tree) = &self.prio else { return out };
        out.key.reserve(n);
        out.probability.0.reserve(n);
        // An empty table's tree has no weight: nothing is drawn.
        for _ in 0..n {
            let Some((s, p)) = tree.draw(rng) else { break };
            self.gather(&mut out, s);
            out.key.push(self.key_of(s));
            // Never 0 on the wire, however small the share.
            out.probability.0.push((p as f32).max(f32::MIN_POSITIVE));
        }
        self.sampled += out.len() as u64;
        out
    }

    /// Applies new priorities by key; returns how many keys were still held (the
    /// others were overwritten since they were sampled, and are skipped).
    pub fn update_priorities(&mut self, u: &PriorityUpdate) -> usize {
        let mut applied = 0;
        for (k, p) in u.key.iter().zip(u.priority.0.iter()) {
            let Some(s) = self.slot_of(*k) else { continue };
            if let Some(t) = &mut self.prio {
                t.set(s, f64::from(*p));
                applied += 1;
            }
        }
        applied
    }

    /// Up to `n` of the oldest unread items, removed from the queue.
    pub fn take(&mut self, n: usize) -> SampleBatch {
        let n = n.min(self.len);
        let mut out = self.batch_with_capacity(n);
        for i in 0..n {
            self.gather(&mut out, self.slot(i));
        }
        self.len -= n;
        self.tail = self.slot(0);
        self.sampled += n as u64;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    pub(crate) fn batch(worker: &str, seqs: std::ops::Range<u64>) -> TransitionBatch {
        let n = (seqs.end - seqs.start) as usize;
        let v = |k: usize, base: f32| F32s((0..k).map(|i| base + i as f32).collect());
        TransitionBatch {
            worker: worker.into(),
            epoch: 0,
            floor: 0,
            obs_dim: 3,
            act_dim: 2,
            seq: seqs.clone().collect(),
            policy_version: vec![1; n],
            env_slot: vec![0; n],
            step: seqs.clone().map(|s| s as u32).collect(),
            obs: v(3 * n, seqs.start as f32),
            next_obs: v(3 * n, 0.5),
            action: v(2 * n, 0.0),
            prev_action: v(2 * n, 0.0),
            reward: F32s(seqs.clone().map(|s| s as f32).collect()),
            done: vec![0; n],
            truncated: vec![0; n],
            logp: F32s::default(),
            ..Default::default()
        }
    }

    #[test]
    fn ring_overwrites_oldest_and_samples_what_it_holds() {
        let mut t = Table::new(3, 2, 4, false);
        let b = batch("w", 0..6);
        for k in 0..6 {
            t.push_from(&b, k, 0);
        }
        assert_eq!(t.len(), 4);
        assert_eq!(t.item(0).reward, 2.0);
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(1);
        let s = t.sample(100, &mut rng);
        assert_eq!(s.len(), 100);
        assert!(s.reward.0.iter().all(|r| (2.0..=5.0).contains(r)));
        assert_eq!(s.obs.len(), 300);
    }

    #[test]
    fn prioritized_samples_follow_priorities_by_key_and_skip_overwritten_keys() {
        let mut t = Table::new(3, 2, 4, false).prioritized(1.0);
        let b = batch("w", 0..6);
        for k in 0..6 {
            t.push_from(&b, k, 0);
        }
        // Keys 2..=5 are held (rewards 2..=5); 0 and 1 were overwritten.
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
        let s = t.sample_prioritized(64, &mut rng);
        assert_eq!((s.len(), s.key.len(), s.probability.len()), (64, 64, 64));
        for (k, r) in s.key.iter().zip(&s.reward.0) {
            assert_eq!(*k as f32, *r, "a key names the item it came with");
        }
        assert!(s.probability.0.iter().all(|p| (*p - 0.25).abs() < 1e-6), "equal new priorities, equal shares");
        let u = PriorityUpdate { key: vec![0, 1, 3, 4, 5], priority: F32s(vec![9.0, 9.0, 0.0, 0.0, 0.0]) };
        assert_eq!(t.update_priorities(&u), 3, "overwritten keys 0 and 1 are skipped");
        let s = t.sample_prioritized(200, &mut rng);
        let from_2 = s.reward.0.iter().filter(|r| **r == 2.0).count();
        assert!(from_2 >= 199, "key 2 holds nearly all the priority, drawn {from_2} of 200");
        // A newly written item overwrites key 2 and takes the largest priority so far.
        t.push_from(&batch("w", 6..7), 0, 0);
        let s = t.sample_prioritized(50, &mut rng);
        assert!(s.key.iter().all(|k| (3..=6).contains(k)));
        assert!(s.key.iter().filter(|k| **k == 6).count() >= 49, "the new item holds nearly all the priority");
        assert_eq!(t.update_priorities(&PriorityUpdate { key: vec![2, 7, u64::MAX], priority: F32s(vec![1.0; 3]) }), 0, "keys not held are skipped");
        assert_eq!(Table::new(3, 2, 4, false).sample_prioritized(8, &mut rng).len(), 0);
    }

    #[test]
    fn fifo_hands_each_item_out_once_in_order() {
        let mut t = Table::new(3, 2, 10, true);
        let b = batch("w", 0..7);
        for k in 0..7 {
            t.push_from(&b, k, 9);
        }
        let a = t.take(4);
        assert_eq!(a.reward.0, vec![0.0, 1.0, 2.0, 3.0]);
        let c = t.take(10);
        assert_eq!(c.reward.0, vec![4.0, 5.0, 6.0]);
        assert!(t.is_empty());
        assert_eq!(t.sampled, 7);
    }
}
