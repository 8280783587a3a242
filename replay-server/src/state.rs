//! The replay server's state machine, without networking: offered payloads become
//! table items exactly once (by origin), the rate limiter holds inserts or samples
//! back (never drops them), and every accepted batch goes to the write-ahead log.
//! What an origin sees acknowledged is what the log holds on disk: a watermark is
//! published only once the records up to it are committed ([`crate::wal`]).

use crate::dedup::{Admit, Limits, Origins};
use crate::limiter::{LimiterConfig, RateLimiter};
use crate::persist::{LoadReport, Persistence, State};
use crate::wal::{Wal, WalConfig};
use crate::table::Table;
use navrl_proto::{decode_unvalidated, Dims, Message, OriginStats, PriorityUpdate, ProtoError, ReplayStats, SampleBatch, SampleRequest, TableKind, TransitionBatch};
use navrl_proto::cuts::Cuts;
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
    /// uniform (DDPG), fifo (PPO) or prioritized (DDPG with prioritised replay).
    pub table: String,
    /// Prioritised tables: items are drawn in proportion to priority^alpha (0.6, as
    /// in Schaul et al. 2016 and Acme's DQN).
    pub priority_exponent: f64,
    pub limiter: LimiterConfig,
    /// Where snapshots and the append log live; none keeps everything in memory.
    pub data_dir: Option<PathBuf>,
    /// Sync the log to disk before acknowledging (false: the page cache is trusted,
    /// so a machine crash can lose acknowledged data; a process crash cannot).
    pub fsync: bool,
    /// Group commit: a commit once this many records wait, or this long after the first.
    pub commit_records: usize,
    pub commit_interval_ms: u64,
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
    /// An origin with nothing missing and silent this long (s) leaves the stats and is
    /// kept as a compact watermark.
    pub origin_idle_s: u64,
    /// Most retired origins remembered; beyond it the oldest are forgotten, and any
    /// origin from a worker start before theirs is refused.
    pub retired_limit: usize,
    /// Sample queries waiting at most; beyond it new ones are refused at once.
    pub query_limit: usize,
    /// Lockstep: transitions per round, and where to write the table's part of each
    /// cut (set by `navrl train`).
    #[serde(skip)]
    pub lockstep_transitions: u64,
    #[serde(skip)]
    pub cuts: Option<Cuts>,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        ReplayConfig {
            // Ten times the paper's 100,000 (docs/training.md, "A bigger replay table").
            capacity: 1_000_000,
            table: "uniform".into(),
            priority_exponent: 0.6,
            limiter: LimiterConfig::default(),
            data_dir: None,
            fsync: true,
            commit_records: 256,
            commit_interval_ms: 20,
            snapshot_interval_s: 60,
            pending_limit: 400_000,
            stats_interval_ms: 500,
            query_wait_ms: 8_000,
            lockstep: false,
            dedup_window: Limits::default().window,
            dedup_max_ranges: Limits::default().max_ranges,
            origin_idle_s: 600,
            retired_limit: 65_536,
            query_limit: 256,
            lockstep_transitions: 0,
            cuts: None,
        }
    }
}

impl ReplayConfig {
    pub fn table_kind(&self) -> Result<TableKind, String> {
        match self.table.as_str() {
            "uniform" => Ok(TableKind::Uniform),
            "fifo" => Ok(TableKind::Fifo),
            "prioritized" => Ok(TableKind::Prioritized),
            other => Err(format!("replay.table `{other}` is not uniform, fifo or prioritized")),
        }
    }

    /// The table kind, with a prioritised table's own limits: not in lockstep (`lockstep`:
    /// whether the run is), and an exponent in [0, 1].
    pub fn checked_table_kind(&self, lockstep: bool) -> Result<TableKind, String> {
        let kind = self.table_kind()?;
        if kind == TableKind::Prioritized {
            if lockstep {
                return Err("replay.table `prioritized` does not run in lockstep: the learner's priority updates would race the round's samples, and the run would not repeat".into());
            }
            if !(self.priority_exponent.is_finite() && (0.0..=1.0).contains(&self.priority_exponent)) {
                return Err(format!("replay.priority_exponent must be in [0, 1], got {}", self.priority_exponent));
            }
        }
        Ok(kind)
    }

