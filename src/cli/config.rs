//! The one configuration file (TOML). `configs/default.toml` documents every knob;
//! a missing key takes its default, an unknown key is an error naming it.

use anyhow::Context;
use navrl_inference::RobotConfig;
use navrl_learner::LearnerConfig;
use navrl_policy::{Arch, DdpgConfig, PpoConfig};
use navrl_proto::NetConfig;
use navrl_replay::ReplayConfig;
use navrl_ros2::RosConfig;
use navrl_sim::EnvConfig;
use navrl_worker::rollout::RolloutConfig;
use navrl_worker::WorkerConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Run-level settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Directory name under `runs/`, and the run id in every key expression.
    pub name: String,
    pub seed: u64,
    /// Rollout workers started by `navrl train`.
    pub workers: usize,
    /// Wall-clock budget of `navrl train`, minutes (0: until Ctrl-C or max_updates).
    pub minutes: f64,
    /// Episode budget: stop once the workers have finished this many (0: none). The
    /// paper's budget is 1,200 episodes of at most 300 steps.
    pub max_episodes: u64,
    /// Deterministic embedded mode: rounds of `lockstep_steps` env steps per env and
    /// a fixed number of updates per round; same seed, same weights, bit for bit.
    pub lockstep: bool,
    pub lockstep_steps: u64,
    /// Lockstep: a consistent cut (every worker, the replay table, the learner) every
    /// this many rounds, under `<run>/lockstep/`; `--resume` continues from the newest
    /// one bit for bit. The two newest are kept.
    pub lockstep_cut_every: u64,
    /// Scenarios of the held-out test split in the final evaluation (12 legs each).
    pub final_eval_scenarios: usize,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig { name: "default".into(), seed: 1, workers: 1, minutes: 27.0, max_episodes: 0, lockstep: false, lockstep_steps: 32, lockstep_cut_every: 100, final_eval_scenarios: 20 }
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NavrlConfig {
    pub run: RunConfig,
    pub arch: Arch,
    pub ddpg: DdpgConfig,
    pub ppo: PpoConfig,
    pub env: EnvConfig,
    pub rollout: RolloutConfig,
    pub worker: WorkerConfig,
    pub replay: ReplayConfig,
    pub learner: LearnerConfig,
    pub net: NetConfig,
    /// `navrl robot`: control, watchdog and limits on the robot.
    pub robot: RobotConfig,
    /// `navrl robot --ros` and `navrl sim robot --ros`: the ROS 2 graph.
    pub ros: RosConfig,
}

impl NavrlConfig {
    pub fn load(path: &Path) -> anyhow::Result<NavrlConfig> {
        Self::parse(&read(path)?, &path.display().to_string())
    }

    pub fn parse(text: &str, name: &str) -> anyhow::Result<NavrlConfig> {
        let c: NavrlConfig = toml::from_str(text).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        c.validate().map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        Ok(c)
    }

    /// A config navrl wrote itself (a run's config.toml, an experiment row's), perhaps
    /// by an older navrl: a key it lacks that was added with one default and later
    /// given another takes the first, which is what that run trained with.
    pub fn parse_written(text: &str, name: &str) -> anyhow::Result<NavrlConfig> {
        Self::parse(&with_first_defaults(text), name)
    }

    pub fn load_written(path: &Path) -> anyhow::Result<NavrlConfig> {
        Self::parse_written(&read(path)?, &path.display().to_string())
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("config serialises")
    }

