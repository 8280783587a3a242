//! The environment loop of a worker, without any networking: M environments stepped
//! together, actions from the local policy plus exploration noise (eq. 5), and
//! transitions laid out the way the wire carries them.

use navrl_policy::noise::{NoiseConfig, NoiseState};
use navrl_policy::obs::{raw_state, FrameStack, ObsConfig, ObsInput, ScanView};
use navrl_policy::{Arch, Policy};
use navrl_proto::TransitionBatch;
use navrl_sim::batch::{BatchEnv, BatchEnvCut, EpisodeSource, PoolCut, ScenarioPool, StartDistance};
use navrl_sim::scenario::generator::GenConfig;
use navrl_sim::{Env, EnvConfig, EpisodeMetrics, Randomise, Split};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Episode sources a worker draws from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoolConfig {
    /// Layouts generated at start.
    pub initial: usize,
    /// Most layouts held at once.
    pub capacity: usize,
    /// A new layout every this many episodes.
    pub grow_every: u32,
    /// Lattices of pillars with gaps of 0.65-1.0 m in each training layout, in place
    /// of as many clutter pieces (a departure, 2 since docs/results-pillars; 0: the
    /// paper's scene kinds).
    pub pillar_grids: u8,
}

impl Default for PoolConfig {
    fn default() -> Self {
        PoolConfig { initial: 8, capacity: 512, grow_every: 25, pillar_grids: 2 }
    }
}

/// A reverse curriculum over where training episodes start (a departure from the paper,
/// whose episodes all start at the leg's start: `start_within = 0`). Legs are 14-23 m,
/// too far for random actions to reach a goal, so early on no transition carries the
/// arrival reward; starting near the goal gives arrivals from the first episodes, and
/// the start moves back along the leg's path as the worker steps (docs/training.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CurriculumConfig {
    /// Distance from the goal of the first episodes' starts, on the guide path (m; 0: off).
    pub start_within: f32,
    /// The worker's env steps over which the start moves back to the leg's own. Counted
    /// per worker process: one that joins a run late, or restarts, begins again at 1 m.
    pub steps: u64,
}

impl Default for CurriculumConfig {
    fn default() -> Self {
        CurriculumConfig { start_within: 1.0, steps: 1_000_000 }
    }
}

impl CurriculumConfig {
    /// Every episode from its leg's own start, as in the paper.
    pub fn off() -> Self {
        CurriculumConfig { start_within: 0.0, steps: 0 }
    }

    /// Where episodes begun after `env_steps` start: none when off or over.
    pub fn at(&self, env_steps: u64) -> Option<StartDistance> {
        (self.start_within > 0.0 && env_steps < self.steps).then(|| StartDistance { from: self.start_within, progress: (env_steps as f64 / self.steps as f64) as f32 })
    }

    pub fn validate(&self) -> Result<(), String> {
        if !self.start_within.is_finite() || self.start_within < 0.0 {
            return Err(format!("`rollout.curriculum.start_within` must be 0 m or more, got {}", self.start_within));
        }
        if self.start_within > 0.0 && self.steps == 0 {
            return Err("`rollout.curriculum.steps` must be at least 1 when `start_within` is set".into());
        }
        Ok(())
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RolloutConfig {
    /// Environments stepped together (M).
    pub envs: usize,
    pub noise: NoiseConfig,
    /// DDPG variants: uniform random actions for this many steps per worker, and until
    /// the first weights. PPO has no warm-up: on-policy data comes from its own policy,
    /// so a PPO worker waits for the first weights.
    pub warmup_steps: u64,
    pub pool: PoolConfig,
    /// Training episodes' dynamics drawn from ranges: by default only the units' speed,
    /// times [1, 2] (`Randomise::off` is the paper's).
    pub randomise: Randomise,
    /// Training episodes start near the goal first (`CurriculumConfig::off`: the paper).
    pub curriculum: CurriculumConfig,
    /// The worker's env steps before `env.reward.braking` is charged (0: from the first).
    /// A cost on fast approaches from the start can leave the policy standing still
    /// before it has learnt that goals pay (docs/training.md); counted per worker process.
    /// 1,000,000 by default: the curriculum's end (`curriculum.steps`).
    pub braking_after: u64,
    /// n-step returns, from `ddpg.n_step` and `ddpg.gamma` (not a key of its own).
    #[serde(skip)]
    pub returns: Returns,
}

/// How many environment steps one transition spans, and the discount that sums
/// their rewards (the learner's gamma).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Returns {
    pub n_step: u8,
    pub gamma: f64,
}

impl Default for Returns {
    fn default() -> Self {
        Returns { n_step: 1, gamma: 0.99 }
    }
}

impl Default for RolloutConfig {
    fn default() -> Self {
        RolloutConfig { envs: 16, noise: NoiseConfig::default(), warmup_steps: 2_000, pool: PoolConfig::default(), randomise: Randomise::default(), curriculum: CurriculumConfig::default(), braking_after: CurriculumConfig::default().steps, returns: Returns::default() }
    }
}

/// What the policy observes of `env`: its sensors, with the goal the policy was trained
/// on (the scan's carrot or the map's, at its `carrot_margin`).
pub fn obs_input<'a>(env: &'a Env, cfg: &ObsConfig) -> ObsInput<'a> {
    let s = env.sensors_for(navrl_sim::env::GoalSpec { scan_carrot: cfg.goal.wants_scan_carrot(), margin: cfg.carrot_margin, lookahead: None });
    ObsInput {
        pose: s.pose,
        velocity: s.velocity,
        goal: s.goal,
        target: s.target,
        scan: ScanView { angle_min: s.scan.angle_min, angle_increment: s.scan.angle_increment, range_min: s.scan.range_min, range_max: s.scan.range_max, ranges: &s.scan.ranges },
        prev_action: s.prev_action,
    }
}

