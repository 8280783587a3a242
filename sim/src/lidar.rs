//! 2D lidar. The scan carries the fields of a ROS `sensor_msgs/LaserScan`, and follows
//! REP 117: `+inf` for no return within range, `-inf` for a return closer than
//! `range_min`.
//!
//! Speed comes from culling: each candidate shape covers an angular interval as seen
//! from the sensor, and only the beams inside it are cast against it.

use crate::geom::{Extent, Obstacle, Rect, Vec2};
use crate::world::{QueryScratch, World};
use parry2d::query::Ray;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::f32::consts::TAU;

/// Sensor geometry and noise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarConfig {
    /// Number of beams.
    pub beams: usize,
    /// Field of view (rad), centred on the heading. `>= 2 pi` means all around.
    pub fov: f32,
    pub range_min: f32,
    pub range_max: f32,
    /// Standard deviation of additive Gaussian range noise (m); 0 disables it.
    pub noise_std: f32,
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig { beams: 180, fov: TAU, range_min: 0.0, range_max: 6.0, noise_std: 0.01 }
    }
}

impl LidarConfig {
    pub fn full_circle(&self) -> bool {
        self.fov >= TAU - 1e-5
    }
    pub fn angle_min(&self) -> f32 {
        if self.full_circle() { -std::f32::consts::PI } else { -self.fov / 2.0 }
    }
    pub fn angle_increment(&self) -> f32 {
        if self.full_circle() {
            TAU / self.beams as f32
        } else if self.beams > 1 {
            self.fov / (self.beams - 1) as f32
        } else {
            0.0
        }
    }
}

/// One scan, laid out like `sensor_msgs/LaserScan` (angles relative to the heading).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LaserScan {
    pub angle_min: f32,
    pub angle_max: f32,
    pub angle_increment: f32,
    pub range_min: f32,
    pub range_max: f32,
    pub ranges: Vec<f32>,
}

impl LaserScan {
    pub fn empty(cfg: &LidarConfig) -> LaserScan {
        let inc = cfg.angle_increment();
        LaserScan {
            angle_min: cfg.angle_min(),
            angle_max: cfg.angle_min() + inc * (cfg.beams.max(1) - 1) as f32,
            angle_increment: inc,
            range_min: cfg.range_min,
            range_max: cfg.range_max,
            ranges: vec![f32::INFINITY; cfg.beams],
        }
    }
}

/// Casts scans; owns its scratch so a step allocates nothing.
#[derive(Clone, Debug)]
pub struct Lidar {
    pub cfg: LidarConfig,
    /// Beam directions in the sensor frame.
    local_dirs: Vec<Vec2>,
    scratch: QueryScratch,
}

impl Lidar {
    pub fn new(cfg: LidarConfig) -> Lidar {
        let (a0, inc) = (cfg.angle_min(), cfg.angle_increment());
        let local_dirs = (0..cfg.beams).map(|i| {
            let a = a0 + inc * i as f32;
            Vec2::new(a.cos(), a.sin())
        }).collect();
        Lidar { cfg, local_dirs, scratch: QueryScratch::default() }
    }

    /// Fills `out.ranges` for a sensor at `(p, theta)` among static and moving shapes.
    pub fn scan<R: Rng + ?Sized>(&mut self, world: &World, movers: &[Obstacle], p: Vec2, theta: f32, rng: &mut R, out: &mut LaserScan) {
        let n = self.cfg.beams;
        let rmax = self.cfg.range_max;
        out.ranges.resize(n, f32::INFINITY);
        let best = &mut out.ranges;
        best.iter_mut().for_each(|r| *r = rmax);
        let (s, c) = theta.sin_cos();
        let dirs = &self.local_dirs;
        let rot = |d: Vec2| Vec2::new(c * d.x - s * d.y, s * d.x + c * d.y);
        let cast_one = |o: &Obstacle, best: &mut [f32]| {
            let ext = o.extent_from(p);
            for_each_beam(&self.cfg, theta, ext, |i| {
                let ray = Ray::new(p, rot(dirs[i]));
                if let Some(t) = o.cast(&ray, best[i]) {
                    if t < best[i] {
                        best[i] = t;
                    }
                }
            });
        };
        let area = Rect::new(p - Vec2::splat(rmax), p + Vec2::splat(rmax));
        world.query_rect(&area, &mut self.scratch);
        for &i in &self.scratch.hits {
            cast_one(&world.obstacles[i as usize], best);
        }
        for o in movers {
            if o.aabb.intersects(&area) {
                cast_one(o, best);
            }
        }
        let (rmin, std) = (self.cfg.range_min, self.cfg.noise_std);
        for r in best.iter_mut() {
            if *r >= rmax {
                *r = f32::INFINITY;
                continue;
            }
            if std > 0.0 {
                let e: f32 = StandardNormal.sample(rng);
                *r = (*r + std * e).clamp(0.0, rmax);
            }
            if *r < rmin {
                *r = f32::NEG_INFINITY;
            }
        }
    }
}

