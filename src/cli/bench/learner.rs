//! `navrl bench learner`: DDPG updates per second on one thread.

use super::ArchArgs;
use anyhow::Result;
use clap::Args;
use std::time::Instant;

#[derive(Args)]
pub struct LearnerBench {
    #[command(flatten)]
    arch: ArchArgs,
    #[arg(long, default_value_t = 256)]
    batch: usize,
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Product kernel: gemm (default) or nalgebra.
    #[arg(long, default_value = "gemm")]
    gemm: String,
    /// With the twin critic and target smoothing of the training default; without
    /// it (the default here) the update is the peer's: one critic, eq. 6 exactly.
    #[arg(long)]
    twin: bool,
    /// With a LayerNorm before each hidden ReLU of the critics (`ddpg.critic_norm`).
    #[arg(long)]
    critic_norm: bool,
    #[arg(long)]
    json: bool,
}

pub fn random_batch(arch: &navrl_policy::Arch, n: usize, seed: u64) -> navrl_policy::Batch {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let zd = arch.zdim();
    let mut v = |k: usize, s: f32| -> Vec<f32> { (0..k).map(|_| rng.random_range(-s..s)).collect() };
    navrl_policy::Batch {
        obs_dim: zd,
        act_dim: arch.adim,
        obs: v(n * zd, 3.0),
        next_obs: v(n * zd, 3.0),
        action: v(n * arch.adim, 1.0),
        prev_action: v(n * arch.adim, 1.0),
        reward: v(n, 1.0),
        done: vec![0.0; n],
        ..Default::default()
    }
}

pub fn run(b: LearnerBench) -> Result<()> {
    let kernel = match b.gemm.as_str() {
        "gemm" => navrl_policy::linalg::Kernel::Gemm,
        "nalgebra" => navrl_policy::linalg::Kernel::Nalgebra,
        other => anyhow::bail!("unknown --gemm `{other}` (gemm or nalgebra)"),
    };
    navrl_policy::linalg::set_kernel(kernel);
    let arch = b.arch.arch()?;
    let (twin_critic, target_noise) = if b.twin { (true, 0.2) } else { (false, 0.0) };
    let cfg = navrl_policy::DdpgConfig { batch: b.batch, twin_critic, target_noise, critic_norm: b.critic_norm, ..Default::default() };
    let mut d = navrl_policy::Ddpg::<f32>::new(arch.clone(), cfg, 0);
    let batch = random_batch(&arch, b.batch, 1);
    for _ in 0..20 {
        d.update(&batch);
    }
    let (mut n, t0) = (0u64, Instant::now());
    while t0.elapsed().as_secs_f64() < b.seconds {
        d.update(&batch);
        n += 1;
    }
    let dt = t0.elapsed().as_secs_f64();
    let ups = n as f64 / dt;
    if !b.json {
        println!("variant {} zdim {} latent {} hidden {} batch {} kernel {}", arch.variant.name(), arch.zdim(), arch.latent, arch.hidden, b.batch, b.gemm);
        println!("updates_per_s {ups:.1}");
    }
    println!(
        "{}",
        serde_json::json!({"bench": "learner", "updates_per_s": (ups * 10.0).round() / 10.0, "variant": arch.variant.name(), "zdim": arch.zdim(), "latent": arch.latent, "hidden": arch.hidden, "batch": b.batch, "kernel": b.gemm, "twin_critic": b.twin, "critic_norm": b.critic_norm, "updates": n, "seconds": dt})
    );
    Ok(())
}
