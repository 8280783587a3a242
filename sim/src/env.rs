//! One navigation episode at a time: robot, moving units, lidar, guide path, reward
//! and metrics. `step` allocates nothing; `reset` is fully determined by its seed.

use crate::geom::{wrap_angle, Obstacle, Rect, Vec2};
use crate::lidar::{LaserScan, Lidar};
use crate::metrics::{EpisodeMetrics, Hit, MetricsTracker, Outcome};
use crate::movers::{BehaviourSpec, Behaviour, Mover, MoverSpec, Surroundings};
use crate::plan::path::PathTracker;
use crate::plan::Path;
use crate::reward::{RewardConfig, RewardTerms};
use crate::shield::Shield;
use crate::robot::{integrate_arc, RobotConfig, RobotState};
use crate::scenario::Scenario;
use crate::world::QueryScratch;
use rand::{Rng, RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Clearance (m) beyond the robot's radius that the line to the carrot keeps by
/// default: DWA's, `Sensors::goal`'s and a policy's unless its `arch.obs` sets one.
pub const CARROT_MARGIN: f32 = 0.05;

/// Episode settings beyond the scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    pub reward: RewardConfig,
    /// Distance of the carrot (the local goal given to controllers) along the guide path (m).
    pub lookahead: f32,
    /// Lateral distance from the guide path that triggers a replan (m).
    pub replan_offset: f32,
    /// Keep per-step trajectories for rendering.
    pub record: bool,
    /// Per-episode dynamics randomisation. Not read from config files: a rollout
    /// sets it from `rollout.randomise`, so evaluation always runs the scenario's own
    /// control period and limits.
    #[serde(skip)]
    pub randomise: Randomise,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig { reward: RewardConfig::default(), lookahead: 1.5, replan_offset: 2.0, record: false, randomise: Randomise::off() }
    }
}

/// Ranges drawn uniformly per episode in place of the scenario's values. A robot's
/// control rate and speed limit are rarely the simulator's, and a policy trained at one
/// control period drives a different system at another (a full action changes the
/// velocity by `a_max * dt`). `Default` is training's (`unit_speed` [1, 2], the rest
/// the scenario's), so that a partial `[rollout.randomise]` table keeps it;
/// `off` is evaluation's and the paper's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Randomise {
    /// Control period (s), `[lo, hi]`. The episode's time limit stays the scenario's
    /// (`max_steps` is rescaled) and the per-step reward costs are scaled by
    /// `dt / control_period`, so that a second costs the same at every rate.
    pub control_period: Option<[f32; 2]>,
    /// Linear velocity limit (m/s), `[lo, hi]`.
    pub v_max: Option<[f32; 2]>,
    /// Reverse limit (m/s), `[lo, hi]` with `hi <= 0`; `[0, 0]` trains without reverse,
    /// as `navrl robot` drives by default.
    pub v_min: Option<[f32; 2]>,
    /// A factor on every moving unit's drawn speed, `[lo, hi]`, one draw per episode:
    /// people walk faster than the generator's units, and a unit that closes faster
    /// than the policy has seen is one it meets too late. `[1, 1]` is the same
    /// episode as `None` (the factor is drawn last), and is how a file writes it off.
    pub unit_speed: Option<[f32; 2]>,
}

impl Default for Randomise {
    fn default() -> Self {
        Randomise { unit_speed: Some([1.0, 2.0]), ..Randomise::off() }
    }
}

impl Randomise {
    /// Every episode as its scenario gives it.
    pub const fn off() -> Self {
        Randomise { control_period: None, v_max: None, v_min: None, unit_speed: None }
    }

    pub fn is_off(&self) -> bool {
        *self == Self::off()
    }

    /// Ranges must be finite, ordered and positive.
    pub fn validate(&self) -> Result<(), String> {
        for (name, r) in [("control_period", self.control_period), ("v_max", self.v_max)] {
            if let Some([lo, hi]) = r {
                if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
                    return Err(format!("randomise.{name} = [{lo}, {hi}]: want 0 < lo <= hi, both finite"));
                }
            }
        }
        if let Some([lo, hi]) = self.v_min {
            if !(lo.is_finite() && hi.is_finite() && -1.0 <= lo && lo <= hi && hi <= 0.0) {
                return Err(format!("randomise.v_min = [{lo}, {hi}]: want -1 <= lo <= hi <= 0 m/s"));
            }
        }
        if let Some([lo, hi]) = self.control_period {
            if lo < 0.01 || hi > 1.0 {
                return Err(format!("randomise.control_period = [{lo}, {hi}]: want within [0.01, 1] s"));
            }
        }
        if let Some([lo, hi]) = self.unit_speed {
            if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi <= 4.0) {
                return Err(format!("randomise.unit_speed = [{lo}, {hi}]: want 0 <= lo <= hi <= 4 (a factor on the units' speeds)"));
            }
        }
        Ok(())
    }
}

/// This episode's dynamics: the scenario's, or drawn by `Randomise`.
#[derive(Clone, Debug)]
struct Dynamics {
    dt: f32,
    robot: RobotConfig,
    max_steps: u32,
    /// Scale of the per-step reward costs: dt over the scenario's control period.
    cost_scale: f32,
    /// Factor on the units' drawn speeds.
    unit_speed: f32,
}

impl Dynamics {
    fn of(sc: &Scenario) -> Dynamics {
        Dynamics { dt: sc.control_period, robot: sc.robot.clone(), max_steps: sc.max_steps, cost_scale: 1.0, unit_speed: 1.0 }
    }

    /// From its own stream of the episode's seed, so that the rest of the episode
    /// (heading, units, lidar noise) is drawn as without randomisation.
    fn draw(sc: &Scenario, r: &Randomise, seed: u64) -> Dynamics {
        let mut d = Dynamics::of(sc);
        if r.is_off() {
            return d;
        }
        let mut rng = Pcg64Mcg::seed_from_u64(crate::scenario::generator::splitmix(seed ^ 0x6479_6e61_6d69_6373));
        let mut span = |[lo, hi]: [f32; 2]| if hi > lo { rng.random_range(lo..hi) } else { lo };
        if let Some(p) = r.control_period {
            d.dt = span(p);
            d.cost_scale = d.dt / sc.control_period;
            d.max_steps = ((sc.max_steps as f32 * sc.control_period / d.dt).round() as u32).max(1);
        }
        if let Some(v) = r.v_max {
            d.robot.v_max = span(v).max(d.robot.v_min.max(0.0) + 0.05);
        }
        // Drawn last, so that the draws above are those of a run without it.
        if let Some(v) = r.v_min {
            d.robot.v_min = span(v).min(d.robot.v_max - 0.05);
        }
        if let Some(f) = r.unit_speed {
            d.unit_speed = span(f);
        }
        d
    }
}