/// A rollout's state (see `Rollout::cut`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RolloutCut {
    pub worker: String,
    pub epoch: u64,
    pub pool: PoolCut,
    pub envs: Vec<BatchEnvCut>,
    pub stacks: Vec<FrameStack>,
    pub noise: Vec<NoiseState>,
    pub obs: Vec<f32>,
    pub prev: Vec<f32>,
    pub step_in_episode: Vec<u32>,
    pub rng: Pcg64Mcg,
    pub env_steps: u64,
    pub next_seq: u64,
    pub episodes: u64,
    /// Steps of each environment whose n-step return is still open.
    #[serde(default)]
    pub open: Vec<VecDeque<OpenStep>>,
}

/// A step whose transition waits for the rest of its n-step return.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OpenStep {
    obs: Vec<f32>,
    action: Vec<f32>,
    prev_action: Vec<f32>,
    reward: f32,
    version: u64,
    step: u32,
}

pub struct Rollout {
    cfg: RolloutConfig,
    obs_cfg: ObsConfig,
    /// PPO: actions are sampled from the policy and every transition carries its log-prob.
    on_policy: bool,
    zd: usize,
    ad: usize,
    pub worker: String,
    pub epoch: u64,
    envs: BatchEnv,
    /// `env.reward.braking` as configured; the envs charge it from `braking_after` on.
    braking: f32,
    stacks: Vec<FrameStack>,
    noise: Vec<NoiseState>,
    /// Current stacked raw state per env (M x zd) and previous actions (M x ad).
    obs: Vec<f32>,
    prev: Vec<f32>,
    step_in_episode: Vec<u32>,
    policy: Option<Policy>,
    rng: Pcg64Mcg,
    /// Environment steps taken (all envs).
    pub env_steps: u64,
    /// Next sequence number.
    pub next_seq: u64,
    pub episodes: u64,
    recent: VecDeque<EpisodeMetrics>,
    /// Finished episodes not yet collected by `drain_finished` (bounded).
    finished: VecDeque<EpisodeMetrics>,
    raw: Vec<f32>,
    next: Vec<f32>,
    acts: Vec<f32>,
    logp: Vec<f32>,
    reset_idx: Vec<usize>,
    /// Per environment, the steps of its open n-step returns, oldest first.
    open: Vec<VecDeque<OpenStep>>,
    /// Published open steps, whose buffers the next steps reuse: no allocation per step.
    spare: Vec<OpenStep>,
}

impl Rollout {
    /// `stream`/`streams` split the training layouts between workers.
    #[allow(clippy::too_many_arguments)]
    pub fn new(cfg: RolloutConfig, mut env: EnvConfig, arch: &Arch, worker: &str, epoch: u64, seed: u64, stream: u64, streams: u64) -> navrl_sim::error::Result<Rollout> {
        let p = &cfg.pool;
        let gen = GenConfig { pillar_grids: p.pillar_grids, ..GenConfig::default() };
        let pool = ScenarioPool::new(Split::Train, gen, seed, stream, streams, p.initial, p.capacity, p.grow_every)?;
        let m = cfg.envs.max(1);
        env.randomise = cfg.randomise.clone();
        let braking = env.reward.braking;
        let envs = BatchEnv::new(m, Box::new(pool) as Box<dyn EpisodeSource>, env, cfg.curriculum.at(0));
        let (zd, ad, sd) = (arch.zdim(), arch.adim, arch.obs.state_dim());
        let mut r = Rollout {
            obs_cfg: arch.obs.clone(),
            on_policy: arch.variant.is_ppo(),
            zd,
            ad,
            worker: worker.to_string(),
            epoch,
            stacks: (0..m).map(|_| FrameStack::new(sd, arch.obs.frames)).collect(),
            noise: vec![NoiseState::default(); m],
            obs: vec![0.0; m * zd],
            prev: vec![0.0; m * ad],
            step_in_episode: vec![0; m],
            policy: None,
            rng: Pcg64Mcg::seed_from_u64(seed ^ 0x726f_6c6c),
            env_steps: 0,
            next_seq: 0,
            episodes: 0,
            recent: VecDeque::new(),
            finished: VecDeque::new(),
            raw: vec![0.0; sd],
            next: vec![0.0; zd],
            acts: vec![0.0; m * ad],
            logp: vec![0.0; m],
            reset_idx: Vec::new(),
            open: vec![VecDeque::new(); m],
            spare: Vec::new(),
            envs,
            braking,
            cfg,
        };
        for i in 0..m {
            r.observe_fresh(i);
        }
        Ok(r)
    }

