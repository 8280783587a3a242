//! Static and moving shapes, wrapped around parry2d, plus the angular extent a shape
//! covers as seen from a point (used to cull lidar beams: a beam only tests the
//! shapes whose extent contains it).

use parry2d::math::{Pose, Vector};
use parry2d::query::{PointQuery, Ray, RayCast};
use parry2d::shape::{Ball, ConvexPolygon, Cuboid, Segment, Shape};

/// World-frame 2D vector (metres).
pub type Vec2 = Vector;

/// Axis-aligned box in the world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rect {
    pub min: Vec2,
    pub max: Vec2,
}

impl Rect {
    pub fn new(min: Vec2, max: Vec2) -> Self {
        Rect { min, max }
    }
    pub fn contains(&self, p: Vec2) -> bool {
        p.x >= self.min.x && p.y >= self.min.y && p.x <= self.max.x && p.y <= self.max.y
    }
    /// Whether a disc of radius `r` at `p` lies fully inside.
    pub fn contains_disc(&self, p: Vec2, r: f32) -> bool {
        p.x - r >= self.min.x && p.y - r >= self.min.y && p.x + r <= self.max.x && p.y + r <= self.max.y
    }
    pub fn size(&self) -> Vec2 {
        self.max - self.min
    }
    pub fn center(&self) -> Vec2 {
        (self.min + self.max) * 0.5
    }
    pub fn intersects(&self, o: &Rect) -> bool {
        self.min.x <= o.max.x && o.min.x <= self.max.x && self.min.y <= o.max.y && o.min.y <= self.max.y
    }
    pub fn inflate(&self, m: f32) -> Rect {
        Rect::new(self.min - Vec2::splat(m), self.max + Vec2::splat(m))
    }
}

/// The parry shape behind an obstacle. Kept as an enum (not `dyn Shape`) so the hot
/// ray and distance queries dispatch statically.
#[derive(Clone, Debug)]
pub enum Geometry {
    Segment(Segment),
    Circle(Ball),
    Box(Cuboid),
    Polygon(ConvexPolygon),
}

/// A shape placed in the world.
#[derive(Clone, Debug)]
pub struct Obstacle {
    pub geometry: Geometry,
    /// Local-to-world pose.
    pub pose: Pose,
    /// World-frame bounds.
    pub aabb: Rect,
    /// World-frame outline points (segment ends, box corners, polygon vertices); empty
    /// for circles. Used for the angular extent.
    outline: Vec<Vec2>,
}

/// Angular interval `[start, start + span]` (radians, world frame) that a shape covers
/// as seen from a point. `span >= TAU` means every direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Extent {
    pub start: f32,
    pub span: f32,
}

impl Extent {
    pub const FULL: Extent = Extent { start: 0.0, span: std::f32::consts::TAU };
}

impl Obstacle {
    pub fn segment(a: Vec2, b: Vec2) -> Obstacle {
        let seg = Segment::new(a, b);
        Obstacle::build(Geometry::Segment(seg), Pose::identity(), vec![a, b])
    }

    pub fn circle(center: Vec2, radius: f32) -> Obstacle {
        Obstacle::build(Geometry::Circle(Ball::new(radius)), Pose::new(center, 0.0), Vec::new())
    }

    /// A box of full size `size` centred at `center`, rotated by `angle`.
    pub fn rect(center: Vec2, size: Vec2, angle: f32) -> Obstacle {
        let pose = Pose::new(center, angle);
        let h = size * 0.5;
        let corners = [Vec2::new(-h.x, -h.y), Vec2::new(h.x, -h.y), Vec2::new(h.x, h.y), Vec2::new(-h.x, h.y)];
        let outline = corners.iter().map(|c| pose.transform_point(*c)).collect();
        Obstacle::build(Geometry::Box(Cuboid::new(h)), pose, outline)
    }