/// What a controller (policy, DWA, the robot) sees.
#[derive(Clone, Copy, Debug)]
pub struct Sensors<'a> {
    /// x, y, heading.
    pub pose: [f32; 3],
    /// v, omega.
    pub velocity: [f32; 2],
    /// The local goal: the carrot on the guide path.
    pub goal: [f32; 2],
    /// The leg's target.
    pub target: [f32; 2],
    pub scan: &'a LaserScan,
    /// The previous normalised action.
    pub prev_action: [f32; 2],
}

/// Result of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepResult {
    pub reward: f32,
    pub terms: RewardTerms,
    /// Set when the episode ended on this step.
    pub outcome: Option<Outcome>,
}

/// Which carrot a controller steers to, so that a recording draws that one: the
/// scan's or the map's, with its line `margin` beyond the radius (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoalSpec {
    pub scan_carrot: bool,
    pub margin: f32,
    /// The map carrot's lookahead (m) when it is not the env's `lookahead` (DWA's).
    pub lookahead: Option<f32>,
}

impl Default for GoalSpec {
    /// The map's carrot at the env's lookahead and [`CARROT_MARGIN`], as `Env::sensors`
    /// gives it.
    fn default() -> Self {
        GoalSpec { scan_carrot: false, margin: CARROT_MARGIN, lookahead: None }
    }
}

/// Per-step trajectories for rendering.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    pub robot: Vec<RobotState>,
    pub movers: Vec<Vec<Vec2>>,
    pub collision: Option<Vec2>,
    /// The scan and the carrot the controller was given after each step (one fewer
    /// than `robot`: none for the start).
    pub scans: Vec<LaserScan>,
    pub carrots: Vec<Vec2>,
}

pub struct Env {
    pub scenario: Arc<Scenario>,
    pub cfg: EnvConfig,
    leg: usize,
    robot: RobotState,
    prev_action: [f32; 2],
    movers: Vec<Mover>,
    bodies: Vec<Obstacle>,
    lidar: Lidar,
    scan: LaserScan,
    rng: Pcg64Mcg,
    steps: u32,
    goal: Vec2,
    shortest: f32,
    guide: Arc<Path>,
    tracker: PathTracker,
    remaining: f32,
    clearance: f32,
    metrics: MetricsTracker,
    outcome: Option<Outcome>,
    hit: Option<Hit>,
    recording: Option<Recording>,
    /// The carrot a recording draws (`record_goal_of`).
    recorded_goal: GoalSpec,
    scratch: QueryScratch,
    /// The episode's seed and start pose, for the metrics.
    seed: u64,
    start: [f32; 3],
    dynamics: Dynamics,
    /// The actions of this episode so far, as given: with the leg and the seed they
    /// rebuild the episode's exact state (`EnvCut`).
    actions: Vec<[f32; 2]>,
    /// The start's distance from the goal, when a curriculum moved it (`reset_within`).
    within: Option<f32>,
    /// For the reward's braking term: scratch only, no state between steps.
    shield: Shield,
}

/// An episode in progress, as little as rebuilds it bit for bit: the simulator is
/// deterministic given its leg, seed and actions, so replaying them restores every
/// unit, the lidar noise stream and the metrics, with nothing else to serialise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvCut {
    pub leg: usize,
    pub seed: u64,
    pub actions: Vec<[f32; 2]>,
    /// A curriculum's start, this far from the goal along the guide path (none: the leg's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub within: Option<f32>,
}

/// Spacing of the collision checks along one step's arc (m).
const SWEEP_STEP: f32 = 0.05;

impl Env {
    pub fn new(scenario: Arc<Scenario>, cfg: EnvConfig) -> Env {
        let lidar = Lidar::new(scenario.lidar.clone());
        let scan = LaserScan::empty(&scenario.lidar);
        let leg = &scenario.legs[0];
        let (goal, guide, shortest) = (leg.goal, leg.guide.clone(), leg.shortest);
        let tracker = PathTracker::new(&guide, leg.start);
        let mut env = Env {
            cfg,
            leg: 0,
            robot: RobotState::default(),
            prev_action: [0.0; 2],
            movers: Vec::new(),
            bodies: Vec::new(),
            lidar,
            scan,
            rng: Pcg64Mcg::seed_from_u64(0),
            steps: 0,
            goal,
            shortest,
            guide,
            tracker,
            remaining: 0.0,
            clearance: 0.0,
            metrics: MetricsTracker::new(),
            outcome: None,
            hit: None,
            recording: None,
            recorded_goal: GoalSpec::default(),
            scratch: QueryScratch::default(),
            seed: 0,
            start: [0.0; 3],
            dynamics: Dynamics::of(&scenario),
            actions: Vec::new(),
            within: None,
            shield: Shield::default(),
            scenario,
        };
        env.reset(0, 0);
        env
    }

    /// Starts leg `leg` of the scenario; everything random is drawn from `seed`.
    pub fn reset(&mut self, leg: usize, seed: u64) {
        self.reset_within(leg, seed, None);
    }

    /// Starts leg `leg` `within` metres from its goal along the leg's guide path: a
    /// curriculum's easy start. The leg's own start when `within` is none, not positive
    /// or no shorter than the path. The path's waypoints are cells the planner keeps
    /// clear for the robot's body; a start between two of them is not checked.
    pub fn reset_within(&mut self, leg: usize, seed: u64, within: Option<f32>) {
        let sc = self.scenario.clone();
        let leg = leg % sc.legs.len();
        let l = &sc.legs[leg];
        self.rng = Pcg64Mcg::seed_from_u64(seed);
        self.seed = seed;
        let heading = match (leg, sc.start_heading) {
            (0, Some(h)) => h,
            _ => self.rng.random_range(-std::f32::consts::PI..std::f32::consts::PI),
        };
        let cut = within.filter(|d| d.is_finite() && *d > 0.0 && *d < l.guide.length());
        match cut {
            Some(d) => {
                let guide = Arc::new(l.guide.suffix(l.guide.length() - d));
                let start = guide.points[0];
                self.begin(leg, start, heading, l.goal, guide, d);
            }
            None => self.begin(leg, l.start, heading, l.goal, l.guide.clone(), l.shortest),
        }
        self.within = cut;
    }