    /// Starts env i's observation history from its current state.
    fn observe_fresh(&mut self, i: usize) {
        self.stacks[i].reset();
        self.noise[i].reset();
        self.step_in_episode[i] = 0;
        self.prev[i * self.ad..(i + 1) * self.ad].iter_mut().for_each(|v| *v = 0.0);
        raw_state(&self.obs_cfg, &obs_input(&self.envs.envs[i], &self.obs_cfg), &mut self.raw);
        let zd = self.zd;
        self.stacks[i].push(&self.raw, &mut self.obs[i * zd..(i + 1) * zd]);
    }

    pub fn set_policy(&mut self, p: Policy) {
        self.policy = Some(p);
    }

    pub fn policy_version(&self) -> Option<u64> {
        self.policy.as_ref().map(|p| p.version)
    }

    pub fn envs(&self) -> usize {
        self.envs.len()
    }

    /// Whether `step` can run: an on-policy worker needs its policy first.
    pub fn ready(&self) -> bool {
        !(self.on_policy && self.policy.is_none())
    }

    /// Success rate and mean return over the last 100 episodes.
    pub fn recent(&self) -> (f32, f32, usize) {
        let n = self.recent.len();
        if n == 0 {
            return (0.0, 0.0, 0);
        }
        let succ = self.recent.iter().filter(|m| m.outcome == navrl_sim::Outcome::Success).count() as f32 / n as f32;
        let ret = self.recent.iter().map(|m| m.episode_return).sum::<f32>() / n as f32;
        (succ, ret, n)
    }

    /// Episodes finished since the last call (at most the last 10,000).
    pub fn drain_finished(&mut self) -> Vec<EpisodeMetrics> {
        self.finished.drain(..).collect()
    }

    /// Steps every environment once and appends their M transitions to `out`. Every
    /// batch is consistent: the log-prob column is there for every transition of an
    /// on-policy worker and for none of an off-policy one.
    pub fn step(&mut self, out: &mut TransitionBatch) {
        assert!(self.ready(), "an on-policy rollout steps only with a policy");
        let (m, zd, ad) = (self.envs.len(), self.zd, self.ad);
        let random = !self.on_policy && (self.policy.is_none() || self.env_steps < self.cfg.warmup_steps);
        let version = self.policy_version().unwrap_or(0);
        if random {
            self.acts.iter_mut().for_each(|a| *a = self.rng.random_range(-1.0..1.0));
        } else {
            let p = self.policy.as_mut().unwrap();
            if self.on_policy {
                p.sample(&self.obs, &self.prev, &mut self.acts, &mut self.logp, &mut self.rng);
            } else {
                p.act(&self.obs, &self.prev, &mut self.acts);
                let sigma_steps = self.env_steps;
                for i in 0..m {
                    let e = self.noise[i].sample(&self.cfg.noise, sigma_steps, &mut self.rng);
                    for j in 0..ad {
                        let a = &mut self.acts[i * ad + j];
                        *a = (*a + e[j]).clamp(-1.0, 1.0);
                    }
                }
            }
        }
        let actions: Vec<[f32; 2]> = (0..m).map(|i| [self.acts[i * ad], self.acts[i * ad + 1.min(ad - 1)]]).collect();
        // A function of env_steps alone, so a restored cut charges as the run it came from.
        let k_b = if self.env_steps >= self.cfg.braking_after { self.braking } else { 0.0 };
        self.envs.envs.iter_mut().for_each(|e| e.cfg.reward.braking = k_b);
        let results: Vec<_> = self.envs.step(&actions).to_vec();
        let ppo = self.on_policy;
        for (i, r) in results.iter().enumerate() {
            let inp = obs_input(&self.envs.envs[i], &self.obs_cfg);
            let applied = inp.prev_action;
            raw_state(&self.obs_cfg, &inp, &mut self.raw);
            let next = &mut self.next;
            self.stacks[i].push(&self.raw, next);
            let terminal = matches!(r.outcome, Some(navrl_sim::Outcome::Success | navrl_sim::Outcome::Collision));
            let timeout = matches!(r.outcome, Some(navrl_sim::Outcome::Timeout));
            let s = Step { obs: &self.obs[i * zd..(i + 1) * zd], action: &self.acts[i * ad..(i + 1) * ad], prev_action: &self.prev[i * ad..(i + 1) * ad], version, step: self.step_in_episode[i] };
            if self.cfg.returns.n_step <= 1 {
                push_transition(out, &mut self.next_seq, i, s, next, r.reward, (terminal, timeout));
                if ppo {
                    out.logp.0.push(self.logp[i]);
                }
            } else {
                self.open[i].push_back(open_step(&mut self.spare, s, r.reward));
                if terminal || timeout {
                    let n = self.open[i].len();
                    emit_open(&mut self.open[i], &mut self.spare, n, self.cfg.returns.gamma, i, next, (terminal, timeout), &mut self.next_seq, out);
                } else if self.open[i].len() >= usize::from(self.cfg.returns.n_step) {
                    emit_open(&mut self.open[i], &mut self.spare, 1, self.cfg.returns.gamma, i, next, (false, false), &mut self.next_seq, out);
                }
            }
            self.obs[i * zd..(i + 1) * zd].copy_from_slice(next);
            // The env clips; what it applied (`applied`) is the next step's previous action.
            self.prev[i * ad..(i + 1) * ad].copy_from_slice(&applied[..ad]);
            self.step_in_episode[i] += 1;
        }
        self.env_steps += m as u64;
        for f in self.envs.finished.drain(..) {
            self.recent.push_back(f.clone());
            if self.recent.len() > 100 {
                self.recent.pop_front();
            }
            self.finished.push_back(f);
            if self.finished.len() > 10_000 {
                self.finished.pop_front();
            }
            self.episodes += 1;
        }
        let mut idx = std::mem::take(&mut self.reset_idx);
        self.envs.start = self.cfg.curriculum.at(self.env_steps);
        self.envs.reset_finished(&mut idx);
        for &i in &idx {
            self.observe_fresh(i);
        }
        self.reset_idx = idx;
    }

