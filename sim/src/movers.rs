//! Dynamic disturbance units: moving discs and boxes with simple behaviours.
//!
//! Movers never enter static geometry, never leave their area, never overlap each
//! other, and stop short of the robot (a yield margin): a collision is then always the
//! robot driving into something, which keeps every failure avoidable. A unit marked
//! `yields: false` (evaluation worlds only; the generator never makes one) walks on
//! regardless, and a collision it causes is counted apart (`Hit::Struck`).

use crate::geom::{wrap_angle, Obstacle, Rect, Vec2};
use crate::world::{QueryScratch, World};
use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// A scalar or a `[lo, hi]` range drawn uniformly per episode.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Span {
    Fixed(f32),
    Range([f32; 2]),
}

impl Span {
    pub fn draw<R: Rng + ?Sized>(&self, rng: &mut R) -> f32 {
        match *self {
            Span::Fixed(v) => v,
            Span::Range([lo, hi]) if hi > lo => rng.random_range(lo..hi),
            Span::Range([lo, _]) => lo,
        }
    }
    pub fn bounds(&self) -> (f32, f32) {
        match *self {
            Span::Fixed(v) => (v, v),
            Span::Range([lo, hi]) => (lo, hi),
        }
    }
}

/// Shape of a moving unit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum MoverShape {
    Disc { radius: f32 },
    /// Full size `[length, width]`; the length runs along the direction of motion.
    Box { size: [f32; 2] },
}

impl MoverShape {
    pub fn bounding_radius(&self) -> f32 {
        match self {
            MoverShape::Disc { radius } => *radius,
            MoverShape::Box { size } => 0.5 * (size[0] * size[0] + size[1] * size[1]).sqrt(),
        }
    }
}

/// Steering pattern, with parameters drawn per episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum BehaviourSpec {
    /// Straight line; turns back (with jitter) when blocked.
    Bounce,
    /// Visits waypoints in a loop; with none given, draws `count` free points in the area.
    Patrol {
        #[serde(default)]
        waypoints: Vec<[f32; 2]>,
        #[serde(default = "default_patrol_count")]
        count: usize,
    },
    /// Random walk of the heading, `turn_std` in rad per sqrt(second).
    Wander { turn_std: Span },
    /// Back and forth across the active leg's path, `half_width` either side of it.
    Cross { half_width: Span },
    /// Sinusoidal heading around a base direction.
    Zigzag { amplitude: Span, period: Span },
}

fn default_patrol_count() -> usize {
    3
}

impl BehaviourSpec {
    pub fn kind(&self) -> &'static str {
        match self {
            BehaviourSpec::Bounce => "bounce",
            BehaviourSpec::Patrol { .. } => "patrol",
            BehaviourSpec::Wander { .. } => "wander",
            BehaviourSpec::Cross { .. } => "cross",
            BehaviourSpec::Zigzag { .. } => "zigzag",
        }
    }
}

/// A moving unit as written in a world file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MoverSpec {
    pub shape: MoverShape,
    pub start: [f32; 2],
    /// Initial heading (rad); drawn uniformly when absent.
    #[serde(default)]
    pub heading: Option<f32>,
    /// Speed (m/s), drawn per episode.
    pub speed: Span,
    /// One is drawn per episode.
    pub behaviours: Vec<BehaviourSpec>,
    /// Region the unit stays in; the world bounds when absent.
    #[serde(default)]
    pub area: Option<[[f32; 2]; 2]>,
    /// Whether the unit stops short of the robot (the default).
    #[serde(default = "crate::scenario::file::yes", skip_serializing_if = "is_true")]
    pub yields: bool,
}

fn is_true(b: &bool) -> bool {
    *b
}

/// Behaviour state during an episode.
#[derive(Clone, Debug, PartialEq)]
pub enum Behaviour {
    Bounce,
    Patrol { waypoints: Vec<Vec2>, next: usize },
    Wander { turn_std: f32 },
    Cross { ends: [Vec2; 2], toward: usize },
    Zigzag { base: f32, amplitude: f32, period: f32 },
}

