//! A batch of transitions as the learner consumes it: structure of arrays, one
//! transition per row-major record (which is one column of a column-major matrix).

/// Transitions with raw stacked states z = [s_t, s_{t-1}] (not normalised).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    pub obs_dim: usize,
    pub act_dim: usize,
    /// n x obs_dim.
    pub obs: Vec<f32>,
    pub next_obs: Vec<f32>,
    /// n x act_dim: the action taken (normalised, [-1, 1] after clipping).
    pub action: Vec<f32>,
    /// n x act_dim: the action before it, a_{t-1}.
    pub prev_action: Vec<f32>,
    pub reward: Vec<f32>,
    /// 1 where the episode ended in a terminal state (collision, arrival): no bootstrap.
    pub done: Vec<f32>,
    /// 1 where the episode was cut by the time limit (bootstrap, but end of a trajectory).
    pub truncated: Vec<f32>,
    /// Log-probability of the action under the behaviour policy (PPO only; else empty).
    pub logp: Vec<f32>,
    /// Trajectory keys (PPO): an id per (worker, epoch, env slot) and the step in it.
    pub stream: Vec<u64>,
    pub seq: Vec<u64>,
    /// Environment steps each transition spans (n-step returns): its target
    /// bootstraps with gamma^horizon. Empty: one step each.
    pub horizon: Vec<u8>,
    /// n x act_dim: the action just before `next_obs`, which the target encoder reads
    /// beside it. Empty: `action`, as with one step each.
    pub last_action: Vec<f32>,
    /// Importance weights of the critic's loss (prioritised replay). Empty: 1 each.
    pub weight: Vec<f32>,
    /// Importance weights of the actor's loss (`ddpg.actor_importance_exponent`).
    /// Empty: 1 each.
    pub actor_weight: Vec<f32>,
}

impl Batch {
    pub fn len(&self) -> usize {
        self.reward.len()
    }

    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }

    /// Checks that every array has the size its count implies.
    pub fn validate(&self) -> Result<(), String> {
        let n = self.len();
        let chk = |name: &str, len: usize, want: usize| if len == want { Ok(()) } else { Err(format!("batch field `{name}` has {len} values, expected {want}")) };
        chk("obs", self.obs.len(), n * self.obs_dim)?;
        chk("next_obs", self.next_obs.len(), n * self.obs_dim)?;
        chk("action", self.action.len(), n * self.act_dim)?;
        chk("prev_action", self.prev_action.len(), n * self.act_dim)?;
        chk("done", self.done.len(), n)?;
        if !self.truncated.is_empty() {
            chk("truncated", self.truncated.len(), n)?;
        }
        if !self.logp.is_empty() {
            chk("logp", self.logp.len(), n)?;
        }
        if !self.horizon.is_empty() {
            chk("horizon", self.horizon.len(), n)?;
        }
        if !self.last_action.is_empty() {
            chk("last_action", self.last_action.len(), n * self.act_dim)?;
        }
        if !self.weight.is_empty() {
            chk("weight", self.weight.len(), n)?;
        }
        if !self.actor_weight.is_empty() {
            chk("actor_weight", self.actor_weight.len(), n)?;
        }
        Ok(())
    }
}