    /// Closes every open n-step return at the current state (each spans the steps it
    /// has, bootstrapped from there): a lockstep round ends with all of its steps
    /// published, and a stopping worker loses none.
    pub fn flush(&mut self, out: &mut TransitionBatch) {
        let zd = self.zd;
        for i in 0..self.open.len() {
            let n = self.open[i].len();
            if n > 0 {
                emit_open(&mut self.open[i], &mut self.spare, n, self.cfg.returns.gamma, i, &self.obs[i * zd..(i + 1) * zd], (false, false), &mut self.next_seq, out);
            }
        }
    }

    /// Everything this rollout would need to go on exactly as it would have: the
    /// pool and each environment's episode (rebuilt by replaying it), observation
    /// stacks, noise, RNG and counters. Not the policy (a lockstep round's weights
    /// come from the learner) nor the recent episodes of the progress stats.
    pub fn cut(&self) -> Option<RolloutCut> {
        let (pool, envs) = self.envs.cut()?;
        Some(RolloutCut {
            worker: self.worker.clone(),
            epoch: self.epoch,
            pool,
            envs,
            stacks: self.stacks.clone(),
            noise: self.noise.clone(),
            obs: self.obs.clone(),
            prev: self.prev.clone(),
            step_in_episode: self.step_in_episode.clone(),
            rng: self.rng.clone(),
            env_steps: self.env_steps,
            next_seq: self.next_seq,
            episodes: self.episodes,
            open: self.open.clone(),
        })
    }

    /// Continues from `cut`, taken of a rollout built with the same configuration.
    pub fn restore(&mut self, cut: RolloutCut) -> Result<(), String> {
        let m = self.envs.len();
        let sizes = [(cut.stacks.len(), m), (cut.noise.len(), m), (cut.obs.len(), m * self.zd), (cut.prev.len(), m * self.ad), (cut.step_in_episode.len(), m), (if cut.open.is_empty() { m } else { cut.open.len() }, m)];
        if cut.worker != self.worker || sizes.iter().any(|(a, b)| a != b) {
            return Err(format!("the cut of worker `{}` ({} environments) does not fit worker `{}` with {m}", cut.worker, cut.envs.len(), self.worker));
        }
        let history = self.stacks.first().map_or(0, |s| s.history_len());
        if let Some((i, s)) = cut.stacks.iter().enumerate().find(|(_, s)| s.history_len() != history) {
            return Err(format!("the cut's stack of environment {i} holds {} history values, this worker's {history} (another arch.obs.frames)", s.history_len()));
        }
        let (zd, ad, n) = (self.zd, self.ad, usize::from(self.cfg.returns.n_step));
        if let Some(i) = cut.open.iter().position(|o| o.len() >= n.max(1) || o.iter().any(|s| s.obs.len() != zd || s.action.len() != ad || s.prev_action.len() != ad)) {
            return Err(format!("the cut's open n-step returns of environment {i} do not fit {n}-step returns of {zd} state and {ad} action values"));
        }
        self.envs.restore(&cut.pool, &cut.envs).map_err(|e| e.to_string())?;
        self.epoch = cut.epoch;
        self.stacks = cut.stacks;
        self.noise = cut.noise;
        self.obs = cut.obs;
        self.prev = cut.prev;
        self.step_in_episode = cut.step_in_episode;
        self.rng = cut.rng;
        self.env_steps = cut.env_steps;
        self.next_seq = cut.next_seq;
        self.episodes = cut.episodes;
        self.open = if cut.open.is_empty() { vec![VecDeque::new(); m] } else { cut.open };
        // Recent episodes only feed the progress stats; they start again.
        self.recent.clear();
        self.finished.clear();
        Ok(())
    }