/// Calls `f` with every beam index whose direction lies inside `ext`.
#[inline]
fn for_each_beam(cfg: &LidarConfig, theta: f32, ext: Extent, mut f: impl FnMut(usize)) {
    let n = cfg.beams;
    if ext.span >= TAU - 1e-6 {
        (0..n).for_each(f);
        return;
    }
    let inc = cfg.angle_increment();
    if inc <= 0.0 {
        return;
    }
    let last = (n - 1) as f32;
    let rel = (ext.start - theta - cfg.angle_min()).rem_euclid(TAU);
    for off in [0.0, -TAU] {
        let lo = ((rel + off) / inc).ceil().max(0.0);
        let hi = ((rel + off + ext.span) / inc).floor().min(last);
        if hi >= lo {
            (lo as usize..=hi as usize).for_each(&mut f);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn quiet(beams: usize, fov: f32) -> Lidar {
        Lidar::new(LidarConfig { beams, fov, range_min: 0.0, range_max: 10.0, noise_std: 0.0 })
    }

    fn walled_world(obstacles: Vec<Obstacle>) -> World {
        World::new(Rect::new(Vec2::splat(-20.0), Vec2::splat(20.0)), obstacles)
    }

    #[test]
    fn wall_at_known_angles() {
        // Infinite-looking wall x = 3; beam at angle a reads 3 / cos(a).
        let w = walled_world(vec![Obstacle::segment(Vec2::new(3.0, -15.0), Vec2::new(3.0, 15.0))]);
        let mut l = quiet(360, TAU);
        let mut scan = LaserScan::empty(&l.cfg);
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(1);
        l.scan(&w, &[], Vec2::ZERO, 0.0, &mut rng, &mut scan);
        for (i, r) in scan.ranges.iter().enumerate() {
            let a = scan.angle_min + scan.angle_increment * i as f32;
            if a.cos() > 0.31 {
                assert!((r - 3.0 / a.cos()).abs() < 1e-4, "beam {i} angle {a}: {r}");
            } else if a.cos() < 0.0 {
                assert!(r.is_infinite() && *r > 0.0, "beam {i} should miss");
            }
        }
    }

    #[test]
    fn rotated_sensor_and_box_and_circle() {
        let w = walled_world(vec![
            Obstacle::rect(Vec2::new(0.0, 5.0), Vec2::new(2.0, 2.0), 0.0),
            Obstacle::circle(Vec2::new(-4.0, 0.0), 1.0),
        ]);
        let mut l = quiet(4, TAU); // beams at -pi, -pi/2, 0, pi/2
        let mut scan = LaserScan::empty(&l.cfg);
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(1);
        // Heading +y: beam 2 (angle 0) looks at the box, beam 1 (-pi/2) looks +x,
        // beam 3 (+pi/2) looks -x at the circle.
        l.scan(&w, &[], Vec2::ZERO, std::f32::consts::FRAC_PI_2, &mut rng, &mut scan);
        assert!((scan.ranges[2] - 4.0).abs() < 1e-4, "{:?}", scan.ranges);
        assert!((scan.ranges[3] - 3.0).abs() < 1e-4, "{:?}", scan.ranges);
        assert!(scan.ranges[1].is_infinite());
    }

    #[test]
    fn moving_disc_and_limited_fov() {
        let w = walled_world(vec![]);
        let mover = Obstacle::circle(Vec2::new(0.0, -2.0), 0.5);
        let mut l = quiet(3, std::f32::consts::PI); // -pi/2, 0, +pi/2
        let mut scan = LaserScan::empty(&l.cfg);
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(1);
        l.scan(&w, std::slice::from_ref(&mover), Vec2::ZERO, 0.0, &mut rng, &mut scan);
        assert!((scan.ranges[0] - 1.5).abs() < 1e-4, "{:?}", scan.ranges);
        assert!(scan.ranges[1].is_infinite() && scan.ranges[2].is_infinite());
        assert!((scan.angle_max - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
    }

    #[test]
    fn culling_agrees_with_brute_force() {
        let mut obs = vec![];
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
        use rand::RngExt;
        for _ in 0..30 {
            let c = Vec2::new(rng.random_range(-9.0..9.0), rng.random_range(-9.0..9.0));
            if c.length() < 1.5 { continue; }
            match rng.random_range(0..3) {
                0 => obs.push(Obstacle::circle(c, rng.random_range(0.1..0.8))),
                1 => obs.push(Obstacle::rect(c, Vec2::new(rng.random_range(0.2..2.0), rng.random_range(0.2..2.0)), rng.random_range(-3.0..3.0))),
                _ => obs.push(Obstacle::segment(c, c + Vec2::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)))),
            }
        }
        let w = walled_world(obs.clone());
        for fov in [TAU, 3.14, 1.0] {
            let mut l = quiet(181, fov);
            let mut scan = LaserScan::empty(&l.cfg);
            for theta in [0.0f32, 1.0, -2.5, 3.1] {
                l.scan(&w, &[], Vec2::ZERO, theta, &mut rng, &mut scan);
                for (i, r) in scan.ranges.iter().enumerate() {
                    let a = theta + scan.angle_min + scan.angle_increment * i as f32;
                    let ray = Ray::new(Vec2::ZERO, Vec2::new(a.cos(), a.sin()));
                    let brute = obs.iter().filter_map(|o| o.cast(&ray, 10.0)).fold(f32::INFINITY, f32::min);
                    let brute = if brute >= 10.0 { f32::INFINITY } else { brute };
                    assert!((r - brute).abs() < 1e-4 || (r.is_infinite() && brute.is_infinite()), "fov {fov} theta {theta} beam {i}: {r} vs {brute}");
                }
            }
        }
    }
}
