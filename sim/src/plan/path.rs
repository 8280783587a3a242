//! Polylines with arc-length bookkeeping.

use crate::geom::Vec2;

/// A polyline path with cumulative arc lengths.
#[derive(Clone, Debug, PartialEq)]
pub struct Path {
    pub points: Vec<Vec2>,
    /// `cum[i]` is the arc length from `points[0]` to `points[i]`.
    pub cum: Vec<f32>,
}

impl Path {
    pub fn new(points: Vec<Vec2>) -> Path {
        let mut cum = Vec::with_capacity(points.len());
        let mut acc = 0.0;
        for (i, p) in points.iter().enumerate() {
            if i > 0 {
                acc += (*p - points[i - 1]).length();
            }
            cum.push(acc);
        }
        Path { points, cum }
    }

    pub fn length(&self) -> f32 {
        *self.cum.last().unwrap_or(&0.0)
    }

    /// Point at arc length `s` (clamped to the ends).
    pub fn point_at(&self, s: f32) -> Vec2 {
        if self.points.len() == 1 || s <= 0.0 {
            return self.points[0];
        }
        if s >= self.length() {
            return *self.points.last().unwrap();
        }
        let k = self.cum.partition_point(|&c| c <= s).clamp(1, self.points.len() - 1);
        let (a, b) = (self.points[k - 1], self.points[k]);
        let seg = self.cum[k] - self.cum[k - 1];
        if seg <= 0.0 {
            return b;
        }
        a + (b - a) * ((s - self.cum[k - 1]) / seg)
    }

    /// The part of the path from arc length `s` on (the whole path for `s <= 0`).
    pub fn suffix(&self, s: f32) -> Path {
        if s <= 0.0 || self.points.len() < 2 {
            return self.clone();
        }
        // At most len: every vertex from here on lies beyond `s`.
        let k = self.cum.partition_point(|&c| c <= s);
        let mut points = Vec::with_capacity(self.points.len() - k + 1);
        points.push(self.point_at(s));
        points.extend_from_slice(&self.points[k..]);
        Path::new(points)
    }

    /// Projects `p` onto the segments `[from, to)`: returns (arc length, distance, segment).
    pub fn project_range(&self, p: Vec2, from: usize, to: usize) -> (f32, f32, usize) {
        if self.points.len() == 1 {
            return (0.0, (p - self.points[0]).length(), 0);
        }
        let mut best = (0.0, f32::INFINITY, from);
        for k in from.max(1)..to.min(self.points.len()) {
            let (a, b) = (self.points[k - 1], self.points[k]);
            let ab = b - a;
            let l2 = ab.length_squared();
            let t = if l2 > 0.0 { ((p - a).dot(ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
            let q = a + ab * t;
            let d = (p - q).length();
            if d < best.1 {
                best = (self.cum[k - 1] + t * (self.cum[k] - self.cum[k - 1]), d, k);
            }
        }
        best
    }

    /// Projects `p` onto the whole path.
    pub fn project(&self, p: Vec2) -> (f32, f32, usize) {
        self.project_range(p, 1, self.points.len())
    }
}

/// Follows a robot along a path: a projection that only moves forward (within a
/// window), the carrot `lookahead` metres ahead, and the remaining distance.
#[derive(Clone, Debug, PartialEq)]
pub struct PathTracker {
    pub s: f32,
    pub offset: f32,
    seg: usize,
}

impl PathTracker {
    pub fn new(path: &Path, p: Vec2) -> PathTracker {
        let (s, offset, seg) = path.project(p);
        PathTracker { s, offset, seg }
    }

    /// Re-projects `p`, searching a few segments back and ahead of the last match.
    pub fn update(&mut self, path: &Path, p: Vec2) {
        let from = self.seg.saturating_sub(3).max(1);
        let to = (self.seg + 40).min(path.points.len());
        let (s, offset, seg) = path.project_range(p, from, to);
        self.s = s;
        self.offset = offset;
        self.seg = seg;
    }

    /// Remaining distance to the end: arc length left plus the lateral offset.
    pub fn remaining(&self, path: &Path) -> f32 {
        (path.length() - self.s).max(0.0) + self.offset
    }

    pub fn carrot(&self, path: &Path, lookahead: f32) -> Vec2 {
        path.point_at(self.s + lookahead)
    }

    /// Pure pursuit with visibility: the farthest carrot at most `lookahead` ahead for
    /// which `clear(carrot)` holds (the straight line to it is free), stepping back
    /// 0.25 m at a time to 0.3 m at least. The simulator tests the line against the
    /// static map, the robot against its scan.
    pub fn visible_carrot(&self, path: &Path, lookahead: f32, clear: impl Fn(Vec2) -> bool) -> Vec2 {
        let mut ahead = lookahead;
        while ahead > 0.3 {
            let c = self.carrot(path, ahead);
            if clear(c) {
                return c;
            }
            ahead -= 0.25;
        }
        self.carrot(path, ahead.max(0.3))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_and_carrot() {
        let p = Path::new(vec![Vec2::new(0.0, 0.0), Vec2::new(4.0, 0.0), Vec2::new(4.0, 3.0)]);
        assert_eq!(p.length(), 7.0);
        let (s, d, _) = p.project(Vec2::new(2.0, 1.0));
        assert!((s - 2.0).abs() < 1e-6 && (d - 1.0).abs() < 1e-6);
        let mut t = PathTracker::new(&p, Vec2::new(3.9, 0.5));
        // Nearest is the second segment at (4, 0.5), s = 4.5; the carrot is 1 m further.
        assert!((t.carrot(&p, 1.0) - Vec2::new(4.0, 1.5)).length() < 1e-5);
        t.update(&p, Vec2::new(4.2, 2.0));
        assert!((t.remaining(&p) - (1.0 + 0.2)).abs() < 1e-5);
        assert_eq!(p.point_at(100.0), Vec2::new(4.0, 3.0));
    }
}
