//! The replay server's state machine, without networking: offered payloads become
//! table items exactly once (by origin), the rate limiter holds inserts or samples
//! back (never drops them), and every accepted batch goes to the append log.

use crate::dedup::{Admit, Limits, Origins};
use crate::limiter::{LimiterConfig, RateLimiter};
use crate::persist::{LoadReport, Persistence, State};
use crate::table::Table;
use navrl_proto::{decode, decode_unvalidated, Dims, Message, OriginStats, ProtoError, ReplayStats, SampleBatch, SampleRequest, TableKind, TransitionBatch};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplayConfig {
    /// Table capacity (items).
    pub capacity: usize,
    /// uniform (DDPG) or fifo (PPO).
    pub table: String,
    pub limiter: LimiterConfig,
    /// Where snapshots and the append log live; none keeps everything in memory.
    pub data_dir: Option<PathBuf>,
    /// Log buffer flush interval (ms): the most a SIGKILL can lose.
    pub flush_interval_ms: u64,
    /// Seconds between snapshots.
    pub snapshot_interval_s: u64,
    /// Most transitions held back by the limiter before new ones are refused.
    pub pending_limit: usize,
    /// Stats (and flow-control) publication interval (ms).
    pub stats_interval_ms: u64,
    /// Longest a sample query may wait for data (ms) before it is answered with an error.
    pub query_wait_ms: u64,
    /// Lockstep runs: stage inserts and commit them in canonical order when a sample
    /// request asks for them; no rate limiting.
    pub lockstep: bool,
    /// Seqs at least this far ahead of an origin's watermark are not tracked (the
    /// worker sends them again); must exceed every worker's `buffer_limit`.
    pub dedup_window: u64,
    /// Most out-of-order ranges tracked per origin.
    pub dedup_max_ranges: usize,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        ReplayConfig {
            capacity: 100_000,
            table: "uniform".into(),
            limiter: LimiterConfig::default(),
            data_dir: None,
            flush_interval_ms: 1000,
            snapshot_interval_s: 60,
            pending_limit: 400_000,
            stats_interval_ms: 500,
            query_wait_ms: 8_000,
            lockstep: false,
            dedup_window: Limits::default().window,
            dedup_max_ranges: Limits::default().max_ranges,
        }
    }
}

impl ReplayConfig {
    pub fn table_kind(&self) -> Result<TableKind, String> {
        match self.table.as_str() {
            "uniform" => Ok(TableKind::Uniform),
            "fifo" => Ok(TableKind::Fifo),
            other => Err(format!("replay.table `{other}` is not uniform or fifo")),
        }
    }

    pub fn limits(&self) -> Limits {
        Limits { window: self.dedup_window, max_ranges: self.dedup_max_ranges }
    }
}

/// What became of an offered payload.
#[derive(Clone, Debug, PartialEq)]
pub enum Offer {
    /// Stored now: new transitions and duplicates skipped.
    Stored { new: usize, duplicates: usize },
    /// Held back by the rate limiter (or staged in lockstep).
    Pending,
    Rejected(ProtoError),
}

/// Trajectory key of (worker, epoch, env slot).
pub fn stream_id(worker: &str, epoch: u64, slot: u32) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in worker.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x100_0000_01b3);
    }
    mix64(h ^ epoch.rotate_left(17) ^ ((slot as u64) << 40))
}

fn mix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

pub struct ReplayState {
    pub cfg: ReplayConfig,
    pub dims: Dims,
    pub kind: TableKind,
    pub table: Table,
    pub origins: Origins,
    pub limiter: RateLimiter,
    pub persist: Option<Persistence>,
    /// Decoded batches waiting for the limiter (or a lockstep commit), with payloads.
    pending: VecDeque<(TransitionBatch, Vec<u8>)>,
    pending_items: usize,
    pub rejected: BTreeMap<&'static str, u64>,
    pub batches_served: u64,
    rng: Pcg64Mcg,
}