    /// Convex hull of `points` (world frame). `None` if the points are degenerate.
    pub fn polygon(points: &[Vec2]) -> Option<Obstacle> {
        let poly = ConvexPolygon::from_convex_hull(points)?;
        let outline = poly.points().to_vec();
        Some(Obstacle::build(Geometry::Polygon(poly), Pose::identity(), outline))
    }

    fn build(geometry: Geometry, pose: Pose, outline: Vec<Vec2>) -> Obstacle {
        let aabb = match &geometry {
            Geometry::Circle(b) => {
                let c = pose.translation;
                Rect::new(c - Vec2::splat(b.radius), c + Vec2::splat(b.radius))
            }
            _ => {
                let mut min = Vec2::splat(f32::INFINITY);
                let mut max = Vec2::splat(f32::NEG_INFINITY);
                for p in &outline {
                    min = min.min(*p);
                    max = max.max(*p);
                }
                Rect::new(min, max)
            }
        };
        Obstacle { geometry, pose, aabb, outline }
    }

    /// Moves the obstacle to a new pose (moving obstacles only; circles and boxes).
    pub fn set_pose(&mut self, center: Vec2, angle: f32) {
        let pose = Pose::new(center, angle);
        match &self.geometry {
            Geometry::Circle(b) => {
                self.aabb = Rect::new(center - Vec2::splat(b.radius), center + Vec2::splat(b.radius));
            }
            Geometry::Box(c) => {
                let h = c.half_extents;
                let corners = [Vec2::new(-h.x, -h.y), Vec2::new(h.x, -h.y), Vec2::new(h.x, h.y), Vec2::new(-h.x, h.y)];
                let mut min = Vec2::splat(f32::INFINITY);
                let mut max = Vec2::splat(f32::NEG_INFINITY);
                for (o, c) in self.outline.iter_mut().zip(corners) {
                    *o = pose.transform_point(c);
                    min = min.min(*o);
                    max = max.max(*o);
                }
                self.aabb = Rect::new(min, max);
            }
            Geometry::Segment(_) | Geometry::Polygon(_) => unreachable!("static shapes do not move"),
        }
        self.pose = pose;
    }

    pub fn shape(&self) -> &dyn Shape {
        match &self.geometry {
            Geometry::Segment(s) => s,
            Geometry::Circle(s) => s,
            Geometry::Box(s) => s,
            Geometry::Polygon(s) => s,
        }
    }

    pub fn outline(&self) -> &[Vec2] {
        &self.outline
    }

    /// Distance from `p` to the shape (0 inside).
    #[inline]
    pub fn distance(&self, p: Vec2) -> f32 {
        match &self.geometry {
            Geometry::Circle(b) => ((p - self.pose.translation).length() - b.radius).max(0.0),
            Geometry::Segment(s) => s.distance_to_local_point(p, true),
            Geometry::Box(c) => c.distance_to_point(&self.pose, p, true),
            Geometry::Polygon(poly) => poly.distance_to_local_point(p, true),
        }
    }

    /// Time of impact of a unit-direction world ray, up to `max`. A miss is `None`.
    #[inline]
    pub fn cast(&self, ray: &Ray, max: f32) -> Option<f32> {
        match &self.geometry {
            Geometry::Circle(b) => {
                let local = Ray::new(ray.origin - self.pose.translation, ray.dir);
                b.cast_local_ray(&local, max, true)
            }
            Geometry::Segment(s) => s.cast_local_ray(ray, max, true),
            Geometry::Box(c) => c.cast_ray(&self.pose, ray, max, true),
            Geometry::Polygon(poly) => poly.cast_local_ray(ray, max, true),
        }
    }

    /// Angular extent of the shape seen from `o`.
    pub fn extent_from(&self, o: Vec2) -> Extent {
        match &self.geometry {
            Geometry::Circle(b) => {
                let d = self.pose.translation - o;
                let dist = d.length();
                if dist <= b.radius {
                    return Extent::FULL;
                }
                let half = (b.radius / dist).asin();
                Extent { start: d.y.atan2(d.x) - half, span: 2.0 * half }
            }
            _ => outline_extent(o, &self.outline),
        }
    }
}