    /// Range checks the types cannot express, each naming its key.
    pub fn validate(&self) -> Result<(), String> {
        navrl_proto::messages::check_id("run.name", &self.run.name).map_err(|e| e.to_string())?;
        let pos = |k: &str, v: f64| if v.is_finite() && v > 0.0 { Ok(()) } else { Err(format!("`{k}` must be positive, got {v}")) };
        if self.run.workers == 0 {
            return Err("`run.workers` must be at least 1".into());
        }
        if !(self.run.minutes >= 0.0 && self.run.minutes.is_finite()) {
            return Err(format!("`run.minutes` must be >= 0, got {}", self.run.minutes));
        }
        self.arch.check_bounds()?;
        self.ddpg.validate()?;
        pos("ppo.lr", self.ppo.lr)?;
        if self.ppo.rollout == 0 || self.ppo.rollout > 65_536 {
            return Err(format!("`ppo.rollout` must be in 1..=65536, got {}", self.ppo.rollout));
        }
        let k_b = self.env.reward.braking;
        if !(k_b.is_finite() && k_b >= 0.0) {
            return Err(format!("`env.reward.braking` must be a finite cost >= 0, got {k_b}"));
        }
        // The braking check is the shield's, so its range is the shield's own.
        let check = navrl_sim::shield::ShieldConfig { unseen_speed: self.env.reward.braking_unseen_speed, ..Default::default() };
        check.validate_as(|field| format!("`env.reward.braking_{field}`"))?;
        self.rollout.randomise.validate().map_err(|e| format!("rollout.{e}"))?;
        self.rollout.curriculum.validate()?;
        if self.run.lockstep_cut_every == 0 {
            return Err("`run.lockstep_cut_every` must be at least 1".into());
        }
        if self.rollout.envs == 0 {
            return Err("`rollout.envs` must be at least 1".into());
        }
        navrl_sim::scenario::generator::check_pillar_grids(self.rollout.pool.pillar_grids).map_err(|e| format!("`rollout.pool.pillar_grids` {e}"))?;
        if self.replay.capacity == 0 {
            return Err("`replay.capacity` must be at least 1".into());
        }
        self.replay.checked_table_kind(self.run.lockstep)?;
        pos("replay.limiter.samples_per_insert", self.replay.limiter.samples_per_insert)?;
        if self.arch.variant.is_ppo() && self.replay.table != "fifo" {
            return Err("variant `ppo` needs `replay.table = \"fifo\"`".into());
        }
        if !self.arch.variant.is_ppo() && self.replay.table == "fifo" {
            return Err(format!("variant `{}` needs `replay.table = \"uniform\"` or `\"prioritized\"`", self.arch.variant.name()));
        }
        // Its weights come from the table's draw probabilities: a uniform table has none.
        if self.ddpg.actor_importance_exponent > 0.0 && self.replay.table != "prioritized" {
            return Err(format!("`ddpg.actor_importance_exponent` ({}) needs `replay.table = \"prioritized\"`: a `{}` table has no draw probabilities to weigh by", self.ddpg.actor_importance_exponent, self.replay.table));
        }
        if self.worker.publish_every == 0 {
            return Err("`worker.publish_every` must be at least 1".into());
        }
        if (self.worker.buffer_limit + self.worker.publish_every) as u64 >= self.replay.dedup_window {
            return Err(format!("`worker.buffer_limit` ({}) plus a batch must stay below `replay.dedup_window` ({}): the replay server would not track what the worker resends", self.worker.buffer_limit, self.replay.dedup_window));
        }
        if self.replay.dedup_max_ranges == 0 {
            return Err("`replay.dedup_max_ranges` must be at least 1".into());
        }
        for e in self.net.listen.iter().chain(&self.net.connect).chain(&self.ros.listen).chain(&self.ros.connect) {
            NetConfig::check_endpoint(e).map_err(|e| e.to_string())?;
        }
        self.robot.validate()?;
        self.ros.validate()?;
        Ok(())
    }

    /// The learner's settings, with the table kind it asks for (`replay.table`).
    pub fn learner(&self) -> LearnerConfig {
        LearnerConfig { prioritized: self.replay.table == "prioritized", ..self.learner.clone() }
    }

    /// The workers' rollout settings, with the n-step returns of `ddpg` (PPO's
    /// transitions are single steps: GAE does its own returns).
    pub fn worker_rollout(&self) -> RolloutConfig {
        let mut r = self.rollout.clone();
        if !self.arch.variant.is_ppo() {
            r.returns = navrl_worker::rollout::Returns { n_step: self.ddpg.n_step, gamma: self.ddpg.gamma };
        }
        r
    }