impl ReplayState {
    /// Builds the state, reloading snapshot and log from `data_dir` if present.
    pub fn open(cfg: ReplayConfig, dims: Dims, seed: u64) -> Result<(ReplayState, LoadReport), String> {
        let kind = cfg.table_kind()?;
        let fifo = kind == TableKind::Fifo;
        let mut persist = match &cfg.data_dir {
            Some(d) => Some(Persistence::open(d).map_err(|e| e.to_string())?),
            None => None,
        };
        let empty = || State { table: Table::new(dims.obs_dim, dims.act_dim, cfg.capacity, fifo), origins: Origins::default(), limiter: RateLimiter::new(cfg.limiter.clone()), generation: 0 };
        let (state, replay, report) = match &mut persist {
            Some(p) => p.load(empty, &cfg.limiter),
            None => (empty(), vec![], LoadReport::default()),
        };
        let mut report = report;
        if state.table.obs_dim != dims.obs_dim || state.table.act_dim != dims.act_dim || state.table.is_fifo() != fifo {
            return Err(format!(
                "snapshot in {} holds a {} table of obs {} act {}, this run needs {} obs {} act {}; move it away to start fresh",
                cfg.data_dir.as_ref().map(|d| d.display().to_string()).unwrap_or_default(),
                if state.table.is_fifo() { "fifo" } else { "uniform" }, state.table.obs_dim, state.table.act_dim,
                cfg.table, dims.obs_dim, dims.act_dim
            ));
        }
        let mut s = ReplayState {
            kind,
            table: state.table,
            origins: state.origins,
            limiter: state.limiter,
            persist: None,
            pending: VecDeque::new(),
            pending_items: 0,
            rejected: BTreeMap::new(),
            batches_served: 0,
            rng: Pcg64Mcg::seed_from_u64(seed),
            dims,
            cfg,
        };
        // Replay the log without re-logging it, and without holding it back.
        for payload in replay {
            match decode::<TransitionBatch>(&payload, &dims) {
                Ok(b) => {
                    s.store(&b);
                }
                Err(e) => report.problems.push(format!("log record refused: {e}")),
            }
        }
        s.persist = persist;
        Ok((s, report))
    }

    pub fn reject(&mut self, e: &ProtoError) {
        *self.rejected.entry(e.reason()).or_insert(0) += 1;
    }

    /// Offers a transition payload that arrived on the key of worker `from` (None:
    /// trusted, e.g. the log). A batch whose `worker` is not `from` is refused
    /// unattributed; a well-framed batch with invalid content is refused and charged
    /// to its origin, so the worker learns which seqs were refused and why.
    pub fn offer(&mut self, from: Option<&str>, payload: &[u8]) -> Offer {
        let b = match decode_unvalidated::<TransitionBatch>(payload) {
            Ok(b) => b,
            Err(e) => {
                self.reject(&e);
                return Offer::Rejected(e);
            }
        };
        if let Some(k) = from.filter(|k| *k != b.worker) {
            let e = ProtoError::Invalid { field: "worker", reason: format!("`{}` does not match the key expression's worker `{k}`", b.worker.chars().take(64).collect::<String>()) };
            *self.rejected.entry("origin_mismatch").or_insert(0) += 1;
            return Offer::Rejected(e);
        }
        if let Err(e) = b.validate(&self.dims) {
            self.reject(&e);
            if b.origin_is_sound() {
                self.refuse(&b, &e.to_string());
            }
            return Offer::Rejected(e);
        }
        let n = b.len();
        let must_wait = self.cfg.lockstep || !self.pending.is_empty() || !self.insert_allowed(n);
        if must_wait {
            if self.pending_items + n > self.cfg.pending_limit {
                let e = ProtoError::Invalid { field: "transitions", reason: format!("server overloaded: {} transitions already held back", self.pending_items) };
                *self.rejected.entry("overloaded").or_insert(0) += 1;
                return Offer::Rejected(e);
            }
            // In the server's custody from here: logged now, stored when allowed.
            self.log(payload);
            self.pending_items += n;
            self.pending.push_back((b, payload.to_vec()));
            return Offer::Pending;
        }
        self.log(payload);
        let (new, duplicates) = self.store(&b);
        Offer::Stored { new, duplicates }
    }

    fn insert_allowed(&self, n: usize) -> bool {
        match self.kind {
            TableKind::Uniform => self.limiter.can_insert(n as u64, self.table.len() as u64),
            TableKind::Fifo => self.table.free() >= n,
        }
    }

    /// Charges a refused batch to its origin (and logs the refusal, so that a restart
    /// does not reopen the seqs the worker has since dropped).
    fn refuse(&mut self, b: &TransitionBatch, reason: &str) {
        let lim = self.cfg.limits();
        self.origins.raise_floor(&b.worker, b.epoch, b.floor);
        self.origins.refuse(&b.worker, b.epoch, &b.seq, reason, &lim);
    }

