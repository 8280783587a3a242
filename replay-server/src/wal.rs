//! The replay server's write-ahead log, on a thread of its own, with group commit.
//!
//! Records (framed `[len u32][crc32 u32][payload]`) are numbered as they are handed
//! over (log sequence numbers, from 1). The writer thread appends them to
//! `log-<generation>.bin` and commits (flush, then `fdatasync`) once `commit_records`
//! records are waiting or `commit_interval_ms` has passed since the first of them;
//! then [`Wal::durable`] reaches the last committed number. The server acknowledges
//! only what is durable.
//!
//! A failed write or sync keeps the uncommitted records in memory, reports the error
//! ([`Wal::error`]) and retries every second: the file is cut back to its last
//! committed length (a torn record never stays in the middle) and the records are
//! written again. Nothing is acknowledged meanwhile.

use std::fs::{File, OpenOptions};
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Clone, Debug, PartialEq)]
pub struct WalConfig {
    /// Sync to disk before acknowledging (false: the page cache is trusted).
    pub fsync: bool,
    pub commit_interval: Duration,
    pub commit_records: usize,
}

impl Default for WalConfig {
    fn default() -> Self {
        WalConfig { fsync: true, commit_interval: Duration::from_millis(20), commit_records: 256 }
    }
}

/// Frames a record: `[len u32][crc32 u32][payload]`.
pub fn frame(payload: &[u8]) -> Vec<u8> {
    let mut r = Vec::with_capacity(8 + payload.len());
    r.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    r.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
    r.extend_from_slice(payload);
    r
}

pub fn log_path(dir: &Path, generation: u64) -> PathBuf {
    dir.join(format!("log-{generation}.bin"))
}

enum Cmd {
    Append(u64, Vec<u8>),
    /// Commit everything, then continue in a new generation's file.
    Rotate(u64, mpsc::Sender<Result<(), String>>),
    /// Commit everything now.
    Sync(mpsc::Sender<Result<(), String>>),
}

/// Shared between the handle and the writer thread.
#[derive(Default)]
struct Status {
    durable: AtomicU64,
    error: Mutex<Option<String>>,
    commits: AtomicU64,
}

pub struct Wal {
    tx: Option<SyncSender<Cmd>>,
    next_lsn: u64,
    status: Arc<Status>,
    thread: Option<std::thread::JoinHandle<()>>,
}

struct Writer {
    dir: PathBuf,
    generation: u64,
    file: Option<File>,
    /// Length of the file up to the last commit.
    committed_len: u64,
    /// Records written (or to write) since the last commit, with their numbers.
    uncommitted: Vec<(u64, Vec<u8>)>,
    written: usize,
    since: Option<Instant>,
    cfg: WalConfig,
    status: Arc<Status>,
}

impl Writer {
    fn open(&mut self) -> Result<(), String> {
        let p = log_path(&self.dir, self.generation);
        let mut f = OpenOptions::new().create(true).append(false).write(true).truncate(false).open(&p).map_err(|e| format!("{}: {e}", p.display()))?;
        let len = f.seek(SeekFrom::End(0)).map_err(|e| format!("{}: {e}", p.display()))?;
        self.committed_len = len;
        self.file = Some(f);
        Ok(())
    }

    /// Writes what is not written yet.
    fn write_pending(&mut self) -> Result<(), String> {
        if self.file.is_none() {
            self.open()?;
        }
        let p = log_path(&self.dir, self.generation);
        let f = self.file.as_mut().expect("opened");
        for (_, r) in &self.uncommitted[self.written..] {
            f.write_all(r).map_err(|e| format!("{}: {e}", p.display()))?;
            self.written += 1;
        }
        Ok(())
    }

