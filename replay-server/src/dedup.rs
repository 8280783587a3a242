//! Exactly-once bookkeeping by origin (worker id, epoch, sequence number).
//!
//! Each origin stream keeps a watermark (every seq below it is resolved: stored,
//! refused, or lost below the worker's floor) and the resolved ranges above it. A
//! transition is new unless it falls below the watermark or inside one of those
//! ranges. Gaps are the holes below the highest resolved seq, plus the lost ones.
//!
//! The watermark moves only by contiguous arrivals, by a refusal of a well-framed
//! batch of that origin, or by the origin's own floor (the seqs it has dropped after
//! seeing them acknowledged). Nothing else can move it: seqs more than `window` ahead
//! of it are not tracked (the worker still holds them and sends them again), and an
//! origin whose ranges fragment past `max_ranges` takes only seqs that join an
//! existing range until its holes fill. Memory per origin is therefore bounded, and
//! sparse seqs under another origin cannot make the server give anything up.
//!
//! An origin with nothing missing and silent past a window is retired: it leaves the
//! stats and is kept as its watermark alone (revived as it was if its worker speaks
//! again). Retired origins are kept up to a limit, the oldest starts forgotten first;
//! an origin from a worker start at or before the newest one forgotten is refused,
//! since its duplicates could no longer be told apart.

use navrl_proto::Refusal;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};

/// Bounds of the per-origin bookkeeping.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Seqs at or beyond watermark + window are not tracked.
    pub window: u64,
    /// Most resolved ranges kept above the watermark.
    pub max_ranges: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits { window: 1 << 22, max_ranges: 4096 }
    }
}

/// How many refusals an origin remembers for its stats.
const REFUSALS_KEPT: usize = 8;

/// What became of one offered seq.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Admit {
    New,
    Duplicate,
    /// Beyond the window, or would fragment the origin past its range limit: not
    /// tracked, the worker will send it again.
    Deferred,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Stream {
    /// Every seq below this is resolved.
    pub next: u64,
    /// Resolved ranges `[start, end)` above `next`, disjoint and not touching each other.
    #[serde(with = "ranges")]
    pub ahead: BTreeMap<u64, u64>,
    /// Seqs inside `ahead`.
    pub ahead_count: u64,
    pub inserted: u64,
    pub duplicates: u64,
    pub refused: u64,
    /// Seqs below the origin's floor that never arrived.
    pub lost: u64,
    pub refusals: VecDeque<Refusal>,
    /// Wall-clock ms of its last batch.
    #[serde(default)]
    pub last_ms: u64,
}

mod ranges {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};
    use std::collections::BTreeMap;

    pub fn serialize<S: Serializer>(m: &BTreeMap<u64, u64>, s: S) -> Result<S::Ok, S::Error> {
        m.iter().map(|(a, b)| [*a, *b]).collect::<Vec<_>>().serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<BTreeMap<u64, u64>, D::Error> {
        Ok(Vec::<[u64; 2]>::deserialize(d)?.into_iter().map(|[a, b]| (a, b)).collect())
    }
}

impl Stream {
    /// Holes below the highest resolved seq, plus the lost seqs.
    pub fn gaps(&self) -> u64 {
        let top = self.ahead.iter().next_back().map(|(_, e)| *e).unwrap_or(self.next);
        (top - self.next - self.ahead_count) + self.lost
    }

    fn resolved(&self, seq: u64) -> bool {
        seq < self.next || self.ahead.range(..=seq).next_back().is_some_and(|(_, e)| seq < *e)
    }

    /// Absorbs ranges that now touch the watermark.
    fn settle(&mut self) {
        while let Some((&s, &e)) = self.ahead.iter().next() {
            if s > self.next {
                break;
            }
            self.ahead.remove(&s);
            self.ahead_count -= e - s;
            self.next = self.next.max(e);
        }
    }

