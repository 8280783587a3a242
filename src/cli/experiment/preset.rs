//! The rows of an experiment: each a visible diff of the default config.

use super::super::config::NavrlConfig;
use navrl_policy::obs::GoalInput;
use navrl_policy::Variant;

/// The paper's figures for a row (Tables 5 and 6, section 4.3), where it gives them.
#[derive(Clone, Copy, Debug, Default)]
pub struct Paper {
    pub success_pct: Option<f64>,
    pub path_length: Option<f64>,
    pub path_cost: Option<f64>,
    pub latency_s: Option<f64>,
    pub jitter: Option<f64>,
    pub convergence_episode: Option<f64>,
}

pub struct Row {
    pub name: &'static str,
    /// What differs from `full`.
    pub what: &'static str,
    /// `None`: DWA, which is not trained.
    pub apply: Option<fn(&mut NavrlConfig)>,
    pub paper: Paper,
    /// The table the row belongs to: "5" (baselines), "6" (ablations), "d" (navrl's departures).
    pub table: &'static str,
}

fn variant(c: &mut NavrlConfig, v: Variant) {
    c.arch.variant = v;
    *c = c.clone().for_variant();
}

const fn paper(success: f64, cost: f64, latency: f64, jitter: f64) -> Paper {
    Paper { success_pct: Some(success), path_length: None, path_cost: Some(cost), latency_s: Some(latency), jitter: Some(jitter), convergence_episode: None }
}

pub fn full() -> Row {
    Row { name: "full", what: "the default config (gated encoder, twin critics, target smoothing, carrot goal, 21 lidar sectors, a replay table of 1,000,000, 3-step returns, a reverse curriculum from 1 m, a braking cost of 2 from the curriculum's end, training units at up to twice their drawn speed, two lattices of narrow-gapped pillars in each training layout)", apply: Some(|_| {}), paper: Paper { path_length: Some(18.6), convergence_episode: Some(420.0), ..paper(96.7, 24.9, 0.041, 0.22) }, table: "5" }
}

/// The paper's replay table (Table 4), a tenth of navrl's.
fn replay_paper() -> Row {
    departure("replay-paper", "the paper's replay table of 100,000 transitions (replay.capacity; 1,000,000 by default)", |c| c.replay.capacity = 100_000)
}

fn no_curriculum() -> Row {
    departure("no-curriculum", "every training episode from its leg's own start, as the paper (rollout.curriculum.start_within = 0; 1 m by default)", |c| c.rollout.curriculum = navrl_worker::rollout::CurriculumConfig::off())
}

/// The paper's reward, without the braking cost (the default since docs/results-braking-late).
fn no_braking() -> Row {
    departure("no-braking", "the paper's reward: no cost on actions the safety shield would refuse (env.reward.braking = 0; 2 from the 1,000,000th env step by default)", |c| c.env.reward.braking = 0.0)
}

fn one_step() -> Row {
    departure("one-step", "the paper's one-step TD target (ddpg.n_step = 1; 3 by default)", |c| c.ddpg.n_step = 1)
}

pub fn dwa() -> Row {
    Row { name: "dwa", what: "the Dynamic Window Approach (not trained; deterministic, so one run)", apply: None, paper: Paper::default(), table: "5" }
}

pub fn ddpg() -> Row {
    Row {
        name: "ddpg",
        what: "the paper's DDPG baseline: no encoder, one critic, eq. 6 exactly (one step, no target noise), no beta correction, lambda2 = 0, acting with the online networks",
        apply: Some(|c| {
            variant(c, Variant::NoDr);
            c.arch.beta = 0.0;
            c.ddpg.lambda2 = 0.0;
            c.ddpg.twin_critic = false;
            c.ddpg.target_noise = 0.0;
            c.ddpg.n_step = 1;
            c.ddpg.deploy_target = false;
        }),
        paper: Paper { path_length: Some(20.9), ..paper(91.9, 28.8, 0.052, 0.31) },
        table: "5",
    }
}