    fn commit(&mut self) -> Result<(), String> {
        self.write_pending()?;
        if self.uncommitted.is_empty() {
            return Ok(());
        }
        let p = log_path(&self.dir, self.generation);
        let f = self.file.as_mut().expect("opened");
        if self.cfg.fsync {
            f.sync_data().map_err(|e| format!("{}: sync: {e}", p.display()))?;
        }
        let last = self.uncommitted.last().map(|(l, _)| *l).unwrap_or(0);
        self.committed_len += self.uncommitted.iter().map(|(_, r)| r.len() as u64).sum::<u64>();
        self.uncommitted.clear();
        self.written = 0;
        self.since = None;
        self.status.durable.store(last, Ordering::Release);
        self.status.commits.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    /// After a failure: cut the file back to its last commit and write everything again.
    fn recover(&mut self) -> Result<(), String> {
        self.file = None;
        let p = log_path(&self.dir, self.generation);
        if let Ok(f) = OpenOptions::new().write(true).open(&p) {
            // A file shorter than what was committed was replaced under the server:
            // its own length is the truth then.
            let len = f.metadata().map(|m| m.len()).unwrap_or(0).min(self.committed_len);
            f.set_len(len).map_err(|e| format!("{}: truncate: {e}", p.display()))?;
        }
        self.open()?;
        self.written = 0;
        self.commit()
    }

    fn run(mut self, rx: Receiver<Cmd>) {
        let mut failing_since: Option<Instant> = None;
        loop {
            let wait = match (failing_since, self.since) {
                (Some(_), _) => Duration::from_secs(1),
                (None, Some(t)) => self.cfg.commit_interval.saturating_sub(t.elapsed()),
                (None, None) => Duration::from_secs(3600),
            };
            let cmd = match rx.recv_timeout(wait) {
                Ok(c) => Some(c),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => {
                    let _ = self.commit();
                    return;
                }
            };
            let mut reply = None;
            let mut rotate_to = None;
            match cmd {
                Some(Cmd::Append(lsn, r)) => {
                    self.since.get_or_insert_with(Instant::now);
                    self.uncommitted.push((lsn, r));
                }
                Some(Cmd::Sync(ack)) => reply = Some(ack),
                Some(Cmd::Rotate(g, ack)) => {
                    rotate_to = Some(g);
                    reply = Some(ack);
                }
                None => {}
            }
            let due = reply.is_some() || self.uncommitted.len() >= self.cfg.commit_records || self.since.is_some_and(|t| t.elapsed() >= self.cfg.commit_interval);
            let res = if failing_since.is_some() {
                if failing_since.is_some_and(|t| t.elapsed() >= Duration::from_secs(1)) || reply.is_some() { self.recover() } else { Err(String::new()) }
            } else if due {
                self.commit()
            } else {
                // Hand records to the OS as they come; the sync waits for the group.
                self.write_pending()
            };
            match res {
                Ok(()) => {
                    if failing_since.take().is_some() {
                        tracing::warn!("replay log: writing again; {} records caught up", self.status.durable.load(Ordering::Relaxed));
                        *self.status.error.lock().unwrap_or_else(|p| p.into_inner()) = None;
                    }
                    if let Some(g) = rotate_to {
                        self.generation = g;
                        self.file = None;
                        self.committed_len = 0;
                    }
                    if let Some(ack) = reply {
                        let _ = ack.send(Ok(()));
                    }
                }
                Err(e) if e.is_empty() => {
                    if let Some(ack) = reply {
                        let _ = ack.send(Err("the log is failing".into()));
                    }
                }
                Err(e) => {
                    if failing_since.is_none() {
                        tracing::error!("replay log: {e}; nothing more is acknowledged until it can write again");
                    }
                    failing_since = Some(Instant::now());
                    *self.status.error.lock().unwrap_or_else(|p| p.into_inner()) = Some(e.clone());
                    if let Some(ack) = reply {
                        let _ = ack.send(Err(e));
                    }
                }
            }
        }
    }
}

impl Wal {
    /// Starts the writer on `log-<generation>.bin` in `dir`; numbers continue after `last_lsn`.
    pub fn open(dir: &Path, generation: u64, cfg: WalConfig) -> std::io::Result<Wal> {
        let status = Arc::new(Status::default());
        // Bounded: a stalled disk pushes back on the server (and, through Zenoh, on the
        // workers) instead of growing memory.
        let (tx, rx) = mpsc::sync_channel(4096);
        let w = Writer { dir: dir.to_path_buf(), generation, file: None, committed_len: 0, uncommitted: vec![], written: 0, since: None, cfg, status: status.clone() };
        let thread = std::thread::Builder::new().name("replay-wal".into()).spawn(move || w.run(rx))?;
        Ok(Wal { tx: Some(tx), next_lsn: 1, status, thread: Some(thread) })
    }