    /// Marks `seq` resolved; `Admit::New` if it was not.
    fn resolve(&mut self, seq: u64, lim: &Limits) -> Admit {
        if seq == self.next {
            self.next += 1;
            self.settle();
            return Admit::New;
        }
        if self.resolved(seq) {
            return Admit::Duplicate;
        }
        if seq - self.next >= lim.window {
            return Admit::Deferred;
        }
        let before = self.ahead.range(..seq).next_back().map(|(s, e)| (*s, *e)).filter(|(_, e)| *e == seq);
        let after = self.ahead.get(&(seq + 1)).copied();
        match (before, after) {
            (Some((s, _)), Some(e)) => {
                self.ahead.remove(&(seq + 1));
                self.ahead.insert(s, e);
            }
            (Some((s, _)), None) => {
                self.ahead.insert(s, seq + 1);
            }
            (None, Some(e)) => {
                self.ahead.remove(&(seq + 1));
                self.ahead.insert(seq, e);
            }
            (None, None) => {
                if self.ahead.len() >= lim.max_ranges {
                    return Admit::Deferred;
                }
                self.ahead.insert(seq, seq + 1);
            }
        }
        self.ahead_count += 1;
        Admit::New
    }

    /// Everything below `floor` is resolved from now on; what never arrived is lost.
    fn raise_floor(&mut self, floor: u64) {
        if floor <= self.next {
            return;
        }
        let mut covered = 0;
        while let Some((&s, &e)) = self.ahead.iter().next() {
            if s >= floor {
                break;
            }
            self.ahead.remove(&s);
            self.ahead_count -= e - s;
            if e > floor {
                covered += floor - s;
                self.ahead.insert(floor, e);
                self.ahead_count += e - floor;
                break;
            }
            covered += e - s;
        }
        self.lost += (floor - self.next) - covered;
        self.next = floor;
        self.settle();
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Origins {
    /// Keyed by (worker, epoch); stored as a list in files (JSON keys are strings).
    #[serde(with = "as_list")]
    pub streams: BTreeMap<(String, u64), Stream>,
    /// Retired origins: their watermarks.
    #[serde(with = "watermarks")]
    pub retired: BTreeMap<(String, u64), u64>,
    /// Origins of worker starts before this epoch that are neither live nor retired
    /// were forgotten.
    pub horizon: u64,
}

mod watermarks {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};
    use std::collections::BTreeMap;

    pub fn serialize<S: Serializer>(m: &BTreeMap<(String, u64), u64>, s: S) -> Result<S::Ok, S::Error> {
        m.iter().collect::<Vec<_>>().serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<BTreeMap<(String, u64), u64>, D::Error> {
        Ok(Vec::<((String, u64), u64)>::deserialize(d)?.into_iter().collect())
    }
}

mod as_list {
    use super::Stream;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};
    use std::collections::BTreeMap;

    pub fn serialize<S: Serializer>(m: &BTreeMap<(String, u64), Stream>, s: S) -> Result<S::Ok, S::Error> {
        m.iter().collect::<Vec<_>>().serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<BTreeMap<(String, u64), Stream>, D::Error> {
        Ok(Vec::<((String, u64), Stream)>::deserialize(d)?.into_iter().collect())
    }
}

impl Origins {
    fn stream(&mut self, worker: &str, epoch: u64) -> &mut Stream {
        // Looked up before inserting, so the common case allocates no key.
        let key = (worker.to_string(), epoch);
        if !self.streams.contains_key(&key) {
            // A retired origin comes back as it left: its watermark.
            let next = self.retired.remove(&key).unwrap_or(0);
            self.streams.insert(key.clone(), Stream { next, ..Stream::default() });
        }
        self.streams.get_mut(&key).expect("just inserted")
    }

    /// Whether batches of this origin can still be told from duplicates.
    pub fn check_live(&self, worker: &str, epoch: u64) -> Result<(), String> {
        let key = (worker.to_string(), epoch);
        if epoch < self.horizon && !self.streams.contains_key(&key) && !self.retired.contains_key(&key) {
            return Err(format!("origin ({worker}, epoch {epoch}) is from before the oldest origin still remembered (epoch {}): restart the worker", self.horizon));
        }
        Ok(())
    }

    pub fn touch(&mut self, worker: &str, epoch: u64, now_ms: u64) {
        if let Some(s) = self.streams.get_mut(&(worker.to_string(), epoch)) {
            s.last_ms = now_ms;
        }
    }

    /// Retires an origin (complete and idle): only its watermark stays. Beyond `limit`
    /// retired origins, the oldest worker starts are forgotten.
    pub fn retire(&mut self, key: &(String, u64), limit: usize) {
        if let Some(s) = self.streams.remove(key) {
            self.retired.insert(key.clone(), s.next);
        }
        let limit = limit.max(1);
        if self.retired.len() > limit {
            // Forget the oldest starts in one sweep, down to 90 % of the limit.
            let mut by_epoch: Vec<(u64, (String, u64))> = self.retired.keys().map(|k| (k.1, k.clone())).collect();
            by_epoch.sort();
            let drop = self.retired.len() - limit * 9 / 10;
            for (e, k) in by_epoch.into_iter().take(drop) {
                self.horizon = self.horizon.max(e + 1);
                self.retired.remove(&k);
            }
        }
    }

    /// The origin's floor: the seqs below it are resolved (lost where never seen).
    pub fn raise_floor(&mut self, worker: &str, epoch: u64, floor: u64) {
        if floor > 0 {
            self.stream(worker, epoch).raise_floor(floor);
        }
    }

    /// Records `seq` of (worker, epoch) as stored if it is new.
    pub fn admit(&mut self, worker: &str, epoch: u64, seq: u64, lim: &Limits) -> Admit {
        let s = self.stream(worker, epoch);
        let a = s.resolve(seq, lim);
        match a {
            Admit::New => s.inserted += 1,
            Admit::Duplicate => s.duplicates += 1,
            Admit::Deferred => {}
        }
        a
    }

    /// Resolves the unresolved seqs of a refused batch without storing them, and
    /// remembers why; returns how many were newly refused.
    pub fn refuse(&mut self, worker: &str, epoch: u64, seqs: &[u64], reason: &str, lim: &Limits) -> u64 {
        let s = self.stream(worker, epoch);
        let n = seqs.iter().filter(|q| s.resolve(**q, lim) == Admit::New).count() as u64;
        if n > 0 {
            s.refused += n;
            s.refusals.push_back(Refusal { first: seqs[0], last: *seqs.last().unwrap(), count: seqs.len() as u64, reason: reason.to_string() });
            while s.refusals.len() > REFUSALS_KEPT {
                s.refusals.pop_front();
            }
        }
        n
    }

    pub fn gaps(&self) -> u64 {
        self.streams.values().map(Stream::gaps).sum()
    }

    pub fn duplicates(&self) -> u64 {
        self.streams.values().map(|s| s.duplicates).sum()
    }

    pub fn refused(&self) -> u64 {
        self.streams.values().map(|s| s.refused).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const L: Limits = Limits { window: 1000, max_ranges: 4 };

    fn stream(o: &Origins) -> &Stream {
        &o.streams[&("w".to_string(), 0)]
    }

    #[test]
    fn exactly_once_and_gaps() {
        let mut o = Origins::default();
        for s in [0, 1, 2, 5, 6] {
            assert_eq!(o.admit("w", 0, s, &L), Admit::New);
        }
        assert_eq!(o.gaps(), 2, "3 and 4 missing");
        assert_eq!(o.admit("w", 0, 1, &L), Admit::Duplicate, "below the watermark");
        assert_eq!(o.admit("w", 0, 5, &L), Admit::Duplicate, "above it");
        assert_eq!(o.admit("w", 0, 4, &L), Admit::New);
        assert_eq!(o.admit("w", 0, 3, &L), Admit::New);
        assert_eq!(o.gaps(), 0);
        assert_eq!(stream(&o).next, 7);
        assert!(stream(&o).ahead.is_empty() && stream(&o).ahead_count == 0);
        assert_eq!(o.admit("w", 1, 0, &L), Admit::New, "a new epoch is a new origin");
        assert_eq!(o.duplicates(), 2);
    }

    #[test]
    fn sparse_seqs_cannot_move_the_watermark() {
        let mut o = Origins::default();
        o.admit("w", 0, 0, &L);
        // Far ahead: not tracked at all.
        assert_eq!(o.admit("w", 0, 5000, &L), Admit::Deferred);
        // Isolated seqs fill the range budget, then are deferred; the watermark stays.
        for s in [10, 20, 30, 40] {
            assert_eq!(o.admit("w", 0, s, &L), Admit::New);
        }
        assert_eq!(o.admit("w", 0, 50, &L), Admit::Deferred);
        assert_eq!(o.admit("w", 0, 41, &L), Admit::New, "joins a range");
        assert_eq!(stream(&o).next, 1);
        // The real seqs all arrive and are stored, none mistaken for duplicates.
        let new = (1..100).filter(|s| o.admit("w", 0, *s, &L) == Admit::New).count();
        assert_eq!(new, 99 - 5);
        assert_eq!(stream(&o).next, 100);
        assert_eq!(o.gaps(), 0);
    }

    #[test]
    fn floor_resolves_what_the_worker_dropped() {
        let mut o = Origins::default();
        for s in [0, 1, 5, 6, 9] {
            o.admit("w", 0, s, &L);
        }
        o.raise_floor("w", 0, 6);
        let st = stream(&o);
        // 2, 3, 4 were never seen: lost. 5 was, 6 is stored, 7 and 8 are open above it.
        assert_eq!((st.next, st.lost), (7, 3));
        assert_eq!(o.gaps(), 3 + 2);
        o.raise_floor("w", 0, 3);
        assert_eq!(stream(&o).next, 7, "a lower floor changes nothing");
        // A restarted server that never saw this origin: everything below is lost.
        let mut fresh = Origins::default();
        fresh.raise_floor("w", 0, 500);
        assert_eq!(fresh.admit("w", 0, 500, &L), Admit::New);
        assert_eq!((stream(&fresh).next, stream(&fresh).lost), (501, 500));
    }

    #[test]
    fn refusals_resolve_and_are_remembered() {
        let mut o = Origins::default();
        o.admit("w", 0, 0, &L);
        assert_eq!(o.refuse("w", 0, &[1, 2, 3], "logp holds 2 values, expected 3", &L), 3);
        assert_eq!(o.refuse("w", 0, &[1, 2, 3], "again", &L), 0, "already resolved");
        let st = stream(&o);
        assert_eq!((st.next, st.refused, st.inserted), (4, 3, 1));
        assert_eq!(st.refusals.len(), 1);
        assert_eq!((st.refusals[0].first, st.refusals[0].last), (1, 3));
        assert_eq!(o.gaps(), 0);
        for k in 0..20u64 {
            o.refuse("w", 0, &[10 + k], "x", &L);
        }
        assert_eq!(stream(&o).refusals.len(), REFUSALS_KEPT);
    }

    #[test]
    fn idle_origins_retire_and_come_back() {
        let mut o = Origins::default();
        for e in 1..=5u64 {
            for q in 0..3 {
                o.admit("w", e, q, &L);
            }
            o.retire(&("w".to_string(), e), 3);
        }
        assert!(o.streams.is_empty());
        assert!(o.retired.len() <= 3, "the limit holds");
        assert_eq!(o.horizon, 3, "epochs 1 and 2 forgotten");
        assert!(o.check_live("w", 1).is_err() && o.check_live("w", 4).is_ok() && o.check_live("w", 9).is_ok());
        // A retired origin's worker speaks again: old seqs are duplicates, new ones new.
        assert_eq!(o.admit("w", 4, 2, &L), Admit::Duplicate);
        assert_eq!(o.admit("w", 4, 3, &L), Admit::New);
        assert!(!o.retired.contains_key(&("w".to_string(), 4)));
    }

    #[test]
    fn snapshot_form_round_trips() {
        let mut o = Origins::default();
        for s in [0, 3, 4, 8] {
            o.admit("w", 0, s, &L);
        }
        let back: Origins = serde_json::from_str(&serde_json::to_string(&o).unwrap()).unwrap();
        assert_eq!(back, o);
    }
}