    /// An empty batch with this worker's origin filled in.
    pub fn empty_batch(&self) -> TransitionBatch {
        TransitionBatch { worker: self.worker.clone(), epoch: self.epoch, obs_dim: self.zd as u32, act_dim: self.ad as u32, ..Default::default() }
    }
}

/// A step as a transition starts: the state, the action taken in it and the one before.
struct Step<'a> {
    obs: &'a [f32],
    action: &'a [f32],
    prev_action: &'a [f32],
    version: u64,
    step: u32,
}

/// Appends one transition from `s` to `next` (the columns both kinds of return share).
fn push_transition(out: &mut TransitionBatch, next_seq: &mut u64, slot: usize, s: Step, next: &[f32], reward: f32, (done, truncated): (bool, bool)) {
    out.seq.push(*next_seq);
    *next_seq += 1;
    out.policy_version.push(s.version);
    out.env_slot.push(slot as u32);
    out.step.push(s.step);
    out.obs.0.extend_from_slice(s.obs);
    out.next_obs.0.extend_from_slice(next);
    out.action.0.extend_from_slice(s.action);
    out.prev_action.0.extend_from_slice(s.prev_action);
    out.reward.0.push(reward);
    out.done.push(done as u8);
    out.truncated.push(truncated as u8);
}

/// Publishes the `k` oldest of an environment's open steps, each as one transition
/// to `next`: its reward the discounted sum of its own and the later open steps'
/// rewards, its horizon their count, and `next`'s previous action the newest step's.
/// The published steps go to `spare`.
#[allow(clippy::too_many_arguments)]
fn emit_open(open: &mut VecDeque<OpenStep>, spare: &mut Vec<OpenStep>, k: usize, gamma: f64, slot: usize, next: &[f32], (done, truncated): (bool, bool), next_seq: &mut u64, out: &mut TransitionBatch) {
    for _ in 0..k.min(open.len()) {
        let ret = open.iter().rev().fold(0.0f64, |acc, s| f64::from(s.reward) + gamma * acc);
        let s = open.pop_front().expect("k is at most the open steps");
        let step = Step { obs: &s.obs, action: &s.action, prev_action: &s.prev_action, version: s.version, step: s.step };
        push_transition(out, next_seq, slot, step, next, ret as f32, (done, truncated));
        out.horizon.push((open.len() + 1) as u8);
        // The newest open step took the action before `next`: `s` itself once it was the last.
        let last = open.back().map_or(&s.action, |b| &b.action);
        out.last_action.0.extend_from_slice(last);
        spare.push(s);
    }
}

/// `s` as an open step, in a spare one's buffers when there is one.
fn open_step(spare: &mut Vec<OpenStep>, s: Step, reward: f32) -> OpenStep {
    let mut o = spare.pop().unwrap_or_default();
    for (buf, src) in [(&mut o.obs, s.obs), (&mut o.action, s.action), (&mut o.prev_action, s.prev_action)] {
        buf.clear();
        buf.extend_from_slice(src);
    }
    OpenStep { reward, version: s.version, step: s.step, ..o }
}

#[cfg(test)]
mod tests {
    use super::*;
    use navrl_policy::{Ddpg, Ppo, Variant};
    use navrl_proto::{decode, encode, Dims};

    fn small(variant: Variant) -> Arch {
        Arch { variant, hidden: 16, latent: 8, ..Arch::default() }
    }

    fn policy(arch: &Arch, version: u64) -> Policy {
        let b = if arch.variant.is_ppo() { Ppo::<f32>::new(arch.clone(), Default::default(), 1).export_policy(version) } else { Ddpg::<f32>::new(arch.clone(), Default::default(), 1).export_policy(version) };
        Policy::from_bundle(&b, Some(arch)).unwrap()
    }