    pub fn limits(&self) -> Limits {
        Limits { window: self.dedup_window, max_ranges: self.dedup_max_ranges }
    }

    pub fn wal(&self) -> WalConfig {
        WalConfig { fsync: self.fsync, commit_interval: std::time::Duration::from_millis(self.commit_interval_ms.max(1)), commit_records: self.commit_records.max(1) }
    }
}

/// What an origin has on disk: the acknowledgement its worker sees.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Acked {
    pub next: u64,
    pub refused: u64,
    pub lost: u64,
}

impl Acked {
    fn of(s: &crate::dedup::Stream) -> Acked {
        Acked { next: s.next, refused: s.refused, lost: s.lost }
    }
}

/// Where a payload comes from.
#[derive(Clone, Copy)]
enum Source<'a> {
    /// The network, on this worker's key: checked against it, logged, may be held back.
    Key(&'a str),
    /// A trusted caller in this process: logged, may be held back.
    Local,
    /// The log, at start: neither logged again nor held back.
    Replay,
}

/// Largest stats message the server builds (the wire limit is 1 MiB).
const STATS_BUDGET: usize = 900 << 10;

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
    wal: Option<Wal>,
    /// Origins whose newest log record is not committed yet: (record, origin, state).
    unsynced: VecDeque<(u64, (String, u64), Acked)>,
    /// What the disk holds, per origin (with persistence).
    acked: BTreeMap<(String, u64), Acked>,
    /// Decoded batches waiting for the limiter (or a lockstep commit), with payloads
    /// and their log record.
    pending: VecDeque<(TransitionBatch, Vec<u8>, u64)>,
    pending_items: usize,
    pub rejected: BTreeMap<&'static str, u64>,
    pub batches_served: u64,
    pub snapshot_failures: u64,
    /// Priorities set, and those whose items had already been overwritten.
    pub priorities_applied: u64,
    pub priorities_stale: u64,
    /// Wall-clock milliseconds, as the service last set them (origin activity).
    now_ms: u64,
    rng: Pcg64Mcg,
}

