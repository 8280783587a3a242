//! Message types. Arrays of per-transition values are structures of arrays: one
//! vector per field, transitions in the same order in each.

use crate::codec::{Dims, Kind, Message};
use crate::error::ProtoError;
use crate::floats::F32s;
use bincode::{Decode, Encode};

/// Largest magnitude a transition's value may have. States are metres, radians and
/// m/s, rewards and actions are small; a value beyond this is no navigation data, and
/// its square summed over a table would overflow the learner's f32 statistics.
pub const PLAUSIBLE: f32 = 1e6;

/// Most environment steps one transition may span (n-step returns).
pub const MAX_HORIZON: u8 = 16;

fn finite(field: &'static str, v: &F32s) -> Result<(), ProtoError> {
    if let Some(index) = v.first_non_finite() {
        return Err(ProtoError::NonFinite { field, index });
    }
    match v.0.iter().position(|x| x.abs() > PLAUSIBLE) {
        Some(index) => Err(ProtoError::OutOfRange { field, index, value: v.0[index], bound: PLAUSIBLE }),
        None => Ok(()),
    }
}

fn len(field: &'static str, got: usize, want: usize) -> Result<(), ProtoError> {
    if got == want { Ok(()) } else { Err(ProtoError::Length { field, got, want }) }
}

/// Ids that become key-expression chunks: no separators or wildcards.
pub fn check_id(field: &'static str, id: &str) -> Result<(), ProtoError> {
    if id.is_empty() || id.len() > 128 {
        return Err(ProtoError::Invalid { field, reason: format!("must be 1..=128 characters, got {}", id.len()) });
    }
    if let Some(c) = id.chars().find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))) {
        return Err(ProtoError::Invalid { field, reason: format!("character {c:?} not allowed (letters, digits, - _ .)") });
    }
    Ok(())
}

/// Transitions from one worker, in sequence order. States are raw stacked states
/// z = [s_t, s_{t-1}] (eq. 1 and 3); normalisation belongs to the model.
#[derive(Clone, Debug, Default, PartialEq, Encode, Decode)]
pub struct TransitionBatch {
    /// Worker id (key-expression safe).
    pub worker: String,
    /// Incremented every time the worker process starts: with `seq`, the origin.
    pub epoch: u64,
    /// The lowest seq the worker still holds: everything below it the worker saw
    /// acknowledged and dropped, so a replay server that lacks some of it (restarted
    /// without its data) counts them as lost instead of waiting for them.
    pub floor: u64,
    pub obs_dim: u32,
    pub act_dim: u32,
    /// Sequence number of each transition within (worker, epoch), strictly increasing.
    pub seq: Vec<u64>,
    /// Version of the weights that chose each action.
    pub policy_version: Vec<u64>,
    /// Environment slot and step within its episode (PPO rebuilds trajectories from these).
    pub env_slot: Vec<u32>,
    pub step: Vec<u32>,
    pub obs: F32s,
    pub next_obs: F32s,
    pub action: F32s,
    pub prev_action: F32s,
    pub reward: F32s,
    /// 1 for terminal transitions (collision, arrival).
    pub done: Vec<u8>,
    /// 1 where the time limit cut the episode.
    pub truncated: Vec<u8>,
    /// Behaviour log-probabilities (PPO); empty otherwise.
    pub logp: F32s,
    /// Environment steps each transition spans (n-step returns): its reward is the
    /// discounted sum over them and `next_obs` the state after the last. Empty: one
    /// step each.
    pub horizon: Vec<u8>,
    /// The action just before `next_obs` (the last of the horizon's), which the
    /// encoder reads beside it. Empty: `action`, as with one step each.
    pub last_action: F32s,
}

impl TransitionBatch {
    pub fn len(&self) -> usize {
        self.seq.len()
    }
    pub fn is_empty(&self) -> bool {
        self.seq.is_empty()
    }
}