    /// A batch that spans warm-up and policy switches must pass the replay server's checks.
    fn check(arch: &Arch, b: &TransitionBatch) {
        let dims = Dims { obs_dim: arch.zdim(), act_dim: arch.adim };
        decode::<TransitionBatch>(&encode(b), &dims).unwrap_or_else(|e| panic!("{:?}: {e}", arch.variant));
    }

    #[test]
    fn batches_are_consistent_across_warmup_and_switches() {
        for variant in [Variant::Ppo, Variant::Full] {
            let arch = small(variant);
            let cfg = RolloutConfig { envs: 3, warmup_steps: 6, pool: PoolConfig { initial: 1, capacity: 1, grow_every: 1000, ..Default::default() }, ..Default::default() };
            let mut r = Rollout::new(cfg, EnvConfig::default(), &arch, "w0", 1, 7, 0, 1).unwrap();
            let mut b = r.empty_batch();
            if variant.is_ppo() {
                assert!(!r.ready(), "PPO waits for its policy");
            } else {
                // Warm-up without a policy, then with one, in the same batch.
                r.step(&mut b);
            }
            r.set_policy(policy(&arch, 1));
            for _ in 0..4 {
                r.step(&mut b);
            }
            r.set_policy(policy(&arch, 2));
            r.step(&mut b);
            assert_eq!(b.logp.len(), if variant.is_ppo() { b.len() } else { 0 }, "{variant:?}");
            check(&arch, &b);
        }
    }

    #[test]
    fn the_curriculum_moves_the_start_back_to_the_legs_own() {
        let c = CurriculumConfig { start_within: 2.0, steps: 1000 };
        c.validate().unwrap();
        let at = |t| c.at(t).and_then(|s| s.within(20.0));
        assert_eq!(at(0), Some(2.0));
        assert_eq!(at(500), Some(11.0));
        assert_eq!(at(1000), None, "over: the leg's own start");
        assert_eq!(CurriculumConfig::off().at(0), None, "off: the legs' own starts");
        CurriculumConfig::off().validate().unwrap();
        // A path shorter than the first start distance starts at its own start.
        assert_eq!(c.at(0).and_then(|s| s.within(1.5)), Some(2.0));
        for bad in [CurriculumConfig { start_within: -1.0, steps: 10 }, CurriculumConfig { start_within: f32::NAN, steps: 10 }, CurriculumConfig { start_within: 2.0, steps: 0 }] {
            assert!(bad.validate().unwrap_err().contains("rollout.curriculum"), "{bad:?}");
        }
    }

    /// The curriculum's purpose: random actions reach goals 1 m away (13 of 68 episodes
    /// on this seed; from 2 m, 2 of 64), never 14-23 m away.
    #[test]
    fn random_actions_reach_the_goals_of_curriculum_starts() {
        let arch = small(Variant::Full);
        let arrivals = |curriculum| {
            let cfg = RolloutConfig { envs: 8, warmup_steps: u64::MAX, curriculum, ..Default::default() };
            let mut r = Rollout::new(cfg, EnvConfig::default(), &arch, "w0", 1, 3, 0, 1).unwrap();
            let mut sink = r.empty_batch();
            for _ in 0..1500 {
                r.step(&mut sink);
                sink = r.empty_batch();
            }
            let eps = r.drain_finished();
            (eps.iter().filter(|m| m.outcome == navrl_sim::Outcome::Success).count(), eps.len())
        };
        let near = arrivals(CurriculumConfig { start_within: 1.0, steps: 1_000_000 });
        let far = arrivals(CurriculumConfig::off());
        eprintln!("arrivals: near {near:?}, far {far:?}");
        assert!(near.0 >= 8, "starts 1 m out: {near:?}");
        assert_eq!(far.0, 0, "the legs' own starts: {far:?}");
    }

    /// `braking_after` holds the braking cost back: on one seed (random actions, so the
    /// same trajectories), every reward before it is the cost-free run's, every one after
    /// it the run's charged from the start, and both windows hold charged steps.
    #[test]
    fn the_braking_cost_is_charged_from_braking_after_on() {
        let arch = small(Variant::Full);
        let rewards = |k_b: f32, braking_after: u64| {
            let cfg = RolloutConfig { envs: 8, warmup_steps: u64::MAX, braking_after, ..Default::default() };
            let env = EnvConfig { reward: navrl_sim::reward::RewardConfig { braking: k_b, ..Default::default() }, ..Default::default() };
            let mut r = Rollout::new(cfg, env, &arch, "w0", 1, 3, 0, 1).unwrap();
            (0..400)
                .map(|_| {
                    let mut b = r.empty_batch();
                    r.step(&mut b);
                    b.reward.0
                })
                .collect::<Vec<_>>()
        };
        let (free, early, late) = (rewards(0.0, 0), rewards(5.0, 0), rewards(5.0, 200 * 8));
        let (before, after) = (0..200, 200..400);
        assert!(before.clone().all(|t| late[t] == free[t]), "charged before braking_after");
        assert!(after.clone().all(|t| late[t] == early[t]), "not charged after braking_after");
        assert!(before.clone().any(|t| early[t] != free[t]) && after.clone().any(|t| late[t] != free[t]), "no step was refused in a window");
    }