    /// Switches the defaults that differ between DDPG and PPO.
    pub fn for_variant(mut self) -> Self {
        if self.arch.variant.is_ppo() {
            self.replay.table = "fifo".into();
        }
        self
    }
}

/// A config file's text, bounded at 1 MiB.
fn read(path: &Path) -> anyhow::Result<String> {
    navrl_sim::error::read_text(path, 1 << 20).with_context(|| format!("reading config {}", path.display()))
}

/// The keys whose default changed after they were added, with their first default
/// (in the comment: the commit that changed it, and to what).
fn first_defaults() -> [(&'static str, &'static str, toml::Value); 7] {
    use toml::Value::{Array, Float, Integer};
    [
        ("ddpg", "n_step", Integer(1)),                      // 17b3b6a: 3
        ("rollout.curriculum", "start_within", Float(0.0)), // 3c840e1: 1 m
        ("rollout.curriculum", "steps", Integer(0)),        // 3c840e1: 1,000,000
        ("env.reward", "braking", Float(0.0)),              // 8144ff7: 2
        ("rollout", "braking_after", Integer(0)),           // 8144ff7: 1,000,000
        // Its first default was None, which TOML cannot write; [1, 1] gives the same episodes.
        ("rollout.randomise", "unit_speed", Array(vec![Float(1.0), Float(1.0)])), // with docs/results-units-smooth: [1, 2]
        ("rollout.pool", "pillar_grids", Integer(0)), // with docs/results-pillars: 2
    ]
}

