//! What the robot's sensors and planner say, checked and bounded before anything
//! uses it: a malformed message is refused with its reason, counted, and stops the
//! robot for that period; nothing from the wire reaches the decision unchecked.
//!
//! The robot's clock is ROS time from the messages: the stamp of the newest
//! odometry received (the robot's state estimate), plus the local time elapsed since
//! it arrived. A scan stamped more than `stale_ms` behind it is stale, whatever this
//! machine's own clock says. The newest arrival sets it, not the largest stamp: one
//! message stamped in the future cannot make every later scan look stale.

use crate::config::RobotConfig;
use crate::tf::{Tf2, TfBuffer};
use navrl_proto::SensorFrame;
use navrl_ros2::msg::{LaserScan, Odometry, Path, PoseStamped, TfMessage};
use std::collections::BTreeMap;
use std::time::Instant;

/// A scan, as the features read it (angles in the robot's frame).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scan {
    pub angle_min: f32,
    pub angle_increment: f32,
    pub range_min: f32,
    pub range_max: f32,
    pub ranges: Vec<f32>,
    pub frame: String,
    pub stamp_ns: u64,
}

/// Odometry: pose in `frame`, velocity of the body.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Odom {
    pub pose: Tf2,
    pub v: f32,
    pub w: f32,
    pub frame: String,
    pub stamp_ns: u64,
}

/// A path to follow, in `frame`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Plan {
    pub frame: String,
    pub points: Vec<[f64; 2]>,
    /// Built from a goal pose (a straight line from where the robot was), not a planner.
    pub straight: bool,
}

fn bad(what: &str, reason: impl Into<String>) -> String {
    format!("{what}: {}", reason.into())
}

/// Positions beyond this are not from a robot's map (m).
const FAR: f64 = 1e6;

fn finite_xy(what: &str, x: f64, y: f64) -> Result<(), String> {
    if !(x.is_finite() && y.is_finite()) {
        return Err(bad(what, "position is not finite"));
    }
    if x.abs() > FAR || y.abs() > FAR {
        return Err(bad(what, format!("position ({x:.3e}, {y:.3e}) is beyond {FAR:e} m")));
    }
    Ok(())
}

fn check_frame(what: &str, f: &str) -> Result<(), String> {
    if f.len() > 256 {
        return Err(bad(what, format!("frame id of {} bytes", f.len())));
    }
    Ok(())
}

impl Scan {
    /// The scan as the simulator's geometry reads it (`sim::plan::sight::Beams`).
    pub fn beams(&self) -> navrl_sim::plan::sight::Beams<'_> {
        navrl_sim::plan::sight::Beams { angle_min: self.angle_min, angle_increment: self.angle_increment, range_min: self.range_min, range_max: self.range_max, ranges: &self.ranges }
    }

    pub fn from_ros(m: &LaserScan, cfg: &RobotConfig) -> Result<Scan, String> {
        check_frame("scan", &m.header.frame_id)?;
        let n = m.ranges.len();
        if n == 0 || n > cfg.max_beams {
            return Err(bad("scan", format!("{n} ranges (accepted: 1..={})", cfg.max_beams)));
        }
        Scan::checked(m.angle_min, m.angle_increment, m.range_min, m.range_max, n)?;
        Ok(Scan { angle_min: m.angle_min, angle_increment: m.angle_increment, range_min: m.range_min, range_max: m.range_max, ranges: m.ranges.clone(), frame: m.header.frame_id.clone(), stamp_ns: m.header.stamp.as_nanos() })
    }

    /// Angles and limits a scan must have before its beams mean anything.
    fn checked(angle_min: f32, inc: f32, range_min: f32, range_max: f32, n: usize) -> Result<(), String> {
        let tau = std::f32::consts::TAU;
        if !(angle_min.is_finite() && angle_min.abs() <= 2.0 * tau) {
            return Err(bad("scan", format!("angle_min {angle_min} is not an angle in [-4 pi, 4 pi]")));
        }
        if !(inc.is_finite() && inc.abs() * (n.max(2) - 1) as f32 <= tau + 1e-3) {
            return Err(bad("scan", format!("angle_increment {inc} over {n} beams spans more than a turn")));
        }
        if !(range_min.is_finite() && range_max.is_finite() && range_min >= 0.0 && range_max > range_min && range_max <= 1e4) {
            return Err(bad("scan", format!("range limits [{range_min}, {range_max}] are not 0 <= min < max <= 1e4")));
        }
        Ok(())
    }
}