/// Every preset `rows` knows, for its error message and its test.
const PRESETS: [&str; 31] = ["paper", "robot", "safety", "warmup", "capacity", "noise", "replay", "delay", "sectors", "ratio", "nstep", "horizon", "curriculum", "critic", "prioritized", "prioritized-variants", "collisions", "frames", "history", "braking", "braking-late", "smoothing", "foresight", "units", "units-smooth", "reward-smooth", "pillars", "carrot-smooth", "carrot", "default", "tiny"];

pub fn rows(preset: &str) -> anyhow::Result<Vec<Row>> {
    Ok(match preset {
        "paper" => vec![
            full(),
            ddpg(),
            Row { name: "ppo", what: "PPO (the on-policy baseline)", apply: Some(|c| variant(c, Variant::Ppo)), paper: Paper { path_length: Some(22.7), ..paper(88.8, 31.4, 0.063, 0.38) }, table: "5" },
            dwa(),
            Row { name: "no-dr", what: "no encoder: z goes straight to actor and critic", apply: Some(|c| variant(c, Variant::NoDr)), paper: Paper { convergence_episode: Some(560.0), ..paper(91.8, 27.8, 0.049, 0.27) }, table: "6" },
            Row { name: "no-gate", what: "the gate fixed at g = 1", apply: Some(|c| variant(c, Variant::NoGate)), paper: Paper { convergence_episode: Some(610.0), ..paper(92.6, 26.9, 0.046, 0.31) }, table: "6" },
            Row {
                name: "no-smooth",
                what: "lambda2 = 0, beta = 0, and no action-change term in the reward",
                apply: Some(|c| {
                    variant(c, Variant::NoSmooth);
                    c.env.reward.smooth = 0.0;
                }),
                paper: paper(94.1, 26.1, 0.044, 0.29),
                table: "6",
            },
            departure("state-paper", "eq. 1's state: no lidar sector minima (arch.obs.sectors = 0)", |c| c.arch.obs.sectors = 0),
            departure("goal-target", "the goal features describe the final target, not the carrot (arch.obs.goal = target)", |c| c.arch.obs.goal = GoalInput::Target),
            departure("joint-encoder", "the encoder trained by the whole of eq. 13: the actor's loss reaches it too (ddpg.actor_trains_encoder = true)", |c| c.ddpg.actor_trains_encoder = true),
            replay_paper(),
            one_step(),
            no_curriculum(),
            no_braking(),
            no_units(),
            departure("single-critic", "one critic, no target smoothing (ddpg.twin_critic = false, target_noise = 0)", |c| {
                c.ddpg.twin_critic = false;
                c.ddpg.target_noise = 0.0;
            }),
        ],
        // The sim-to-robot gap: training at one control rate, driving at another.
        "robot" => vec![
            full(),
            departure("rate-dr", "training episodes at a control period drawn from [0.05, 0.1] s (rollout.randomise.control_period)", |c| c.rollout.randomise.control_period = Some([0.05, 0.1])),
            departure("robot-dr", "rate-dr, and the speed limit drawn from [0.7, 1.0] m/s (rollout.randomise.v_max)", |c| {
                c.rollout.randomise.control_period = Some([0.05, 0.1]);
                c.rollout.randomise.v_max = Some([0.7, 1.0]);
            }),
            departure("carrot-scan", "the carrot stepped back for every return of the scan, units too, as navrl robot --ros takes it without a map (arch.obs.goal = scan_carrot)", |c| c.arch.obs.goal = GoalInput::ScanCarrot),
            departure("robot-settings", "every training episode at `navrl robot`'s settings: 20 Hz, 0.8 m/s, no reverse (rollout.randomise control_period, v_max and v_min fixed)", |c| {
                c.rollout.randomise.control_period = Some([0.05, 0.05]);
                c.rollout.randomise.v_max = Some([0.8, 0.8]);
                c.rollout.randomise.v_min = Some([0.0, 0.0]);
            }),
        ],
        // Against the two failures of `full`: collisions with units (the reward's safety
        // terms) and seeds whose policy never leaves its start (a longer warm-up).
        "safety" => vec![
            full(),
            warmup_20k(),
            departure("scan-warmup", "the two that lowered collisions, together: the scan's carrot (arch.obs.goal = scan_carrot, robot preset) and 20,000 random steps per worker first", |c| {
                c.arch.obs.goal = GoalInput::ScanCarrot;
                c.rollout.warmup_steps = 20_000;
            }),
            collision_40(),
            departure("clearance-wide", "the clearance penalty from 0.8 m instead of 0.4 m, weight 0.5 instead of 0.3 (env.reward.clearance_margin, clearance)", |c| {
                c.env.reward.clearance_margin = 0.8;
                c.env.reward.clearance = 0.5;
            }),
        ],
        // The one promising safety row, on more seeds (its first three are the safety
        // preset's): copy docs/results-safety's full and warmup-20k runs to extend them.
        "warmup" => vec![full(), warmup_20k()],
        // Against the plateau near 90 %: twice the width (issue 13's "a bigger network").
        // docs/results-warmup10's full runs were copied in to pair with it at 10 minutes:
        // sound only for runs of the same machine (env_steps in runs.csv agree).
        "capacity" => vec![full(), departure("hidden-256", "twice the hidden width (arch.hidden = 256, 128 by default): half the updates per second", |c| c.arch.hidden = 256)],
        // Against the collisions: exploration noise at TD3's published scale, so that
        // the data near units comes from actions close to the deterministic policy's.
        "noise" => vec![
            full(),
            departure("noise-0.1", "Gaussian exploration noise of sigma 0.1, TD3's published value (rollout.noise.sigma_start and sigma_end, 0.3 by default)", |c| {
                c.rollout.noise.sigma_start = 0.1;
                c.rollout.noise.sigma_end = 0.1;
            }),
        ],
        // Against the collisions: at 10,000-13,000 environment steps/s the paper's
        // 100,000-item table holds the last 8-10 seconds, so a rare contact leaves it
        // before it is replayed much. Ten times the table (DDPG's published size).
        // docs/results-replay and results-replay27 ran it when the paper's table was the
        // default, as `full` against a row `replay-1m`.
        "replay" => vec![full(), replay_paper()],
        // Against the plateau and the collisions: TD3's third ingredient (navrl has its
        // clipped double-Q and target smoothing), the actor and the averages stepping on
        // every second update only, so that they follow a critic that has settled.
        "delay" => vec![full(), departure("delay-2", "TD3's delayed policy updates: the actor and the Polyak averages step on every second update (ddpg.policy_delay = 2, 1 by default)", |c| c.ddpg.policy_delay = 2), dwa()],
        // Against the collisions in narrow gaps (nav2's tb3 sandbox, doors): sectors of
        // about 8.6 degrees instead of 17, so that a gap between two pillars can read
        // open in one sector.
        "sectors" => vec![full(), departure("sectors-42", "twice the lidar sector minima: 42 sectors (arch.obs.sectors, 21 by default)", |c| c.arch.obs.sectors = 42), dwa()],
        // Against the plateau: half the replay ratio. On two cores the learner and the
        // workers share the CPU, so each transition replayed 4 times instead of 8 buys
        // more, fresher data (and more of the rare contacts) for fewer updates.
        "ratio" => vec![full(), departure("spi-4", "each transition replayed 4 times on average, not 8 (replay.limiter.samples_per_insert)", |c| c.replay.limiter.samples_per_insert = 4.0), dwa()],
        // 3-step returns (the default since docs/results-nstep, where this preset's row was
        // `nstep-3` against a one-step default) against the paper's one-step target.
        "nstep" => vec![full(), one_step(), dwa()],
        // Against the collisions that 3-step returns left: D4PG's 5 steps, so that a
        // contact's penalty reaches five steps back per update (more off-policy bias,
        // since there is no correction).
        "horizon" => vec![full(), departure("nstep-5", "5-step returns, D4PG's (ddpg.n_step = 5, 3 by default)", |c| c.ddpg.n_step = 5), dwa()],
        // The reverse curriculum (the default since docs/results-curriculum, where this
        // preset's row was `curriculum`, starting 1 m from the goal, against a default
        // without it) against the paper's episodes, every one from its leg's start.
        "curriculum" => vec![full(), no_curriculum(), dwa()],
        // Against the collisions: a LayerNorm before each hidden ReLU of the critics, so
        // that their values stay bounded for actions the data never took.
        "critic" => vec![full(), departure("critic-norm", "a LayerNorm before each hidden ReLU of both critics (ddpg.critic_norm, off by default)", |c| c.ddpg.critic_norm = true), dwa()],
        // Replay that draws the transitions the critic gets most wrong more often (the
        // rare collisions among them), weighed back by importance weights.
        "prioritized" => vec![full(), prioritized(), dwa()],
        // Against prioritised replay's jitter: the actor's loss weighed back to the
        // uniform distribution, so that only the critic trains mostly on large TD errors
        // (Saglam et al., 2022); or twice the smoothness term of eq. 13.
        "prioritized-variants" => vec![
            full(),
            prioritized(),
            departure("prioritized-actor", "prioritised replay, the actor's loss weighed by importance weights of beta 1, mean 1 (ddpg.actor_importance_exponent = 1, 0 by default)", |c| {
                c.replay.table = "prioritized".into();
                c.ddpg.actor_importance_exponent = 1.0;
            }),
            departure("prioritized-smooth", "prioritised replay and twice the smoothness weight (ddpg.lambda2 = 0.1, 0.05 by default)", |c| {
                c.replay.table = "prioritized".into();
                c.ddpg.lambda2 = 0.1;
            }),
            dwa(),
        ],
        // Against the collisions on the uniform table, whose jitter is already below DWA's:
        // the doubled penalty again (the safety preset tried it on a default without
        // 3-step returns, whose penalty reached one step back per update), and twice the
        // environments per worker, so that a batch holds more independent episodes.
        "collisions" => vec![
            full(),
            collision_40(),
            departure("envs-32", "twice the environments per worker: 32 (rollout.envs, 16 by default)", |c| c.rollout.envs = 32),
            dwa(),
        ],
        // Most collisions are with units, whose motion z_t carries only as the difference
        // of two states 0.1 s apart: a third state gives a longer span and an
        // acceleration; a single state shows what the history is worth at all.
        "frames" => vec![
            full(),
            departure("frames-3", "three stacked states, z_t = [s_t, s_{t-1}, s_{t-2}] (arch.obs.frames = 3; 2 by default, eq. 3)", |c| c.arch.obs.frames = 3),
            frames_1(),
            dwa(),
        ],
        // full and frames-1 again, for 8 seeds: whether a single state's lower collisions
        // hold, and how often its runs stand still, against eq. 3's two states.
        "history" => vec![full(), frames_1(), dwa()],
        // Against the collisions, from the shield's check: a cost on every step whose
        // action the robot could not brake from 5 cm clear of the scan, so that the
        // critic tells apart, in one state, the action that can still stop. The
        // default charges it from the curriculum's end on (docs/results-braking-late,
        // where this preset's rows were `full` without it and `braking-late-2`);
        // docs/results-braking ran `braking-2` from the first step against a default
        // without it.
        "braking" => vec![
            full(),
            no_braking(),
            departure("braking-early", "the braking cost from the worker's first env step, not the curriculum's end (rollout.braking_after = 0; 1,000,000 by default)", |c| c.rollout.braking_after = 0),
            dwa(),
        ],
        // The cost's size: twice the default's.
        "braking-late" => vec![
            full(),
            no_braking(),
            departure("braking-late-4", "a braking cost of 4 (env.reward.braking; 2 by default)", |c| c.env.reward.braking = 4.0),
            dwa(),
        ],
        // Against the jitter the braking cost added: twice eq. 13's smoothness weight,
        // which took prioritised replay's jitter from 0.425 to 0.346 (prioritized-variants),
        // and four times.
        "smoothing" => vec![
            full(),
            departure("lambda2-0.1", "twice the smoothness weight of eq. 13 (ddpg.lambda2 = 0.1, 0.05 by default)", |c| c.ddpg.lambda2 = 0.1),
            lambda2_02(),
            dwa(),
        ],
        // Against the collisions with units, half of the default's: the braking check
        // taking every return to come closer, at half and at all of the training units'
        // mean speed, so that the cost charges driving at what may step into the path.
        "foresight" => vec![
            full(),
            departure("unseen-0.15", "the braking cost's check takes every return to come closer at 0.15 m/s, half the training units' mean speed (env.reward.braking_unseen_speed = 0.15; 0 by default)", |c| c.env.reward.braking_unseen_speed = 0.15),
            departure("unseen-0.3", "the braking cost's check takes every return to come closer at 0.3 m/s, the training units' mean speed (env.reward.braking_unseen_speed = 0.3; 0 by default)", |c| c.env.reward.braking_unseen_speed = 0.3),
            dwa(),
        ],
        // Faster units in training only, instead of foresight in the cost: the check
        // stays the shield's, so walls and boxes are not charged as if they moved. The
        // default since docs/results-units-smooth; docs/results-units ran this preset's
        // `units-1.5` and `units-2` against a default without the factor.
        "units" => vec![
            full(),
            no_units(),
            departure("units-1.5", "training episodes' units walk at their drawn speed times a factor drawn from [1, 1.5] per episode (rollout.randomise.unit_speed; [1, 2] by default)", |c| c.rollout.randomise.unit_speed = Some([1.0, 1.5])),
            dwa(),
        ],
        // Against the jitter that faster units added: four times eq. 13's smoothness
        // weight, which took the braking cost's jitter below DWA's. docs/results-units-smooth
        // ran it as `units-2-lambda2-0.2` beside `units-2` and a default without the factor.
        "units-smooth" => vec![
            full(),
            no_units(),
            lambda2_02(),
            dwa(),
        ],
        // Against the same jitter through the reward instead of the actor's loss: the
        // reward's action-change term is the jitter's own measure, so it charges what the
        // figure counts, where lambda2 = 0.2 bent the paths (docs/results-units-smooth).
        "reward-smooth" => vec![
            full(),
            departure("smooth-0.2", "four times the reward's action-change cost (env.reward.smooth = 0.2 times ||a_t - a_{t-1}||^2; 0.05 by default)", |c| c.env.reward.smooth = 0.2),
            departure("smooth-0.5", "ten times the reward's action-change cost (env.reward.smooth = 0.5 times ||a_t - a_{t-1}||^2; 0.05 by default)", |c| c.env.reward.smooth = 0.5),
            dwa(),
        ],
        // The tb3 sandbox's pillars stand 0.75 m apart, where no generated gap is under
        // 0.9 m (docs/training.md): training layouts with lattices that narrow.
        "pillars" => vec![
            full(),
            departure("no-pillars", "no lattices of narrow-gapped pillars in training layouts, the paper's scene kinds (rollout.pool.pillar_grids = 0; 2 by default, since docs/results-pillars)", |c| c.rollout.pool.pillar_grids = 0),
            departure("pillars-1", "one lattice of pillars with 0.65-1.0 m gaps in each training layout, in a clutter piece's place (rollout.pool.pillar_grids = 1)", |c| c.rollout.pool.pillar_grids = 1),
            dwa(),
        ],
        // Two levers on top of the pillar lattices: a carrot line wider than 5 cm, for
        // the tb3 sandbox's corners, and the reward's action-change cost at four times,
        // which met the jitter target without them but lost the narrow passages.
        "carrot-smooth" => vec![
            full(),
            carrot_015(),
            departure("smooth-0.2", "four times the reward's action-change cost (env.reward.smooth = 0.2 times ||a_t - a_{t-1}||^2; 0.05 by default)", |c| c.env.reward.smooth = 0.2),
            dwa(),
        ],
        // carrot-0.15 alone beside full, for more seeds than carrot-smooth's three.
        "carrot" => vec![full(), carrot_015(), dwa()],
        // The default config beside DWA, on the same episodes: the baseline of a change.
        "default" => vec![full(), dwa()],
        // Two rows for the test of the harness itself.
        "tiny" => vec![full(), ddpg()],
        other => anyhow::bail!("unknown preset `{other}` ({})", PRESETS.join(", ")),
    })
}

