//! Per-cell clearance over a world, the input of every planning query.

use crate::geom::Vec2;
use crate::world::World;

/// Distance to the nearest static obstacle at each cell centre, capped.
#[derive(Clone, Debug)]
pub struct ClearanceGrid {
    pub origin: Vec2,
    pub res: f32,
    pub nx: usize,
    pub ny: usize,
    pub clearance: Vec<f32>,
}

impl ClearanceGrid {
    /// Samples `world.clearance` at every cell centre (cap keeps it cheap).
    pub fn new(world: &World, res: f32, cap: f32) -> ClearanceGrid {
        let size = world.bounds.size();
        let nx = (size.x / res).ceil() as usize;
        let ny = (size.y / res).ceil() as usize;
        let origin = world.bounds.min;
        let mut clearance = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                let p = origin + Vec2::new((i as f32 + 0.5) * res, (j as f32 + 0.5) * res);
                clearance.push(world.clearance(p, cap));
            }
        }
        ClearanceGrid { origin, res, nx, ny, clearance }
    }

    pub fn cell_of(&self, p: Vec2) -> Option<(usize, usize)> {
        let q = (p - self.origin) / self.res;
        if q.x < 0.0 || q.y < 0.0 {
            return None;
        }
        let (i, j) = (q.x as usize, q.y as usize);
        (i < self.nx && j < self.ny).then_some((i, j))
    }

    pub fn center(&self, i: usize, j: usize) -> Vec2 {
        self.origin + Vec2::new((i as f32 + 0.5) * self.res, (j as f32 + 0.5) * self.res)
    }

    #[inline]
    pub fn at(&self, i: usize, j: usize) -> f32 {
        self.clearance[j * self.nx + i]
    }

    /// Clearance at the cell holding `p` (0 outside the grid).
    pub fn at_point(&self, p: Vec2) -> f32 {
        self.cell_of(p).map(|(i, j)| self.at(i, j)).unwrap_or(0.0)
    }

    /// Whether the straight segment a-b keeps at least `min_clear` everywhere
    /// (sampled at half a cell).
    pub fn segment_clear(&self, a: Vec2, b: Vec2, min_clear: f32) -> bool {
        let len = (b - a).length();
        let n = (len / (0.5 * self.res)).ceil().max(1.0) as usize;
        (0..=n).all(|k| self.at_point(a + (b - a) * (k as f32 / n as f32)) >= min_clear)
    }

    /// Nearest cell within `radius` metres of `p` whose clearance is at least `min_clear`.
    pub fn nearest_free(&self, p: Vec2, min_clear: f32, radius: f32) -> Option<(usize, usize)> {
        let (ci, cj) = self.cell_of(p)?;
        if self.at(ci, cj) >= min_clear {
            return Some((ci, cj));
        }
        let r = (radius / self.res).ceil() as isize;
        let mut best: Option<((usize, usize), f32)> = None;
        for dj in -r..=r {
            for di in -r..=r {
                let (i, j) = (ci as isize + di, cj as isize + dj);
                if i < 0 || j < 0 || i >= self.nx as isize || j >= self.ny as isize {
                    continue;
                }
                let (i, j) = (i as usize, j as usize);
                let d = (self.center(i, j) - p).length();
                if d <= radius && self.at(i, j) >= min_clear && best.is_none_or(|(_, bd)| d < bd) {
                    best = Some(((i, j), d));
                }
            }
        }
        best.map(|(c, _)| c)
    }
}