    fn log(&mut self, payload: &[u8]) {
        if let Some(p) = &mut self.persist {
            if let Err(e) = p.append(payload) {
                tracing::error!("replay log: {e}; continuing in memory");
                *self.rejected.entry("log_write_failed").or_insert(0) += 1;
            }
        }
    }

    /// Stores the new transitions of a batch; returns (new, duplicates).
    fn store(&mut self, b: &TransitionBatch) -> (usize, usize) {
        let (mut new, mut dup) = (0, 0);
        let lim = self.cfg.limits();
        self.origins.raise_floor(&b.worker, b.epoch, b.floor);
        for k in 0..b.len() {
            match self.origins.admit(&b.worker, b.epoch, b.seq[k], &lim) {
                Admit::New => {
                    self.table.push_from(b, k, stream_id(&b.worker, b.epoch, b.env_slot[k]));
                    new += 1;
                }
                Admit::Duplicate => dup += 1,
                Admit::Deferred => *self.rejected.entry("deferred").or_insert(0) += 1,
            }
        }
        self.limiter.inserted(new as u64);
        (new, dup)
    }

    /// Admits held-back batches the limiter now allows (in arrival order).
    pub fn drain_pending(&mut self) -> usize {
        if self.cfg.lockstep {
            return 0;
        }
        let mut moved = 0;
        while let Some((b, _)) = self.pending.front() {
            if !self.insert_allowed(b.len()) {
                break;
            }
            let (b, _) = self.pending.pop_front().unwrap();
            self.pending_items -= b.len();
            moved += self.store(&b).0;
        }
        moved
    }

    /// Lockstep: commits every staged batch in canonical order (policy version,
    /// worker, epoch, first seq), so the table's order never depends on arrival order.
    pub fn commit_staged(&mut self) {
        let mut staged: Vec<(TransitionBatch, Vec<u8>)> = self.pending.drain(..).collect();
        self.pending_items = 0;
        staged.sort_by(|(a, _), (b, _)| {
            let ka = (a.policy_version.first().copied(), &a.worker, a.epoch, a.seq.first().copied());
            let kb = (b.policy_version.first().copied(), &b.worker, b.epoch, b.seq.first().copied());
            ka.cmp(&kb)
        });
        for (b, _) in staged {
            self.store(&b);
        }
    }

    /// Transitions inserted so far plus those staged (lockstep accounting).
    pub fn inserted_with_staged(&self) -> u64 {
        self.table.inserted + self.pending_items as u64
    }

    /// Answers a sample request now if possible.
    pub fn try_sample(&mut self, req: &SampleRequest) -> Option<SampleBatch> {
        let n = req.batch as usize;
        if req.table != self.kind {
            return None;
        }
        if self.cfg.lockstep {
            if self.inserted_with_staged() < req.wait_for_inserted {
                return None;
            }
            self.commit_staged();
        } else if self.table.inserted < req.wait_for_inserted {
            return None;
        }
        let out = match self.kind {
            TableKind::Uniform => {
                if !self.cfg.lockstep && !self.limiter.can_sample(n as u64, self.table.len() as u64) {
                    return None;
                }
                if self.table.is_empty() {
                    return None;
                }
                match req.seed {
                    Some(seed) => {
                        let mut r = Pcg64Mcg::seed_from_u64(seed);
                        self.table.sample(n, &mut r)
                    }
                    None => self.table.sample(n, &mut self.rng),
                }
            }
            TableKind::Fifo => {
                if self.table.len() < n {
                    return None;
                }
                self.table.take(n)
            }
        };
        self.limiter.sampled(out.len() as u64);
        self.batches_served += 1;
        self.drain_pending();
        Some(out)
    }

    pub fn pending_items(&self) -> usize {
        self.pending_items
    }

    /// Whether workers may keep sending (the limiter is not holding anything back).
    pub fn accepting(&self) -> bool {
        self.pending.is_empty() || self.cfg.lockstep
    }

