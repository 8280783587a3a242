//! Where a lockstep run's consistent cuts live on disk, shared by the roles that write
//! them and the command that resumes from them.
//!
//! A cut at round k is what a lockstep run needs to continue bit for bit:
//! - each worker as it finished round k (`worker-<id>.json`);
//! - the replay table the moment round k's transitions were committed, before any of
//!   round k's samples (`replay/snapshot.bin`, the replay server's snapshot format);
//! - the learner after round k - 1's updates, having published version k
//!   (`learner.safetensors`, its checkpoint format).
//!
//! Each role writes its part atomically; a cut counts only once every part is there.

use std::path::{Path, PathBuf};

#[derive(Clone, Debug, PartialEq)]
pub struct Cuts {
    /// `<run>/lockstep`.
    pub dir: PathBuf,
    /// A cut every this many rounds (1 or more).
    pub every: u64,
}

impl Cuts {
    pub fn due(&self, round: u64) -> bool {
        round > 0 && round % self.every.max(1) == 0
    }
    pub fn round_dir(&self, round: u64) -> PathBuf {
        self.dir.join(format!("round-{round:08}"))
    }
    pub fn worker_file(&self, round: u64, worker: &str) -> PathBuf {
        self.round_dir(round).join(format!("worker-{worker}.json"))
    }
    pub fn learner_file(&self, round: u64) -> PathBuf {
        self.round_dir(round).join("learner.safetensors")
    }
    pub fn replay_dir(&self, round: u64) -> PathBuf {
        self.round_dir(round).join("replay")
    }

    /// Rounds with a directory, oldest first.
    pub fn rounds(&self) -> Vec<u64> {
        let mut v: Vec<u64> = std::fs::read_dir(&self.dir).into_iter().flatten().flatten().filter_map(|e| e.file_name().to_str()?.strip_prefix("round-")?.parse().ok()).collect();
        v.sort_unstable();
        v
    }

    pub fn complete(&self, round: u64, workers: &[String]) -> bool {
        self.learner_file(round).is_file() && self.replay_dir(round).join("snapshot.bin").is_file() && workers.iter().all(|w| self.worker_file(round, w).is_file())
    }

    /// The newest round whose cut is complete.
    pub fn latest_complete(&self, workers: &[String]) -> Option<u64> {
        self.rounds().into_iter().rev().find(|&r| self.complete(r, workers))
    }

    /// Removes every round older than the `keep` newest complete ones (incomplete
    /// rounds newer than those stay: they may still be being written).
    pub fn prune(&self, workers: &[String], keep: usize) {
        let complete: Vec<u64> = self.rounds().into_iter().filter(|&r| self.complete(r, workers)).collect();
        let Some(&oldest_kept) = complete.iter().rev().take(keep.max(1)).last() else { return };
        for r in self.rounds().into_iter().filter(|&r| r < oldest_kept) {
            let _ = std::fs::remove_dir_all(self.round_dir(r));
        }
    }
}

/// Writes `bytes` to `path` by a rename from a synced temporary file, creating the
/// directory; a reader sees the old file or the new one, never a part.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d)?;
    }
    let tmp = path.with_extension("tmp");
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cut_counts_once_every_part_is_there_and_pruning_keeps_the_newest() {
        let d = tempfile::tempdir().unwrap();
        let c = Cuts { dir: d.path().join("lockstep"), every: 2 };
        let ws = vec!["w0".to_string(), "w1".to_string()];
        assert!(!c.due(0) && !c.due(3) && c.due(4));
        for r in [2u64, 4, 6] {
            write_atomic(&c.learner_file(r), b"l").unwrap();
            write_atomic(&c.replay_dir(r).join("snapshot.bin"), b"s").unwrap();
            write_atomic(&c.worker_file(r, "w0"), b"w").unwrap();
            if r != 6 {
                write_atomic(&c.worker_file(r, "w1"), b"w").unwrap();
            }
        }
        assert_eq!(c.latest_complete(&ws), Some(4), "round 6 lacks worker w1");
        c.prune(&ws, 1);
        assert_eq!(c.rounds(), vec![4, 6]);
        assert_eq!(c.latest_complete(&ws), Some(4));
    }
}
