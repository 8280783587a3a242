//! `navrl sim ...`: scenario generation, rendering and the difficulty floors.

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use navrl_sim::controllers::{CarrotFollower, Controller, Dwa, RandomActions, StraightToGoal};
use navrl_sim::eval::{evaluate, split_scenarios};
use navrl_sim::{EnvConfig, Split, Summary};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args)]
pub struct SimArgs {
    #[command(subcommand)]
    what: What,
}

#[derive(Subcommand)]
enum What {
    /// Runs the non-learning controllers (DWA, straight-to-goal, random) on a split.
    Baselines {
        #[arg(long, default_value = "test")]
        split: String,
        /// Number of scenarios (12 legs each).
        #[arg(long, default_value_t = 20)]
        scenarios: usize,
    },
    /// Renders one episode of a non-learning controller to SVG and PNG (and a GIF).
    Render {
        /// World file, or a ROS map_server YAML alone (its legs as `navrl eval --world` draws them); a generated scenario of `--split` when absent.
        #[arg(long)]
        world: Option<PathBuf>,
        #[arg(long, default_value = "test")]
        split: String,
        #[arg(long, default_value_t = 0)]
        index: u64,
        #[arg(long, default_value_t = 0)]
        leg: usize,
        /// dwa, straight or random.
        #[arg(long, default_value = "dwa")]
        controller: String,
        /// Drive with a trained policy (policy or checkpoint file) instead of `--controller`.
        #[arg(long)]
        weights: Option<PathBuf>,
        /// Output path without extension: writes .svg and .png.
        #[arg(long, default_value = "episode")]
        out: PathBuf,
        /// Also writes the episode as an animated GIF (.gif): lidar rays, units, the
        /// guide path and the carrot, with time and speed.
        #[arg(long)]
        animate: bool,
    },
    /// Runs the simulator as a robot on the network, driven by `navrl robot`.
    Robot(super::simrobot::SimRobotArgs),
    /// Writes generated scenarios as world files.
    Generate {
        #[arg(long, default_value = "test")]
        split: String,
        #[arg(long, default_value_t = 0)]
        index: u64,
        #[arg(long, default_value_t = 1)]
        count: u64,
        #[arg(long, default_value = "worlds/generated")]
        out: PathBuf,
        /// Lattices of narrow-gapped pillars per layout, as `rollout.pool.pillar_grids`
        /// gives training (2 by default there; here 0, the paper's scene kinds; up to 4;
        /// the train split only).
        #[arg(long, default_value_t = 0)]
        pillar_grids: u8,
    },
}

pub fn parse_split(s: &str) -> Result<Split> {
    Split::parse(s).with_context(|| format!("unknown split `{s}` (train or test)"))
}

