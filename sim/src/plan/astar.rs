//! A* over a clearance grid, 8-connected.
//!
//! Two queries share it: `shortest` (obstacles inflated by the robot radius, then
//! string-pulled: the near-optimal length SPL divides by) and `guide` (a cost that
//! grows as clearance shrinks, the way nav2 inflates its costmap: the path the
//! policy and DWA follow stays centred in gates and away from corners).

use super::grid::ClearanceGrid;
use super::path::Path;
use crate::geom::Vec2;
use crate::world::World;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Grid resolution of all planning (m).
pub const PLAN_RES: f32 = 0.1;

#[derive(Clone, Debug)]
pub struct Planner {
    pub grid: ClearanceGrid,
    /// Clearance a robot centre needs to be collision-free.
    pub inflation: f32,
    /// Clearance beyond which the guide cost adds nothing.
    pub preferred: f32,
}

#[derive(Copy, Clone, PartialEq)]
struct Node {
    f: f32,
    idx: u32,
}
impl Eq for Node {}
impl Ord for Node {
    fn cmp(&self, o: &Self) -> Ordering {
        o.f.partial_cmp(&self.f).unwrap_or(Ordering::Equal).then(o.idx.cmp(&self.idx))
    }
}
impl PartialOrd for Node {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

impl Planner {
    pub fn new(world: &World, robot_radius: f32) -> Planner {
        let preferred = robot_radius + 0.6;
        let grid = ClearanceGrid::new(world, PLAN_RES, preferred + 0.1);
        // A little margin over the radius, since cells are sampled at their centres.
        Planner { grid, inflation: robot_radius + 0.03, preferred }
    }

    /// Shortest collision-free path, string-pulled. `None` if unreachable.
    pub fn shortest(&self, a: Vec2, b: Vec2) -> Option<Path> {
        let cells = self.search(a, b, 0.0)?;
        Some(self.smooth(a, b, &cells))
    }

    /// Clearance-aware path for following. `None` if unreachable.
    pub fn guide(&self, a: Vec2, b: Vec2) -> Option<Path> {
        let cells = self.search(a, b, 4.0)?;
        let mut pts = vec![a];
        // Keep every third cell: the carrot lookahead smooths the rest.
        for (k, &(i, j)) in cells.iter().enumerate() {
            if k % 3 == 1 {
                pts.push(self.grid.center(i, j));
            }
        }
        pts.push(b);
        Some(Path::new(pts))
    }

    /// Geodesic grid distance (8-connected, inflated obstacles) from `a` to every cell;
    /// infinity where unreachable. One Dijkstra serves many candidate goals.
    pub fn distances_from(&self, a: Vec2) -> Vec<f32> {
        let g = &self.grid;
        let (nx, ny) = (g.nx, g.ny);
        let mut dist = vec![f32::INFINITY; nx * ny];
        let Some(start) = g.nearest_free(a, self.inflation, 0.3) else { return dist };
        let mut open = BinaryHeap::new();
        let s = (start.1 * nx + start.0) as u32;
        dist[s as usize] = 0.0;
        open.push(Node { f: 0.0, idx: s });
        while let Some(Node { f, idx }) = open.pop() {
            if f > dist[idx as usize] {
                continue;
            }
            let (ci, cj) = ((idx as usize) % nx, (idx as usize) / nx);
            for (di, dj) in [(-1i32, 0i32), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)] {
                let (ni, nj) = (ci as i32 + di, cj as i32 + dj);
                if ni < 0 || nj < 0 || ni >= nx as i32 || nj >= ny as i32 {
                    continue;
                }
                let (ni, nj) = (ni as usize, nj as usize);
                if g.at(ni, nj) < self.inflation {
                    continue;
                }
                if di != 0 && dj != 0 && (g.at(ci, nj) < self.inflation || g.at(ni, cj) < self.inflation) {
                    continue;
                }
                let step = if di != 0 && dj != 0 { std::f32::consts::SQRT_2 } else { 1.0 } * g.res;
                let t = nj * nx + ni;
                if f + step < dist[t] {
                    dist[t] = f + step;
                    open.push(Node { f: f + step, idx: t as u32 });
                }
            }
        }
        dist
    }