    /// Starts an episode from an arbitrary free pose toward the leg's goal, guided by a
    /// straight line (no planning: used where resets must be cheap, as in benchmarks).
    pub fn reset_at(&mut self, leg: usize, start: Vec2, heading: f32, seed: u64) {
        let sc = self.scenario.clone();
        let leg = leg % sc.legs.len();
        let goal = sc.legs[leg].goal;
        self.rng = Pcg64Mcg::seed_from_u64(seed);
        self.seed = seed;
        let straight = Arc::new(Path::new(vec![start, goal]));
        let d = (goal - start).length();
        self.begin(leg, start, heading, goal, straight, d);
        self.within = None;
    }

    /// A random collision-free start position, drawn from `rng`.
    pub fn random_free_point<R: Rng>(&self, rng: &mut R, clearance: f32) -> Vec2 {
        let b = self.scenario.world.bounds;
        for _ in 0..1000 {
            let p = Vec2::new(rng.random_range(b.min.x..b.max.x), rng.random_range(b.min.y..b.max.y));
            if self.scenario.world.clearance(p, clearance + 0.1) >= clearance {
                return p;
            }
        }
        self.scenario.legs[0].start
    }

    fn begin(&mut self, leg: usize, start: Vec2, heading: f32, goal: Vec2, guide: Arc<Path>, shortest: f32) {
        self.dynamics = Dynamics::draw(&self.scenario, &self.cfg.randomise, self.seed);
        self.actions.clear();
        self.actions.reserve(self.dynamics.max_steps as usize + 1);
        self.leg = leg;
        self.robot = RobotState { x: start.x, y: start.y, theta: wrap_angle(heading), v: 0.0, w: 0.0 };
        self.start = [start.x, start.y, self.robot.theta];
        self.prev_action = [0.0; 2];
        self.steps = 0;
        self.goal = goal;
        self.shortest = shortest;
        self.tracker = PathTracker::new(&guide, start);
        self.guide = guide;
        self.remaining = self.tracker.remaining(&self.guide);
        self.outcome = None;
        self.hit = None;
        self.metrics = MetricsTracker::new();
        self.spawn_movers(start);
        self.recording = self.cfg.record.then(|| Recording {
            robot: vec![self.robot],
            movers: self.movers.iter().map(|m| vec![m.pos]).collect(),
            collision: None,
            scans: vec![],
            carrots: vec![],
        });
        self.clearance = self.body_clearance(start);
        self.scan_now();
    }

    fn spawn_movers(&mut self, robot: Vec2) {
        let sc = self.scenario.clone();
        self.movers.clear();
        self.bodies.clear();
        for spec in &sc.movers {
            let m = self.instantiate(spec, robot);
            self.bodies.push(m.body.clone());
            self.movers.push(m);
        }
    }

    /// Draws a unit's speed, behaviour and parameters for this episode.
    fn instantiate(&mut self, spec: &MoverSpec, robot: Vec2) -> Mover {
        let sc = self.scenario.clone();
        let world = &sc.world;
        let rng = &mut self.rng;
        let area = spec.area.map(|[a, b]| Rect::new(Vec2::new(a[0], a[1]), Vec2::new(b[0], b[1]))).unwrap_or(world.bounds);
        let speed = spec.speed.draw(rng) * self.dynamics.unit_speed;
        let heading = spec.heading.unwrap_or_else(|| rng.random_range(-std::f32::consts::PI..std::f32::consts::PI));
        let r = spec.shape.bounding_radius();
        let free = |p: Vec2| area.contains_disc(p, r) && world.clearance(p, r + 0.2) >= r + 0.05;
        let random_free = |rng: &mut Pcg64Mcg, inside: Rect| -> Option<Vec2> {
            (0..100).map(|_| Vec2::new(rng.random_range(inside.min.x..inside.max.x), rng.random_range(inside.min.y..inside.max.y))).find(|&p| free(p))
        };
        let mut start = Vec2::new(spec.start[0], spec.start[1]);
        let b = &spec.behaviours[rng.random_range(0..spec.behaviours.len())];
        let mut unit_area = area;
        let behaviour = match b {
            BehaviourSpec::Bounce => Behaviour::Bounce,
            BehaviourSpec::Wander { turn_std } => Behaviour::Wander { turn_std: turn_std.draw(rng) },
            BehaviourSpec::Zigzag { amplitude, period } => Behaviour::Zigzag { base: heading, amplitude: amplitude.draw(rng), period: period.draw(rng).max(0.1) },
            BehaviourSpec::Patrol { waypoints, count } => {
                let pts: Vec<Vec2> = if waypoints.is_empty() {
                    // Drawn waypoints lie within 2.5 m of the leg's route, so that the
                    // unit's loop meets the robot's path (a unit elsewhere teaches nothing).
                    let g = self.guide.clone();
                    unit_area = world.bounds;
                    let anywhere = |p: Vec2| world.bounds.contains_disc(p, r) && world.clearance(p, r + 0.2) >= r + 0.05;
                    let near_route = |rng: &mut Pcg64Mcg| -> Option<Vec2> {
                        (0..50).map(|_| g.point_at(rng.random_range(0.15..0.85) * g.length()) + Vec2::new(rng.random_range(-2.5..2.5), rng.random_range(-2.5..2.5))).find(|&p| anywhere(p))
                    };
                    (0..*count).filter_map(|_| near_route(rng)).collect()
                } else {
                    waypoints.iter().map(|w| Vec2::new(w[0], w[1])).collect()
                };
                if pts.is_empty() {
                    Behaviour::Bounce
                } else {
                    start = pts[0];
                    let next = 1 % pts.len();
                    Behaviour::Patrol { waypoints: pts, next }
                }
            }
            BehaviourSpec::Cross { half_width } => {
                // Across the guide path, somewhere in its middle part, where the whole
                // crossing line is open (never in a doorway).
                let g = self.guide.clone();
                let w = half_width.draw(rng);
                unit_area = world.bounds;
                let grid = &sc.planner.grid;
                let mut ends = None;
                for _ in 0..30 {
                    let s = rng.random_range(0.3..0.7) * g.length();
                    let c = g.point_at(s);
                    let t = g.point_at(s + 0.2) - g.point_at(s - 0.2);
                    if t.length() < 1e-6 {
                        continue;
                    }
                    let n = Vec2::new(-t.y, t.x) / t.length();
                    let (a, b) = (c + n * w, c - n * w);
                    if grid.segment_clear(a, b, r + 0.1) {
                        ends = Some([a, b]);
                        break;
                    }
                }
                match ends {
                    Some(ends) => {
                        let first = rng.random_range(0..2usize);
                        start = ends[first];
                        Behaviour::Cross { ends, toward: 1 - first }
                    }
                    None => Behaviour::Bounce,
                }
            }
        };
        let clear_of_robot = |p: Vec2| (p - robot).length() >= r + 1.0;
        if !(free(start) || matches!(behaviour, Behaviour::Cross { .. })) || !clear_of_robot(start) {
            let inside = if matches!(behaviour, Behaviour::Cross { .. }) { world.bounds } else { area };
            for _ in 0..100 {
                if let Some(p) = random_free(rng, inside) {
                    if clear_of_robot(p) {
                        start = p;
                        break;
                    }
                }
            }
        }
        let mut m = Mover::new(spec.shape.clone(), start, heading, speed, behaviour, unit_area);
        m.yields = spec.yields;
        m
    }