impl Message for TransitionBatch {
    const KIND: Kind = Kind::Transitions;
    fn validate(&self, d: &Dims) -> Result<(), ProtoError> {
        check_id("worker", &self.worker)?;
        let n = self.seq.len();
        Columns { obs_dim: self.obs_dim, act_dim: self.act_dim, obs: &self.obs, next_obs: &self.next_obs, action: &self.action, prev_action: &self.prev_action, reward: &self.reward, done: &self.done, truncated: &self.truncated, logp: &self.logp, policy_version: &self.policy_version, step: &self.step, horizon: &self.horizon, last_action: &self.last_action }.check(n, d)?;
        len("env_slot", self.env_slot.len(), n)?;
        if let Some(i) = self.seq.windows(2).position(|w| w[1] <= w[0]) {
            return Err(ProtoError::Invalid { field: "seq", reason: format!("not strictly increasing at index {}", i + 1) });
        }
        if self.done.iter().chain(&self.truncated).any(|b| *b > 1) {
            return Err(ProtoError::Invalid { field: "done", reason: "flags must be 0 or 1".into() });
        }
        if self.seq.first().is_some_and(|s| *s < self.floor) {
            return Err(ProtoError::Invalid { field: "floor", reason: format!("floor {} is above the first seq {}", self.floor, self.seq[0]) });
        }
        Ok(())
    }
}

impl TransitionBatch {
    /// Whether a refusal of this batch can be charged to its origin: a valid worker id
    /// and strictly increasing seqs, so the refused range is well defined.
    pub fn origin_is_sound(&self) -> bool {
        check_id("worker", &self.worker).is_ok() && !self.seq.is_empty() && self.seq.windows(2).all(|w| w[1] > w[0])
    }
}

/// Which table a sample comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Encode, Decode)]
pub enum TableKind {
    /// Uniform sampling with replacement (DDPG).
    #[default]
    Uniform,
    /// First in, first out, each item handed out once (PPO).
    Fifo,
    /// Drawn with replacement in proportion to priority^alpha (Reverb's
    /// `Prioritized` selector); the learner sends the priorities back.
    Prioritized,
}

/// A learner's query to the replay server.
#[derive(Clone, Debug, Default, PartialEq, Encode, Decode)]
pub struct SampleRequest {
    /// Transitions wanted (256 by default).
    pub batch: u32,
    pub table: TableKind,
    /// Sampling seed: replies depend only on it and the table, not on arrival order
    /// (lockstep runs rely on this). Random when absent.
    pub seed: Option<u64>,
    /// Answer only once this many transitions have been inserted in total (lockstep).
    pub wait_for_inserted: u64,
}

impl Message for SampleRequest {
    const KIND: Kind = Kind::SampleRequest;
    fn validate(&self, _d: &Dims) -> Result<(), ProtoError> {
        if self.batch == 0 || self.batch > 65_536 {
            return Err(ProtoError::Invalid { field: "batch", reason: format!("must be in 1..=65536, got {}", self.batch) });
        }
        Ok(())
    }
}

/// Sampled transitions (structure of arrays).
#[derive(Clone, Debug, Default, PartialEq, Encode, Decode)]
pub struct SampleBatch {
    pub obs_dim: u32,
    pub act_dim: u32,
    /// Table size and lifetime inserts when sampled.
    pub table_size: u64,
    pub inserted: u64,
    pub obs: F32s,
    pub next_obs: F32s,
    pub action: F32s,
    pub prev_action: F32s,
    pub reward: F32s,
    pub done: Vec<u8>,
    pub truncated: Vec<u8>,
    pub logp: F32s,
    pub policy_version: Vec<u64>,
    /// Trajectory keys: one id per (worker, epoch, env slot), and seq within it.
    pub stream: Vec<u64>,
    pub step: Vec<u32>,
    /// Environment steps each transition spans (see `TransitionBatch::horizon`).
    pub horizon: Vec<u8>,
    /// The action just before `next_obs` (see `TransitionBatch::last_action`).
    pub last_action: F32s,
    /// Prioritised tables: each item's key (its insert number over the table's
    /// life), for priority updates, and the probability it was drawn with, for
    /// importance weights. Empty from other tables.
    pub key: Vec<u64>,
    pub probability: F32s,
}

impl SampleBatch {
    pub fn len(&self) -> usize {
        self.reward.len()
    }
    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }
}

