//! Durability of the replay server: snapshots plus a write-ahead log ([`crate::wal`]).
//!
//! Files in the data directory:
//! - `snapshot.bin`: the whole state (table items in order, origin bookkeeping,
//!   counters) as of the start of its log generation, written to `snapshot.bin.tmp`,
//!   synced, then renamed; the one it replaces is kept as `snapshot.prev.bin`;
//! - `log-<generation>.bin`: every record accepted since that generation began, framed
//!   `[len u32][crc32 u32][payload]`.
//!
//! Logs are deleted only once two snapshots cover them: a corrupt `snapshot.bin` is
//! recovered from `snapshot.prev.bin` and the logs since it, and with no sound snapshot
//! at all from every log still there. On start each file is checked (magic, version,
//! length, CRC, declared sizes against the file) and the logs replayed record by record;
//! the first bad record ends a log's replay, is reported, and its tail is set aside
//! (`.corrupt`), never loaded blindly.

use crate::dedup::Origins;
use crate::limiter::RateLimiter;
use crate::table::{Item, Table};
use std::fs::{self, File, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

const SNAP_MAGIC: &[u8; 8] = b"NVRLSNAP";
/// 2: ranges in the origin bookkeeping, refusals, lost seqs.
/// 3: each item's horizon and last action (n-step returns).
const SNAP_VERSION: u32 = 3;
/// Largest table a snapshot may declare: its preallocation (bytes).
const MAX_TABLE_BYTES: u64 = 16 << 30;

#[derive(Debug, thiserror::Error)]
pub enum PersistError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> PersistError + '_ {
    move |source| PersistError::Io { path: path.display().to_string(), source }
}

/// Everything a snapshot restores.
pub struct State {
    pub table: Table,
    pub origins: Origins,
    pub limiter: RateLimiter,
    pub generation: u64,
}

/// What `load` found.
#[derive(Debug, Default)]
pub struct LoadReport {
    pub snapshot_items: usize,
    pub log_records: usize,
    /// Which snapshot the state came from: `snapshot.bin`, `snapshot.prev.bin` or none.
    pub snapshot: Option<String>,
    /// Problems found and skipped (each also logged).
    pub problems: Vec<String>,
}

pub struct Persistence {
    dir: PathBuf,
    generation: u64,
}

fn put_u64(out: &mut Vec<u8>, v: u64) {
    out.extend_from_slice(&v.to_le_bytes());
}

fn put_f32s(out: &mut Vec<u8>, v: &[f32]) {
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

struct Cursor<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.at.checked_add(n).filter(|e| *e <= self.b.len()).ok_or_else(|| format!("truncated at byte {}", self.at))?;
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn f32s(&mut self, n: usize, out: &mut Vec<f32>) -> Result<(), String> {
        out.clear();
        out.extend(self.take(n * 4)?.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])));
        Ok(())
    }
    fn left(&self) -> usize {
        self.b.len() - self.at
    }
}

/// The generation of a `log-<g>.bin` file name.
fn log_generation(name: &str) -> Option<u64> {
    name.strip_prefix("log-")?.strip_suffix(".bin")?.parse().ok()
}

impl Persistence {
    pub fn open(dir: &Path) -> Result<Persistence, PersistError> {
        fs::create_dir_all(dir).map_err(io(dir))?;
        Ok(Persistence { dir: dir.to_path_buf(), generation: 0 })
    }

    /// Serialises the state, from borrowed parts, into a snapshot body: only the items
    /// the table holds, never its preallocated capacity.
    pub fn encode_parts(t: &Table, origins: &Origins, limiter: &RateLimiter, generation: u64) -> Vec<u8> {
        let mut body = Vec::with_capacity(t.len() * (8 * t.obs_dim + 64) + 4096);
        for v in [generation, t.obs_dim as u64, t.act_dim as u64, t.capacity as u64, t.is_fifo() as u64, t.inserted, t.sampled, limiter.inserts, limiter.samples, t.len() as u64] {
            put_u64(&mut body, v);
        }
        for i in 0..t.len() {
            let it = t.item(i);
            put_f32s(&mut body, it.obs);
            put_f32s(&mut body, it.next_obs);
            put_f32s(&mut body, it.action);
            put_f32s(&mut body, it.prev_action);
            put_f32s(&mut body, it.last_action);
            put_f32s(&mut body, &[it.reward, it.logp]);
            body.push(it.done);
            body.push(it.truncated);
            body.push(it.horizon);
            put_u64(&mut body, it.version);
            put_u64(&mut body, it.stream);
            put_u64(&mut body, it.step as u64);
        }
        let origins = serde_json::to_vec(origins).expect("origins serialise");
        put_u64(&mut body, origins.len() as u64);
        body.extend_from_slice(&origins);
        body
    }

