//! The embedded lockstep mode with a fixed seed reproduces a run bit for bit: two
//! runs, two workers each, same seed, byte-identical final weights; another seed
//! gives other weights.

mod util;

use std::time::Duration;
use util::{navrl, write_config, Proc};

fn run(dir: &std::path::Path, name: &str, seed: &str) -> Vec<u8> {
    let cfg = write_config(dir, "");
    let mut c = navrl();
    c.args(["train", "--quiet", "--lockstep", "--workers", "2", "--max-updates", "48", "--minutes", "0", "--final-eval-scenarios", "0", "--seed", seed, "--name", name]);
    c.arg("--config").arg(&cfg).arg("--runs-dir").arg(dir);
    let mut p = Proc::start(c);
    assert!(p.finish(Duration::from_secs(120)).success(), "lockstep run {name} failed");
    let stopped = p.json("event", "stopped");
    assert_eq!(stopped["updates"].as_u64().unwrap(), 48, "{stopped}");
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