impl ReplayState {
    /// Builds the state, reloading snapshots and logs from `data_dir` if present.
    pub fn open(cfg: ReplayConfig, dims: Dims, seed: u64) -> Result<(ReplayState, LoadReport), String> {
        let kind = cfg.checked_table_kind(cfg.lockstep)?;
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
        let mut state = state;
        if kind == TableKind::Prioritized {
            state.table = state.table.prioritized(cfg.priority_exponent);
        }
        if state.table.obs_dim != dims.obs_dim || state.table.act_dim != dims.act_dim || state.table.is_fifo() != fifo {
            return Err(format!(
                "snapshot in {} holds a {} table of obs {} act {}, this run needs {} obs {} act {}; move it away to start fresh",
                cfg.data_dir.as_ref().map(|d| d.display().to_string()).unwrap_or_default(),
                if state.table.is_fifo() { "fifo" } else { "uniform" }, state.table.obs_dim, state.table.act_dim,
                cfg.table, dims.obs_dim, dims.act_dim
            ));
        }
        let now_ms = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis() as u64).unwrap_or(0);
        let mut s = ReplayState {
            kind,
            table: state.table,
            origins: state.origins,
            limiter: state.limiter,
            persist: None,
            wal: None,
            unsynced: VecDeque::new(),
            acked: BTreeMap::new(),
            pending: VecDeque::new(),
            pending_items: 0,
            rejected: BTreeMap::new(),
            batches_served: 0,
            snapshot_failures: 0,
            priorities_applied: 0,
            priorities_stale: 0,
            now_ms,
            rng: Pcg64Mcg::seed_from_u64(seed),
            dims,
            cfg,
        };
        // Replay the logs through the same checks, without re-logging or holding back.
        for payload in replay {
            if let Err(e) = s.admit_payload(Source::Replay, &payload) {
                report.problems.push(format!("log record refused: {e}"));
            }
        }
        // Everything restored is on disk.
        s.acked = s.origins.streams.iter().map(|(k, st)| (k.clone(), Acked::of(st))).collect();
        if let Some(p) = &persist {
            s.wal = Some(Wal::open(p.dir(), p.generation(), s.cfg.wal()).map_err(|e| format!("starting the log writer: {e}"))?);
        }
        s.persist = persist;
        Ok((s, report))
    }

    pub fn reject(&mut self, e: &ProtoError) {
        *self.rejected.entry(e.reason()).or_insert(0) += 1;
    }

    /// Sets the clock origins are stamped with; retires idle origins.
    pub fn tick(&mut self, now_ms: u64) {
        self.now_ms = now_ms;
        let idle = self.cfg.origin_idle_s.saturating_mul(1000);
        let pending: std::collections::BTreeSet<(String, u64)> = self.pending.iter().map(|(b, _, _)| (b.worker.clone(), b.epoch)).collect();
        let waiting: std::collections::BTreeSet<(String, u64)> = self.unsynced.iter().map(|(_, o, _)| o.clone()).collect();
        let durable = |k: &(String, u64), st: &crate::dedup::Stream, acked: &BTreeMap<(String, u64), Acked>| acked.get(k).is_some_and(|a| a.next == st.next);
        let done: Vec<(String, u64)> = self
            .origins
            .streams
            .iter()
            .filter(|(k, st)| st.ahead.is_empty() && now_ms.saturating_sub(st.last_ms) > idle && !pending.contains(*k) && !waiting.contains(*k) && (self.wal.is_none() || durable(k, st, &self.acked)))
            .map(|(k, _)| k.clone())
            .collect();
        for k in done {
            self.origins.retire(&k, self.cfg.retired_limit);
            self.acked.remove(&k);
        }
    }

    /// Decodes and checks a payload, then stores it, holds it back or refuses it.
    fn admit_payload(&mut self, src: Source, payload: &[u8]) -> Result<Offer, ProtoError> {
        let b = decode_unvalidated::<TransitionBatch>(payload)?;
        if let Source::Key(k) = src {
            if k != b.worker {
                *self.rejected.entry("origin_mismatch").or_insert(0) += 1;
                return Err(ProtoError::Invalid { field: "worker", reason: format!("`{}` does not match the key expression's worker `{k}`", b.worker.chars().take(64).collect::<String>()) });
            }
        }
        if let Err(reason) = self.origins.check_live(&b.worker, b.epoch) {
            *self.rejected.entry("retired_origin").or_insert(0) += 1;
            return Err(ProtoError::Invalid { field: "epoch", reason });
        }
        let logged = !matches!(src, Source::Replay);
        if let Err(e) = b.validate(&self.dims) {
            self.reject(&e);
            if b.origin_is_sound() {
                // Logged without its columns, so that refusals cost the disk a few bytes
                // a transition: replayed after a restart, the stub is refused and
                // charged to its origin the same way (its reason reads "length").
                let stub = TransitionBatch { worker: b.worker.clone(), epoch: b.epoch, floor: b.floor, obs_dim: b.obs_dim, act_dim: b.act_dim, seq: b.seq.clone(), ..Default::default() };
                let lsn = if logged { self.log_if(true, &navrl_proto::encode(&stub)) } else { None };
                self.refuse(&b, &e.to_string());
                self.note(&b.worker, b.epoch, lsn);
            }
            return Err(e);
        }
        let n = b.len();
        // Replayed records are never held back: they were accepted once already.
        let must_wait = logged && (self.cfg.lockstep || !self.pending.is_empty() || !self.insert_allowed(n));
        if must_wait {
            if self.pending_items + n > self.cfg.pending_limit {
                *self.rejected.entry("overloaded").or_insert(0) += 1;
                return Err(ProtoError::Invalid { field: "transitions", reason: format!("server overloaded: {} transitions already held back", self.pending_items) });
            }
            // In the server's custody from here: logged now, stored when allowed.
            let lsn = self.log_if(true, payload).unwrap_or(0);
            self.pending_items += n;
            self.pending.push_back((b, payload.to_vec(), lsn));
            return Ok(Offer::Pending);
        }
        let lsn = self.log_if(logged, payload);
        let (new, duplicates) = self.store(&b);
        self.note(&b.worker, b.epoch, lsn);
        Ok(Offer::Stored { new, duplicates })
    }

    /// Offers a transition payload that arrived on the key of worker `from` (None: a
    /// trusted caller). A batch whose `worker` is not `from` is refused unattributed; a
    /// well-framed batch with invalid content is refused and charged to its origin, so
    /// the worker learns which seqs were refused and why.
    pub fn offer(&mut self, from: Option<&str>, payload: &[u8]) -> Offer {
        let src = match from {
            Some(k) => Source::Key(k),
            None => Source::Local,
        };
        match self.admit_payload(src, payload) {
            Ok(o) => o,
            Err(e) => {
                if matches!(e, ProtoError::TooLarge { .. } | ProtoError::TooShort(_) | ProtoError::BadMagic(_) | ProtoError::Version { .. } | ProtoError::UnknownKind(_) | ProtoError::WrongKind { .. } | ProtoError::Body { .. } | ProtoError::Trailing { .. }) {
                    self.reject(&e);
                }
                Offer::Rejected(e)
            }
        }
    }

    fn insert_allowed(&self, n: usize) -> bool {
        match self.kind {
            TableKind::Uniform | TableKind::Prioritized => self.limiter.can_insert(n as u64, self.table.len() as u64),
            TableKind::Fifo => self.table.free() >= n,
        }
    }

    /// Charges a refused batch to its origin.
    fn refuse(&mut self, b: &TransitionBatch, reason: &str) {
        let lim = self.cfg.limits();
        self.origins.raise_floor(&b.worker, b.epoch, b.floor);
        self.origins.refuse(&b.worker, b.epoch, &b.seq, reason, &lim);
        self.origins.touch(&b.worker, b.epoch, self.now_ms);
    }

    /// Appends to the log when `yes` and there is one; the record's number.
    fn log_if(&mut self, yes: bool, payload: &[u8]) -> Option<u64> {
        if !yes {
            return None;
        }
        self.wal.as_mut().map(|w| w.append(payload))
    }

    /// Remembers that the origin's state is acknowledged once record `lsn` is durable.
    fn note(&mut self, worker: &str, epoch: u64, lsn: Option<u64>) {
        let key = (worker.to_string(), epoch);
        let Some(st) = self.origins.streams.get(&key) else { return };
        let a = Acked::of(st);
        match (lsn, self.wal.is_some()) {
            (Some(l), true) => self.unsynced.push_back((l, key, a)),
            _ => {
                self.acked.insert(key, a);
            }
        }
    }

    /// Moves what the log has committed into the acknowledgements.
    pub fn refresh_durable(&mut self) {
        let Some(w) = &self.wal else { return };
        let durable = w.durable();
        while self.unsynced.front().is_some_and(|(l, _, _)| *l <= durable) {
            let (_, k, a) = self.unsynced.pop_front().unwrap();
            let e = self.acked.entry(k).or_default();
            *e = Acked { next: e.next.max(a.next), refused: e.refused.max(a.refused), lost: e.lost.max(a.lost) };
        }
    }

    /// Why the log cannot write, while it cannot.
    pub fn durability_error(&self) -> Option<String> {
        self.wal.as_ref().and_then(|w| w.error())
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
        self.origins.touch(&b.worker, b.epoch, self.now_ms);
        self.limiter.inserted(new as u64);
        (new, dup)
    }

    /// Admits held-back batches the limiter now allows (in arrival order).
    pub fn drain_pending(&mut self) -> usize {
        if self.cfg.lockstep {
            return 0;
        }
        let mut moved = 0;
        while let Some((b, _, _)) = self.pending.front() {
            if !self.insert_allowed(b.len()) {
                break;
            }
            let (b, _, lsn) = self.pending.pop_front().unwrap();
            self.pending_items -= b.len();
            moved += self.store(&b).0;
            self.note(&b.worker, b.epoch, Some(lsn));
        }
        moved
    }

    /// Lockstep: commits every staged batch in canonical order (policy version,
    /// worker, epoch, first seq), so the table's order never depends on arrival order.
    pub fn commit_staged(&mut self) {
        let mut staged: Vec<(TransitionBatch, Vec<u8>, u64)> = self.pending.drain(..).collect();
        self.pending_items = 0;
        staged.sort_by(|(a, _, _), (b, _, _)| {
            let ka = (a.policy_version.first().copied(), &a.worker, a.epoch, a.seq.first().copied());
            let kb = (b.policy_version.first().copied(), &b.worker, b.epoch, b.seq.first().copied());
            ka.cmp(&kb)
        });
        for (b, _, lsn) in staged {
            self.store(&b);
            self.note(&b.worker, b.epoch, Some(lsn));
        }
    }

    /// Lockstep: once a round's transitions are committed, and before any of that
    /// round's samples, the table is its part of the round's cut. A cut that cannot
    /// be written is counted with the snapshot failures and logged; the run goes on.
    fn write_cut_if_due(&mut self) {
        let t = self.cfg.lockstep_transitions;
        let Some(cuts) = &self.cfg.cuts else { return };
        let round = self.table.inserted / t.max(1);
        if t == 0 || self.table.inserted % t != 0 || !cuts.due(round) {
            return;
        }
        let dir = cuts.replay_dir(round);
        let body = Persistence::encode_parts(&self.table, &self.origins, &self.limiter, 0);
        if let Err(e) = std::fs::create_dir_all(&dir).map_err(|e| e.to_string()).and_then(|_| Persistence::write_snapshot(&dir, 0, &body).map_err(|e| e.to_string())) {
            self.snapshot_failed(&format!("lockstep cut at round {round} in {}: {e}", dir.display()));
        }
    }

    /// Transitions inserted so far plus those staged (lockstep accounting).
    pub fn inserted_with_staged(&self) -> u64 {
        self.table.inserted + self.pending_items as u64
    }

    /// Why a request can never be answered (the wrong table, or more inserts than
    /// could arrive while it waits), or None.
    pub fn impossible(&self, req: &SampleRequest) -> Option<String> {
        if req.table != self.kind {
            return Some(format!("this server holds a {:?} table, the request asks for {:?}", self.kind, req.table));
        }
        let reachable = self.inserted_with_staged().saturating_add((self.cfg.pending_limit + self.cfg.capacity) as u64 * 64);
        if req.wait_for_inserted > reachable {
            return Some(format!("wait_for_inserted {} is beyond anything this server will insert soon ({} so far)", req.wait_for_inserted, self.inserted_with_staged()));
        }
        if req.table == TableKind::Fifo && req.batch as usize > self.cfg.capacity {
            return Some(format!("a FIFO batch of {} exceeds the table's capacity {}", req.batch, self.cfg.capacity));
        }
        None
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
            let staged = self.pending_items > 0;
            self.commit_staged();
            if staged {
                self.write_cut_if_due();
            }
        } else if self.table.inserted < req.wait_for_inserted {
            return None;
        }
        let out = match self.kind {
            TableKind::Uniform | TableKind::Prioritized => {
                if !self.cfg.lockstep && !self.limiter.can_sample(n as u64, self.table.len() as u64) {
                    return None;
                }
                if self.table.is_empty() {
                    return None;
                }
                let mut seeded = req.seed.map(Pcg64Mcg::seed_from_u64);
                let rng = seeded.as_mut().unwrap_or(&mut self.rng);
                if self.kind == TableKind::Prioritized {
                    self.table.sample_prioritized(n, rng)
                } else {
                    self.table.sample(n, rng)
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

    /// Applies a learner's priority update to a prioritised table; one for any other
    /// table is refused and counted.
    pub fn prioritize(&mut self, u: &PriorityUpdate) -> Result<usize, String> {
        if !self.table.is_prioritized() {
            *self.rejected.entry("priorities_unused").or_insert(0) += 1;
            return Err(format!("this server holds a {:?} table, which keeps no priorities", self.kind));
        }
        let applied = self.table.update_priorities(u);
        self.priorities_applied += applied as u64;
        self.priorities_stale += (u.key.len() - applied) as u64;
        Ok(applied)
    }

    pub fn pending_items(&self) -> usize {
        self.pending_items
    }

    /// Whether workers may keep sending: the limiter holds nothing back and the log
    /// can write.
    pub fn accepting(&self) -> bool {
        (self.pending.is_empty() || self.cfg.lockstep) && self.durability_error().is_none()
    }

    pub fn stats(&self) -> ReplayStats {
        // Most recently active first, within the size budget: every origin still
        // producing is there, whatever the number of worker starts.
        let mut live: Vec<(&(String, u64), &crate::dedup::Stream)> = self.origins.streams.iter().collect();
        live.sort_by_key(|(_, s)| std::cmp::Reverse(s.last_ms));
        let mut origins = vec![];
        let mut size = 0usize;
        for ((w, e), s) in live {
            let a = if self.wal.is_some() { self.acked.get(&(w.clone(), *e)).copied().unwrap_or_default() } else { Acked::of(s) };
            let o = OriginStats { worker: w.clone(), epoch: *e, watermark: a.next, inserted: s.inserted, duplicates: s.duplicates, gaps: s.gaps(), refused: a.refused, lost: a.lost, refusals: s.refusals.iter().cloned().collect() };
            size += 80 + w.len() + o.refusals.iter().map(|r| 32 + r.reason.len()).sum::<usize>();
            if size > STATS_BUDGET {
                break;
            }
            origins.push(o);
        }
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
            origins,
            durability_error: self.durability_error().unwrap_or_default(),
            snapshot_failures: self.snapshot_failures,
            retired_origins: self.origins.retired.len() as u64,
            // Filled in where the stats are published.
            presence: Default::default(),
        }
    }

    /// The snapshot body of the current state, stamped with a new log generation.
    pub fn snapshot_body(&mut self) -> Option<(u64, Vec<u8>)> {
        let p = self.persist.as_mut()?;
        let generation = p.rotate();
        if let Err(e) = self.wal.as_ref().map(|w| w.rotate(generation)).unwrap_or(Ok(())) {
            self.snapshot_failures += 1;
            tracing::error!("replay snapshot: the log cannot start generation {generation}: {e} ({} snapshot failures)", self.snapshot_failures);
            return None;
        }
        // Held-back batches are not in the table yet: keep them in the new log.
        let pending: Vec<Vec<u8>> = self.pending.iter().map(|(_, p, _)| p.clone()).collect();
        // Encoded from borrows: a clone of the table would copy its whole preallocated
        // capacity (about 620 MB at a million slots) on the loop that acknowledges.
        let body = Persistence::encode_parts(&self.table, &self.origins, &self.limiter, generation);
        for (k, payload) in pending.into_iter().enumerate() {
            if let Some(lsn) = self.log_if(true, &payload) {
                self.pending[k].2 = lsn;
            }
        }
        Some((generation, body))
    }

    /// Commits everything handed to the log (at a clean stop).
    pub fn sync(&mut self) -> Result<(), String> {
        match &self.wal {
            Some(w) => {
                let r = w.sync();
                self.refresh_durable();
                r
            }
            None => Ok(()),
        }
    }

    /// Counts a failed snapshot write.
    pub fn snapshot_failed(&mut self, e: &str) {
        self.snapshot_failures += 1;
        tracing::error!("replay snapshot failed: {e} ({} so far); the logs it would have covered are kept", self.snapshot_failures);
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
            ..Default::default()
        }
    }

    /// `b` as n-step transitions: horizons 1..=4 and last actions of their own.
    fn n_step(mut b: TransitionBatch) -> TransitionBatch {
        b.horizon = b.seq.iter().map(|s| (s % 4 + 1) as u8).collect();
        b.last_action = F32s((0..2 * b.len()).map(|i| -(i as f32) * 0.5).collect());
        b
    }

    fn cfg(dir: Option<PathBuf>) -> ReplayConfig {
        ReplayConfig { capacity: 1000, data_dir: dir, limiter: LimiterConfig { samples_per_insert: 2.0, min_size: 10, error_buffer: 20.0 }, commit_interval_ms: 1, ..Default::default() }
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
    fn a_prioritized_table_serves_keys_takes_priorities_and_survives_restart() {
        let dir = tempfile::tempdir().unwrap();
        let pcfg = || ReplayConfig { table: "prioritized".into(), ..cfg(Some(dir.path().to_path_buf())) };
        let (mut s, _) = ReplayState::open(pcfg(), D, 1).unwrap();
        s.offer(None, &encode(&batch("a", 0, 0..50)));
        let req = SampleRequest { batch: 16, table: TableKind::Prioritized, seed: Some(5), wait_for_inserted: 0 };
        let b = s.try_sample(&req).unwrap();
        assert_eq!((b.key.len(), b.probability.len()), (16, 16));
        assert!(b.probability.0.iter().all(|p| (*p - 0.02).abs() < 1e-6), "50 items at one priority");
        // Nearly all the weight on key 7.
        let keys: Vec<u64> = (0..50).collect();
        let mut pr = vec![0.0f32; 50];
        pr[7] = 1.0;
        assert_eq!(s.prioritize(&PriorityUpdate { key: keys, priority: F32s(pr) }), Ok(50));
        let b = s.try_sample(&SampleRequest { seed: Some(6), ..req.clone() }).unwrap();
        // The 49 others keep MIN_PRIORITY^0.6 each, about 1 % of the mass together.
        assert!(b.key.iter().filter(|k| **k == 7).count() >= 15, "{:?}", b.key);
        assert!(s.prioritize(&PriorityUpdate { key: vec![1_000], priority: F32s(vec![1.0]) }).is_ok_and(|n| n == 0), "a key never inserted is skipped");
        // A uniform request to it, and priorities to a uniform table, are refused.
        assert!(s.impossible(&SampleRequest { table: TableKind::Uniform, ..req.clone() }).is_some());
        let (mut u, _) = ReplayState::open(cfg(None), D, 1).unwrap();
        assert!(u.prioritize(&PriorityUpdate { key: vec![0], priority: F32s(vec![1.0]) }).is_err());
        assert_eq!(u.rejected.get("priorities_unused"), Some(&1));
        // Restarted, it holds the same items, every one at one priority again.
        s.sync().unwrap();
        drop(s);
        let (mut r, _) = ReplayState::open(pcfg(), D, 1).unwrap();
        assert_eq!(r.table.len(), 50);
        let b = r.try_sample(&SampleRequest { seed: Some(6), ..req.clone() }).unwrap();
        assert!(b.probability.0.iter().all(|p| (*p - 0.02).abs() < 1e-6));
        // Not in lockstep, and not with an exponent outside [0, 1].
        assert!(ReplayState::open(ReplayConfig { lockstep: true, ..pcfg() }, D, 1).err().unwrap().contains("lockstep"));
        assert!(ReplayState::open(ReplayConfig { priority_exponent: 2.0, ..ReplayConfig { table: "prioritized".into(), ..cfg(None) } }, D, 1).err().unwrap().contains("priority_exponent"));
    }

    #[test]
    fn survives_restart_and_skips_corruption() {
        let dir = tempfile::tempdir().unwrap();
        // No rate limit here: everything offered is in the table at once.
        let c = ReplayConfig { limiter: LimiterConfig { samples_per_insert: 1.0, min_size: 1, error_buffer: 1e9 }, ..cfg(Some(dir.path().to_path_buf())) };
        let items = |s: &ReplayState| (0..s.table.len()).map(|i| format!("{:?}", s.table.item(i))).collect::<Vec<_>>();
        let before = {
            let (mut s, _) = ReplayState::open(c.clone(), D, 1).unwrap();
            s.offer(None, &encode(&n_step(batch("a", 0, 0..20))));
            let (g, body) = s.snapshot_body().unwrap();
            Persistence::write_snapshot(dir.path(), g, &body).unwrap();
            s.offer(None, &encode(&n_step(batch("a", 0, 20..30))));
            s.offer(None, &encode(&batch("b", 1, 0..5)));
            s.sync().unwrap();
            items(&s)
        };
        let (s, report) = ReplayState::open(c.clone(), D, 1).unwrap();
        assert_eq!(items(&s), before, "{report:?}");
        assert_eq!((s.table.item(7).horizon, s.table.item(27).horizon, s.table.item(32).horizon), (4, 4, 1), "horizons from the snapshot and the log");
        assert_eq!(s.table.item(7).last_action, &[-7.0, -7.5]);
        assert_eq!((report.snapshot_items, report.log_records), (20, 2));
        assert!(report.problems.is_empty());
        drop(s);
        // A corrupt snapshot: set aside, and the logs it covered (still there until a
        // second snapshot covers them) rebuild the same table.
        let snap = dir.path().join("snapshot.bin");
        let mut bytes = std::fs::read(&snap).unwrap();
        bytes[40] ^= 0x55;
        std::fs::write(&snap, &bytes).unwrap();
        let (s, report) = ReplayState::open(c.clone(), D, 1).unwrap();
        assert!(report.problems.iter().any(|p| p.contains("corrupt snapshot")), "{report:?}");
        assert!(dir.path().join("snapshot.bin.corrupt").exists());
        assert_eq!(items(&s), before, "recovered from the logs");
        assert_eq!(s.stats().origins.iter().map(|o| o.watermark).sum::<u64>(), 35);
        drop(s);
        // Corrupt the newest log's last record: it is reported and skipped, the rest loads.
        let mut logs: Vec<_> = std::fs::read_dir(dir.path()).unwrap().flatten().map(|e| e.path()).filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("log-") && p.extension().unwrap() == "bin").collect();
        logs.sort_by_key(|p| std::fs::metadata(p).unwrap().len());
        let log = logs.iter().find(|p| std::fs::read(p).unwrap().len() > 100).unwrap().clone();
        let mut bytes = std::fs::read(&log).unwrap();
        let last = bytes.len() - 3;
        bytes[last] ^= 0xff;
        std::fs::write(&log, &bytes).unwrap();
        let (s, report) = ReplayState::open(c, D, 1).unwrap();
        assert!(s.table.len() < 35 && s.table.len() >= 20, "{}", s.table.len());
        assert_eq!(report.problems.len(), 1, "{report:?}");
    }

    #[test]
    fn acknowledges_only_what_the_log_committed() {
        let dir = tempfile::tempdir().unwrap();
        let c = ReplayConfig { commit_interval_ms: 60_000, commit_records: 1_000_000, ..cfg(Some(dir.path().to_path_buf())) };
        let (mut s, _) = ReplayState::open(c, D, 1).unwrap();
        s.offer(Some("a"), &encode(&batch("a", 0, 0..8)));
        s.refresh_durable();
        assert_eq!(s.stats().origins[0].watermark, 0, "stored, not yet on disk");
        assert_eq!(s.table.len(), 8);
        s.sync().unwrap();
        assert_eq!(s.stats().origins[0].watermark, 8);
        // Without a data directory there is nothing to wait for.
        let (mut m, _) = ReplayState::open(cfg(None), D, 1).unwrap();
        m.offer(Some("a"), &encode(&batch("a", 0, 0..8)));
        assert_eq!(m.stats().origins[0].watermark, 8);
    }

    #[test]
    fn stats_stay_small_whatever_the_number_of_origins() {
        let unlimited = LimiterConfig { samples_per_insert: 1.0, min_size: 1, error_buffer: 1e12 };
        let (mut s, _) = ReplayState::open(ReplayConfig { origin_idle_s: 1, retired_limit: 50_000, limiter: unlimited, capacity: 1000, ..cfg(None) }, D, 1).unwrap();
        for e in 0..100_000u64 {
            if e % 1000 == 0 {
                s.tick(e);
            }
            s.offer(Some("w"), &encode(&batch("w", e + 1, 0..1)));
        }
        let st = s.stats();
        assert!(navrl_proto::encode(&navrl_proto::Stats::Replay(st.clone())).len() < 1 << 20, "stats within the 1 MiB limit");
        assert!(st.origins.iter().any(|o| o.epoch == 100_000), "the newest origins are listed");
        assert!(st.origins.iter().all(|o| o.epoch > 98_000), "only the recently active ones");
        // Idle origins retire; beyond the limit the oldest are forgotten.
        s.tick(200_000);
        let st = s.stats();
        assert!(st.origins.is_empty() && st.retired_origins <= 50_000 && st.retired_origins >= 45_000, "{}", st.retired_origins);
        assert!(matches!(s.offer(Some("w"), &encode(&batch("w", 10, 1..2))), Offer::Rejected(_)), "a forgotten origin is refused");
        assert_eq!(s.offer(Some("w"), &encode(&batch("w", 99_999, 0..2))), Offer::Stored { new: 1, duplicates: 1 }, "a retired one comes back");
    }
}
