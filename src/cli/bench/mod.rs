//! `navrl bench <sim|learner|inference|replay|robot>`: each prints human lines, then
//! one JSON object as its last line. One file per benchmark.

mod inference;
mod learner;
mod replay;
mod robot;
mod sim;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};

#[derive(Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: What,
}

#[derive(Subcommand)]
enum What {
    /// Simulator steps per second on one core, scan read every step.
    Sim(sim::SimBench),
    /// DDPG updates per second on one thread (the reference architecture).
    Learner(learner::LearnerBench),
    /// Batch-1 decision latency: normalise + stack + encoder + actor.
    Inference(inference::InferenceBench),
    /// Replay server over Zenoh on TCP loopback: ingest and sampling.
    Replay(replay::ReplayBench),
    /// `navrl robot`'s path over Zenoh loopback: scan published to command received.
    Robot(robot::RobotBench),
}

#[derive(Args)]
pub struct ArchArgs {
    /// Stacked state size z (2 x (15 + K sectors)).
    #[arg(long, default_value_t = 72)]
    pub zdim: usize,
    #[arg(long, default_value_t = 32)]
    pub latent: usize,
    #[arg(long, default_value_t = 256)]
    pub hidden: usize,
    /// full, no-dr, no-gate or no-smooth.
    #[arg(long, default_value = "full")]
    pub variant: String,
}

impl ArchArgs {
    pub fn arch(&self) -> Result<navrl_policy::Arch> {
        anyhow::ensure!(self.zdim % 2 == 0 && self.zdim >= 30, "--zdim must be even and at least 30 (2 x 15 base features)");
        let variant = navrl_policy::Variant::parse(&self.variant).with_context(|| format!("unknown variant `{}`", self.variant))?;
        anyhow::ensure!(!variant.is_ppo(), "the learner benchmark measures DDPG variants");
        Ok(navrl_policy::Arch {
            variant,
            obs: navrl_policy::obs::ObsConfig { sectors: self.zdim / 2 - navrl_policy::obs::BASE_FEATURES, ..Default::default() },
            latent: self.latent,
            hidden: self.hidden,
            ..Default::default()
        })
    }
}

pub fn run(a: BenchArgs) -> Result<()> {
    match a.what {
        What::Sim(b) => sim::run(b),
        What::Learner(b) => learner::run(b),
        What::Inference(b) => inference::run(b),
        What::Replay(b) => crate::cli::common::runtime()?.block_on(replay::run(b)),
        What::Robot(b) => crate::cli::common::runtime()?.block_on(robot::run(b)),
    }
}