    /// Decodes a snapshot body; every size it declares is checked against the bytes
    /// that are there before anything is allocated.
    fn decode_state(body: &[u8], limiter_cfg: &crate::limiter::LimiterConfig) -> Result<State, String> {
        let mut c = Cursor { b: body, at: 0 };
        let generation = c.u64()?;
        let (o, a, cap, fifo) = (c.u64()? as usize, c.u64()? as usize, c.u64()?, c.u64()? != 0);
        if o == 0 || o > 1 << 16 || a == 0 || a > 64 || cap == 0 {
            return Err(format!("implausible dimensions obs {o} act {a} capacity {cap}"));
        }
        let item_bytes = (2 * o + 3 * a + 2) as u64 * 4 + 3 + 24;
        if cap.saturating_mul(item_bytes) > MAX_TABLE_BYTES {
            return Err(format!("a table of {cap} items of {item_bytes} bytes is beyond the {MAX_TABLE_BYTES}-byte limit"));
        }
        let (inserted, sampled, l_ins, l_samp, n) = (c.u64()?, c.u64()?, c.u64()?, c.u64()?, c.u64()?);
        if n > cap {
            return Err(format!("{n} items exceed capacity {cap}"));
        }
        if n.saturating_mul(item_bytes) > c.left() as u64 {
            return Err(format!("{n} items declared, {} bytes left", c.left()));
        }
        let mut table = Table::new(o, a, cap as usize, fifo);
        let (mut ob, mut nb, mut ab, mut pb, mut lb, mut rb) = (vec![], vec![], vec![], vec![], vec![], vec![]);
        for _ in 0..n {
            c.f32s(o, &mut ob)?;
            c.f32s(o, &mut nb)?;
            c.f32s(a, &mut ab)?;
            c.f32s(a, &mut pb)?;
            c.f32s(a, &mut lb)?;
            c.f32s(2, &mut rb)?;
            let flags = c.take(3)?;
            if !(1..=navrl_proto::MAX_HORIZON).contains(&flags[2]) {
                return Err(format!("an item's horizon is {}, must be 1..={}", flags[2], navrl_proto::MAX_HORIZON));
            }
            let (version, stream, step) = (c.u64()?, c.u64()?, c.u64()? as u32);
            table.push(&Item { obs: &ob, next_obs: &nb, action: &ab, prev_action: &pb, reward: rb[0], done: flags[0], truncated: flags[1], logp: rb[1], version, stream, step, horizon: flags[2], last_action: &lb });
        }
        table.inserted = inserted;
        table.sampled = sampled;
        let olen = c.u64()?;
        if olen > c.left() as u64 {
            return Err(format!("origin table of {olen} bytes declared, {} left", c.left()));
        }
        let origins: Origins = serde_json::from_slice(c.take(olen as usize)?).map_err(|e| format!("origin table: {e}"))?;
        if c.at != body.len() {
            return Err(format!("{} trailing bytes", body.len() - c.at));
        }
        let mut limiter = RateLimiter::new(limiter_cfg.clone());
        limiter.inserts = l_ins;
        limiter.samples = l_samp;
        Ok(State { table, origins, limiter, generation })
    }

    /// The next log generation: the state captured right now, stamped with it, is what
    /// the next snapshot holds.
    pub fn rotate(&mut self) -> u64 {
        self.generation += 1;
        self.generation
    }

