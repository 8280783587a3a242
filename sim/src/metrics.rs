//! Episode metrics (Tables 5 and 6), each with its formula.
//!
//! - **outcome**: success (within `goal_tolerance` of the target), collision, or
//!   timeout (`max_steps` reached).
//! - **path length** L = sum_t ||p_{t+1} - p_t||; **time to goal** = steps * dt on
//!   success; **shortest** l = the leg's shortest collision-free path.
//! - **SPL** = S * l / max(L, l), S = 1 on success (Anderson et al., 2018).
//! - **path cost** (section 4.2: collision risk, path length and action adjustment in
//!   one number) = L + w_risk * T_risk + w_act * sum_t ||a_t - a_{t-1}||, where T_risk
//!   is the time (s) spent with body clearance under `risk_margin`. A crash cuts an
//!   episode short and would make it cheap, so `Summary` reports path cost, path
//!   length, time to goal and SPL over successful episodes only, with the collision
//!   rate beside them.
//! - **jitter amplitude** = sqrt(mean_t ||a_t - a_{t-1}||^2) on the normalised action.
//! - **turning** = sum_t |wrap(theta_{t+1} - theta_t)| (rad).
//! - **curvature** = mean over steps that move at least `CURVE_MIN_STEP` of
//!   |wrap(theta_{t+1} - theta_t)| / ||p_{t+1} - p_t|| (1/m): how sharply the driven
//!   path bends (Arena-Rosnav's smoothness figure).
//! - **jerk** = sqrt(mean_t j_t^2), j_t = (v_{t+1} - 2 v_t + v_{t-1}) / dt^2 on the
//!   linear velocity (m/s^3), from the second step on (Arena-Rosnav's other one).
//! - **pauses** = number of runs of at least `pause_steps` steps with v < `pause_speed`.
//! - **min clearance** = min_t distance from the body to the nearest obstacle (m).
//! - **path deviation** = mean and max over steps of the lateral distance from the
//!   guide path being followed (section 4.4).

use serde::{Deserialize, Serialize};

pub const RISK_MARGIN: f32 = 0.3;
pub const W_RISK: f32 = 2.0;
pub const W_ACT: f32 = 0.1;
pub const PAUSE_SPEED: f32 = 0.05;
pub const PAUSE_STEPS: u32 = 10;
pub const CURVE_MIN_STEP: f32 = 0.01;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    Success,
    Collision,
    Timeout,
}

/// What a collision was with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Hit {
    /// Walls, static obstacles, the map, or the world's bounds.
    Static,
    /// A moving unit: the robot drove into it.
    Unit,
    /// A unit that does not yield walked into the robot (caused by the unit).
    Struck,
}

impl Outcome {
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::Collision => "collision",
            Outcome::Timeout => "timeout",
        }
    }
}

/// Everything measured about one episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    pub scenario: String,
    pub leg: usize,
    pub outcome: Outcome,
    /// Set on collisions.
    pub hit: Option<Hit>,
    pub steps: u32,
    pub time_s: f32,
    pub path_length: f32,
    pub shortest: f32,
    pub spl: f32,
    pub path_cost: f32,
    pub jitter: f32,
    pub turning: f32,
    pub pauses: u32,
    pub min_clearance: f32,
    pub risk_time_s: f32,
    pub episode_return: f32,
    pub deviation_mean: f32,
    pub deviation_max: f32,
    pub curvature: f32,
    pub jerk: f32,
    /// The episode's seed and start pose (x, y, heading): identical episodes have
    /// identical ones, whatever the controller.
    pub seed: u64,
    pub start: [f32; 3],
}

/// Accumulates the metrics step by step.
#[derive(Clone, Debug, Default)]
pub struct MetricsTracker {
    steps: u32,
    path: f32,
    turning: f32,
    risk_time: f32,
    act_sum: f32,
    act_sq: f32,
    slow_run: u32,
    pauses: u32,
    min_clear: f32,
    ret: f32,
    dev_sum: f32,
    dev_max: f32,
    dev_n: u32,
    curve_sum: f32,
    curve_n: u32,
    v_prev: [f32; 2],
    jerk_sq: f32,
    jerk_n: u32,
}

impl MetricsTracker {
    pub fn new() -> Self {
        MetricsTracker { min_clear: f32::INFINITY, ..Default::default() }
    }

