//! Whether a straight line from the robot is clear, judged from its scan alone: the
//! rule a robot without a map applies to its carrot (`navrl robot --ros`), and the one
//! the simulator applies for policies trained with `arch.obs.goal = "scan_carrot"`.
//! Unlike the map rule (`ClearanceGrid::segment_clear`, static geometry only), every
//! return counts, units included.

use crate::geom::Vec2;

/// A scan as `sensor_msgs/LaserScan` lays it out, angles relative to the heading.
#[derive(Clone, Copy, Debug)]
pub struct Beams<'a> {
    pub angle_min: f32,
    pub angle_increment: f32,
    pub range_min: f32,
    pub range_max: f32,
    pub ranges: &'a [f32],
}

impl<'a> From<&'a crate::lidar::LaserScan> for Beams<'a> {
    fn from(s: &'a crate::lidar::LaserScan) -> Self {
        Beams { angle_min: s.angle_min, angle_increment: s.angle_increment, range_min: s.range_min, range_max: s.range_max, ranges: &s.ranges }
    }
}

/// Whether the segment from the robot at `pose` (x, y, heading) to `c` keeps
/// `clearance` from every return. A NaN or too-close reading counts as a return at
/// `range_min` (REP 117: blocked, never free); beyond `range_max` nothing was seen.
pub fn scan_clear(scan: Beams, pose: [f32; 3], c: Vec2, clearance: f32) -> bool {
    let (s, co) = pose[2].sin_cos();
    let d = Vec2::new(c.x - pose[0], c.y - pose[1]);
    let local = Vec2::new(co * d.x + s * d.y, -s * d.x + co * d.y);
    let l2 = local.length_squared();
    for (i, &r) in scan.ranges.iter().enumerate() {
        let r = if r > scan.range_max || r == f32::INFINITY {
            continue;
        } else if r >= scan.range_min {
            r
        } else {
            scan.range_min
        };
        let a = scan.angle_min + scan.angle_increment * i as f32;
        let q = Vec2::new(r * a.cos(), r * a.sin());
        let t = if l2 > 0.0 { (q.dot(local) / l2).clamp(0.0, 1.0) } else { 0.0 };
        if (q - local * t).length() < clearance {
            return false;
        }
    }
    true
}
