//! The static world: bounds plus obstacles, with a uniform-grid index so that
//! distance and lidar queries only look at nearby shapes (ROS maps hold thousands).

use crate::geom::{Obstacle, Rect, Vec2};

/// Static geometry of a world.
#[derive(Clone, Debug)]
pub struct World {
    /// Region the robot must stay in; leaving it counts as a collision.
    pub bounds: Rect,
    pub obstacles: Vec<Obstacle>,
    index: GridIndex,
}

/// Buckets obstacles by the grid cells their bounds overlap (CSR layout).
#[derive(Clone, Debug)]
struct GridIndex {
    origin: Vec2,
    cell: f32,
    nx: usize,
    ny: usize,
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl GridIndex {
    fn build(bounds: Rect, obstacles: &[Obstacle], cell: f32) -> GridIndex {
        let span = bounds.size();
        let nx = ((span.x / cell).ceil() as usize).max(1);
        let ny = ((span.y / cell).ceil() as usize).max(1);
        let mut buckets: Vec<Vec<u32>> = vec![Vec::new(); nx * ny];
        let mut g = GridIndex { origin: bounds.min, cell, nx, ny, starts: Vec::new(), items: Vec::new() };
        for (i, o) in obstacles.iter().enumerate() {
            let (x0, y0, x1, y1) = g.cell_range(&o.aabb);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    buckets[y * nx + x].push(i as u32);
                }
            }
        }
        g.starts.reserve(nx * ny + 1);
        for b in &buckets {
            g.starts.push(g.items.len() as u32);
            g.items.extend_from_slice(b);
        }
        g.starts.push(g.items.len() as u32);
        g
    }

    fn cell_range(&self, r: &Rect) -> (usize, usize, usize, usize) {
        let clamp = |v: f32, n: usize| -> usize { (v.floor().max(0.0) as usize).min(n - 1) };
        let a = (r.min - self.origin) / self.cell;
        let b = (r.max - self.origin) / self.cell;
        (clamp(a.x, self.nx), clamp(a.y, self.ny), clamp(b.x, self.nx), clamp(b.y, self.ny))
    }

    fn cell_items(&self, x: usize, y: usize) -> &[u32] {
        let c = y * self.nx + x;
        &self.items[self.starts[c] as usize..self.starts[c + 1] as usize]
    }
}

/// Reusable de-duplication marks for queries that visit several cells.
#[derive(Clone, Debug, Default)]
pub struct QueryScratch {
    stamp: u32,
    marks: Vec<u32>,
    pub hits: Vec<u32>,
}

impl World {
    /// Builds a world; `cell` is the index resolution in metres (1 m suits most maps).
    pub fn new(bounds: Rect, obstacles: Vec<Obstacle>) -> World {
        let cell = 1.0;
        let index = GridIndex::build(bounds, &obstacles, cell);
        World { bounds, obstacles, index }
    }

    /// Obstacles whose bounds overlap `r`, each once, into `scratch.hits`.
    pub fn query_rect(&self, r: &Rect, scratch: &mut QueryScratch) {
        scratch.hits.clear();
        if scratch.marks.len() != self.obstacles.len() {
            scratch.marks = vec![0; self.obstacles.len()];
            scratch.stamp = 0;
        }
        scratch.stamp = scratch.stamp.wrapping_add(1);
        if scratch.stamp == 0 {
            scratch.marks.iter_mut().for_each(|m| *m = 0);
            scratch.stamp = 1;
        }
        let (x0, y0, x1, y1) = self.index.cell_range(r);
        for y in y0..=y1 {
            for x in x0..=x1 {
                for &i in self.index.cell_items(x, y) {
                    let m = &mut scratch.marks[i as usize];
                    if *m != scratch.stamp && self.obstacles[i as usize].aabb.intersects(r) {
                        *m = scratch.stamp;
                        scratch.hits.push(i);
                    }
                }
            }
        }
    }

    /// Distance from `p` to the nearest static obstacle or the bounds, capped at `cap`.
    pub fn clearance(&self, p: Vec2, cap: f32) -> f32 {
        let b = &self.bounds;
        let mut best = (p.x - b.min.x).min(b.max.x - p.x).min(p.y - b.min.y).min(b.max.y - p.y).max(0.0).min(cap);
        let r = Rect::new(p - Vec2::splat(best), p + Vec2::splat(best));
        let (x0, y0, x1, y1) = self.index.cell_range(&r);
        for y in y0..=y1 {
            for x in x0..=x1 {
                for &i in self.index.cell_items(x, y) {
                    let o = &self.obstacles[i as usize];
                    if aabb_distance(&o.aabb, p) < best {
                        best = best.min(o.distance(p));
                    }
                }
            }
        }
        best
    }