    /// Writes a snapshot of `generation` atomically. The one it replaces becomes
    /// `snapshot.prev.bin`, and only the logs older than that one are deleted.
    pub fn write_snapshot(dir: &Path, generation: u64, body: &[u8]) -> Result<(), PersistError> {
        let tmp = dir.join("snapshot.bin.tmp");
        {
            let mut f = File::create(&tmp).map_err(io(&tmp))?;
            let mut head = Vec::with_capacity(24);
            head.extend_from_slice(SNAP_MAGIC);
            head.extend_from_slice(&SNAP_VERSION.to_le_bytes());
            head.extend_from_slice(&(body.len() as u64).to_le_bytes());
            head.extend_from_slice(&crc32fast::hash(body).to_le_bytes());
            f.write_all(&head).map_err(io(&tmp))?;
            f.write_all(body).map_err(io(&tmp))?;
            f.sync_all().map_err(io(&tmp))?;
        }
        let snap = dir.join("snapshot.bin");
        let prev = dir.join("snapshot.prev.bin");
        // The generation the previous snapshot started: its logs must stay.
        let keep_from = fs::read(&snap).ok().and_then(|b| Self::check_snapshot(&b).ok().map(|body| body.get(..8).map(|g| u64::from_le_bytes(g.try_into().unwrap())).unwrap_or(0))).unwrap_or(0);
        if snap.exists() {
            fs::rename(&snap, &prev).map_err(io(&prev))?;
        }
        fs::rename(&tmp, &snap).map_err(io(&snap))?;
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
        for e in fs::read_dir(dir).into_iter().flatten().flatten() {
            if e.file_name().to_str().and_then(log_generation).is_some_and(|g| g < keep_from.min(generation)) {
                let _ = fs::remove_file(e.path());
            }
        }
        Ok(())
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Loads the newest sound snapshot (or none) and returns the log payloads to replay
    /// on top of it. `empty` builds the state to use without a snapshot.
    pub fn load(&mut self, empty: impl Fn() -> State, limiter_cfg: &crate::limiter::LimiterConfig) -> (State, Vec<Vec<u8>>, LoadReport) {
        let mut report = LoadReport::default();
        let mut state = None;
        for name in ["snapshot.bin", "snapshot.prev.bin"] {
            let p = self.dir.join(name);
            let Ok(bytes) = fs::read(&p) else { continue };
            match Self::check_snapshot(&bytes).and_then(|body| Self::decode_state(body, limiter_cfg)) {
                Ok(st) => {
                    report.snapshot_items = st.table.len();
                    report.snapshot = Some(name.to_string());
                    state = Some(st);
                    break;
                }
                Err(reason) => {
                    let aside = self.dir.join(format!("{name}.corrupt"));
                    let msg = format!("{}: corrupt snapshot ({reason}); set aside as {}", p.display(), aside.display());
                    tracing::error!("{msg}");
                    let _ = fs::rename(&p, &aside);
                    report.problems.push(msg);
                }
            }
        }
        let mut gens: Vec<u64> = fs::read_dir(&self.dir).into_iter().flatten().flatten().filter_map(|e| e.file_name().to_str().and_then(log_generation)).collect();
        gens.sort();
        let state = match state {
            Some(s) => s,
            None => {
                let s = empty();
                if gens.first().is_some_and(|g| *g > 0) && !report.problems.is_empty() {
                    let msg = format!("no sound snapshot, and the logs start at generation {}: what was before it is lost", gens[0]);
                    tracing::error!("{msg}");
                    report.problems.push(msg);
                }
                s
            }
        };
        let mut state = state;
        gens.retain(|g| *g >= state.generation);
        let mut payloads = vec![];
        for g in &gens {
            let p = crate::wal::log_path(&self.dir, *g);
            let mut bytes = vec![];
            if let Err(e) = File::open(&p).and_then(|mut f| f.read_to_end(&mut bytes)) {
                let msg = format!("{}: unreadable log ({e}); skipped", p.display());
                tracing::error!("{msg}");
                report.problems.push(msg);
                continue;
            }
            let mut at = 0;
            while at < bytes.len() {
                let bad = |why: String| format!("{}: record at byte {at}: {why}", p.display());
                if bytes.len() - at < 8 {
                    report.problems.push(bad("truncated header".into()));
                    break;
                }
                let len = u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
                let crc = u32::from_le_bytes(bytes[at + 4..at + 8].try_into().unwrap());
                let Some(payload) = bytes.get(at + 8..at + 8 + len) else {
                    report.problems.push(bad(format!("truncated: {len} bytes announced")));
                    break;
                };
                if crc32fast::hash(payload) != crc {
                    report.problems.push(bad("checksum mismatch".into()));
                    break;
                }
                payloads.push(payload.to_vec());
                at += 8 + len;
            }
            if at < bytes.len() {
                tracing::error!("{}", report.problems.last().unwrap());
                // Keep what was good; set the damaged tail aside for inspection.
                let _ = fs::write(p.with_extension("bin.corrupt"), &bytes[at..]);
                let _ = OpenOptions::new().write(true).open(&p).and_then(|f| f.set_len(at as u64));
            }
        }
        // Continue in a fresh generation after everything found.
        let next = gens.last().map(|g| g + 1).unwrap_or(state.generation).max(state.generation);
        self.generation = next;
        state.generation = next;
        report.log_records = payloads.len();
        (state, payloads, report)
    }

    /// Whether the snapshot file at `path` would load: readable, magic, version, length
    /// and CRC (the checks `load` makes before decoding), without touching the file.
    pub fn verify_snapshot(path: &Path) -> Result<(), String> {
        let bytes = fs::read(path).map_err(|e| e.to_string())?;
        Self::check_snapshot(&bytes).map(|_| ())
    }

    fn check_snapshot(bytes: &[u8]) -> Result<&[u8], String> {
        if bytes.len() < 24 || &bytes[..8] != SNAP_MAGIC {
            return Err("bad magic or too short".into());
        }
        let v = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
        if v != SNAP_VERSION {
            return Err(format!("version {v}, this build reads {SNAP_VERSION}"));
        }
        let len = u64::from_le_bytes(bytes[12..20].try_into().unwrap());
        let crc = u32::from_le_bytes(bytes[20..24].try_into().unwrap());
        if len != (bytes.len() - 24) as u64 {
            return Err(format!("{len} body bytes declared, {} present", bytes.len() - 24));
        }
        let body = &bytes[24..];
        if crc32fast::hash(body) != crc {
            return Err("checksum mismatch".into());
        }
        Ok(body)
    }

    pub fn generation(&self) -> u64 {
        self.generation
    }
}