/// The units at the speed the scenario draws, as the paper's (the default before
/// docs/results-units-smooth).
fn no_units() -> Row {
    departure("no-units", "training units at their drawn speed, as the paper's (rollout.randomise.unit_speed = [1, 1]; [1, 2] by default)", |c| c.rollout.randomise.unit_speed = Some([1.0, 1.0]))
}

/// A carrot line 0.15 m wide: in carrot-smooth, and again in carrot.
fn carrot_015() -> Row {
    departure("carrot-0.15", "the straight line to the policy's carrot keeps 0.15 m beyond the radius from what the carrot steps back for (arch.obs.carrot_margin = 0.15; 0.05 by default)", |c| c.arch.obs.carrot_margin = 0.15)
}

/// Four times eq. 13's smoothness weight: in smoothing, and again in units-smooth.
fn lambda2_02() -> Row {
    departure("lambda2-0.2", "four times the smoothness weight of eq. 13 (ddpg.lambda2 = 0.2, 0.05 by default)", |c| c.ddpg.lambda2 = 0.2)
}

/// Prioritised replay with the defaults of its other settings.
fn prioritized() -> Row {
    departure("prioritized", "prioritised replay: drawn in proportion to |TD error|^0.6, importance weights of beta 0.2 (replay.table = prioritized, uniform by default)", |c| c.replay.table = "prioritized".into())
}