/// Angular extent of a convex outline seen from `o`: bearings relative to the first
/// vertex, so that the interval never straddles the +-pi cut.
fn outline_extent(o: Vec2, pts: &[Vec2]) -> Extent {
    let first = pts[0] - o;
    let ref_angle = first.y.atan2(first.x);
    let (mut lo, mut hi) = (0.0f32, 0.0f32);
    for p in &pts[1..] {
        let d = *p - o;
        let mut a = d.y.atan2(d.x) - ref_angle;
        if a > std::f32::consts::PI {
            a -= std::f32::consts::TAU;
        } else if a < -std::f32::consts::PI {
            a += std::f32::consts::TAU;
        }
        lo = lo.min(a);
        hi = hi.max(a);
    }
    // A convex shape seen from outside spans less than pi; anything wider means the
    // point sits on or inside it, so every beam may hit.
    if hi - lo >= std::f32::consts::PI - 1e-4 {
        return Extent::FULL;
    }
    // Small angular pad so beams grazing a vertex are still tested.
    Extent { start: ref_angle + lo - 1e-4, span: hi - lo + 2e-4 }
}

/// Wraps an angle into (-pi, pi].
#[inline]
pub fn wrap_angle(a: f32) -> f32 {
    let mut a = a % std::f32::consts::TAU;
    if a > std::f32::consts::PI {
        a -= std::f32::consts::TAU;
    } else if a <= -std::f32::consts::PI {
        a += std::f32::consts::TAU;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_hits_circle_at_analytic_distance() {
        let c = Obstacle::circle(Vec2::new(5.0, 0.0), 1.0);
        let ray = Ray::new(Vec2::ZERO, Vec2::new(1.0, 0.0));
        assert!((c.cast(&ray, 10.0).unwrap() - 4.0).abs() < 1e-5);
        let miss = Ray::new(Vec2::ZERO, Vec2::new(0.0, 1.0));
        assert!(c.cast(&miss, 10.0).is_none());
    }

    #[test]
    fn extent_of_circle_matches_tangents() {
        let c = Obstacle::circle(Vec2::new(2.0, 0.0), 1.0);
        let e = c.extent_from(Vec2::ZERO);
        let half = (0.5f32).asin();
        assert!((e.start + half).abs() < 1e-5 && (e.span - 2.0 * half).abs() < 1e-5);
    }

    #[test]
    fn extent_of_segment_across_the_cut() {
        // Segment behind the origin, spanning the +-pi direction.
        let s = Obstacle::segment(Vec2::new(-2.0, 1.0), Vec2::new(-2.0, -1.0));
        let e = s.extent_from(Vec2::ZERO);
        let expect = 2.0 * (0.5f32).atan();
        assert!((e.span - expect).abs() < 1e-3, "span {}", e.span);
        // pi (straight behind) must lie inside the extent.
        let rel = wrap_angle(std::f32::consts::PI - e.start);
        let rel = if rel < 0.0 { rel + std::f32::consts::TAU } else { rel };
        assert!(rel <= e.span);
    }

    #[test]
    fn box_distance_and_moving() {
        let mut b = Obstacle::rect(Vec2::new(0.0, 0.0), Vec2::new(2.0, 2.0), 0.0);
        assert!((b.distance(Vec2::new(3.0, 0.0)) - 2.0).abs() < 1e-5);
        b.set_pose(Vec2::new(10.0, 0.0), std::f32::consts::FRAC_PI_4);
        let d = b.distance(Vec2::new(12.0, 0.0));
        assert!((d - (2.0 - 2f32.sqrt())).abs() < 1e-4, "{d}");
        assert!(b.aabb.contains(Vec2::new(11.4, 0.0)));
    }
}
