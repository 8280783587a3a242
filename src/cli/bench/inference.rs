//! `navrl bench inference`: the batch-1 decision, normalise to action.

use super::ArchArgs;
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args)]
pub struct InferenceBench {
    #[command(flatten)]
    arch: ArchArgs,
    /// An exported policy to time (its architecture replaces the one above); a freshly
    /// initialised network of the given architecture when absent.
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Decisions to time (after 2,000 warm-up decisions).
    #[arg(long, default_value_t = 100_000)]
    decisions: usize,
    #[arg(long)]
    json: bool,
}

pub fn run(b: InferenceBench) -> Result<()> {
    let mut policy = match &b.policy {
        Some(p) => {
            navrl_policy::Policy::from_bundle(&navrl_policy::weights::read_file(p)?, None).with_context(|| format!("loading policy {}", p.display()))?
        }
        None => {
            let arch = b.arch.arch()?;
            let d = navrl_policy::Ddpg::<f32>::new(arch.clone(), Default::default(), 0);
            navrl_policy::Policy::from_bundle(&d.export_policy(1), Some(&arch))?
        }
    };
    let arch = policy.arch.clone();
    let (mut lat, mut full, prev) = time_decisions(&mut policy, b.decisions);
    full.sort_by(f64::total_cmp);
    let full_p50 = full[full.len() / 2];
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| lat[((lat.len() as f64 * p) as usize).min(lat.len() - 1)];
    let (p50, p99) = (q(0.5), q(0.99));
    // The shield on the same scan (every action passes), and on a ring 0.3 m away at
    // 0.8 m/s (none does: the whole grid is searched before braking).
    let pass = time_shield(&bench_ranges(), 0.5, b.decisions);
    let blocked = time_shield(&[0.3; 180], 0.8, b.decisions);
    let sq = |v: &[f64], p: f64| v[((v.len() as f64 * p) as usize).min(v.len() - 1)];
    let (pass50, block50, block99) = (sq(&pass, 0.5), sq(&blocked, 0.5), sq(&blocked, 0.99));
    if !b.json {
        println!("variant {} zdim {} latent {} hidden {}: {} decisions (raw state from a 180-beam scan included)", arch.variant.name(), arch.zdim(), arch.latent, arch.hidden, lat.len());
        println!("p50_us {p50:.2} p99_us {p99:.2} (with raw-state features from the scan: p50 {full_p50:.2} us)");
        println!("shield: p50 {pass50:.2} us when the action passes, p50 {block50:.2} / p99 {block99:.2} us when nothing on its grid does");
    }
    println!(
        "{}",
        serde_json::json!({"bench": "inference", "p50_us": (p50 * 100.0).round() / 100.0, "p99_us": (p99 * 100.0).round() / 100.0, "p50_with_features_us": (full_p50 * 100.0).round() / 100.0, "variant": arch.variant.name(), "zdim": arch.zdim(), "latent": arch.latent, "hidden": arch.hidden, "decisions": lat.len(), "last_action": prev, "shield_pass_p50_us": (pass50 * 100.0).round() / 100.0, "shield_blocked_p50_us": (block50 * 100.0).round() / 100.0, "shield_blocked_p99_us": (block99 * 100.0).round() / 100.0})
    );
    Ok(())
}

/// The ranges of the fixed 180-beam scan both timings read.
fn bench_ranges() -> Vec<f32> {
    (0..180).map(|i| 1.0 + (i % 17) as f32 * 0.3).collect()
}

/// Times `n` filterings of a full-speed action by the safety shield (after 1,000
/// warm-up ones), at speed `v` on a 180-beam scan of `ranges`; sorted, in us.
fn time_shield(ranges: &[f32], v: f32, n: usize) -> Vec<f64> {
    use navrl_sim::plan::sight::Beams;
    let scan = Beams { angle_min: -std::f32::consts::PI, angle_increment: std::f32::consts::TAU / 180.0, range_min: 0.0, range_max: 6.0, ranges };
    let (mut shield, limits) = (navrl_sim::shield::Shield::default(), navrl_sim::robot::RobotConfig::default());
    let mut lat = Vec::with_capacity(n);
    for k in 0..n + 1000 {
        let t0 = Instant::now();
        let verdict = shield.filter(scan, v, 0.0, &limits, 0.05, [1.0, 0.0]);
        let t = t0.elapsed();
        std::hint::black_box(verdict);
        if k >= 1000 {
            lat.push(t.as_nanos() as f64 / 1e3);
        }
    }
    lat.sort_by(f64::total_cmp);
    lat
}

/// Times `n` batch-1 decisions after 2,000 warm-up ones, on a fixed 180-beam scan:
/// (decision-only latencies, latencies with the raw-state features, in us; last action).
pub fn time_decisions(policy: &mut navrl_policy::Policy, n: usize) -> (Vec<f64>, Vec<f64>, [f32; 2]) {
    use navrl_policy::obs::{raw_state, FrameStack, ObsInput, ScanView};
    let arch = policy.arch.clone();
    let ranges = bench_ranges();
    let scan = ScanView { angle_min: -std::f32::consts::PI, angle_increment: std::f32::consts::TAU / 180.0, range_min: 0.0, range_max: 6.0, ranges: &ranges };
    let sd = arch.obs.state_dim();
    let mut s = vec![0.0f32; sd];
    let mut z = vec![0.0f32; arch.zdim()];
    let mut stack = FrameStack::new(sd, arch.obs.frames);
    let mut lat = Vec::with_capacity(n);
    let mut full = Vec::with_capacity(n);
    let mut prev = [0.0f32; 2];
    for k in 0..n + 2000 {
        let inp = ObsInput { pose: [k as f32 * 1e-3, 2.0, 0.3], velocity: [0.5, 0.1], goal: [9.0, 9.0], target: [9.0, 9.0], scan, prev_action: prev };
        let t0 = Instant::now();
        raw_state(&arch.obs, &inp, &mut s);
        // The decision proper: stack, normalise, encode, act.
        let t1 = Instant::now();
        stack.push(&s, &mut z);
        prev = policy.decide(&z, prev);
        let t2 = Instant::now();
        if k >= 2000 {
            lat.push((t2 - t1).as_nanos() as f64 / 1e3);
            full.push((t2 - t0).as_nanos() as f64 / 1e3);
        }
    }
    (lat, full, prev)
}