    pub fn stats(&self) -> ReplayStats {
        ReplayStats {
            size: self.table.len() as u64,
            capacity: self.table.capacity as u64,
            inserted: self.table.inserted,
            sampled: self.table.sampled,
            batches_served: self.batches_served,
            duplicates: self.origins.duplicates(),
            gaps: self.origins.gaps(),
            refused: self.origins.refused(),
            rejected: self.rejected.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
            pending: self.pending_items as u64,
            accepting: self.accepting(),
            origins: self
                .origins
                .streams
                .iter()
                .map(|((w, e), s)| OriginStats { worker: w.clone(), epoch: *e, watermark: s.next, inserted: s.inserted, duplicates: s.duplicates, gaps: s.gaps(), refused: s.refused, lost: s.lost, refusals: s.refusals.iter().cloned().collect() })
                .collect(),
        }
    }

    /// The snapshot body of the current state, stamped with a new log generation.
    pub fn snapshot_body(&mut self) -> Option<(u64, Vec<u8>)> {
        let p = self.persist.as_mut()?;
        let generation = match p.rotate() {
            Ok(g) => g,
            Err(e) => {
                tracing::error!("replay snapshot: {e}");
                return None;
            }
        };
        // Staged/pending batches are not in the table yet: keep them in the new log.
        let pending: Vec<Vec<u8>> = self.pending.iter().map(|(_, p)| p.clone()).collect();
        let st = State { table: self.table.clone(), origins: self.origins.clone(), limiter: self.limiter.clone(), generation };
        let body = Persistence::encode_state(&st);
        for payload in pending {
            self.log(&payload);
        }
        Some((generation, body))
    }