    /// Records one step: distance moved, heading change, action change, clearance,
    /// speed after the step, and the reward.
    pub fn record(&mut self, moved: f32, dtheta: f32, da: [f32; 2], clearance: f32, v: f32, dt: f32, reward: f32) {
        self.steps += 1;
        self.path += moved;
        self.turning += dtheta.abs();
        if moved >= CURVE_MIN_STEP {
            self.curve_sum += dtheta.abs() / moved;
            self.curve_n += 1;
        }
        // v_prev holds v_{t-1} and v_{t-2}; the robot starts each episode at rest.
        if self.steps >= 2 {
            let j = (v - 2.0 * self.v_prev[0] + self.v_prev[1]) / (dt * dt);
            self.jerk_sq += j * j;
            self.jerk_n += 1;
        }
        self.v_prev = [v, self.v_prev[0]];
        let n2 = da[0] * da[0] + da[1] * da[1];
        self.act_sq += n2;
        self.act_sum += n2.sqrt();
        if clearance < RISK_MARGIN {
            self.risk_time += dt;
        }
        self.min_clear = self.min_clear.min(clearance);
        if v < PAUSE_SPEED {
            self.slow_run += 1;
            if self.slow_run == PAUSE_STEPS {
                self.pauses += 1;
            }
        } else {
            self.slow_run = 0;
        }
        self.ret += reward;
    }

    /// Records the lateral distance from the guide path after a step.
    pub fn record_deviation(&mut self, offset: f32) {
        self.dev_sum += offset;
        self.dev_max = self.dev_max.max(offset);
        self.dev_n += 1;
    }

    pub fn finish(&self, scenario: &str, leg: usize, outcome: Outcome, shortest: f32, dt: f32) -> EpisodeMetrics {
        let success = outcome == Outcome::Success;
        let spl = if success { shortest / self.path.max(shortest).max(1e-6) } else { 0.0 };
        EpisodeMetrics {
            scenario: scenario.to_string(),
            leg,
            outcome,
            hit: None,
            steps: self.steps,
            time_s: self.steps as f32 * dt,
            path_length: self.path,
            shortest,
            spl,
            path_cost: self.path + W_RISK * self.risk_time + W_ACT * self.act_sum,
            jitter: if self.steps > 0 { (self.act_sq / self.steps as f32).sqrt() } else { 0.0 },
            turning: self.turning,
            pauses: self.pauses,
            min_clearance: if self.min_clear.is_finite() { self.min_clear } else { 0.0 },
            risk_time_s: self.risk_time,
            episode_return: self.ret,
            deviation_mean: if self.dev_n > 0 { self.dev_sum / self.dev_n as f32 } else { 0.0 },
            deviation_max: self.dev_max,
            curvature: if self.curve_n > 0 { self.curve_sum / self.curve_n as f32 } else { 0.0 },
            jerk: if self.jerk_n > 0 { (self.jerk_sq / self.jerk_n as f32).sqrt() } else { 0.0 },
            seed: 0,
            start: [0.0; 3],
        }
    }
}

/// Mean and standard deviation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    pub mean: f32,
    pub std: f32,
    pub n: usize,
}

impl Stat {
    pub fn of(xs: impl IntoIterator<Item = f32>) -> Stat {
        let v: Vec<f64> = xs.into_iter().map(|x| x as f64).collect();
        if v.is_empty() {
            return Stat::default();
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        Stat { mean: mean as f32, std: var.sqrt() as f32, n: v.len() }
    }
}

/// The table rows of a set of episodes.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub episodes: usize,
    pub success_rate: f32,
    pub collision_rate: f32,
    /// Collisions with moving units (part of `collision_rate`), the robot's doing.
    pub unit_collision_rate: f32,
    /// Collisions caused by units that do not yield (part of `collision_rate`, not of
    /// `unit_collision_rate`).
    #[serde(default)]
    pub struck_rate: f32,
    pub timeout_rate: f32,
    /// Over successful episodes (a crash is never short or cheap): path length, time
    /// to goal, SPL and path cost.
    pub path_length: Stat,
    pub time_to_goal: Stat,
    pub spl: Stat,
    pub path_cost: Stat,
    /// Over every episode.
    pub jitter: Stat,
    pub turning: Stat,
    pub pauses: Stat,
    pub curvature: Stat,
    pub jerk: Stat,
    pub deviation_mean: Stat,
    pub deviation_max: Stat,
    pub min_clearance: Stat,
    pub episode_return: Stat,
}

