//! `navrl bench sim`: simulator steps per second, the scan read every step.

use anyhow::{Context, Result};
use clap::Args;
use navrl_sim::{Env, EnvConfig, Scenario};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

#[derive(Args)]
pub struct SimBench {
    /// World file, or a ROS map_server YAML alone; the generated 20 m x 20 m training world (test split, scenario 0) when absent.
    #[arg(long)]
    world: Option<PathBuf>,
    /// Seconds to run.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Environments stepped in turn (a rollout worker's batch).
    #[arg(long, default_value_t = 1)]
    envs: usize,
    /// Print only the JSON line.
    #[arg(long)]
    json: bool,
}

pub fn run(b: SimBench) -> Result<()> {
    use rand::{RngExt, SeedableRng};
    let (sc, name) = match &b.world {
        Some(p) => (Scenario::load(p).with_context(|| format!("loading world {}", p.display()))?, p.display().to_string()),
        None => (navrl_sim::scenario::generate(navrl_sim::Split::Test, 0)?, "generated 20x20 training world (test-0)".into()),
    };
    let sc = Arc::new(sc);
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0);
    // The simulator alone, as ir-sim's bench measures it: without the reward's braking
    // check, which is the shield's (timed by `bench inference`) and charged only late in training.
    let cfg = EnvConfig { reward: navrl_sim::reward::RewardConfig { braking: 0.0, ..Default::default() }, ..EnvConfig::default() };
    let mut envs: Vec<Env> = (0..b.envs.max(1)).map(|_| Env::new(sc.clone(), cfg.clone())).collect();
    let clearance = sc.robot.radius + 0.1;
    // Resets as ir-sim's bench does them: a random free start, on collision, arrival or 300 steps.
    let reset = |e: &mut Env, rng: &mut rand_pcg::Pcg64Mcg| {
        let p = e.random_free_point(rng, clearance);
        let h = rng.random_range(-3.14..3.14);
        let seed = rng.random();
        e.reset_at(0, p, h, seed);
    };
    for e in envs.iter_mut() {
        reset(e, &mut rng);
    }
    let (mut steps, mut resets, mut checksum) = (0u64, 0u64, 0.0f64);
    let t0 = Instant::now();
    let deadline = b.seconds;
    while t0.elapsed().as_secs_f64() < deadline {
        for _ in 0..256 {
            for e in envs.iter_mut() {
                let a = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
                let r = e.step(a);
                // Read the scan, as a training loop would.
                checksum += e.sensors().scan.ranges.iter().filter(|x| x.is_finite()).sum::<f32>() as f64;
                steps += 1;
                if r.outcome.is_some() || e.steps() >= 300 {
                    reset(e, &mut rng);
                    resets += 1;
                }
            }
        }
    }
    let dt = t0.elapsed().as_secs_f64();
    let sps = steps as f64 / dt;
    if !b.json {
        println!("world: {name}");
        println!("beams {} envs {} steps {steps} resets {resets} (scan checksum {checksum:.0})", sc.lidar.beams, envs.len());
        println!("steps_per_s {sps:.0}");
    }
    println!(
        "{}",
        serde_json::json!({"bench": "sim", "world": name, "steps_per_s": sps.round(), "beams": sc.lidar.beams, "envs": envs.len(), "steps": steps, "resets": resets, "seconds": dt})
    );
    Ok(())
}