    pub fn flush(&mut self) {
        if let Some(p) = &mut self.persist {
            if let Err(e) = p.flush() {
                tracing::error!("replay log flush: {e}");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use navrl_proto::{encode, F32s};

    const D: Dims = Dims { obs_dim: 3, act_dim: 2 };

    fn batch(worker: &str, epoch: u64, seqs: std::ops::Range<u64>) -> TransitionBatch {
        let n = (seqs.end - seqs.start) as usize;
        let v = |k: usize| F32s((0..k).map(|i| i as f32 * 0.5).collect());
        TransitionBatch {
            worker: worker.into(),
            epoch,
            floor: 0,
            obs_dim: 3,
            act_dim: 2,
            seq: seqs.clone().collect(),
            policy_version: vec![0; n],
            env_slot: vec![0; n],
            step: seqs.map(|s| s as u32).collect(),
            obs: v(3 * n),
            next_obs: v(3 * n),
            action: v(2 * n),
            prev_action: v(2 * n),
            reward: v(n),
            done: vec![0; n],
            truncated: vec![0; n],
            logp: F32s::default(),
        }
    }

    fn cfg(dir: Option<PathBuf>) -> ReplayConfig {
        ReplayConfig { capacity: 1000, data_dir: dir, limiter: LimiterConfig { samples_per_insert: 2.0, min_size: 10, error_buffer: 20.0 }, ..Default::default() }
    }

    #[test]
    fn exactly_once_and_limited() {
        let (mut s, _) = ReplayState::open(cfg(None), D, 1).unwrap();
        assert_eq!(s.offer(None, &encode(&batch("a", 0, 0..8))), Offer::Stored { new: 8, duplicates: 0 });
        assert_eq!(s.offer(None, &encode(&batch("a", 0, 4..12))), Offer::Stored { new: 4, duplicates: 4 });
        assert!(matches!(s.offer(None, b"junk"), Offer::Rejected(_)));
        assert_eq!(s.stats().rejected, vec![("too_short".to_string(), 1)]);
        let req = SampleRequest { batch: 4, table: TableKind::Uniform, seed: Some(3), wait_for_inserted: 0 };
        // 12 items, spi 2: diff 24, min_diff 0: six batches of 4 allowed... then held back.
        let mut served = 0;
        while s.try_sample(&req).is_some() {
            served += 1;
        }
        assert_eq!(served, 6);
        // Inserting far ahead of sampling is held back, not dropped.
        let mut seq = 12;
        let mut pending = 0;
        for _ in 0..10 {
            if s.offer(None, &encode(&batch("a", 0, seq..seq + 5))) == Offer::Pending {
                pending += 1;
            }
            seq += 5;
        }
        assert!(pending > 0);
        assert!(!s.accepting());
        while s.try_sample(&req).is_some() {}
        let st = s.stats();
        assert_eq!(st.inserted + st.pending, 62, "every transition is stored or still held");
        assert_eq!(st.origins[0].duplicates, 4);
    }

    #[test]
    fn refusals_are_charged_to_the_origin_that_sent_them() {
        let (mut s, _) = ReplayState::open(cfg(None), D, 1).unwrap();
        s.offer(Some("a"), &encode(&batch("a", 0, 0..4)));
        // Invalid content from a sound origin: refused, charged, the watermark passes it.
        let mut bad = batch("a", 0, 4..8);
        bad.logp = F32s(vec![0.0; 2]);
        assert!(matches!(s.offer(Some("a"), &encode(&bad)), Offer::Rejected(_)));
        let o = &s.stats().origins[0];
        assert_eq!((o.watermark, o.inserted, o.refused), (8, 4, 4), "{o:?}");
        assert!(o.refusals[0].reason.contains("logp"), "{o:?}");
        // A batch claiming another worker's origin on this key: refused, charged to nobody.
        assert!(matches!(s.offer(Some("b"), &encode(&batch("a", 0, 8..12))), Offer::Rejected(_)));
        assert_eq!(s.stats().origins[0].watermark, 8);
        assert_eq!(s.stats().rejected.iter().find(|(k, _)| k == "origin_mismatch").map(|(_, v)| *v), Some(1));
        assert_eq!(s.stats().gaps, 0);
    }

    #[test]
    fn a_floor_above_what_the_server_has_counts_as_lost_and_does_not_stall() {
        // A server that lost its data sees a worker that already dropped seqs 0..100.
        let (mut s, _) = ReplayState::open(cfg(None), D, 1).unwrap();
        let mut b = batch("a", 3, 100..110);
        b.floor = 100;
        assert_eq!(s.offer(Some("a"), &encode(&b)), Offer::Stored { new: 10, duplicates: 0 });
        let o = &s.stats().origins[0];
        assert_eq!((o.watermark, o.lost, o.gaps), (110, 100, 100));
    }

    #[test]
    fn same_seed_same_sample() {
        let (mut a, _) = ReplayState::open(cfg(None), D, 1).unwrap();
        let (mut b, _) = ReplayState::open(cfg(None), D, 2).unwrap();
        for s in [&mut a, &mut b] {
            s.offer(None, &encode(&batch("a", 0, 0..50)));
        }
        let req = SampleRequest { batch: 16, table: TableKind::Uniform, seed: Some(99), wait_for_inserted: 0 };
        assert_eq!(a.try_sample(&req), b.try_sample(&req));
    }

    #[test]
    fn survives_restart_and_skips_corruption() {
        let dir = tempfile::tempdir().unwrap();
        let c = cfg(Some(dir.path().to_path_buf()));
        {
            let (mut s, _) = ReplayState::open(c.clone(), D, 1).unwrap();
            s.offer(None, &encode(&batch("a", 0, 0..20)));
            let (g, body) = s.snapshot_body().unwrap();
            Persistence::write_snapshot(dir.path(), g, &body).unwrap();
            s.offer(None, &encode(&batch("a", 0, 20..30)));
            s.offer(None, &encode(&batch("b", 1, 0..5)));
            s.flush();
        }
        let (s, report) = ReplayState::open(c.clone(), D, 1).unwrap();
        assert_eq!(s.table.len(), 35, "{report:?}");
        assert_eq!((report.snapshot_items, report.log_records), (20, 2));
        assert!(report.problems.is_empty());
        // Corrupt the log's last record: it is reported and skipped, the rest loads.
        let log = std::fs::read_dir(dir.path()).unwrap().flatten().find(|e| e.file_name().to_string_lossy().starts_with("log-")).unwrap().path();
        let mut bytes = std::fs::read(&log).unwrap();
        let last = bytes.len() - 3;
        bytes[last] ^= 0xff;
        std::fs::write(&log, &bytes).unwrap();
        let (s, report) = ReplayState::open(c.clone(), D, 1).unwrap();
        assert_eq!(s.table.len(), 30);
        assert_eq!(report.problems.len(), 1, "{report:?}");
        // A corrupt snapshot is set aside, never loaded.
        let snap = dir.path().join("snapshot.bin");
        let mut bytes = std::fs::read(&snap).unwrap();
        bytes[40] ^= 0x55;
        std::fs::write(&snap, &bytes).unwrap();
        let (_, report) = ReplayState::open(c, D, 1).unwrap();
        assert!(report.problems.iter().any(|p| p.contains("corrupt snapshot")), "{report:?}");
        assert!(dir.path().join("snapshot.bin.corrupt").exists());
    }
}