impl Summary {
    pub fn of(eps: &[EpisodeMetrics]) -> Summary {
        let n = eps.len().max(1) as f32;
        let rate = |o: Outcome| eps.iter().filter(|e| e.outcome == o).count() as f32 / n;
        let ok = || eps.iter().filter(|e| e.outcome == Outcome::Success);
        Summary {
            episodes: eps.len(),
            success_rate: rate(Outcome::Success),
            collision_rate: rate(Outcome::Collision),
            unit_collision_rate: eps.iter().filter(|e| e.hit == Some(Hit::Unit)).count() as f32 / n,
            struck_rate: eps.iter().filter(|e| e.hit == Some(Hit::Struck)).count() as f32 / n,
            timeout_rate: rate(Outcome::Timeout),
            path_length: Stat::of(ok().map(|e| e.path_length)),
            time_to_goal: Stat::of(ok().map(|e| e.time_s)),
            spl: Stat::of(ok().map(|e| e.spl)),
            path_cost: Stat::of(ok().map(|e| e.path_cost)),
            jitter: Stat::of(eps.iter().map(|e| e.jitter)),
            turning: Stat::of(eps.iter().map(|e| e.turning)),
            pauses: Stat::of(eps.iter().map(|e| e.pauses as f32)),
            curvature: Stat::of(eps.iter().map(|e| e.curvature)),
            jerk: Stat::of(eps.iter().map(|e| e.jerk)),
            deviation_mean: Stat::of(eps.iter().map(|e| e.deviation_mean)),
            deviation_max: Stat::of(eps.iter().map(|e| e.deviation_max)),
            min_clearance: Stat::of(eps.iter().map(|e| e.min_clearance)),
            episode_return: Stat::of(eps.iter().map(|e| e.episode_return)),
        }
    }

    /// A plain-text table row set, for terminals and READMEs.
    pub fn table(rows: &[(&str, &Summary)]) -> String {
        let mut out = String::new();
        let header = ["controller", "episodes", "success %", "collision %", "struck %", "timeout %", "path m (succ.)", "SPL (succ.)", "path cost (succ.)", "jitter", "turning rad", "pauses", "curvature 1/m", "jerk m/s3", "min clear m"];
        out.push_str(&format!("| {} |\n|{}\n", header.join(" | "), "---|".repeat(header.len())));
        for (name, s) in rows {
            out.push_str(&format!(
                "| {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} ± {:.1} | {:.3} | {:.1} ± {:.1} | {:.3} | {:.1} | {:.2} | {:.2} | {:.1} | {:.2} |\n",
                name, s.episodes, 100.0 * s.success_rate, 100.0 * s.collision_rate, 100.0 * s.struck_rate, 100.0 * s.timeout_rate,
                s.path_length.mean, s.path_length.std, s.spl.mean, s.path_cost.mean, s.path_cost.std,
                s.jitter.mean, s.turning.mean, s.pauses.mean, s.curvature.mean, s.jerk.mean, s.min_clearance.mean
            ));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formulas_on_a_known_episode() {
        let mut t = MetricsTracker::new();
        // 12 slow steps (one pause), then 8 steps of 0.1 m with a jittery action.
        for _ in 0..12 {
            t.record(0.0, 0.0, [0.0, 0.0], 1.0, 0.0, 0.1, -0.01);
        }
        for k in 0..8 {
            let da = if k % 2 == 0 { [0.6, 0.8] } else { [0.0, 0.0] };
            t.record(0.1, 0.05, da, if k < 2 { 0.2 } else { 1.0 }, 1.0, 0.1, 0.1);
        }
        let m = t.finish("s", 0, Outcome::Success, 0.5, 0.1);
        assert_eq!(m.steps, 20);
        assert!((m.path_length - 0.8).abs() < 1e-5);
        assert!((m.spl - 0.5 / 0.8).abs() < 1e-5);
        assert_eq!(m.pauses, 1);
        assert!((m.turning - 0.4).abs() < 1e-5);
        // Only the 8 moving steps bend: 0.05 rad per 0.1 m.
        assert!((m.curvature - 0.5).abs() < 1e-5, "{}", m.curvature);
        // v jumps 0 -> 1 once: j = +100 then -100 m/s^3, over the 19 steps from the second.
        assert!((m.jerk - (20_000.0f32 / 19.0).sqrt()).abs() < 1e-2, "{}", m.jerk);
        assert!((m.risk_time_s - 0.2).abs() < 1e-5);
        assert!((m.path_cost - (0.8 + W_RISK * 0.2 + W_ACT * 4.0)).abs() < 1e-4);
        assert!((m.jitter - (4.0f32 / 20.0).sqrt()).abs() < 1e-5);
        assert!((m.min_clearance - 0.2).abs() < 1e-6);
        let fail = t.finish("s", 0, Outcome::Collision, 0.5, 0.1);
        assert_eq!(fail.spl, 0.0);
        let s = Summary::of(&[m.clone(), fail.clone()]);
        assert_eq!(s.success_rate, 0.5);
        assert_eq!(s.path_length.n, 1);
        // A crash is never cheap: path cost and SPL count successes only.
        assert_eq!((s.path_cost.n, s.spl.n), (1, 1));
        assert_eq!(s.path_cost.mean, m.path_cost);
        assert_eq!(s.jitter.n, 2);
    }
}