    /// Whether a disc of radius `r` at `p` overlaps static geometry or leaves the bounds.
    pub fn disc_collides(&self, p: Vec2, r: f32) -> bool {
        if !self.bounds.contains_disc(p, r) {
            return true;
        }
        let q = Rect::new(p - Vec2::splat(r), p + Vec2::splat(r));
        let (x0, y0, x1, y1) = self.index.cell_range(&q);
        for y in y0..=y1 {
            for x in x0..=x1 {
                for &i in self.index.cell_items(x, y) {
                    let o = &self.obstacles[i as usize];
                    if o.aabb.inflate(r).contains(p) && o.distance(p) < r {
                        return true;
                    }
                }
            }
        }
        false
    }

    /// Whether a shape overlaps static geometry or leaves the bounds (moving boxes).
    pub fn obstacle_collides(&self, shape: &Obstacle, scratch: &mut QueryScratch) -> bool {
        let a = &shape.aabb;
        if a.min.x < self.bounds.min.x || a.min.y < self.bounds.min.y || a.max.x > self.bounds.max.x || a.max.y > self.bounds.max.y {
            return true;
        }
        self.query_rect(a, scratch);
        scratch.hits.iter().any(|&i| {
            let o = &self.obstacles[i as usize];
            parry2d::query::intersection_test(&o.pose, o.shape(), &shape.pose, shape.shape())
                .map(|r| r.intersecting)
                .unwrap_or(true)
        })
    }
}

/// Distance from `p` to an axis-aligned box (0 inside): a cheap lower bound.
#[inline]
pub fn aabb_distance(r: &Rect, p: Vec2) -> f32 {
    let dx = (r.min.x - p.x).max(0.0).max(p.x - r.max.x);
    let dy = (r.min.y - p.y).max(0.0).max(p.y - r.max.y);
    (dx * dx + dy * dy).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world() -> World {
        World::new(
            Rect::new(Vec2::ZERO, Vec2::new(10.0, 10.0)),
            vec![
                Obstacle::circle(Vec2::new(5.0, 5.0), 1.0),
                Obstacle::rect(Vec2::new(2.0, 8.0), Vec2::new(2.0, 1.0), 0.0),
                Obstacle::segment(Vec2::new(7.0, 1.0), Vec2::new(9.0, 1.0)),
            ],
        )
    }

    #[test]
    fn clearance_is_distance_to_nearest() {
        let w = world();
        assert!((w.clearance(Vec2::new(5.0, 3.0), 5.0) - 1.0).abs() < 1e-5);
        assert!((w.clearance(Vec2::new(8.0, 2.0), 5.0) - 1.0).abs() < 1e-5);
        // Near the boundary wall.
        assert!((w.clearance(Vec2::new(0.3, 4.0), 5.0) - 0.3).abs() < 1e-5);
        assert!(w.clearance(Vec2::new(5.0, 5.0), 5.0) == 0.0);
    }

    #[test]
    fn disc_collision() {
        let w = world();
        assert!(w.disc_collides(Vec2::new(5.0, 3.9), 0.2));
        assert!(!w.disc_collides(Vec2::new(5.0, 3.7), 0.2));
        assert!(w.disc_collides(Vec2::new(8.0, 1.1), 0.2));
        assert!(w.disc_collides(Vec2::new(0.1, 5.0), 0.2));
        assert!(!w.disc_collides(Vec2::new(8.0, 1.3), 0.2));
    }

    #[test]
    fn box_collision_against_statics() {
        let w = world();
        let mut s = QueryScratch::default();
        let near = Obstacle::rect(Vec2::new(5.0, 3.5), Vec2::new(1.0, 1.2), 0.0);
        assert!(w.obstacle_collides(&near, &mut s));
        let far = Obstacle::rect(Vec2::new(5.0, 2.5), Vec2::new(1.0, 1.0), 0.0);
        assert!(!w.obstacle_collides(&far, &mut s));
    }
}