impl Behaviour {
    pub fn kind(&self) -> &'static str {
        match self {
            Behaviour::Bounce => "bounce",
            Behaviour::Patrol { .. } => "patrol",
            Behaviour::Wander { .. } => "wander",
            Behaviour::Cross { .. } => "cross",
            Behaviour::Zigzag { .. } => "zigzag",
        }
    }
}

/// A moving unit during an episode.
#[derive(Clone, Debug)]
pub struct Mover {
    pub shape: MoverShape,
    pub body: Obstacle,
    pub pos: Vec2,
    pub heading: f32,
    pub speed: f32,
    pub behaviour: Behaviour,
    pub area: Rect,
    /// Velocity over the last step (m/s), for planners that extrapolate.
    pub velocity: Vec2,
    /// Stops short of the robot (see the module docs).
    pub yields: bool,
    t: f32,
}

/// Gap movers keep from the robot's body (m).
pub const YIELD_MARGIN: f32 = 0.1;

/// What a mover must stay clear of, besides static geometry.
pub struct Surroundings<'a> {
    pub world: &'a World,
    pub robot: Vec2,
    pub robot_radius: f32,
    /// Bodies of the other movers (indexed like the movers; `skip` is this one).
    pub others: &'a [Obstacle],
    pub skip: usize,
}

impl Mover {
    pub fn new(shape: MoverShape, pos: Vec2, heading: f32, speed: f32, behaviour: Behaviour, area: Rect) -> Mover {
        let body = body_at(&shape, pos, heading);
        Mover { shape, body, pos, heading, speed, behaviour, area, velocity: Vec2::ZERO, yields: true, t: 0.0 }
    }

    /// Whether this unit could stand at `(p, heading)`.
    pub fn is_free_at(&self, p: Vec2, heading: f32, env: &Surroundings, scratch: &mut QueryScratch) -> bool {
        let rb = self.shape.bounding_radius();
        let inside = match self.shape {
            MoverShape::Disc { radius } => self.area.contains_disc(p, radius),
            MoverShape::Box { .. } => self.area.contains_disc(p, rb),
        };
        if !inside {
            return false;
        }
        let body = body_at(&self.shape, p, heading);
        let statics_hit = match self.shape {
            MoverShape::Disc { radius } => env.world.disc_collides(p, radius),
            MoverShape::Box { .. } => env.world.obstacle_collides(&body, scratch),
        };
        if statics_hit || (self.yields && body.distance(env.robot) < env.robot_radius + YIELD_MARGIN) {
            return false;
        }
        env.others.iter().enumerate().all(|(j, o)| {
            j == env.skip || (o.aabb.center() - p).length() >= rb + 0.5 * o.aabb.size().length()
        })
    }

    /// Advances one control period.
    pub fn step<R: Rng + ?Sized>(&mut self, env: &Surroundings, dt: f32, rng: &mut R, scratch: &mut QueryScratch) {
        self.t += dt;
        let step_len = self.speed * dt;
        let desired = match &mut self.behaviour {
            Behaviour::Bounce => self.heading,
            Behaviour::Wander { turn_std } => {
                let e: f32 = StandardNormal.sample(rng);
                wrap_angle(self.heading + *turn_std * dt.sqrt() * e)
            }
            Behaviour::Patrol { waypoints, next } => {
                let target = waypoints[*next];
                if (target - self.pos).length() <= step_len.max(0.05) {
                    *next = (*next + 1) % waypoints.len();
                }
                let d = waypoints[*next] - self.pos;
                d.y.atan2(d.x)
            }
            Behaviour::Cross { ends, toward } => {
                if (ends[*toward] - self.pos).length() <= step_len.max(0.05) {
                    *toward = 1 - *toward;
                }
                let d = ends[*toward] - self.pos;
                d.y.atan2(d.x)
            }
            Behaviour::Zigzag { base, amplitude, period } => {
                wrap_angle(*base + *amplitude * (std::f32::consts::TAU * self.t / *period).sin())
            }
        };
        let next = self.pos + Vec2::new(desired.cos(), desired.sin()) * step_len;
        if self.is_free_at(next, desired, env, scratch) {
            self.velocity = (next - self.pos) / dt;
            self.pos = next;
            self.heading = desired;
            self.body = body_at(&self.shape, next, desired);
            return;
        }
        self.velocity = Vec2::ZERO;
        match &mut self.behaviour {
            Behaviour::Bounce | Behaviour::Wander { .. } => {
                self.heading = wrap_angle(self.heading + std::f32::consts::PI + rng.random_range(-0.6..0.6));
            }
            Behaviour::Patrol { waypoints, next } => *next = (*next + 1) % waypoints.len(),
            Behaviour::Cross { toward, .. } => *toward = 1 - *toward,
            Behaviour::Zigzag { base, .. } => *base = wrap_angle(*base + std::f32::consts::PI),
        }
    }
}