    /// Advances one control period with a normalised action in [-1, 1]^2. A
    /// non-finite action component is treated as 0.
    pub fn step(&mut self, action: [f32; 2]) -> StepResult {
        if let Some(o) = self.outcome {
            return StepResult { reward: 0.0, terms: RewardTerms::default(), outcome: Some(o) };
        }
        self.actions.push(action);
        let a = action.map(|x| if x.is_finite() { x.clamp(-1.0, 1.0) } else { 0.0 });
        let sc = self.scenario.clone();
        let dt = self.dynamics.dt;
        let r = sc.robot.radius;
        let old = self.robot;
        self.shield.cfg.unseen_speed = self.cfg.reward.braking_unseen_speed;
        // On the scan the action was chosen on, before the step replaces it.
        let refused = self.cfg.reward.braking > 0.0 && !self.shield.passes((&self.scan).into(), old.v, old.w, &self.dynamics.robot, dt, a);
        let mut next = self.dynamics.robot.step(&old, a, dt);
        self.steps += 1;

        // Sweep the arc against statics and the units' current bodies.
        // On contact the body stays at the last free sample, never inside the obstacle.
        let n = ((next.v * dt) / SWEEP_STEP).ceil().max(1.0) as usize;
        let mut collided = None;
        let mut last_free = Vec2::new(old.x, old.y);
        for k in 1..=n {
            let (x, y, _) = integrate_arc(old.x, old.y, old.theta, next.v, next.w, dt * k as f32 / n as f32);
            let p = Vec2::new(x, y);
            if sc.world.disc_collides(p, r) {
                (collided, self.hit) = (Some(p), Some(Hit::Static));
                break;
            }
            if self.bodies.iter().any(|b| b.distance(p) < r) {
                (collided, self.hit) = (Some(p), Some(Hit::Unit));
                break;
            }
            last_free = p;
        }
        if collided.is_some() {
            next.x = last_free.x;
            next.y = last_free.y;
        }
        self.robot = next;
        let pos = Vec2::new(next.x, next.y);

        if collided.is_none() {
            for i in 0..self.movers.len() {
                let env = Surroundings { world: &sc.world, robot: pos, robot_radius: r, others: &self.bodies, skip: i };
                self.movers[i].step(&env, dt, &mut self.rng, &mut self.scratch);
                self.bodies[i] = self.movers[i].body.clone();
            }
            // Only a unit that does not yield can have walked into the robot.
            if let Some(i) = self.bodies.iter().position(|b| b.distance(pos) < r) {
                let hit = if self.movers[i].yields { Hit::Unit } else { Hit::Struck };
                (collided, self.hit) = (Some(pos), Some(hit));
            }
        }
        self.clearance = self.body_clearance(pos);

        self.tracker.update(&self.guide, pos);
        self.metrics.record_deviation(self.tracker.offset);
        if self.tracker.offset > self.cfg.replan_offset {
            if let Some(p) = sc.planner.guide(pos, self.goal) {
                self.guide = Arc::new(p);
                self.tracker = PathTracker::new(&self.guide, pos);
                self.remaining = self.tracker.remaining(&self.guide);
            }
        }
        let remaining = self.tracker.remaining(&self.guide);
        let progress = self.remaining - remaining;
        self.remaining = remaining;

        let arrived = collided.is_none() && (pos - self.goal).length() <= sc.goal_tolerance;
        let outcome = if collided.is_some() {
            Some(Outcome::Collision)
        } else if arrived {
            Some(Outcome::Success)
        } else if self.steps >= self.dynamics.max_steps {
            Some(Outcome::Timeout)
        } else {
            None
        };
        let da = [a[0] - self.prev_action[0], a[1] - self.prev_action[1]];
        let mut terms = self.cfg.reward.terms(progress, arrived, collided.is_some(), da, self.clearance, refused);
        let k = self.dynamics.cost_scale;
        (terms.smooth, terms.clearance, terms.time, terms.braking) = (terms.smooth * k, terms.clearance * k, terms.time * k, terms.braking * k);
        let reward = terms.total();
        let moved = (pos - Vec2::new(old.x, old.y)).length();
        self.metrics.record(moved, wrap_angle(next.theta - old.theta), da, self.clearance, next.v, dt, reward);
        self.prev_action = a;
        self.outcome = outcome;
        if let Some(rec) = &mut self.recording {
            rec.robot.push(next);
            for (trail, m) in rec.movers.iter_mut().zip(&self.movers) {
                trail.push(m.pos);
            }
            rec.collision = collided;
        }
        self.scan_now();
        if self.recording.is_some() {
            let carrot = self.goal_of(self.recorded_goal);
            if let Some(rec) = &mut self.recording {
                rec.scans.push(self.scan.clone());
                rec.carrots.push(carrot);
            }
        }
        StepResult { reward, terms, outcome }
    }

