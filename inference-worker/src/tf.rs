//! A planar transform tree, as `/tf` and `/tf_static` describe it: the newest
//! transform of each child frame in its parent. A ground robot needs x, y and yaw.
//!
//! `lookup(target, source)` walks both frames up to their common root, so a plan in
//! `map` and odometry in `odom` meet through `map -> odom` (from AMCL or SLAM) without
//! the tree being declared anywhere.

use std::collections::HashMap;

/// A rigid planar transform: a point in the child frame maps to `R(yaw) p + t` in the parent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tf2 {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl Default for Tf2 {
    fn default() -> Self {
        Tf2::IDENTITY
    }
}

impl Tf2 {
    pub const IDENTITY: Tf2 = Tf2 { x: 0.0, y: 0.0, yaw: 0.0 };

    /// `self * other`: first `other`, then `self`.
    pub fn compose(&self, o: &Tf2) -> Tf2 {
        let (s, c) = self.yaw.sin_cos();
        Tf2 { x: self.x + c * o.x - s * o.y, y: self.y + s * o.x + c * o.y, yaw: wrap(self.yaw + o.yaw) }
    }

    pub fn inverse(&self) -> Tf2 {
        let (s, c) = self.yaw.sin_cos();
        Tf2 { x: -(c * self.x + s * self.y), y: s * self.x - c * self.y, yaw: wrap(-self.yaw) }
    }

    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw.sin_cos();
        [self.x + c * p[0] - s * p[1], self.y + s * p[0] + c * p[1]]
    }
}

fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let a = a % t;
    if a > std::f64::consts::PI {
        a - t
    } else if a <= -std::f64::consts::PI {
        a + t
    } else {
        a
    }
}

#[derive(Clone, Debug)]
struct Edge {
    parent: String,
    tf: Tf2,
    stamp_ns: u64,
    fixed: bool,
}

/// Most frames kept: a robot has tens; a flood of fresh names must not grow memory.
pub const MAX_FRAMES: usize = 512;
/// Longest chain walked (a cycle sent by a hostile peer ends here).
const MAX_DEPTH: usize = 64;

#[derive(Clone, Debug, Default)]
pub struct TfBuffer {
    edges: HashMap<String, Edge>,
}

impl TfBuffer {
    /// Records `child` in `parent`; false when refused (a self loop or a full buffer).
    pub fn insert(&mut self, parent: &str, child: &str, tf: Tf2, stamp_ns: u64, fixed: bool) -> bool {
        if parent == child || parent.is_empty() || child.is_empty() {
            return false;
        }
        if !self.edges.contains_key(child) && self.edges.len() >= MAX_FRAMES {
            return false;
        }
        // The newest arrival wins (Zenoh keeps one publisher's order): a transform
        // stamped in the future is replaced by the next real one, not kept.
        self.edges.insert(child.to_string(), Edge { parent: parent.to_string(), tf, stamp_ns, fixed });
        true
    }

    /// Walks up from `frame`: each ancestor with the transform of `frame` in it.
    fn ancestors(&self, frame: &str) -> Result<Vec<(String, Tf2, Option<(&Edge, String)>)>, String> {
        let mut out = vec![(frame.to_string(), Tf2::IDENTITY, None)];
        let mut t = Tf2::IDENTITY;
        let mut f = frame.to_string();
        for _ in 0..MAX_DEPTH {
            let Some(e) = self.edges.get(&f) else { return Ok(out) };
            t = e.tf.compose(&t);
            out.push((e.parent.clone(), t, Some((e, f.clone()))));
            f = e.parent.clone();
        }
        Err(format!("frame `{frame}` is more than {MAX_DEPTH} transforms from a root (a cycle?)"))
    }