/// The obstacle a unit presents at a pose.
pub fn body_at(shape: &MoverShape, p: Vec2, heading: f32) -> Obstacle {
    match shape {
        MoverShape::Disc { radius } => Obstacle::circle(p, *radius),
        MoverShape::Box { size } => Obstacle::rect(p, Vec2::new(size[0], size[1]), heading),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn world() -> World {
        let b = Rect::new(Vec2::ZERO, Vec2::splat(10.0));
        World::new(b, vec![
            Obstacle::segment(Vec2::new(5.0, 0.0), Vec2::new(5.0, 7.0)),
            Obstacle::circle(Vec2::new(2.5, 5.0), 1.0),
            Obstacle::rect(Vec2::new(7.5, 7.5), Vec2::new(1.5, 2.0), 0.4),
        ])
    }

    #[test]
    fn movers_stay_in_free_space() {
        let w = world();
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
        let area = w.bounds;
        let mut movers = vec![
            Mover::new(MoverShape::Disc { radius: 0.4 }, Vec2::new(1.0, 1.0), 0.3, 0.8, Behaviour::Bounce, area),
            Mover::new(MoverShape::Box { size: [0.8, 0.5] }, Vec2::new(8.0, 2.0), 1.7, 0.6, Behaviour::Wander { turn_std: 2.0 }, area),
            Mover::new(MoverShape::Disc { radius: 0.3 }, Vec2::new(7.0, 4.0), 0.0, 0.7, Behaviour::Zigzag { base: 3.0, amplitude: 1.0, period: 2.0 }, area),
            Mover::new(MoverShape::Disc { radius: 0.3 }, Vec2::new(3.0, 8.5), 0.0, 0.7,
                Behaviour::Cross { ends: [Vec2::new(1.0, 8.5), Vec2::new(9.0, 8.5)], toward: 1 }, area),
        ];
        let robot = Vec2::new(3.5, 2.5);
        let mut scratch = QueryScratch::default();
        for _ in 0..5000 {
            for i in 0..movers.len() {
                let bodies: Vec<Obstacle> = movers.iter().map(|m| m.body.clone()).collect();
                let env = Surroundings { world: &w, robot, robot_radius: 0.2, others: &bodies, skip: i };
                movers[i].step(&env, 0.1, &mut rng, &mut scratch);
                let m = &movers[i];
                match m.shape {
                    MoverShape::Disc { radius } => assert!(!w.disc_collides(m.pos, radius - 1e-4), "disc inside a wall at {:?}", m.pos),
                    MoverShape::Box { .. } => assert!(!w.obstacle_collides(&m.body, &mut scratch), "box inside a wall at {:?}", m.pos),
                }
                assert!(m.body.distance(robot) >= 0.2 + YIELD_MARGIN - 1e-4);
            }
        }
        // The crossing unit still moves (it is not wedged).
        assert!(movers[3].speed > 0.0);
    }
}