impl Message for SampleBatch {
    const KIND: Kind = Kind::SampleBatch;
    fn validate(&self, d: &Dims) -> Result<(), ProtoError> {
        let n = self.reward.len();
        Columns { obs_dim: self.obs_dim, act_dim: self.act_dim, obs: &self.obs, next_obs: &self.next_obs, action: &self.action, prev_action: &self.prev_action, reward: &self.reward, done: &self.done, truncated: &self.truncated, logp: &self.logp, policy_version: &self.policy_version, step: &self.step, horizon: &self.horizon, last_action: &self.last_action }.check(n, d)?;
        len("stream", self.stream.len(), n)?;
        if !self.key.is_empty() || !self.probability.is_empty() {
            len("key", self.key.len(), n)?;
            len("probability", self.probability.len(), n)?;
            if let Some(i) = self.probability.0.iter().position(|p| !(p.is_finite() && *p > 0.0 && *p <= 1.0)) {
                return Err(ProtoError::Invalid { field: "probability", reason: format!("{} at index {i}, must be in (0, 1]", self.probability.0[i]) });
            }
        }
        Ok(())
    }
}

/// New priorities for items of a prioritised table, by key (`SampleBatch::key`).
/// Keys no longer in the table are skipped.
#[derive(Clone, Debug, Default, PartialEq, Encode, Decode)]
pub struct PriorityUpdate {
    pub key: Vec<u64>,
    pub priority: F32s,
}

/// Most priorities in one update.
pub const MAX_PRIORITIES: usize = 65_536;

impl Message for PriorityUpdate {
    const KIND: Kind = Kind::Priorities;
    fn validate(&self, _d: &Dims) -> Result<(), ProtoError> {
        len("priority", self.priority.len(), self.key.len())?;
        if self.key.len() > MAX_PRIORITIES {
            return Err(ProtoError::Invalid { field: "key", reason: format!("{} priorities in one update, at most {MAX_PRIORITIES}", self.key.len()) });
        }
        if let Some(i) = self.priority.0.iter().position(|p| !(p.is_finite() && *p >= 0.0 && *p <= PLAUSIBLE)) {
            return Err(ProtoError::Invalid { field: "priority", reason: format!("{} at index {i}, must be finite, 0 or more and at most {PLAUSIBLE}", self.priority.0[i]) });
        }
        Ok(())
    }
}

/// One named tensor, row-major.
#[derive(Clone, Debug, Default, PartialEq, Encode, Decode)]
pub struct NamedTensor {
    pub name: String,
    pub shape: Vec<u32>,
    pub data: F32s,
}

/// Versioned policy weights: architecture and normaliser in `meta`, the networks in
/// `tensors`, a SHA-256 checksum in `meta` (checked by the policy crate on import).
#[derive(Clone, Debug, Default, PartialEq, Encode, Decode)]
pub struct Weights {
    pub run: String,
    /// Strictly increasing within a run; consumers ignore anything not newer.
    pub version: u64,
    pub meta: Vec<(String, String)>,
    pub tensors: Vec<NamedTensor>,
    /// ed25519 signature of the learner over run, version and metadata (which holds
    /// the tensors' checksum); empty when unsigned. See [`crate::auth`].
    pub signature: Vec<u8>,
}

impl Message for Weights {
    const KIND: Kind = Kind::Weights;
    fn validate(&self, _d: &Dims) -> Result<(), ProtoError> {
        check_id("run", &self.run)?;
        if !(self.signature.is_empty() || self.signature.len() == 64) {
            return Err(ProtoError::Invalid { field: "signature", reason: format!("{} bytes, an ed25519 signature has 64", self.signature.len()) });
        }
        if self.tensors.is_empty() {
            return Err(ProtoError::Invalid { field: "tensors", reason: "no tensors".into() });
        }
        for t in &self.tensors {
            let want: usize = t.shape.iter().map(|d| *d as usize).product();
            if want != t.data.len() {
                return Err(ProtoError::Length { field: "tensor data", got: t.data.len(), want });
            }
            if let Some(index) = t.data.first_non_finite() {
                return Err(ProtoError::NonFinite { field: "tensor data", index });
            }
        }
        Ok(())
    }
}