    #[test]
    fn a_restored_rollout_continues_exactly_as_the_original() {
        // The last case cuts mid-curriculum: its episodes start near their goals.
        let curriculum = CurriculumConfig { start_within: 2.0, steps: 1_000_000 };
        for (variant, n_step, curriculum) in [(Variant::Full, 1, CurriculumConfig::off()), (Variant::Ppo, 1, CurriculumConfig::off()), (Variant::Full, 3, CurriculumConfig::off()), (Variant::Full, 3, curriculum)] {
            let arch = small(variant);
            // A pool that grows and replaces layouts, episodes that end and restart.
            let returns = Returns { n_step, gamma: 0.9 };
            let cfg = RolloutConfig { envs: 3, warmup_steps: 20, pool: PoolConfig { initial: 2, capacity: 3, grow_every: 2, ..Default::default() }, returns, curriculum, ..Default::default() };
            let make = || Rollout::new(cfg.clone(), EnvConfig::default(), &arch, "w0", 9, 7, 0, 1).unwrap();
            let mut a = make();
            a.set_policy(policy(&arch, 1));
            let mut sink = a.empty_batch();
            // Until episodes have ended and restarted (time-outs at 300 steps, if not before), then into the next ones.
            while a.episodes < 4 && a.env_steps < 3 * 2000 {
                a.step(&mut sink);
            }
            for _ in 0..37 {
                a.step(&mut sink);
            }
            assert!(a.episodes >= 4, "{variant:?}: episodes must have ended and restarted");
            let cut = a.cut().expect("a pool rollout can be cut");
            assert_eq!(cut.envs.iter().any(|e| e.episode.within.is_some()), cfg.curriculum.start_within > 0.0, "{variant:?}: the cut records curriculum starts");
            let json = serde_json::to_vec(&cut).unwrap();
            let mut b = Rollout::new(cfg.clone(), EnvConfig::default(), &arch, "w0", 1, 99, 0, 1).unwrap();
            b.restore(serde_json::from_slice(&json).unwrap()).unwrap();
            assert_eq!(b.epoch, 9, "the origin comes back");
            b.set_policy(policy(&arch, 2));
            a.set_policy(policy(&arch, 2));
            let (mut ba, mut bb) = (a.empty_batch(), b.empty_batch());
            for _ in 0..300 {
                a.step(&mut ba);
                b.step(&mut bb);
            }
            if n_step > 1 {
                assert!(cut.open.iter().any(|o| !o.is_empty()), "the cut holds open n-step returns");
            }
            assert_eq!(encode(&ba), encode(&bb), "{variant:?}: the same transitions, bit for bit");
            assert_eq!((a.env_steps, a.episodes, a.next_seq), (b.env_steps, b.episodes, b.next_seq));
        }
    }

