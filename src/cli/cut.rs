//! Which lockstep cut `navrl train --resume` continues from: the newest complete one
//! whose every part would load. A damaged part (a torn disk, a bad copy) is named and
//! skipped for the cut before it, instead of starting a role from nothing and silently
//! losing bit-for-bit resumption.

use anyhow::Context;
use navrl_policy::arch::Arch;
use navrl_proto::cuts::Cuts;
use std::path::Path;

/// Why one part of the cut at `round` would not load, naming the file.
fn damaged_part(c: &Cuts, round: u64, workers: &[String], arch: &Arch) -> Option<String> {
    let snap = c.replay_dir(round).join("snapshot.bin");
    if let Err(why) = navrl_replay::persist::Persistence::verify_snapshot(&snap) {
        return Some(format!("{}: {why}", snap.display()));
    }
    let learner = c.learner_file(round);
    if let Err(e) = navrl_learner::service::load_checkpoint(&learner, arch) {
        return Some(format!("{}: {e:#}", learner.display()));
    }
    for w in workers {
        let p = c.worker_file(round, w);
        let parsed = std::fs::read(&p).map_err(anyhow::Error::from).and_then(|b| Ok(serde_json::from_slice::<navrl_worker::rollout::RolloutCut>(&b)?));
        if let Err(e) = parsed {
            return Some(format!("{}: {e:#}", p.display()));
        }
    }
    None
}

/// The newest complete cut whose parts all load, and how many damaged ones newer than
/// it were skipped (each logged with the file and the reason).
pub fn newest_sound(c: &Cuts, workers: &[String], arch: &Arch) -> anyhow::Result<(u64, usize)> {
    let mut skipped = vec![];
    for round in c.rounds().into_iter().rev().filter(|&r| c.complete(r, workers)) {
        match damaged_part(c, round, workers, arch) {
            None => {
                if !skipped.is_empty() {
                    tracing::warn!("lockstep: {} damaged cut(s) skipped; resuming from round {round}", skipped.len());
                }
                return Ok((round, skipped.len()));
            }
            Some(why) => {
                tracing::error!("lockstep: the cut at round {round} is damaged, trying the one before: {why}");
                skipped.push(why);
            }
        }
    }
    let dir: &Path = &c.dir;
    let why = if skipped.is_empty() { format!("none is complete (one is written every {} rounds)", c.every) } else { format!("every complete one is damaged: {}", skipped.join("; ")) };
    Err(anyhow::anyhow!("no lockstep cut in {} to resume from: {why}", dir.display())).context("resuming a lockstep run")
}
