//! What a training run leaves in `runs/<name>/`: final weights, the final evaluation
//! next to DWA's on the same episodes, learning curves, an episode picture and a summary.

use super::config::NavrlConfig;
use super::sim::write_picture;
use super::train::TrainOutcome;
use anyhow::Context;
use navrl_learner::eval::PolicyController;
use navrl_sim::controllers::{Controller, Dwa};
use navrl_sim::eval::{episode_seed, evaluate, run_episode, split_scenarios};
use navrl_sim::render::{line_chart, render_episode, Series};
use navrl_sim::{Env, EnvConfig, EpisodeMetrics, Outcome, Split, Summary};
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

pub const EPISODE_CSV_HEADER: &str = "controller,set,scenario,leg,seed,start_x,start_y,start_heading,outcome,hit,steps,time_s,path_length,shortest,spl,path_cost,jitter,turning,pauses,curvature,jerk,deviation_mean,deviation_max,min_clearance,return\n";

/// One CSV line per episode (`set`: the split, world or `field` it ran on).
pub fn episode_rows(controller: &str, set: &str, eps: &[EpisodeMetrics], out: &mut String) {
    for e in eps {
        let _ = writeln!(
            out,
            "{controller},{set},{},{},{},{},{},{},{},{},{},{:.2},{:.3},{:.3},{:.4},{:.3},{:.4},{:.3},{},{:.4},{:.3},{:.4},{:.4},{:.3},{:.3}",
            e.scenario,
            e.leg,
            e.seed,
            e.start[0],
            e.start[1],
            e.start[2],
            e.outcome.name(),
            e.hit.map(|h| format!("{h:?}").to_lowercase()).unwrap_or_default(),
            e.steps,
            e.time_s,
            e.path_length,
            e.shortest,
            e.spl,
            e.path_cost,
            e.jitter,
            e.turning,
            e.pauses,
            e.curvature,
            e.jerk,
            e.deviation_mean,
            e.deviation_max,
            e.min_clearance,
            e.episode_return
        );
    }
}

/// Learning curves from `eval.csv`: success and collision rates, and return, against
/// environment steps, on the held-out test split and the validation split.
pub fn learning_curves(run_dir: &Path) -> anyhow::Result<()> {
    let p = run_dir.join("eval.csv");
    let Ok(text) = std::fs::read_to_string(&p) else { return Ok(()) };
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let (Some(sp), Some(xs), Some(succ), Some(ret), Some(coll)) = (col("split"), col("env_steps"), col("success_rate"), col("return"), col("collision_rate")) else { return Ok(()) };
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect::<Vec<_>>()).filter(|r| r.len() == header.len()).collect();
    if rows.is_empty() {
        return Ok(());
    }
    let series = |split: &str, c: usize, name: &str, colour: usize| Series {
        name: name.into(),
        points: rows.iter().filter(|r| r[sp] == split).map(|r| (r[xs].parse().unwrap_or(f64::NAN), r[c].parse().unwrap_or(f64::NAN))).collect(),
        colour: navrl_sim::render::chart::palette(colour),
        band: vec![],
    };
    let svg = line_chart(
        "Success rate during training",
        "environment steps",
        "rate",
        &[series("test", succ, "success, held-out test", 0), series("val", succ, "success, validation", 2), series("test", coll, "collision, held-out test", 4)],
        Some((0.0, 1.0)),
    );
    write_picture(&run_dir.join("success"), &svg)?;
    let svg = line_chart("Mean episode return", "environment steps", "return", &[series("test", ret, "held-out test", 0), series("val", ret, "validation", 2)], None);
    write_picture(&run_dir.join("return"), &svg)?;
    Ok(())
}

/// Transport accounting of the run, one line.
fn replay_line(out: &TrainOutcome) -> String {
    let Some(r) = &out.replay else { return String::new() };
    let acked: u64 = out.workers.iter().map(|w| w.acknowledged).sum();
    let refused: u64 = out.workers.iter().map(|w| w.refused).sum();
    format!("Replay: {} transitions stored, {} duplicates, {} gaps, {} refused; workers saw {} acknowledged and {} refused.\n", r.inserted, r.duplicates, r.gaps, r.refused, acked, refused)
}

/// Final evaluation of `policy` and DWA on the first `n` test scenarios.
pub fn final_eval(cfg_env: &EnvConfig, policy: navrl_policy::Policy, n: usize) -> anyhow::Result<(Vec<EpisodeMetrics>, Vec<EpisodeMetrics>, Vec<Arc<navrl_sim::Scenario>>)> {
    let sc = split_scenarios(Split::Test, n)?;
    let mut pc = PolicyController::new(policy);
    let learned = evaluate(&sc, &mut pc, cfg_env);
    let dwa = evaluate(&sc, &mut Dwa::default(), cfg_env);
    Ok((learned, dwa, sc))
}