/// Replay server state, published for flow control and dashboards.
#[derive(Clone, Debug, Default, PartialEq, Encode, Decode)]
pub struct ReplayStats {
    pub size: u64,
    pub capacity: u64,
    pub inserted: u64,
    pub sampled: u64,
    pub batches_served: u64,
    /// Duplicates skipped (already stored, by origin).
    pub duplicates: u64,
    /// Missing sequence numbers, over all origins: holes below the highest seq seen,
    /// and seqs below a worker's floor that never arrived (lost).
    pub gaps: u64,
    /// Transitions of well-framed batches refused (invalid content), over all origins.
    pub refused: u64,
    /// Payloads refused, by reason.
    pub rejected: Vec<(String, u64)>,
    /// Batches waiting for the rate limiter.
    pub pending: u64,
    /// Whether the limiter currently accepts inserts (workers hold back when false).
    pub accepting: bool,
    /// Per (worker, epoch) origin: the workers' acknowledgement and exact accounting,
    /// most recently active first (idle origins are retired and not listed).
    pub origins: Vec<OriginStats>,
    /// Why the log cannot write, while it cannot (nothing is acknowledged then).
    pub durability_error: String,
    pub snapshot_failures: u64,
    pub retired_origins: u64,
    pub presence: Presence,
}

/// Bookkeeping of one origin at the replay server.
#[derive(Clone, Debug, Default, PartialEq, Encode, Decode)]
pub struct OriginStats {
    pub worker: String,
    pub epoch: u64,
    /// Every seq below this is stored (the worker may forget them).
    pub watermark: u64,
    pub inserted: u64,
    pub duplicates: u64,
    pub gaps: u64,
    /// Seqs refused for invalid content (below the watermark: resolved, not stored).
    pub refused: u64,
    /// Seqs below the worker's floor that never arrived (below the watermark too).
    pub lost: u64,
    /// The most recent refused ranges, with their reasons.
    pub refusals: Vec<Refusal>,
}

/// Seqs `first..=last` of one origin refused as a batch, and why.
#[derive(Clone, Debug, Default, PartialEq, Eq, Encode, Decode, serde::Serialize, serde::Deserialize)]
pub struct Refusal {
    pub first: u64,
    pub last: u64,
    /// Transitions in the batch (seqs need not be contiguous).
    pub count: u64,
    pub reason: String,
}

/// Where a role runs and since when: `navrl status` shows it.
#[derive(Clone, Debug, Default, PartialEq, Encode, Decode, serde::Serialize)]
pub struct Presence {
    pub host: String,
    /// When the process running the role started, in milliseconds since the Unix epoch.
    pub started_ms: u64,
}

impl Presence {
    /// This process's host and start: the start is the first call, which navrl's
    /// `main` makes before anything else.
    pub fn of_process() -> Presence {
        static P: std::sync::OnceLock<Presence> = std::sync::OnceLock::new();
        P.get_or_init(|| {
            let host = std::fs::read_to_string("/proc/sys/kernel/hostname").or_else(|_| std::env::var("HOSTNAME")).unwrap_or_default();
            let host: String = host.trim().chars().filter(|c| c.is_ascii_graphic()).take(PRESENCE_HOST_MAX).collect();
            let started_ms = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_millis() as u64);
            Presence { host: if host.is_empty() { "unknown".into() } else { host }, started_ms }
        })
        .clone()
    }
}

/// Longest host name a presence carries.
pub const PRESENCE_HOST_MAX: usize = 253;

/// Learner progress.
#[derive(Clone, Debug, Default, PartialEq, Encode, Decode)]
pub struct LearnerStats {
    pub updates: u64,
    pub version: u64,
    pub updates_per_s: f32,
    pub critic_loss: f32,
    pub actor_loss: f32,
    pub q_mean: f32,
    /// Last evaluation on the held-out test split.
    pub eval_success: f32,
    pub eval_env_steps: u64,
    /// Updates rolled back for a non-finite loss or weight.
    pub rollbacks: u64,
    pub presence: Presence,
}