impl Odom {
    pub fn from_ros(m: &Odometry) -> Result<Odom, String> {
        check_frame("odometry", &m.header.frame_id)?;
        let p = &m.pose.pose;
        finite_xy("odometry", p.position.x, p.position.y)?;
        let yaw = p.orientation.yaw().ok_or_else(|| bad("odometry", "orientation is not a rotation"))?;
        let (v, w) = (m.twist.twist.linear.x, m.twist.twist.angular.z);
        if !(v.is_finite() && w.is_finite() && v.abs() < 100.0 && w.abs() < 100.0) {
            return Err(bad("odometry", format!("twist ({v}, {w}) is not a robot's velocity")));
        }
        Ok(Odom { pose: Tf2 { x: p.position.x, y: p.position.y, yaw }, v: v as f32, w: w as f32, frame: m.header.frame_id.clone(), stamp_ns: m.header.stamp.as_nanos() })
    }
}

impl Plan {
    pub fn from_ros(m: &Path, cfg: &RobotConfig) -> Result<Plan, String> {
        check_frame("plan", &m.header.frame_id)?;
        let n = m.poses.len();
        if n == 0 || n > cfg.max_plan_poses {
            return Err(bad("plan", format!("{n} poses (accepted: 1..={})", cfg.max_plan_poses)));
        }
        let mut points = Vec::with_capacity(n);
        for (i, p) in m.poses.iter().enumerate() {
            finite_xy(&format!("plan pose {i}"), p.pose.position.x, p.pose.position.y)?;
            points.push([p.pose.position.x, p.pose.position.y]);
        }
        Ok(Plan { frame: m.header.frame_id.clone(), points, straight: false })
    }

    /// A goal pose: the target of a straight path, drawn once the robot's position in
    /// the goal's frame is known.
    pub fn goal_from_ros(m: &PoseStamped) -> Result<(String, [f64; 2]), String> {
        check_frame("goal", &m.header.frame_id)?;
        finite_xy("goal", m.pose.position.x, m.pose.position.y)?;
        Ok((m.header.frame_id.clone(), [m.pose.position.x, m.pose.position.y]))
    }

    /// The end of the path.
    pub fn target(&self) -> [f64; 2] {
        *self.points.last().expect("plans hold at least one point")
    }
}

/// Checks a TF message: every transform finite and named; (parent, child, transform, stamp).
pub fn transforms_from_ros(m: &TfMessage, cfg: &RobotConfig) -> Result<Vec<(String, String, Tf2, u64)>, String> {
    if m.transforms.len() > cfg.max_transforms {
        return Err(bad("tf", format!("{} transforms (accepted: up to {})", m.transforms.len(), cfg.max_transforms)));
    }
    let mut out = Vec::with_capacity(m.transforms.len());
    for t in &m.transforms {
        check_frame("tf", &t.header.frame_id)?;
        check_frame("tf", &t.child_frame_id)?;
        if t.header.frame_id.is_empty() || t.child_frame_id.is_empty() || t.header.frame_id == t.child_frame_id {
            return Err(bad("tf", format!("transform `{}` -> `{}` needs two different frame ids", t.header.frame_id, t.child_frame_id)));
        }
        let tr = &t.transform.translation;
        finite_xy("tf", tr.x, tr.y)?;
        let yaw = t.transform.rotation.yaw().ok_or_else(|| bad("tf", "rotation is not a rotation"))?;
        out.push((t.header.frame_id.clone(), t.child_frame_id.clone(), Tf2 { x: tr.x, y: tr.y, yaw }, t.header.stamp.as_nanos()));
    }
    Ok(out)
}

