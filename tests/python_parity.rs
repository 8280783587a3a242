//! A Python script (numpy + the safetensors package) loads an exported policy and
//! reproduces the Rust decision on 100 states to within 1e-5, for every DDPG variant.
//! The test makes its own virtualenv under target/ when numpy or safetensors is missing.

mod util;

use navrl_policy::{Arch, Ddpg, Policy, Variant};
use rand::{RngExt, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::Command;

fn python() -> PathBuf {
    util::python("py-parity-venv", "import numpy, safetensors", &["numpy", "safetensors"])
}

#[test]
fn numpy_reproduces_the_rust_decision() {
    let py = python();
    let dir = tempfile::tempdir().unwrap();
    for (k, variant) in [Variant::Full, Variant::NoDr, Variant::NoGate, Variant::NoSmooth].into_iter().enumerate() {
        let arch = Arch { variant, ..Arch::default() };
        let mut d = Ddpg::<f32>::new(arch.clone(), Default::default(), 10 + k as u64);
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(k as u64);
        let sd = arch.obs.state_dim();
        // Non-trivial statistics, as after training.
        let data: Vec<f32> = (0..sd * 500).map(|i| rng.random_range(-2.0..6.0) * (1.0 + (i % sd) as f32)).collect();
        d.normalizer.update(&data);
        let bundle = d.export_policy(7);
        let path = dir.path().join(format!("{}.safetensors", variant.name()));
        std::fs::write(&path, bundle.to_safetensors()).unwrap();
        let mut policy = Policy::from_bundle(&bundle, Some(&arch)).unwrap();
        let (mut states, mut prev, mut actions) = (vec![], vec![], vec![]);
        for _ in 0..100 {
            let z: Vec<f32> = (0..2 * sd).map(|i| rng.random_range(-3.0..8.0) * (1.0 + (i % sd) as f32)).collect();
            let p = [rng.random_range(-1.0f32..1.0), rng.random_range(-1.0f32..1.0)];
            let a = policy.decide(&z, p);
            states.push(z);
            prev.push(p.to_vec());
            actions.push(a.to_vec());
        }
        let cases = dir.path().join(format!("{}.json", variant.name()));
        std::fs::write(&cases, serde_json::json!({"states": states, "prev": prev, "actions": actions}).to_string()).unwrap();
        let out = Command::new(&py).arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/parity.py")).arg(&path).arg(&cases).output().unwrap();
        let msg = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        eprintln!("{}: {}", variant.name(), msg.trim());
        assert!(out.status.success(), "{variant:?}: {msg}");
    }
}