    fn body_clearance(&self, p: Vec2) -> f32 {
        let r = self.scenario.robot.radius;
        let mut c = self.scenario.world.clearance(p, 2.0 + r);
        for b in &self.bodies {
            c = c.min(b.distance(p));
        }
        c - r
    }

    fn scan_now(&mut self) {
        let sc = &self.scenario;
        self.lidar.scan(&sc.world, &self.bodies, Vec2::new(self.robot.x, self.robot.y), self.robot.theta, &mut self.rng, &mut self.scan);
    }

    /// The carrot that the recording's `carrots` take: the one the controller is given
    /// (`Controller::goal_spec`, which `eval::run_episode` passes here).
    pub fn record_goal_of(&mut self, goal: GoalSpec) {
        self.recorded_goal = goal;
    }

    /// The carrot `goal` names, now (a scan carrot takes the env's lookahead).
    pub fn goal_of(&self, goal: GoalSpec) -> Vec2 {
        if goal.scan_carrot {
            let c = self.scan_carrot(goal.margin);
            Vec2::new(c[0], c[1])
        } else {
            self.carrot_with(goal.lookahead.unwrap_or(self.cfg.lookahead), goal.margin)
        }
    }

    pub fn sensors(&self) -> Sensors<'_> {
        self.sensors_for(GoalSpec::default())
    }

    /// `sensors` with the goal a controller is given (`goal_of`): a policy's is the
    /// scan's carrot when it was trained on it, else the map's, each with its line
    /// `margin` beyond the radius (m). The goal is computed once.
    pub fn sensors_for(&self, goal: GoalSpec) -> Sensors<'_> {
        let goal = self.goal_of(goal);
        Sensors {
            pose: [self.robot.x, self.robot.y, self.robot.theta],
            velocity: [self.robot.v, self.robot.w],
            goal: [goal.x, goal.y],
            target: [self.goal.x, self.goal.y],
            scan: &self.scan,
            prev_action: self.prev_action,
        }
    }

    /// The carrot: the farthest point of the guide path at most `lookahead` metres
    /// ahead that the robot sees in a straight line clear of static geometry (pure
    /// pursuit with visibility). Without the visibility test the straight line to a
    /// carrot beyond a door cuts across the door frame. The line keeps
    /// [`CARROT_MARGIN`] beyond the radius, as DWA and the sensors take it.
    pub fn carrot(&self, lookahead: f32) -> Vec2 {
        self.carrot_with(lookahead, CARROT_MARGIN)
    }

    /// `carrot` with the line's clearance beyond the radius given (m).
    pub fn carrot_with(&self, lookahead: f32, margin: f32) -> Vec2 {
        let sc = &self.scenario;
        let p = Vec2::new(self.robot.x, self.robot.y);
        let clear = sc.robot.radius + margin;
        self.tracker.visible_carrot(&self.guide, lookahead, |c| sc.planner.grid.segment_clear(p, c, clear))
    }

    /// The carrot as a robot without a map takes it (`plan::sight`): stepped back until
    /// the straight line to it clears every return of the scan, units included, by
    /// `margin` beyond the radius.
    pub fn scan_carrot(&self, margin: f32) -> [f32; 2] {
        let s = &self.scan;
        let beams = crate::plan::sight::Beams::from(s);
        let pose = [self.robot.x, self.robot.y, self.robot.theta];
        let clear = self.scenario.robot.radius + margin;
        let c = self.tracker.visible_carrot(&self.guide, self.cfg.lookahead, |c| crate::plan::sight::scan_clear(beams, pose, c, clear));
        [c.x, c.y]
    }

    pub fn robot(&self) -> &RobotState {
        &self.robot
    }
    /// The episode so far, to rebuild it with `restore` (episodes begun by `reset`).
    pub fn cut(&self) -> EnvCut {
        EnvCut { leg: self.leg, seed: self.seed, actions: self.actions.clone(), within: self.within }
    }

    /// Rebuilds the episode `cut` describes: a reset, then its actions again.
    pub fn restore(&mut self, cut: &EnvCut) {
        self.reset_within(cut.leg, cut.seed, cut.within);
        for a in &cut.actions {
            self.step(*a);
        }
    }

    /// This episode's control period (s): the scenario's unless randomised.
    pub fn control_period(&self) -> f32 {
        self.dynamics.dt
    }
    /// This episode's robot limits: the scenario's unless randomised.
    pub fn robot_limits(&self) -> &RobotConfig {
        &self.dynamics.robot
    }
    pub fn movers(&self) -> &[Mover] {
        &self.movers
    }
    pub fn leg(&self) -> usize {
        self.leg
    }
    pub fn steps(&self) -> u32 {
        self.steps
    }
    pub fn outcome(&self) -> Option<Outcome> {
        self.outcome
    }
    pub fn clearance(&self) -> f32 {
        self.clearance
    }
    pub fn guide(&self) -> &Path {
        &self.guide
    }
    pub fn goal(&self) -> Vec2 {
        self.goal
    }
    pub fn recording(&self) -> Option<&Recording> {
        self.recording.as_ref()
    }

    /// Metrics of the episode so far (final once `outcome()` is set).
    pub fn metrics(&self) -> EpisodeMetrics {
        let dt = self.dynamics.dt;
        let mut m = self.metrics.finish(&self.scenario.name, self.leg, self.outcome.unwrap_or(Outcome::Timeout), self.shortest, dt);
        m.hit = self.hit;
        m.seed = self.seed;
        m.start = self.start;
        m
    }

    /// Heap bytes this environment owns (the scenario is shared and counted apart).
    pub fn memory_bytes(&self) -> usize {
        let rec = self.recording.as_ref().map(|r| r.robot.capacity() * 20 + r.movers.iter().map(|t| t.capacity() * 8).sum::<usize>() + r.scans.iter().map(|x| x.ranges.capacity() * 4 + 48).sum::<usize>() + r.carrots.capacity() * 8).unwrap_or(0);
        std::mem::size_of::<Env>()
            + self.scan.ranges.capacity() * 4 * 2
            + self.movers.capacity() * (std::mem::size_of::<Mover>() + 64)
            + self.bodies.capacity() * (std::mem::size_of::<Obstacle>() + 64)
            + self.guide.points.capacity() * 12
            + rec
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::WorldFile;

    fn scenario() -> Arc<Scenario> {
        scenario_of("bounds: [[0, 0], [10, 10]]\nstart: [1, 5, 0]\ngoals: [[9, 5]]\nstatics:\n  - {type: circle, center: [5, 5], radius: 1}\nmovers:\n  - {shape: {type: disc, radius: 0.3}, start: [7, 8], speed: [0.2, 0.4], behaviours: [{type: wander, turn_std: 1.0}]}\n")
    }

    fn scenario_of(yaml: &str) -> Arc<Scenario> {
        Arc::new(Scenario::build(WorldFile::parse(yaml, "t").unwrap(), std::path::Path::new("."), "t").unwrap())
    }

    /// An env drawing its dynamics by `r` (checked valid), and one on the scenario's own.
    fn randomised_and_plain(sc: &Arc<Scenario>, r: Randomise) -> (Env, Env) {
        r.validate().unwrap();
        (Env::new(sc.clone(), EnvConfig { randomise: r, ..EnvConfig::default() }), Env::new(sc.clone(), EnvConfig::default()))
    }

    #[test]
    fn same_seed_same_trajectory() {
        let sc = scenario();
        let run = |seed| {
            let mut e = Env::new(sc.clone(), EnvConfig::default());
            e.reset(0, seed);
            let mut traj = vec![];
            for k in 0..200 {
                let s = e.sensors();
                let a = [((k as f32) * 0.1).sin(), s.scan.ranges[0].min(5.0) / 5.0 - 0.5];
                let r = e.step(a);
                traj.push((e.robot().x.to_bits(), e.robot().y.to_bits(), r.reward.to_bits(), e.movers()[0].pos.x.to_bits()));
                if r.outcome.is_some() {
                    break;
                }
            }
            traj
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }

    #[test]
    fn a_curriculum_start_lies_on_the_guide_path_and_its_cut_restores_it() {
        let sc = scenario();
        let guide = sc.legs[0].guide.clone();
        let mut e = Env::new(sc.clone(), EnvConfig::default());
        e.reset_within(0, 7, Some(2.0));
        let at = guide.point_at(guide.length() - 2.0);
        assert!((e.robot().x - at.x).abs() < 1e-4 && (e.robot().y - at.y).abs() < 1e-4, "start {:?}, path point {at:?}", e.robot());
        assert!(sc.world.clearance(at, 1.0) >= sc.robot.radius, "the start is free");
        for k in 0..25 {
            e.step([0.5, (k as f32 * 0.3).sin()]);
        }
        let cut = e.cut();
        assert_eq!(cut.within, Some(2.0));
        let mut f = Env::new(sc.clone(), EnvConfig::default());
        f.restore(&serde_json::from_slice(&serde_json::to_vec(&cut).unwrap()).unwrap());
        assert_eq!((f.robot().x.to_bits(), f.robot().y.to_bits(), f.robot().theta.to_bits()), (e.robot().x.to_bits(), e.robot().y.to_bits(), e.robot().theta.to_bits()));
        // None, or a distance the path does not have, is the leg's own start, as reset gives.
        let mut plain = Env::new(sc.clone(), EnvConfig::default());
        plain.reset(0, 7);
        for within in [None, Some(guide.length() + 1.0), Some(0.0), Some(f32::NAN)] {
            f.reset_within(0, 7, within);
            assert_eq!((f.robot().x, f.robot().y, f.robot().theta), (plain.robot().x, plain.robot().y, plain.robot().theta), "{within:?}");
            assert_eq!(f.cut().within, None);
        }
        // Cuts written before the curriculum have no `within`: the leg's own start.
        let old: EnvCut = serde_json::from_str(r#"{"leg":0,"seed":7,"actions":[]}"#).unwrap();
        assert_eq!(old.within, None);
    }

    #[test]
    fn a_wider_carrot_margin_keeps_the_line_to_the_carrot_further_off_the_circle() {
        let sc = scenario();
        let mut e = Env::new(sc.clone(), EnvConfig::default());
        e.reset(0, 1);
        let (clear, wide_margin) = (|m: f32| sc.robot.radius + m, 0.45);
        let (mut differed, mut dwa) = (0, crate::controllers::Dwa::default());
        for _ in 0..150 {
            if e.outcome().is_some() {
                break;
            }
            let p = Vec2::new(e.robot.x, e.robot.y);
            let (narrow, wide) = (e.carrot(e.cfg.lookahead), e.carrot_with(e.cfg.lookahead, wide_margin));
            assert_eq!(e.sensors().goal, [narrow.x, narrow.y]);
            assert_eq!(e.sensors_for(GoalSpec { margin: wide_margin, ..GoalSpec::default() }).goal, [wide.x, wide.y]);
            // The wide line keeps its margin unless no line does (the 0.3 m fallback),
            // and where the narrow carrot's line keeps it too, the two are one carrot.
            let grid = &sc.planner.grid;
            assert!(grid.segment_clear(p, wide, clear(wide_margin)) || wide == e.tracker.carrot(&e.guide, 0.3), "{wide:?} from {p:?}");
            if grid.segment_clear(p, narrow, clear(wide_margin)) {
                assert_eq!(wide, narrow);
            }
            differed += (narrow != wide) as usize;
            let a = crate::controllers::Controller::act(&mut dwa, &e);
            e.step(a);
        }
        assert!(differed > 0, "the circle should pull the wide carrot in somewhere");
    }

    /// DWA's actions, declaring a carrot of its own and noting the ones it was given.
    struct Declares {
        dwa: crate::controllers::Dwa,
        goal: GoalSpec,
        given: Vec<Vec2>,
        narrow: Vec<Vec2>,
    }

    impl crate::controllers::Controller for Declares {
        fn name(&self) -> String {
            "declares".into()
        }
        fn goal_spec(&self) -> GoalSpec {
            self.goal
        }
        fn act(&mut self, env: &Env) -> [f32; 2] {
            let g = match self.goal.lookahead {
                Some(l) => env.carrot_with(l, self.goal.margin),
                None => {
                    let g = env.sensors_for(self.goal).goal;
                    Vec2::new(g[0], g[1])
                }
            };
            self.given.push(g);
            self.narrow.push(env.carrot(env.cfg.lookahead));
            crate::controllers::Controller::act(&mut self.dwa, env)
        }
    }

    #[test]
    fn a_recording_draws_the_carrot_its_controller_was_given() {
        let sc = scenario();
        let dwa = crate::controllers::Dwa::default();
        let dwa_goal = crate::controllers::Controller::goal_spec(&dwa);
        assert_eq!(dwa_goal, GoalSpec { lookahead: Some(dwa.cfg.lookahead), ..GoalSpec::default() }, "DWA steers to the map carrot at its own lookahead");
        let wide = |scan_carrot| GoalSpec { scan_carrot, margin: 0.45, lookahead: None };
        for goal in [wide(false), wide(true), dwa_goal] {
            let mut e = Env::new(sc.clone(), EnvConfig { record: true, ..EnvConfig::default() });
            let mut c = Declares { dwa: Default::default(), goal, given: vec![], narrow: vec![] };
            crate::eval::run_episode(&mut e, &mut c, 0, 1);
            let rec = e.recording().unwrap();
            // After step i the controller is given carrot i+1; the last is never asked for.
            assert_eq!(rec.carrots[..c.given.len() - 1], c.given[1..], "{goal:?}");
            assert!(c.given.iter().zip(&c.narrow).any(|(g, n)| g != n), "{goal:?}: the declared carrot should differ from the 0.05 m map carrot somewhere");
        }
    }

    #[test]
    fn driving_into_the_circle_collides() {
        let mut e = Env::new(scenario(), EnvConfig::default());
        e.reset(0, 1);
        let mut out = None;
        for _ in 0..300 {
            let r = e.step([1.0, 0.0]);
            if r.outcome.is_some() {
                out = r.outcome;
                break;
            }
        }
        assert_eq!(out, Some(Outcome::Collision));
        // The body stops at contact, never inside the obstacle.
        assert!(e.robot().x < 4.0 - 0.2 + 1e-3 && e.robot().x > 3.5, "x = {}", e.robot().x);
        assert!(e.step([1.0, 0.0]).outcome == Some(Outcome::Collision));
    }

    /// The braking term charges the steps from which the robot could no longer stop
    /// short of the circle, not those far from it, and nothing when its weight is 0.
    #[test]
    fn the_braking_cost_charges_the_approach_it_could_not_stop_from() {
        let charged = |k_b: f32| {
            let cfg = EnvConfig { reward: RewardConfig { braking: k_b, ..RewardConfig::default() }, ..EnvConfig::default() };
            let mut e = Env::new(scenario(), cfg);
            e.reset(0, 1);
            let mut terms = vec![];
            for _ in 0..300 {
                let r = e.step([1.0, 0.0]);
                assert_eq!(r.reward, r.terms.total());
                terms.push((r.terms.braking, e.robot().x));
                if r.outcome.is_some() {
                    break;
                }
            }
            terms
        };
        let with = charged(0.5);
        assert_eq!(with[0].0, 0.0, "3 m from the circle at rest");
        let first = with.iter().position(|t| t.0 > 0.0).expect("some step is charged");
        assert!(with[first..].iter().all(|t| t.0 == 0.5), "every step after the first charged one: {with:?}");
        // Charged before the contact: the robot was still 10 cm or more from it.
        assert!(4.0 - 0.2 - with[first].1 > 0.1, "first charged at x = {}", with[first].1);
        assert!(charged(0.0).iter().all(|t| t.0 == 0.0));
    }

    /// With an unseen speed the check takes the circle to come closer while the robot
    /// brakes, so the same drive is first charged farther from it.
    #[test]
    fn the_braking_cost_with_an_unseen_speed_charges_earlier() {
        let first_charged = |unseen: f32| {
            let reward = RewardConfig { braking: 1.0, braking_unseen_speed: unseen, ..RewardConfig::default() };
            let mut e = Env::new(scenario(), EnvConfig { reward, ..EnvConfig::default() });
            e.reset(0, 1);
            for _ in 0..300 {
                let x = e.robot().x;
                let r = e.step([1.0, 0.0]);
                if r.terms.braking > 0.0 {
                    return x;
                }
                assert!(r.outcome.is_none(), "the drive ended before a step was charged");
            }
            panic!("never charged");
        };
        let (still, moving) = (first_charged(0.0), first_charged(0.3));
        assert!(moving < still - 0.05, "first charged at x = {moving} with 0.3 m/s, {still} with 0");
    }

    #[test]
    fn nan_actions_do_not_panic() {
        let mut e = Env::new(scenario(), EnvConfig::default());
        let r = e.step([f32::NAN, f32::INFINITY]);
        assert!(r.reward.is_finite());
        assert_eq!(e.robot().v, 0.0);
    }

    #[test]
    fn randomised_dynamics_stay_in_range_and_keep_the_episode_time_limit() {
        let sc = scenario();
        let r = Randomise { control_period: Some([0.05, 0.1]), v_max: Some([0.6, 0.9]), v_min: Some([0.0, 0.0]), unit_speed: None };
        let (mut e, mut plain) = randomised_and_plain(&sc, r);
        let mut dts = vec![];
        for seed in 0..50 {
            e.reset(0, seed);
            plain.reset(0, seed);
            let (dt, v) = (e.control_period(), e.robot_limits().v_max);
            assert!((0.05..=0.1).contains(&dt) && (0.6..=0.9).contains(&v), "seed {seed}: dt {dt}, v_max {v}");
            assert_eq!(e.robot_limits().v_min, 0.0, "no reverse");
            let limit_s = e.dynamics.max_steps as f32 * dt;
            assert!((limit_s - sc.max_steps as f32 * sc.control_period).abs() <= dt, "time limit {limit_s} s");
            // The rest of the episode is drawn as without randomisation.
            assert_eq!(e.robot().theta.to_bits(), plain.robot().theta.to_bits());
            assert_eq!(e.movers()[0].pos, plain.movers()[0].pos);
            dts.push(dt);
        }
        assert!(dts.iter().any(|&d| d < 0.065) && dts.iter().any(|&d| d > 0.085), "draws span the range: {dts:?}");
        // A full forward action changes v by a_max * dt at this episode's dt.
        e.reset(0, 3);
        let dt = e.control_period();
        e.step([1.0, 0.0]);
        assert!((e.robot().v - sc.robot.a_max * dt).abs() < 1e-5);
        assert_eq!(plain.control_period(), sc.control_period);
    }

    /// `[1, 1]` is how a config file turns the training default off, so it must be the
    /// plain episode to the bit, units' paths included.
    #[test]
    fn a_unit_speed_of_one_is_the_plain_episode() {
        let sc = scenario_of("bounds: [[0, 0], [10, 10]]\nstart: [1, 5, 0]\ngoals: [[9, 5]]\nmovers:\n  - {shape: {type: disc, radius: 0.3}, start: [7, 8], speed: [0.2, 0.4], behaviours: [{type: wander, turn_std: 1.0}]}\n");
        let (mut e, mut plain) = randomised_and_plain(&sc, Randomise { unit_speed: Some([1.0, 1.0]), ..Randomise::off() });
        for seed in 0..10 {
            e.reset(0, seed);
            plain.reset(0, seed);
            for t in 0..50 {
                let a = [(t as f32 * 0.3).sin(), (t as f32 * 0.2).cos()];
                let (r, p) = (e.step(a), plain.step(a));
                assert_eq!((r.reward.to_bits(), r.outcome), (p.reward.to_bits(), p.outcome), "seed {seed} step {t}");
                let (m, q) = (&e.movers()[0], &plain.movers()[0]);
                assert_eq!((m.pos, m.speed.to_bits()), (q.pos, q.speed.to_bits()), "seed {seed} step {t}");
                assert_eq!(e.robot(), plain.robot(), "seed {seed} step {t}: the robot's pose and velocity");
                if p.outcome.is_some() {
                    break;
                }
            }
        }
        assert!(Randomise::off().is_off() && !Randomise::default().is_off(), "training's default draws the units' speed; off is off");
    }

    #[test]
    fn a_unit_speed_factor_scales_every_unit_and_leaves_the_rest_of_the_episode() {
        let sc = scenario_of("bounds: [[0, 0], [10, 10]]\nstart: [1, 5, 0]\ngoals: [[9, 5]]\nmovers:\n  - {shape: {type: disc, radius: 0.3}, start: [7, 8], speed: [0.2, 0.4], behaviours: [{type: wander, turn_std: 1.0}]}\n  - {shape: {type: disc, radius: 0.3}, start: [3, 2], speed: 0.3, behaviours: [{type: bounce}]}\n");
        let (mut e, mut plain) = randomised_and_plain(&sc, Randomise { unit_speed: Some([1.2, 2.0]), ..Randomise::off() });
        let mut factors = vec![];
        for seed in 0..40 {
            e.reset(0, seed);
            plain.reset(0, seed);
            assert_eq!(plain.movers().len(), 2);
            let k = e.movers()[0].speed / plain.movers()[0].speed;
            for (m, p) in e.movers().iter().zip(plain.movers()) {
                assert!((m.speed - k * p.speed).abs() < 1e-5, "seed {seed}: one factor for every unit");
                assert_eq!((m.pos, m.heading), (p.pos, p.heading), "seed {seed}: the units start as without it");
            }
            assert!((1.2..=2.0).contains(&k), "seed {seed}: factor {k}");
            assert_eq!((e.control_period(), e.robot_limits().v_max), (plain.control_period(), plain.robot_limits().v_max));
            assert_eq!(e.robot().theta.to_bits(), plain.robot().theta.to_bits());
            factors.push(k);
        }
        assert!(factors.iter().any(|&k| k < 1.4) && factors.iter().any(|&k| k > 1.8), "draws span the range: {factors:?}");
    }

    #[test]
    fn randomise_rejects_bad_ranges() {
        let none = Randomise::off();
        for r in [
            Randomise { control_period: Some([0.1, 0.05]), ..none.clone() },
            Randomise { control_period: Some([0.0, 0.1]), ..none.clone() },
            Randomise { v_max: Some([f32::NAN, 1.0]), ..none.clone() },
            Randomise { control_period: Some([0.05, 5.0]), ..none.clone() },
            Randomise { v_min: Some([-0.2, 0.1]), ..none.clone() },
            Randomise { v_min: Some([0.0, -0.1]), ..none.clone() },
            Randomise { unit_speed: Some([1.5, 1.0]), ..none.clone() },
            Randomise { unit_speed: Some([-0.5, 1.0]), ..none.clone() },
            Randomise { unit_speed: Some([1.0, f32::INFINITY]), ..none.clone() },
        ] {
            assert!(r.validate().is_err(), "{r:?}");
        }
    }

    #[test]
    fn a_unit_that_does_not_yield_walks_into_a_standing_robot_and_is_blamed() {
        let run = |yields: bool| {
            let wf = WorldFile::parse(
                &format!("bounds: [[0, 0], [10, 4]]\nstart: [5, 2, 0]\ngoals: [[9, 2]]\nmovers:\n  - {{shape: {{type: disc, radius: 0.25}}, start: [1, 2], heading: 0, speed: 0.5, behaviours: [{{type: bounce}}], yields: {yields}}}\n"),
                "t",
            )
            .unwrap();
            let sc = Arc::new(Scenario::build(wf, std::path::Path::new("."), "t").unwrap());
            let mut e = Env::new(sc, EnvConfig::default());
            e.reset(0, 1);
            // The unit's start is moved if it is too close to the robot; it still heads at it.
            for _ in 0..200 {
                if e.step([0.0, 0.0]).outcome.is_some() {
                    break;
                }
            }
            e.metrics()
        };
        let m = run(false);
        assert_eq!((m.outcome, m.hit), (Outcome::Collision, Some(Hit::Struck)));
        let s = crate::metrics::Summary::of(std::slice::from_ref(&m));
        assert_eq!((s.struck_rate, s.unit_collision_rate, s.collision_rate), (1.0, 0.0, 1.0));
        let m = run(true);
        assert_ne!(m.outcome, Outcome::Collision, "a yielding unit stops short: {:?}", m.hit);
    }
}