/// Rollout worker progress.
#[derive(Clone, Debug, Default, PartialEq, Encode, Decode)]
pub struct WorkerStats {
    pub worker: String,
    pub epoch: u64,
    pub env_steps: u64,
    pub episodes: u64,
    /// Sent transitions (first sends, not resends).
    pub sent: u64,
    pub resent: u64,
    /// Transitions the replay server stored for this worker (acknowledged), and those
    /// it refused for invalid content.
    pub acknowledged: u64,
    pub refused: u64,
    /// Transitions waiting for the replay server.
    pub buffered: u64,
    pub policy_version: u64,
    /// Versions behind the newest seen.
    pub policy_lag: u64,
    /// Weights messages refused (unsigned, forged, malformed, mismatched).
    pub weights_refused: u64,
    pub success_rate: f32,
    pub mean_return: f32,
    pub steps_per_s: f32,
    pub presence: Presence,
}

/// The on-robot inference worker (`navrl robot`).
#[derive(Clone, Debug, Default, PartialEq, Encode, Decode, serde::Serialize)]
pub struct RobotStats {
    pub robot: String,
    pub policy_version: u64,
    /// Decisions taken (one per scan) and commands published (including stops).
    pub decisions: u64,
    pub commands: u64,
    /// Decisions whose action the safety shield replaced (`robot.shield`; 0 with it off).
    pub shield_replaced: u64,
    /// Scan received to command published, over the recent decisions (us).
    pub loop_p50_us: f32,
    pub loop_p99_us: f32,
    pub loop_max_us: f32,
    /// The decision alone (us).
    pub decide_p50_us: f32,
    pub decide_p99_us: f32,
    pub decide_max_us: f32,
    /// How late the watchdog's timer ever woke (ms).
    pub watchdog_max_late_ms: f32,
    /// Stop episodes by reason (a run of stop commands with one reason counts once).
    pub stops: Vec<(String, u64)>,
    pub weights_refused: u64,
    /// Per input topic: received = accepted + refused.
    pub inputs: Vec<InputCounts>,
    pub presence: Presence,
}

#[derive(Clone, Debug, Default, PartialEq, Encode, Decode, serde::Serialize)]
pub struct InputCounts {
    pub topic: String,
    pub received: u64,
    pub accepted: u64,
    pub refused: Vec<(String, u64)>,
}

#[derive(Clone, Debug, PartialEq, Encode, Decode)]
pub enum Stats {
    Replay(ReplayStats),
    Learner(LearnerStats),
    Worker(WorkerStats),
    Robot(RobotStats),
}

impl Message for Stats {
    const KIND: Kind = Kind::Stats;
    fn validate(&self, _d: &Dims) -> Result<(), ProtoError> {
        let presence = match self {
            Stats::Worker(w) => {
                check_id("worker", &w.worker)?;
                &w.presence
            }
            Stats::Robot(r) => {
                check_id("robot", &r.robot)?;
                &r.presence
            }
            Stats::Replay(r) => &r.presence,
            Stats::Learner(l) => &l.presence,
        };
        if presence.host.len() > PRESENCE_HOST_MAX || presence.host.chars().any(|c| !c.is_ascii_graphic()) {
            return Err(ProtoError::Invalid { field: "presence.host", reason: format!("not a host name ({} bytes)", presence.host.len()) });
        }
        Ok(())
    }
}

/// What the robot's sensors give the inference worker (one control period).
#[derive(Clone, Debug, Default, PartialEq, Encode, Decode)]
pub struct SensorFrame {
    /// Sender's monotonic clock (ns), echoed in the command.
    pub stamp_ns: u64,
    pub pose: [f32; 3],
    pub velocity: [f32; 2],
    pub goal: [f32; 2],
    pub angle_min: f32,
    pub angle_increment: f32,
    pub range_min: f32,
    pub range_max: f32,
    /// LaserScan ranges (REP 117: +inf no return, -inf too close; NaN errors).
    pub ranges: F32s,
    /// Episode boundary: forget the previous state.
    pub reset: bool,
}

