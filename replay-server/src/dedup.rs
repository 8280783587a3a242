//! Exactly-once bookkeeping by origin (worker id, epoch, sequence number).
//!
//! Each origin stream keeps a watermark (every seq below it was seen) and the set of
//! seqs seen above it; a transition is new unless it falls below the watermark or in
//! that set. Gaps are the seqs missing below the highest seen. So that one lost
//! transition cannot grow the set forever, a stream more than `MAX_AHEAD` items ahead
//! of its watermark gives the oldest gap up as lost (still counted).

use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};

pub const MAX_AHEAD: usize = 1 << 16;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Stream {
    /// Every seq below this was seen (or given up).
    pub next: u64,
    pub ahead: BTreeSet<u64>,
    /// Seqs given up as lost.
    pub lost: u64,
    pub inserted: u64,
    pub duplicates: u64,
}

impl Stream {
    /// Missing seqs below the highest seen, plus those given up.
    pub fn gaps(&self) -> u64 {
        let missing = match self.ahead.iter().next_back() {
            Some(&max) => (max + 1 - self.next) - self.ahead.len() as u64,
            None => 0,
        };
        missing + self.lost
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Origins {
    /// Keyed by (worker, epoch); stored as a list in files (JSON keys are strings).
    #[serde(with = "as_list")]
    pub streams: BTreeMap<(String, u64), Stream>,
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
    /// Records `seq` of (worker, epoch); false if it was already stored.
    pub fn admit(&mut self, worker: &str, epoch: u64, seq: u64) -> bool {
        let s = match self.streams.get_mut(&(worker.to_string(), epoch)) {
            Some(s) => s,
            None => self.streams.entry((worker.to_string(), epoch)).or_default(),
        };
        if seq < s.next || s.ahead.contains(&seq) {
            s.duplicates += 1;
            return false;
        }
        if seq == s.next {
            s.next += 1;
            while s.ahead.remove(&s.next) {
                s.next += 1;
            }
        } else {
            s.ahead.insert(seq);
            while s.ahead.len() > MAX_AHEAD {
                let first = *s.ahead.iter().next().unwrap();
                s.lost += first - s.next;
                s.next = first;
                while s.ahead.remove(&s.next) {
                    s.next += 1;
                }
            }
        }
        s.inserted += 1;
        true
    }

    pub fn gaps(&self) -> u64 {
        self.streams.values().map(Stream::gaps).sum()
    }

    pub fn duplicates(&self) -> u64 {
        self.streams.values().map(|s| s.duplicates).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exactly_once_and_gaps() {
        let mut o = Origins::default();
        for s in [0, 1, 2, 5, 6] {
            assert!(o.admit("w", 0, s));
        }
        assert_eq!(o.gaps(), 2, "3 and 4 missing");
        assert!(!o.admit("w", 0, 1), "duplicate below the watermark");
        assert!(!o.admit("w", 0, 5), "duplicate above it");
        assert!(o.admit("w", 0, 3));
        assert!(o.admit("w", 0, 4));
        assert_eq!(o.gaps(), 0);
        assert_eq!(o.streams[&("w".to_string(), 0)].next, 7);
        assert!(o.admit("w", 1, 0), "a new epoch is a new origin");
        assert_eq!(o.duplicates(), 2);
    }

    #[test]
    fn a_lost_item_does_not_grow_memory_forever() {
        let mut o = Origins::default();
        o.admit("w", 0, 0);
        for s in 2..(MAX_AHEAD as u64 + 10) {
            o.admit("w", 0, s);
        }
        let st = &o.streams[&("w".to_string(), 0)];
        assert!(st.ahead.len() <= MAX_AHEAD);
        assert_eq!(st.gaps(), 1, "seq 1 counted as lost");
        assert!(!o.admit("w", 0, 1), "given up: a late copy is not stored twice... or at all");
    }
}