    /// Hands a record payload to the writer; returns its number.
    pub fn append(&mut self, payload: &[u8]) -> u64 {
        let lsn = self.next_lsn;
        self.next_lsn += 1;
        if let Some(tx) = &self.tx {
            let _ = tx.send(Cmd::Append(lsn, frame(payload)));
        }
        lsn
    }

    /// The last record number committed to disk.
    pub fn durable(&self) -> u64 {
        self.status.durable.load(Ordering::Acquire)
    }

    /// The last record number handed over.
    pub fn appended(&self) -> u64 {
        self.next_lsn - 1
    }

    /// Why the log is not writing, while it is not.
    pub fn error(&self) -> Option<String> {
        self.status.error.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    pub fn commits(&self) -> u64 {
        self.status.commits.load(Ordering::Relaxed)
    }

    fn ask(&self, make: impl FnOnce(mpsc::Sender<Result<(), String>>) -> Cmd) -> Result<(), String> {
        let (ack, rx) = mpsc::channel();
        self.tx.as_ref().ok_or("the log is closed")?.send(make(ack)).map_err(|_| "the log writer is gone".to_string())?;
        rx.recv().map_err(|_| "the log writer is gone".to_string())?
    }

    /// Commits everything handed over so far.
    pub fn sync(&self) -> Result<(), String> {
        self.ask(Cmd::Sync)
    }

    /// Commits everything, then writes to `generation`'s file from here on.
    pub fn rotate(&self, generation: u64) -> Result<(), String> {
        self.ask(|a| Cmd::Rotate(generation, a))
    }
}

impl Drop for Wal {
    fn drop(&mut self) {
        drop(self.tx.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn group_commit_makes_records_durable() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = Wal::open(dir.path(), 0, WalConfig { commit_interval: Duration::from_millis(5), commit_records: 1000, ..Default::default() }).unwrap();
        for k in 0..10u8 {
            assert_eq!(w.append(&[k; 10]), k as u64 + 1);
        }
        // Not 1000 records: the interval commits them.
        let t0 = Instant::now();
        while w.durable() < 10 {
            assert!(t0.elapsed() < Duration::from_secs(5), "never committed");
            std::thread::sleep(Duration::from_millis(1));
        }
        w.rotate(1).unwrap();
        w.append(b"next");
        w.sync().unwrap();
        assert_eq!(w.durable(), 11);
        drop(w);
        assert_eq!(std::fs::read(log_path(dir.path(), 0)).unwrap().len(), 10 * 18);
        assert_eq!(std::fs::read(log_path(dir.path(), 1)).unwrap(), frame(b"next"));
    }

    #[test]
    fn a_failing_disk_acknowledges_nothing_and_catches_up() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("gone");
        std::fs::create_dir(&sub).unwrap();
        let mut w = Wal::open(&sub, 0, WalConfig { commit_interval: Duration::from_millis(2), ..Default::default() }).unwrap();
        w.append(b"a");
        w.sync().unwrap();
        assert_eq!(w.durable(), 1);
        // The next generation's directory is gone: writing fails.
        std::fs::remove_dir_all(&sub).unwrap();
        w.rotate(1).unwrap();
        w.append(b"b");
        std::thread::sleep(Duration::from_millis(50));
        assert_eq!(w.durable(), 1, "nothing past the failure is durable");
        assert!(w.error().is_some());
        assert!(w.sync().is_err());
        // The disk comes back: the records are written and acknowledged.
        std::fs::create_dir(&sub).unwrap();
        let t0 = Instant::now();
        while w.durable() < 2 {
            assert!(t0.elapsed() < Duration::from_secs(5), "never caught up: {:?}", w.error());
            std::thread::sleep(Duration::from_millis(20));
        }
        assert!(w.error().is_none());
        drop(w);
        assert_eq!(std::fs::read(log_path(&sub, 1)).unwrap(), frame(b"b"));
    }
}
