//! The embedded lockstep mode with a fixed seed reproduces a run bit for bit: two
//! runs, two workers each, same seed, byte-identical final weights; another seed
//! gives other weights. A lockstep run killed with SIGKILL and resumed from its last
//! cut ends with the same bytes as one never interrupted, DDPG (with one-step and with
//! 3-step returns) and PPO alike, and from the cut before when the newest one's replay
//! table is damaged.

mod util;

use std::path::Path;
use std::time::{Duration, Instant};
use util::{navrl, write_config, Proc};

const CUTS: &str = "[run]\nlockstep_cut_every = 2\n[ppo]\nrollout = 256\n";

fn train(dir: &Path, name: &str, seed: &str, updates: u64, variant: &str) -> std::process::Command {
    train_with(dir, name, seed, updates, variant, CUTS)
}

fn train_with(dir: &Path, name: &str, seed: &str, updates: u64, variant: &str, config: &str) -> std::process::Command {
    let cfg = write_config(dir, config);
    let mut c = navrl();
    c.args(["train", "--quiet", "--lockstep", "--workers", "2", "--minutes", "0", "--final-eval-scenarios", "0", "--variant", variant, "--seed", seed, "--name", name]);
    c.arg("--max-updates").arg(updates.to_string()).arg("--config").arg(&cfg).arg("--runs-dir").arg(dir);
    c
}

fn finish(mut p: Proc, what: &str, updates: u64) -> Proc {
    assert!(p.finish(Duration::from_secs(180)).success(), "{what} failed");
    let stopped = p.json("event", "stopped");
    assert_eq!(stopped["updates"].as_u64().unwrap(), updates, "{what}: {stopped}");
    p
}

fn run(dir: &Path, name: &str, seed: &str) -> Vec<u8> {
    finish(Proc::start(train(dir, name, seed, 48, "full")), name, 48);
    std::fs::read(dir.join(name).join("policy.safetensors")).unwrap()
}

#[test]
fn same_seed_same_weights_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let a = run(dir.path(), "a", "11");
    let b = run(dir.path(), "b", "11");
    assert_eq!(a, b, "lockstep runs with the same seed must give identical weights");
    let c = run(dir.path(), "c", "12");
    assert_ne!(a, c, "another seed gives other weights");
}

fn cuts(run: &Path) -> navrl_proto::cuts::Cuts {
    navrl_proto::cuts::Cuts { dir: run.join("lockstep"), every: 2 }
}

/// The newest round of `run` whose cut has every part (two workers).
fn complete_cut(run: &Path) -> Option<u64> {
    cuts(run).latest_complete(&["w0".to_string(), "w1".to_string()])
}

/// Trains `updates` updates straight through, and again with a SIGKILL once a cut at
/// round 3 or later is on disk followed by `--resume`; the final weights must match.
/// With `damage`, the newest cut's replay snapshot has one byte flipped before the
/// resume, which must then continue from the cut before it.
fn killed_and_resumed(variant: &str, updates: u64, per_round: u64, damage: bool) {
    killed_and_resumed_with(variant, updates, per_round, damage, CUTS);
}

fn killed_and_resumed_with(variant: &str, updates: u64, per_round: u64, damage: bool, config: &str) {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let train = |d: &Path, name: &str, seed: &str, updates: u64, variant: &str| train_with(d, name, seed, updates, variant, config);
    finish(Proc::start(train(d, "straight", "5", updates, variant)), "the uninterrupted run", updates);
    let straight = std::fs::read(d.join("straight").join("policy.safetensors")).unwrap();

    // Unbounded, so that it is still running when killed.
    let p = Proc::start(train(d, "killed", "5", 1_000_000, variant));
    let run = d.join("killed");
    let t0 = Instant::now();
    let first = if damage { 5 } else { 3 };
    while complete_cut(&run).is_none_or(|k| k < first) {
        assert!(t0.elapsed() < Duration::from_secs(120), "no cut at round {first} or later within 120 s");
        std::thread::sleep(Duration::from_millis(5));
    }
    // Mid-round, somewhere past the cut.
    std::thread::sleep(Duration::from_millis(30));
    p.signal(libc::SIGKILL);
    drop(p);
    let mut k = complete_cut(&run).unwrap();
    if damage {
        let snap = cuts(&run).replay_dir(k).join("snapshot.bin");
        let mut b = std::fs::read(&snap).unwrap();
        let mid = b.len() / 2;
        b[mid] ^= 0x40;
        std::fs::write(&snap, b).unwrap();
        k -= 2;
        assert!(cuts(&run).round_dir(k).is_dir(), "the cut before the damaged one is kept");
    }
    assert!((k - 1) * per_round < updates, "the cut at round {k} leaves nothing to redo");
    let saved = std::fs::read_to_string(run.join("config.toml")).unwrap();
    for line in config.lines().filter(|l| l.contains('=')) {
        assert!(saved.lines().any(|l| l.trim() == line), "the run's config has `{line}`");
    }

    let mut c = navrl();
    c.args(["train", "--quiet", "--minutes", "0", "--final-eval-scenarios", "0"]).arg("--resume").arg(&run).arg("--max-updates").arg(updates.to_string());
    let mut resumed = finish(Proc::start(c), "the resumed run", updates);
    let from = resumed.json("event", "resumed");
    assert_eq!(from["round"].as_u64(), Some(k), "{from}");
    assert_eq!(from["damaged_cuts_skipped"].as_u64(), Some(damage as u64), "{from}");
    let _ = resumed.finish(Duration::from_secs(1));
    let again = std::fs::read(run.join("policy.safetensors")).unwrap();
    assert!(again == straight, "{variant}: resumed from the cut at round {k}, the weights differ from the uninterrupted run's");
}

#[test]
fn a_killed_ddpg_lockstep_run_resumes_bit_for_bit() {
    // 2 workers x 4 envs x 32 steps = 256 transitions a round; 256 x 8 / 256 = 8 updates.
    // With the default 3-step returns each round closes its open ones, so it still
    // publishes 256 and its cut holds none.
    killed_and_resumed("full", 96, 8, false);
}

#[test]
fn a_damaged_cut_is_skipped_for_the_one_before_and_the_run_still_resumes_bit_for_bit() {
    killed_and_resumed("full", 96, 8, true);
}

#[test]
fn a_killed_one_step_lockstep_run_resumes_bit_for_bit() {
    // The default (above) has 3-step returns; this is the paper's one-step target.
    killed_and_resumed_with("full", 96, 8, false, &format!("{CUTS}[ddpg]\nn_step = 1\n"));
}

#[test]
fn a_killed_ppo_lockstep_run_resumes_bit_for_bit() {
    // 256 transitions a round, one PPO update on each rollout of 256.
    killed_and_resumed("ppo", 14, 1, false);
}