    fn search(&self, a: Vec2, b: Vec2, clear_weight: f32) -> Option<Vec<(usize, usize)>> {
        let g = &self.grid;
        let start = g.nearest_free(a, self.inflation, 0.3)?;
        let goal = g.nearest_free(b, self.inflation, 0.3)?;
        let (nx, ny) = (g.nx, g.ny);
        let n = nx * ny;
        let mut cost = vec![f32::INFINITY; n];
        let mut parent = vec![u32::MAX; n];
        let mut open = BinaryHeap::new();
        let idx = |i: usize, j: usize| (j * nx + i) as u32;
        let goal_idx = idx(goal.0, goal.1);
        let h = |i: usize, j: usize| {
            let dx = (i as f32 - goal.0 as f32).abs();
            let dy = (j as f32 - goal.1 as f32).abs();
            (dx.max(dy) + (std::f32::consts::SQRT_2 - 1.0) * dx.min(dy)) * g.res
        };
        let s_idx = idx(start.0, start.1);
        cost[s_idx as usize] = 0.0;
        open.push(Node { f: h(start.0, start.1), idx: s_idx });
        let span = self.preferred - self.inflation;
        while let Some(Node { f, idx: cur }) = open.pop() {
            if cur == goal_idx {
                break;
            }
            let (ci, cj) = ((cur as usize) % nx, (cur as usize) / nx);
            let c0 = cost[cur as usize];
            if f - h(ci, cj) > c0 + 1e-4 {
                continue; // stale entry
            }
            for (di, dj) in [(-1i32, 0i32), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)] {
                let (ni, nj) = (ci as i32 + di, cj as i32 + dj);
                if ni < 0 || nj < 0 || ni >= nx as i32 || nj >= ny as i32 {
                    continue;
                }
                let (ni, nj) = (ni as usize, nj as usize);
                let clear = g.at(ni, nj);
                let target = idx(ni, nj);
                if clear < self.inflation && target != goal_idx {
                    continue;
                }
                // Diagonal moves may not cut between two blocked cells.
                if di != 0 && dj != 0 && (g.at(ci, nj) < self.inflation || g.at(ni, cj) < self.inflation) {
                    continue;
                }
                let step = if di != 0 && dj != 0 { std::f32::consts::SQRT_2 } else { 1.0 } * g.res;
                let penalty = if clear_weight > 0.0 { clear_weight * ((self.preferred - clear) / span).clamp(0.0, 1.0).powi(2) } else { 0.0 };
                let nc = c0 + step * (1.0 + penalty);
                if nc < cost[target as usize] {
                    cost[target as usize] = nc;
                    parent[target as usize] = cur;
                    open.push(Node { f: nc + h(ni, nj), idx: target });
                }
            }
        }
        if parent[goal_idx as usize] == u32::MAX && goal_idx != s_idx {
            return None;
        }
        let mut cells = vec![];
        let mut c = goal_idx;
        while c != u32::MAX {
            cells.push(((c as usize) % nx, (c as usize) / nx));
            if c == s_idx {
                break;
            }
            c = parent[c as usize];
        }
        cells.reverse();
        Some(cells)
    }

    /// Greedy string pulling: from each anchor, jump to the farthest visible cell.
    fn smooth(&self, a: Vec2, b: Vec2, cells: &[(usize, usize)]) -> Path {
        let mut pts: Vec<Vec2> = Vec::with_capacity(cells.len() + 2);
        pts.push(a);
        pts.extend(cells.iter().map(|&(i, j)| self.grid.center(i, j)));
        pts.push(b);
        let clear = self.inflation - 0.5 * self.grid.res;
        let mut out = vec![a];
        let mut anchor = 0;
        while anchor < pts.len() - 1 {
            let mut next = anchor + 1;
            // Advance while the view stays clear: linear in the path length, and the
            // cells already follow the optimal grid path, so little is lost.
            while next + 1 < pts.len() && self.grid.segment_clear(pts[anchor], pts[next + 1], clear) {
                next += 1;
            }
            out.push(pts[next]);
            anchor = next;
        }
        Path::new(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::{Obstacle, Rect};

    #[test]
    fn open_world_path_is_straight() {
        let w = World::new(Rect::new(Vec2::ZERO, Vec2::splat(10.0)), vec![]);
        let p = Planner::new(&w, 0.2);
        let path = p.shortest(Vec2::new(1.0, 1.0), Vec2::new(9.0, 7.0)).unwrap();
        let straight = (Vec2::new(8.0, 6.0)).length();
        assert!((path.length() - straight).abs() < 0.05, "{} vs {}", path.length(), straight);
    }

    #[test]
    fn wall_with_gap_forces_detour_and_blocked_is_none() {
        // Wall x = 5 from y = 0 to 8 with the gap above; the detour runs through the gap.
        let wall = Obstacle::segment(Vec2::new(5.0, 0.0), Vec2::new(5.0, 8.0));
        let w = World::new(Rect::new(Vec2::ZERO, Vec2::splat(10.0)), vec![wall]);
        let p = Planner::new(&w, 0.2);
        let (a, b) = (Vec2::new(2.0, 2.0), Vec2::new(8.0, 2.0));
        let path = p.shortest(a, b).unwrap();
        let ideal = 2.0 * ((3.0f32).powi(2) + (6.0f32 + 0.23).powi(2)).sqrt();
        assert!(path.length() > 12.0 && path.length() < ideal + 0.3, "{}", path.length());
        assert!(p.guide(a, b).unwrap().length() >= path.length() - 1e-3);
        let closed = World::new(Rect::new(Vec2::ZERO, Vec2::splat(10.0)),
            vec![Obstacle::segment(Vec2::new(5.0, 0.0), Vec2::new(5.0, 10.0))]);
        assert!(Planner::new(&closed, 0.2).shortest(a, b).is_none());
    }
}
