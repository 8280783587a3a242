//! Evaluation of a policy on held-out scenarios: deterministic actions (no noise),
//! frozen normaliser, the same episodes for every policy and for DWA.

use navrl_policy::obs::{raw_state, FrameStack, ObsInput, ScanView};
use navrl_policy::Policy;
use navrl_sim::controllers::Controller;
use navrl_sim::env::GoalSpec;
use navrl_sim::eval::evaluate;
use navrl_sim::{Env, EnvConfig, EpisodeMetrics, Scenario};
use std::sync::Arc;

/// A policy driving the simulator, one decision per control period.
pub struct PolicyController {
    pub policy: Policy,
    stack: FrameStack,
    s: Vec<f32>,
    z: Vec<f32>,
}

impl PolicyController {
    pub fn new(policy: Policy) -> Self {
        let sd = policy.arch.obs.state_dim();
        PolicyController { stack: FrameStack::new(sd, policy.arch.obs.frames), s: vec![0.0; sd], z: vec![0.0; policy.arch.zdim()], policy }
    }
}

impl Controller for PolicyController {
    fn name(&self) -> String {
        format!("{} v{}", self.policy.arch.variant.name(), self.policy.version)
    }

    fn reset(&mut self, _seed: u64) {
        self.stack.reset();
    }

    fn goal_spec(&self) -> GoalSpec {
        let obs = &self.policy.arch.obs;
        GoalSpec { scan_carrot: obs.goal.wants_scan_carrot(), margin: obs.carrot_margin, lookahead: None }
    }

    fn act(&mut self, env: &Env) -> [f32; 2] {
        let s = env.sensors_for(self.goal_spec());
        let inp = ObsInput {
            pose: s.pose,
            velocity: s.velocity,
            goal: s.goal,
            target: s.target,
            scan: ScanView { angle_min: s.scan.angle_min, angle_increment: s.scan.angle_increment, range_min: s.scan.range_min, range_max: s.scan.range_max, ranges: &s.scan.ranges },
            prev_action: s.prev_action,
        };
        raw_state(&self.policy.arch.obs, &inp, &mut self.s);
        self.stack.push(&self.s, &mut self.z);
        self.policy.decide(&self.z, s.prev_action)
    }
}

/// Every leg of every scenario with the policy.
pub fn evaluate_policy(policy: Policy, scenarios: &[Arc<Scenario>], env: &EnvConfig) -> Vec<EpisodeMetrics> {
    let mut c = PolicyController::new(policy);
    evaluate(scenarios, &mut c, env)
}

/// The first leg of `sc` driven by `policy`, recorded and written as an animated GIF
/// to `path` (atomically: a viewer never sees half a file).
pub fn write_animation(policy: Policy, sc: Arc<Scenario>, env: &EnvConfig, path: &std::path::Path) -> anyhow::Result<()> {
    let mut c = PolicyController::new(policy);
    let title = format!("{} on {}", c.name(), sc.name);
    let mut e = Env::new(sc.clone(), EnvConfig { record: true, ..env.clone() });
    navrl_sim::eval::run_episode(&mut e, &mut c, 0, navrl_sim::eval::episode_seed(0, 0));
    let rec = e.recording().ok_or_else(|| anyhow::anyhow!("the episode was not recorded"))?;
    let gif = navrl_sim::render::animate_episode(&sc, &sc.legs[0].guide.points, rec, sc.control_period, &title).map_err(anyhow::Error::msg)?;
    crate::service::write_atomic(path, &gif)?;
    Ok(())
}