/// A navrl sensor frame (the native transport) as scan + odometry, bounded like the rest.
pub fn from_frame(f: &SensorFrame, cfg: &RobotConfig) -> Result<(Scan, Odom, [f32; 2]), String> {
    let n = f.ranges.len();
    if n == 0 || n > cfg.max_beams {
        return Err(bad("sensor frame", format!("{n} ranges (accepted: 1..={})", cfg.max_beams)));
    }
    for (what, v) in [("pose", &f.pose[..]), ("velocity", &f.velocity[..]), ("goal", &f.goal[..])] {
        if v.iter().any(|x| !x.is_finite() || x.abs() > FAR as f32) {
            return Err(bad("sensor frame", format!("{what} {v:?} is not finite and bounded")));
        }
    }
    Scan::checked(f.angle_min, f.angle_increment, f.range_min, f.range_max, n).map_err(|e| e.replace("scan:", "sensor frame:"))?;
    let scan = Scan { angle_min: f.angle_min, angle_increment: f.angle_increment, range_min: f.range_min, range_max: f.range_max, ranges: f.ranges.0.clone(), frame: String::new(), stamp_ns: f.stamp_ns };
    let odom = Odom { pose: Tf2 { x: f.pose[0] as f64, y: f.pose[1] as f64, yaw: f.pose[2] as f64 }, v: f.velocity[0], w: f.velocity[1], frame: String::new(), stamp_ns: f.stamp_ns };
    Ok((scan, odom, f.goal))
}

/// The robot's clock: ROS time from the messages.
#[derive(Clone, Copy, Debug, Default)]
pub struct RobotClock {
    latest: Option<(u64, Instant)>,
}

impl RobotClock {
    pub fn observe(&mut self, stamp_ns: u64, at: Instant) {
        if stamp_ns > 0 {
            self.latest = Some((stamp_ns, at));
        }
    }

    /// Now, in the messages' time (None before any stamp).
    pub fn now_ns(&self, at: Instant) -> Option<u64> {
        self.latest.map(|(s, t)| s.saturating_add(at.saturating_duration_since(t).as_nanos() as u64))
    }
}

/// Inputs received and refused, per topic: received = accepted + refused.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TopicCounts {
    pub received: u64,
    pub accepted: u64,
    pub refused: BTreeMap<String, u64>,
}

/// Everything the control loop reads, newest first.
#[derive(Default)]
pub struct Inputs {
    pub scan: Option<(Scan, Instant)>,
    /// Bumped for every accepted scan: the control loop decides once per scan.
    pub scan_seq: u64,
    /// The last scan the control loop took.
    pub scan_taken: u64,
    pub odom: Option<(Odom, Instant)>,
    pub plan: Option<Plan>,
    /// Bumped for every plan or goal, so the loop restarts its path tracking.
    pub plan_seq: u64,
    /// A goal pose waiting for the robot's position in its frame.
    pub pending_goal: Option<(String, [f64; 2])>,
    /// The native transport's goal: the carrot, computed by the sender.
    pub native_goal: Option<[f32; 2]>,
    /// An episode boundary sent with a native frame.
    pub reset: bool,
    pub tf: TfBuffer,
    pub clock: RobotClock,
    /// A refused input not yet answered with a stop.
    pub fault: Option<String>,
    pub counts: BTreeMap<&'static str, TopicCounts>,
}

impl Inputs {
    /// Whether the control loop has something to take: a scan or a refusal.
    pub fn pending(&self) -> bool {
        self.fault.is_some() || self.scan_seq != self.scan_taken
    }