    /// The transform taking coordinates in `source` to coordinates in `target`, through
    /// their nearest common ancestor; a dynamic transform on the way older than
    /// `stale_ns` (against `now_ns`) is refused by name.
    pub fn lookup(&self, target: &str, source: &str, now_ns: u64, stale_ns: u64) -> Result<Tf2, String> {
        if target == source {
            return Ok(Tf2::IDENTITY);
        }
        let up_s = self.ancestors(source)?;
        let up_t = self.ancestors(target)?;
        let Some((js, jt)) = up_t.iter().enumerate().find_map(|(jt, (f, _, _))| up_s.iter().position(|(g, _, _)| g == f).map(|js| (js, jt))) else {
            let (rs, rt) = (&up_s.last().unwrap().0, &up_t.last().unwrap().0);
            return Err(format!("frames `{target}` and `{source}` are not connected in TF (roots `{rt}` and `{rs}`)"));
        };
        for (_, _, e) in up_s[..=js].iter().chain(&up_t[..=jt]) {
            if let Some((e, child)) = e {
                if !e.fixed && now_ns.saturating_sub(e.stamp_ns) > stale_ns {
                    return Err(format!("transform {} -> {child} is {} ms old", e.parent, now_ns.saturating_sub(e.stamp_ns) / 1_000_000));
                }
            }
        }
        Ok(up_t[jt].1.inverse().compose(&up_s[js].1))
    }

    pub fn len(&self) -> usize {
        self.edges.len()
    }

    pub fn is_empty(&self) -> bool {
        self.edges.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Tf2, b: Tf2) -> bool {
        (a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9 && (a.yaw - b.yaw).abs() < 1e-9
    }

    #[test]
    fn compose_and_invert() {
        let a = Tf2 { x: 1.0, y: 2.0, yaw: 0.5 };
        assert!(close(a.compose(&a.inverse()), Tf2::IDENTITY));
        let p = a.apply([1.0, 0.0]);
        assert!((p[0] - (1.0 + 0.5f64.cos())).abs() < 1e-12 && (p[1] - (2.0 + 0.5f64.sin())).abs() < 1e-12);
    }

    #[test]
    fn map_odom_base_chain() {
        let mut b = TfBuffer::default();
        let map_odom = Tf2 { x: 1.0, y: -2.0, yaw: 0.3 };
        let odom_base = Tf2 { x: 4.0, y: 1.0, yaw: -1.0 };
        assert!(b.insert("map", "odom", map_odom, 100, false));
        assert!(b.insert("odom", "base_link", odom_base, 100, false));
        assert!(b.insert("base_link", "laser", Tf2 { x: 0.1, y: 0.0, yaw: 3.14 }, 0, true));
        let got = b.lookup("map", "base_link", 200, 1_000).unwrap();
        assert!(close(got, map_odom.compose(&odom_base)));
        // And the other way round.
        assert!(close(b.lookup("base_link", "map", 200, 1_000).unwrap(), map_odom.compose(&odom_base).inverse()));
        // Stale dynamic edges are refused by name; static ones never go stale.
        let e = b.lookup("map", "base_link", 10_000, 1_000).unwrap_err();
        assert!(e.contains("ms old"), "{e}");
        assert!(b.lookup("base_link", "laser", u64::MAX, 1).is_ok());
        assert!(b.lookup("map", "elsewhere", 200, 1_000).unwrap_err().contains("not connected"));
    }

    #[test]
    fn hostile_trees_are_bounded() {
        let mut b = TfBuffer::default();
        assert!(!b.insert("a", "a", Tf2::IDENTITY, 0, false));
        b.insert("a", "b", Tf2::IDENTITY, 0, true);
        b.insert("b", "a", Tf2::IDENTITY, 0, true);
        assert!(b.lookup("x", "a", 0, 1).unwrap_err().contains("cycle"));
        for i in 0..2 * MAX_FRAMES {
            b.insert("root", &format!("f{i}"), Tf2::IDENTITY, 0, false);
        }
        assert_eq!(b.len(), MAX_FRAMES);
    }
}