/// A row of navrl's departures (table "d"), where the paper gives no figure.
fn departure(name: &'static str, what: &'static str, apply: fn(&mut NavrlConfig)) -> Row {
    Row { name, what, apply: Some(apply), paper: Paper::default(), table: "d" }
}

/// Twice the collision penalty: in the safety preset, and again in collisions.
fn collision_40() -> Row {
    departure("collision-40", "twice the collision penalty (env.reward.collision = -40)", |c| c.env.reward.collision = -40.0)
}

/// No history: in the frames preset, and again over more seeds in history.
fn frames_1() -> Row {
    departure("frames-1", "no history, z_t = s_t (arch.obs.frames = 1; 2 by default, eq. 3)", |c| c.arch.obs.frames = 1)
}

/// A ten times longer warm-up: the safety preset's one promising row.
fn warmup_20k() -> Row {
    departure("warmup-20k", "20,000 uniform random steps per worker before acting (rollout.warmup_steps, 2,000 by default)", |c| c.rollout.warmup_steps = 20_000)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_row_is_a_valid_config_differing_from_full() {
        let full = NavrlConfig::default();
        for r in PRESETS.iter().flat_map(|p| rows(p).unwrap()) {
            let Some(apply) = r.apply else { continue };
            let mut c = NavrlConfig::default();
            apply(&mut c);
            c.validate().unwrap_or_else(|e| panic!("row {}: {e}", r.name));
            assert_eq!(r.name == "full", c == full, "row {} must differ from full exactly when it is not full", r.name);
        }
    }
}