    /// Counts a message on `topic`; a refusal becomes the pending fault.
    pub fn count(&mut self, topic: &'static str, res: Result<(), (&'static str, String)>) {
        let c = self.counts.entry(topic).or_default();
        c.received += 1;
        match res {
            Ok(()) => c.accepted += 1,
            Err((reason, msg)) => {
                *c.refused.entry(reason.to_string()).or_insert(0) += 1;
                self.fault = Some(msg);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use navrl_ros2::msg::*;

    fn scan(n: usize) -> LaserScan {
        LaserScan { angle_min: -3.14, angle_increment: 6.28 / n as f32, range_min: 0.1, range_max: 6.0, ranges: vec![1.0; n], ..Default::default() }
    }

    #[test]
    fn scans_are_bounded() {
        let cfg = RobotConfig::default();
        assert!(Scan::from_ros(&scan(360), &cfg).is_ok());
        for (s, why) in [
            (LaserScan { angle_min: 1e9, ..scan(10) }, "angle_min"),
            (LaserScan { angle_min: f32::NAN, ..scan(10) }, "angle_min"),
            (LaserScan { angle_increment: 1.0, ..scan(100) }, "spans"),
            (LaserScan { range_max: f32::INFINITY, ..scan(10) }, "range limits"),
            (LaserScan { range_min: 7.0, ..scan(10) }, "range limits"),
            (scan(0), "0 ranges"),
            (scan(cfg.max_beams + 1), "ranges"),
        ] {
            let e = Scan::from_ros(&s, &cfg).unwrap_err();
            assert!(e.contains(why), "{why}: {e}");
        }
        // NaN and infinite readings are data (REP 117), not malformed.
        assert!(Scan::from_ros(&LaserScan { ranges: vec![f32::NAN, f32::INFINITY, f32::NEG_INFINITY], ..scan(3) }, &cfg).is_ok());
    }

    #[test]
    fn odometry_and_plans_are_bounded() {
        let mut o = Odometry::default();
        o.pose.pose.orientation = Quaternion::from_yaw(0.5);
        o.twist.twist.linear.x = 0.3;
        let od = Odom::from_ros(&o).unwrap();
        assert!((od.pose.yaw - 0.5).abs() < 1e-12 && od.v == 0.3);
        let mut nan = o.clone();
        nan.pose.pose.position.x = f64::NAN;
        assert!(Odom::from_ros(&nan).is_err());
        let mut zero_q = o.clone();
        zero_q.pose.pose.orientation = Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 0.0 };
        assert!(Odom::from_ros(&zero_q).unwrap_err().contains("rotation"));
        let cfg = RobotConfig::default();
        let path = |xs: &[f64]| Path { header: Header { frame_id: "map".into(), ..Default::default() }, poses: xs.iter().map(|x| PoseStamped { pose: Pose { position: Point { x: *x, y: 0.0, z: 0.0 }, ..Default::default() }, ..Default::default() }).collect() };
        assert_eq!(Plan::from_ros(&path(&[0.0, 1.0]), &cfg).unwrap().target(), [1.0, 0.0]);
        assert!(Plan::from_ros(&path(&[]), &cfg).is_err());
        assert!(Plan::from_ros(&path(&[0.0, 1e300]), &cfg).unwrap_err().contains("beyond"));
    }

    #[test]
    fn robot_clock_runs_on_message_time() {
        let t0 = Instant::now();
        let mut c = RobotClock::default();
        assert_eq!(c.now_ns(t0), None);
        c.observe(5_000_000_000, t0);
        let later = t0 + std::time::Duration::from_millis(200);
        assert_eq!(c.now_ns(later), Some(5_200_000_000));
        // A stamp from the far future is undone by the next real one.
        c.observe(u64::MAX / 2, later);
        c.observe(5_300_000_000, later + std::time::Duration::from_millis(100));
        assert_eq!(c.now_ns(later + std::time::Duration::from_millis(150)), Some(5_350_000_000));
    }
}