pub fn run(a: SimArgs) -> Result<()> {
    match a.what {
        What::Baselines { split, scenarios } => {
            let split = parse_split(&split)?;
            let t = Instant::now();
            let sc = split_scenarios(split, scenarios)?;
            let legs: Vec<f32> = sc.iter().flat_map(|s| s.legs.iter().map(|l| l.shortest)).collect();
            println!(
                "generated {} scenarios in {:.2}s; mean shortest leg {:.2} m (min {:.1}, max {:.1})",
                sc.len(),
                t.elapsed().as_secs_f64(),
                legs.iter().sum::<f32>() / legs.len() as f32,
                legs.iter().cloned().fold(f32::INFINITY, f32::min),
                legs.iter().cloned().fold(0.0, f32::max)
            );
            let cfg = EnvConfig::default();
            let mut rows = vec![];
            let mut ctrls: Vec<Box<dyn Controller>> = vec![Box::new(Dwa::default()), Box::new(CarrotFollower), Box::new(StraightToGoal), Box::new(RandomActions::new(1))];
            for c in ctrls.iter_mut() {
                let t = Instant::now();
                let eps = evaluate(&sc, c.as_mut(), &cfg);
                println!("{}: {} episodes in {:.1}s", c.name(), eps.len(), t.elapsed().as_secs_f64());
                rows.push((c.name(), Summary::of(&eps)));
            }
            let table: Vec<(&str, &Summary)> = rows.iter().map(|(n, s)| (n.as_str(), s)).collect();
            println!("{}", Summary::table(&table));
            let json: serde_json::Map<String, serde_json::Value> = rows.iter().map(|(n, s)| (n.clone(), serde_json::to_value(s).unwrap())).collect();
            println!("{}", serde_json::Value::Object(json));
            Ok(())
        }
        What::Render { world, split, index, leg, controller, weights, out, animate } => {
            let sc = match world {
                Some(p) => navrl_sim::Scenario::load(&p)?,
                None => navrl_sim::scenario::generate(parse_split(&split)?, index)?,
            };
            let mut ctrl: Box<dyn Controller> = match &weights {
                Some(w) => {
                    let b = navrl_policy::weights::read_file(w)?;
                    Box::new(navrl_learner::eval::PolicyController::new(navrl_policy::Policy::from_bundle(&b, None)?))
                }
                None => controller_by_name(&controller)?,
            };
            let sc = std::sync::Arc::new(sc);
            let mut env = navrl_sim::Env::new(sc.clone(), EnvConfig { record: true, ..EnvConfig::default() });
            let m = navrl_sim::eval::run_episode(&mut env, ctrl.as_mut(), leg, navrl_sim::eval::episode_seed(index as usize, leg));
            let title = format!("{} on {} leg {}", ctrl.name(), sc.name, leg + 1);
            let guide = sc.legs[leg % sc.legs.len()].guide.points.clone();
            let svg = navrl_sim::render::render_episode(&sc, leg, &guide, env.recording().unwrap(), Some(&m), &title);
            write_picture(&out, &svg)?;
            if animate {
                let gif = navrl_sim::render::animate_episode(&sc, &guide, env.recording().unwrap(), sc.control_period, &title).map_err(anyhow::Error::msg)?;
                let p = out.with_extension("gif");
                std::fs::write(&p, &gif).with_context(|| format!("writing {}", p.display()))?;
                println!("{}: {} KB", p.display(), gif.len() / 1024);
            }
            println!("{}: {} in {} steps, path {:.1} m", title, m.outcome.name(), m.steps, m.path_length);
            Ok(())
        }
        What::Robot(a) => super::simrobot::run(a),
        What::Generate { split, index, count, out, pillar_grids } => {
            let split = parse_split(&split)?;
            navrl_sim::scenario::generator::check_pillar_grids(pillar_grids).map_err(|e| anyhow::anyhow!("--pillar-grids {e}"))?;
            if pillar_grids > 0 && split != Split::Train {
                anyhow::bail!("--pillar-grids {pillar_grids}: the train split only (validation and test layouts never have them)");
            }
            let gen = navrl_sim::scenario::generator::GenConfig { pillar_grids, ..Default::default() };
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            for i in index..index + count {
                let s = navrl_sim::scenario::generator::generate_with(&gen, split, i)?;
                let p = out.join(format!("{}-{i}.yaml", split.name()));
                std::fs::write(&p, s.spec.to_yaml()).with_context(|| format!("writing {}", p.display()))?;
                println!("{}", p.display());
            }
            Ok(())
        }
    }
}

/// A non-learning controller by name.
pub fn controller_by_name(name: &str) -> Result<Box<dyn Controller>> {
    Ok(match name {
        "dwa" => Box::new(Dwa::default()),
        "straight" | "straight-to-goal" => Box::new(StraightToGoal),
        "carrot" | "carrot-follower" => Box::new(CarrotFollower),
        "random" => Box::new(RandomActions::new(1)),
        other => anyhow::bail!("unknown controller `{other}` (dwa, carrot, straight or random)"),
    })
}

/// Writes `<out>.svg` and `<out>.png`.
pub fn write_picture(out: &std::path::Path, svg: &str) -> Result<()> {
    if let Some(d) = out.parent() {
        if !d.as_os_str().is_empty() {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
    }
    let svg_path = out.with_extension("svg");
    std::fs::write(&svg_path, svg).with_context(|| format!("writing {}", svg_path.display()))?;
    let png = navrl_sim::render::svg_to_png(svg, 1.0).map_err(anyhow::Error::msg)?;
    let png_path = out.with_extension("png");
    std::fs::write(&png_path, png).with_context(|| format!("writing {}", png_path.display()))?;
    Ok(())
}