    /// The same seed with 1-step and 3-step returns drives the same episodes (the
    /// returns draw no random numbers), so every 3-step transition can be checked
    /// against the 1-step ones it sums.
    #[test]
    fn n_step_transitions_sum_the_one_step_rewards() {
        let arch = small(Variant::Full);
        let gamma = 0.9;
        let make = |n_step| {
            let cfg = RolloutConfig { envs: 4, warmup_steps: 50, pool: PoolConfig { initial: 2, capacity: 3, grow_every: 2, ..Default::default() }, returns: Returns { n_step, gamma }, ..Default::default() };
            let mut r = Rollout::new(cfg, EnvConfig::default(), &arch, "w0", 1, 5, 0, 1).unwrap();
            r.set_policy(policy(&arch, 1));
            r
        };
        let (mut one, mut three) = (make(1), make(3));
        let (mut a, mut b) = (one.empty_batch(), three.empty_batch());
        for _ in 0..700 {
            one.step(&mut a);
            three.step(&mut b);
        }
        three.flush(&mut b);
        assert!(one.episodes >= 4, "episodes ended: {}", one.episodes);
        check(&arch, &b);
        assert_eq!(b.len(), a.len(), "every step is published once");
        assert!(b.seq.windows(2).all(|w| w[1] > w[0]));
        let zd = arch.zdim();
        // Episodes restart at step 0 in the same slot: a step's transition is the next one
        // of its (slot, step) in seq order.
        let mut by_key: std::collections::HashMap<(u32, u32), Vec<usize>> = Default::default();
        for k in 0..a.len() {
            by_key.entry((a.env_slot[k], a.step[k])).or_default().push(k);
        }
        let mut used: std::collections::HashMap<(u32, u32), usize> = Default::default();
        let (mut horizons, mut ends) = ([0usize; 4], 0);
        let mut one_of = |slot: u32, step: u32| {
            let u = used.entry((slot, step)).or_default();
            let k = by_key[&(slot, step)][*u];
            *u += 1;
            k
        };
        for k in 0..b.len() {
            let (slot, h) = (b.env_slot[k], b.horizon[k] as usize);
            assert!((1..=3).contains(&h), "horizon {h}");
            horizons[h] += 1;
            let first = one_of(slot, b.step[k]);
            // The steps it spans: this one and the next h - 1 of the same episode.
            let mut ks = vec![first];
            for _ in 1..h {
                let prev = *ks.last().unwrap();
                let next = (prev + 1..a.len()).find(|&j| a.env_slot[j] == slot).expect("the later step is there");
                assert_eq!(a.step[next], a.step[prev] + 1, "the horizon stays in one episode");
                ks.push(next);
            }
            let last = *ks.last().unwrap();
            let want: f64 = ks.iter().rev().fold(0.0, |acc, &j| f64::from(a.reward.0[j]) + gamma * acc);
            assert_eq!(b.reward.0[k], want as f32, "transition {k}: the discounted sum");
            assert_eq!(&b.obs.0[k * zd..(k + 1) * zd], &a.obs.0[first * zd..(first + 1) * zd]);
            assert_eq!(&b.action.0[2 * k..2 * k + 2], &a.action.0[2 * first..2 * first + 2]);
            assert_eq!(&b.prev_action.0[2 * k..2 * k + 2], &a.prev_action.0[2 * first..2 * first + 2]);
            assert_eq!(&b.next_obs.0[k * zd..(k + 1) * zd], &a.next_obs.0[last * zd..(last + 1) * zd], "transition {k}: the state after its last step");
            assert_eq!(&b.last_action.0[2 * k..2 * k + 2], &a.action.0[2 * last..2 * last + 2]);
            assert_eq!((b.done[k], b.truncated[k]), (a.done[last], a.truncated[last]), "transition {k}: the end of its last step");
            if h < 3 && a.done[last] + a.truncated[last] > 0 {
                ends += 1;
            }
        }
        assert!(horizons[3] > horizons[1] && horizons[1] > 0 && horizons[2] > 0, "horizons {horizons:?}");
        assert!(ends > 0, "episode ends shorten the horizon");
    }

    #[test]
    fn the_longest_n_step_fits_the_wire() {
        let cfg = navrl_policy::ddpg::DdpgConfig { n_step: navrl_proto::MAX_HORIZON, ..Default::default() };
        assert_eq!(cfg.validate(), Ok(()));
        assert_eq!(navrl_policy::ddpg::MAX_N_STEP, navrl_proto::MAX_HORIZON);
    }

    #[test]
    fn a_cut_of_another_shape_is_refused() {
        let arch = small(Variant::Full);
        let cfg = RolloutConfig { envs: 2, pool: PoolConfig { initial: 1, capacity: 2, grow_every: 1000, ..Default::default() }, ..Default::default() };
        let a = Rollout::new(cfg.clone(), EnvConfig::default(), &arch, "w0", 1, 7, 0, 1).unwrap();
        let mut b = Rollout::new(RolloutConfig { envs: 3, ..cfg.clone() }, EnvConfig::default(), &arch, "w0", 1, 7, 0, 1).unwrap();
        assert!(b.restore(a.cut().unwrap()).unwrap_err().contains("does not fit"));
        let mut c = Rollout::new(cfg.clone(), EnvConfig::default(), &arch, "w1", 1, 7, 0, 1).unwrap();
        assert!(c.restore(a.cut().unwrap()).is_err(), "another worker's cut");
        // Open n-step returns that a 1-step rollout cannot hold.
        let mut d = Rollout::new(cfg.clone(), EnvConfig::default(), &arch, "w0", 1, 7, 0, 1).unwrap();
        let mut cut = a.cut().unwrap();
        cut.open[1].push_back(OpenStep { obs: vec![0.0; arch.zdim()], action: vec![0.0; 2], prev_action: vec![0.0; 2], reward: 0.0, version: 1, step: 0 });
        assert!(d.restore(cut).unwrap_err().contains("open n-step returns of environment 1"));
        // Stacks of another depth, in a cut whose other sizes fit.
        let mut e = Rollout::new(cfg, EnvConfig::default(), &arch, "w0", 1, 7, 0, 1).unwrap();
        let mut cut = a.cut().unwrap();
        cut.stacks[1] = FrameStack::new(arch.obs.state_dim(), 3);
        assert!(e.restore(cut).unwrap_err().contains("stack of environment 1"));
    }
}