pub fn write_outputs(cfg: &NavrlConfig, run_dir: &Path, out: &TrainOutcome) -> anyhow::Result<()> {
    let core = out.core.as_ref().context("no learner ran in this process")?;
    // The weights a run hands over are those that did best on validation, as the paper
    // freezes its network once validation is stable; the last ones are kept beside them.
    let last = core.policy_bundle();
    std::fs::write(run_dir.join("last_policy.safetensors"), last.to_safetensors())?;
    let (bundle, chosen) = match &out.best {
        Some(b) => (b.bundle.clone(), format!("best on validation (version {}, {} updates, {} env steps, validation success {:.1}%)", b.version, b.updates, b.env_steps, 100.0 * b.val.success_rate)),
        None => (last.clone(), "the last weights (no validation ran)".to_string()),
    };
    let weights = run_dir.join("policy.safetensors");
    std::fs::write(&weights, bundle.to_safetensors()).with_context(|| format!("writing {}", weights.display()))?;
    let policy = navrl_policy::Policy::from_bundle(&bundle, Some(&core.arch))?;
    eprintln!("final evaluation on {} held-out test scenarios ({} legs), policy and DWA...", cfg.run.final_eval_scenarios, 12 * cfg.run.final_eval_scenarios);
    let (learned, dwa, scenarios) = final_eval(&cfg.env, policy.clone(), cfg.run.final_eval_scenarios)?;
    let (sl, sd) = (Summary::of(&learned), Summary::of(&dwa));
    let mut csv = EPISODE_CSV_HEADER.to_string();
    let name = format!("navrl-{}", cfg.arch.variant.name());
    episode_rows(&name, "test", &learned, &mut csv);
    episode_rows("dwa", "test", &dwa, &mut csv);
    std::fs::write(run_dir.join("eval_final.csv"), csv)?;
    learning_curves(run_dir)?;
    // One picture: the first failure if there is one, else the first leg.
    let pick = learned.iter().position(|e| e.outcome != Outcome::Success).unwrap_or(0);
    let (si, leg) = (pick / 12, learned[pick].leg);
    let sc = scenarios[si].clone();
    let mut env = Env::new(sc.clone(), EnvConfig { record: true, ..cfg.env.clone() });
    let mut pc = PolicyController::new(policy);
    let m = run_episode(&mut env, &mut pc, leg, episode_seed(si, leg));
    let guide = sc.legs[leg].guide.points.clone();
    let svg = render_episode(&sc, leg, &guide, env.recording().unwrap(), Some(&m), &format!("{} on {} leg {}", pc.name(), sc.name, leg + 1));
    write_picture(&run_dir.join("episode"), &svg)?;

    let table = Summary::table(&[(&name, &sl), ("dwa", &sd)]);
    let summary = serde_json::json!({
        "run": cfg.run.name,
        "variant": cfg.arch.variant.name(),
        "stopped_by": out.stopped_by,
        "wall_s": out.wall_s,
        "env_steps": out.env_steps,
        "updates": core.updates,
        "policy_version": core.version,
        "weights": chosen,
        "replay": out.replay.as_ref().map(|r| serde_json::json!({"inserted": r.inserted, "sampled": r.sampled, "duplicates": r.duplicates, "gaps": r.gaps, "refused": r.refused})),
        "test": sl,
        "dwa": sd,
    });
    std::fs::write(run_dir.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
    let md = format!(
        "# navrl run `{}`\n\nVariant `{}`, stopped by {} after {:.1} min: {} updates, {} environment steps.\nWeights: {}.\n{}\nHeld-out test split, {} scenarios x 12 legs, same episodes for both:\n\n{}\nFiles: `policy.safetensors` (the weights above), `last_policy.safetensors`, `eval.csv` (evaluations during training), `eval_final.csv` (every final episode), `success.png` / `return.png` (learning curves), `episode.png`, `checkpoints/`.\n",
        cfg.run.name, cfg.arch.variant.name(), out.stopped_by, out.wall_s / 60.0, core.updates, out.env_steps, chosen, replay_line(out), cfg.run.final_eval_scenarios, table
    );
    std::fs::write(run_dir.join("summary.md"), &md)?;
    println!("{md}");
    println!("outputs in {}", run_dir.display());
    Ok(())
}