/// `text` with each key of `first_defaults` it lacks set to its first default
/// (unchanged when it is not a TOML table, so that parse names the error).
fn with_first_defaults(text: &str) -> String {
    let Ok(mut doc) = text.parse::<toml::Table>() else { return text.to_string() };
    for (section, key, first) in first_defaults() {
        let mut t = &mut doc;
        for part in section.split('.') {
            t = match t.entry(part).or_insert_with(|| toml::Value::Table(Default::default())) {
                toml::Value::Table(next) => next,
                _ => return text.to_string(),
            };
        }
        t.entry(key).or_insert(first);
    }
    doc.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_default_parses_and_equals_builtin() {
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/default.toml")).unwrap();
        let c = NavrlConfig::parse(&text, "default.toml").unwrap();
        assert_eq!(c, NavrlConfig::default(), "configs/default.toml must document the built-in defaults");
    }

    /// A run's config written before n_step, the curriculum and the braking cost existed
    /// resumes as it trained: with their first defaults, not today's; a config a user
    /// writes takes today's.
    #[test]
    fn a_written_config_lacking_a_later_key_takes_its_first_default() {
        let old = "[run]\nname = \"old\"\n[ddpg]\ngamma = 0.99\n";
        let c = NavrlConfig::parse_written(old, "config.toml").unwrap();
        assert_eq!((c.ddpg.n_step, c.rollout.curriculum.clone(), c.env.reward.braking, c.rollout.braking_after), (1, navrl_worker::rollout::CurriculumConfig::off(), 0.0, 0));
        assert_eq!((c.run.name.as_str(), c.ddpg.gamma, c.rollout.envs), ("old", 0.99, RolloutConfig::default().envs), "the rest as written or today's");
        assert_eq!(c.rollout.randomise.unit_speed, Some([1.0, 1.0]), "the units at their drawn speed, as before the factor");
        assert_eq!(c.rollout.pool.pillar_grids, 0, "the paper's scene kinds, as before the lattices");
        let today = NavrlConfig::parse(old, "mine.toml").unwrap();
        assert_eq!((today.ddpg.n_step, today.env.reward.braking, today.rollout.randomise.unit_speed, today.rollout.pool.pillar_grids), (3, 2.0, Some([1.0, 2.0]), 2));
        let full = NavrlConfig::default();
        assert_eq!(NavrlConfig::parse_written(&full.to_toml(), "config.toml").unwrap(), full, "a complete config is read as written");
        let e = NavrlConfig::parse_written("[ddpg]\nn_step = \"x\"\n", "config.toml").unwrap_err().to_string();
        assert!(e.contains("config.toml") && e.contains("n_step"), "{e}");
    }

    /// A table that sets one of its keys keeps today's default for the others, here
    /// training's unit-speed factor, which `Randomise::off` would drop.
    #[test]
    fn a_partial_randomise_table_keeps_the_unit_speed_default() {
        let c = NavrlConfig::parse("[rollout.randomise]\nv_max = [0.7, 1.0]\n", "mine.toml").unwrap();
        assert_eq!((c.rollout.randomise.v_max, c.rollout.randomise.unit_speed), (Some([0.7, 1.0]), Some([1.0, 2.0])));
        assert_eq!(c.env.randomise, navrl_sim::Randomise::off(), "evaluation's environments keep the scenarios' own speeds");
        let off = NavrlConfig::parse("[rollout.randomise]\nunit_speed = [1.0, 1.0]\n", "mine.toml").unwrap();
        assert_eq!(off.rollout.randomise.unit_speed, Some([1.0, 1.0]));
        let written = NavrlConfig::parse_written(&c.to_toml(), "config.toml").unwrap();
        assert_eq!(written, c, "a written config keeps its factor");
    }

    #[test]
    fn the_robot_config_is_the_default_with_the_scan_carrot() {
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/robot.toml")).unwrap();
        let c = NavrlConfig::parse(&text, "robot.toml").unwrap();
        let mut want = NavrlConfig::default();
        want.run.name = "robot".into();
        want.arch.obs.goal = navrl_policy::obs::GoalInput::ScanCarrot;
        assert_eq!(c, want);
    }

    #[test]
    fn bad_configs_name_the_key() {
        for (text, key) in [
            ("[ddpg]\ngamma = 1.5\n", "ddpg.gamma"),
            ("[ddpg]\ntarget_noise_clip = -0.5\n", "ddpg.target_noise_clip"),
            ("[run]\nworkers = 0\n", "run.workers"),
            ("[run]\nname = \"a/b\"\n", "run.name"),
            ("[replay]\ntable = \"stack\"\n", "replay.table"),
            ("[replay]\ntable = \"prioritized\"\npriority_exponent = 2.0\n", "replay.priority_exponent"),
            ("[run]\nlockstep = true\n[replay]\ntable = \"prioritized\"\n", "replay.table"),
            ("[ddpg]\nactor_importance_exponent = 1.0\n", "ddpg.actor_importance_exponent"),
            ("[ddpg]\nlearning_rate = 1\n", "learning_rate"),
            ("[net]\nconnect = [\"smoke/signal\"]\n", "smoke/signal"),
            ("[robot]\ncontrol_period = -1\n", "robot.control_period"),
            ("[ros]\ncmd_topic = \"a b\"\n", "ros.cmd_topic"),
            ("[rollout.curriculum]\nsteps = 0\n", "rollout.curriculum.steps"),
            ("[rollout.pool]\npillar_grids = 5\n", "rollout.pool.pillar_grids"),
            ("[arch]\nhidden = 20000\n", "arch.hidden"),
            ("[arch]\nbeta = -1\n", "arch.beta"),
            ("[arch.obs]\nframes = 0\n", "arch.obs.frames"),
            ("[arch.obs]\ncarrot_margin = nan\n", "arch.obs.carrot_margin"),
            ("[arch.obs]\ncarrot_margin = 0.9\n", "arch.obs.carrot_margin"),
            ("[env.reward]\nbraking = -1\n", "env.reward.braking"),
            ("[env.reward]\nbraking = nan\n", "env.reward.braking"),
            ("[env.reward]\nbraking_unseen_speed = -0.1\n", "env.reward.braking_unseen_speed"),
            ("[rollout.randomise]\nunit_speed = [2.0, 1.0]\n", "rollout.randomise.unit_speed"),
            ("[learner]\nselect = \"worst\"\n", "select = \"worst\""),
        ] {
            let e = NavrlConfig::parse(text, "c.toml").unwrap_err().to_string();
            assert!(e.contains(key) && e.starts_with("c.toml"), "{key}: {e}");
        }
    }
}