impl Message for SensorFrame {
    const KIND: Kind = Kind::SensorFrame;
    fn validate(&self, _d: &Dims) -> Result<(), ProtoError> {
        for (field, v) in [("pose", &self.pose[..]), ("velocity", &self.velocity[..]), ("goal", &self.goal[..])] {
            if let Some(index) = v.iter().position(|x| !x.is_finite()) {
                return Err(ProtoError::NonFinite { field, index });
            }
        }
        if !(self.angle_min.is_finite() && self.angle_increment.is_finite() && self.range_max.is_finite() && self.range_max > 0.0) {
            return Err(ProtoError::Invalid { field: "scan", reason: "angles and range_max must be finite, range_max > 0".into() });
        }
        if self.ranges.is_empty() || self.ranges.len() > 10_000 {
            return Err(ProtoError::Invalid { field: "ranges", reason: format!("need 1..=10000 beams, got {}", self.ranges.len()) });
        }
        Ok(())
    }
}

/// The inference worker's velocity command.
#[derive(Clone, Debug, Default, PartialEq, Encode, Decode)]
pub struct Command {
    pub stamp_ns: u64,
    /// Linear and angular velocity to apply (m/s, rad/s).
    pub v: f32,
    pub w: f32,
    pub policy_version: u64,
    /// True when the watchdog stopped the robot; `reason` says why.
    pub safe_stop: bool,
    pub reason: String,
}

impl Message for Command {
    const KIND: Kind = Kind::Command;
    fn validate(&self, _d: &Dims) -> Result<(), ProtoError> {
        if !(self.v.is_finite() && self.w.is_finite()) {
            return Err(ProtoError::NonFinite { field: "command", index: 0 });
        }
        Ok(())
    }
}

/// The per-transition columns that transition and sample batches share, checked the
/// same way in both: the run's dimensions, one entry (or one row) per transition, and
/// finite floats.
struct Columns<'a> {
    obs_dim: u32,
    act_dim: u32,
    obs: &'a F32s,
    next_obs: &'a F32s,
    action: &'a F32s,
    prev_action: &'a F32s,
    reward: &'a F32s,
    done: &'a [u8],
    truncated: &'a [u8],
    logp: &'a F32s,
    policy_version: &'a [u64],
    step: &'a [u32],
    horizon: &'a [u8],
    last_action: &'a F32s,
}

impl Columns<'_> {
    fn check(&self, n: usize, d: &Dims) -> Result<(), ProtoError> {
        if self.obs_dim as usize != d.obs_dim {
            return Err(ProtoError::Dims { field: "obs_dim", got: self.obs_dim as usize, want: d.obs_dim });
        }
        if self.act_dim as usize != d.act_dim {
            return Err(ProtoError::Dims { field: "act_dim", got: self.act_dim as usize, want: d.act_dim });
        }
        let (o, a) = (d.obs_dim, d.act_dim);
        len("policy_version", self.policy_version.len(), n)?;
        len("step", self.step.len(), n)?;
        len("obs", self.obs.len(), n * o)?;
        len("next_obs", self.next_obs.len(), n * o)?;
        len("action", self.action.len(), n * a)?;
        len("prev_action", self.prev_action.len(), n * a)?;
        len("reward", self.reward.len(), n)?;
        len("done", self.done.len(), n)?;
        len("truncated", self.truncated.len(), n)?;
        if !self.logp.is_empty() {
            len("logp", self.logp.len(), n)?;
        }
        if !self.horizon.is_empty() {
            len("horizon", self.horizon.len(), n)?;
        }
        if !self.last_action.is_empty() {
            len("last_action", self.last_action.len(), n * a)?;
        }
        if let Some(i) = self.horizon.iter().position(|h| !(1..=MAX_HORIZON).contains(h)) {
            return Err(ProtoError::Invalid { field: "horizon", reason: format!("{} at index {i}, must be 1..={MAX_HORIZON}", self.horizon[i]) });
        }
        for (f, v) in [("obs", self.obs), ("next_obs", self.next_obs), ("action", self.action), ("prev_action", self.prev_action), ("reward", self.reward), ("logp", self.logp), ("last_action", self.last_action)] {
            finite(f, v)?;
        }
        Ok(())
    }
}
