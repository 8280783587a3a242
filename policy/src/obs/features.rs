//! The raw navigation state s_t of eq. 1 and Table 2, with every feature defined
//! exactly (also in docs/observation.md). Angles are radians, positions metres in the
//! map frame, bearings relative to the heading (counter-clockwise positive).
//!
//! | index | feature | definition |
//! |---|---|---|
//! | 0, 1 | x, y | robot position |
//! | 2, 3 | (x_g - x, y_g - y) in the robot frame | goal displacement: forward, left (the paper's frame: origin at the robot's centre, X forward, Y lateral); the goal g is the carrot on the guide path, or the leg's final target with `goal = "target"` (eq. 1's target) |
//! | 4 | d_g | goal distance, norm of the above |
//! | 5, 6 | sin phi, cos phi | relative bearing phi = atan2(y_g - y, x_g - x) - theta |
//! | 7, 8 | v, omega | linear and angular velocity |
//! | 9 | d_f | min range over beams with abs(angle) <= 15 deg |
//! | 10 | d_l | min range over beams with angle in [60, 120] deg |
//! | 11 | d_r | min range over beams with angle in [-120, -60] deg |
//! | 12 | w | traversable width: min over [30, 150] deg of r sin(angle) plus min over [-150, -30] deg of r abs(sin(angle)) |
//! | 13, 14 | a_{t-1} | previous normalised action (dv, domega) |
//! | 15.. | m_k | K sector minima: the scan's beams split in K equal consecutive groups |
//!
//! Ranges (REP 117): `+inf` (no return) and values above `range_max` count as
//! `range_max`; `-inf` (closer than `range_min`), NaN (an erroneous reading: blocked,
//! never free) and values below `range_min` count as `range_min`. A region with no
//! beams (a narrow field of view) reads `range_max`; the width is capped at twice
//! `range_max`. Beam angles are wrapped into (-pi, pi] in constant time, whatever
//! `angle_min` is.

use serde::{Deserialize, Serialize};

/// Features before the K sector minima.
pub const BASE_FEATURES: usize = 15;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObsConfig {
    /// K: number of lidar sector minima (0 allowed; 0 is eq. 1's state).
    pub sectors: usize,
    /// Which point the goal features describe.
    pub goal: GoalInput,
    /// How many raw states z_t stacks, newest first: 2 is eq. 3's [s_t, s_{t-1}], 1 no
    /// history, more a longer one (docs/training.md measures 1 and 3). Left out of a
    /// file at 2, so weights and configs written before the key read and compare the same.
    #[serde(skip_serializing_if = "is_paper_frames")]
    pub frames: usize,
    /// Clearance (m) beyond the robot's radius that the straight line to the carrot
    /// keeps from what the carrot steps back for (walls, or the scan's returns): a
    /// wider line keeps a policy that heads for it off a corner it turns round. 0.05
    /// by default, left out of a file at that value as `frames` is. Not read for
    /// `GoalInput::Target`.
    #[serde(skip_serializing_if = "is_default_margin")]
    pub carrot_margin: f32,
}

fn is_paper_frames(f: &usize) -> bool {
    *f == PAPER_FRAMES
}

/// The carrot's line clearance beyond the radius before `carrot_margin` existed.
pub const CARROT_MARGIN: f32 = 0.05;

/// The margins a config or a weights file may give (m).
pub const CARROT_MARGINS: std::ops::RangeInclusive<f32> = 0.0..=0.5;

fn is_default_margin(m: &f32) -> bool {
    *m == CARROT_MARGIN
}

/// Eq. 3 stacks two steps.
pub const PAPER_FRAMES: usize = 2;

/// The stack depths a config or a weights file may give.
pub const FRAMES: std::ops::RangeInclusive<usize> = 1..=16;

/// The goal of features 2-6.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalInput {
    /// The carrot on the guide path (navrl's default: a local goal the robot can see).
    #[default]
    Carrot,
    /// The leg's final target, as eq. 1 has it.
    Target,
    /// The carrot stepped back until the line to it clears every return of the scan,
    /// units included (`sim::plan::sight`): what a robot without a map can take, so
    /// that training sees the carrot `navrl robot --ros` gives the policy. `Carrot`
    /// steps back only for static geometry, which the simulator knows from its map.
    ScanCarrot,
}

impl GoalInput {
    /// Whether the caller must give the scan's carrot as `ObsInput::goal`.
    pub fn wants_scan_carrot(self) -> bool {
        self == GoalInput::ScanCarrot
    }
}

impl Default for ObsConfig {
    fn default() -> Self {
        ObsConfig { sectors: 21, goal: GoalInput::Carrot, frames: PAPER_FRAMES, carrot_margin: CARROT_MARGIN }
    }
}

impl ObsConfig {
    /// Size of s_t.
    pub fn state_dim(&self) -> usize {
        BASE_FEATURES + self.sectors
    }
    /// Size of z_t = [s_t, s_{t-1}, ...] (`frames` states).
    pub fn stacked_dim(&self) -> usize {
        self.frames * self.state_dim()
    }
}

/// A LaserScan-shaped view (the fields of `sensor_msgs/LaserScan` the features use).
#[derive(Clone, Copy, Debug)]
pub struct ScanView<'a> {
    pub angle_min: f32,
    pub angle_increment: f32,
    pub range_min: f32,
    pub range_max: f32,
    pub ranges: &'a [f32],
}

/// Everything the raw state is computed from.
#[derive(Clone, Copy, Debug)]
pub struct ObsInput<'a> {
    /// x, y, heading.
    pub pose: [f32; 3],
    /// v, omega.
    pub velocity: [f32; 2],
    /// The carrot.
    pub goal: [f32; 2],
    /// The final target.
    pub target: [f32; 2],
    pub scan: ScanView<'a>,
    pub prev_action: [f32; 2],
}

#[inline]
fn clean(r: f32, lo: f32, hi: f32) -> f32 {
    if r > hi {
        hi
    } else if r >= lo {
        r
    } else {
        // Below range_min, -inf and NaN.
        lo
    }
}

/// Writes s_t into `out` (length `cfg.state_dim()`). Allocates nothing.
pub fn raw_state(cfg: &ObsConfig, inp: &ObsInput, out: &mut [f32]) {
    assert_eq!(out.len(), cfg.state_dim(), "raw state buffer size");
    let [x, y, th] = inp.pose;
    let g = match cfg.goal {
        GoalInput::Carrot | GoalInput::ScanCarrot => inp.goal,
        GoalInput::Target => inp.target,
    };
    let (dx, dy) = (g[0] - x, g[1] - y);
    let phi = dy.atan2(dx) - th;
    let (sth, cth) = th.sin_cos();
    out[0] = x;
    out[1] = y;
    out[2] = cth * dx + sth * dy;
    out[3] = -sth * dx + cth * dy;
    out[4] = (dx * dx + dy * dy).sqrt();
    out[5] = phi.sin();
    out[6] = phi.cos();
    out[7] = inp.velocity[0];
    out[8] = inp.velocity[1];
    let s = &inp.scan;
    let (lo, hi) = (s.range_min.max(0.0), s.range_max);
    let deg = std::f32::consts::PI / 180.0;
    let (mut front, mut left, mut right) = (hi, hi, hi);
    let (mut wl, mut wr) = (hi, hi);
    let n = s.ranges.len();
    let (pi, tau) = (std::f32::consts::PI, std::f32::consts::TAU);
    let (sin_inc, cos_inc) = s.angle_increment.sin_cos();
    let (mut sa, mut ca) = (0.0f32, 1.0f32);
    for (i, &r) in s.ranges.iter().enumerate() {
        let r = clean(r, lo, hi);
        // Wrap into (-pi, pi] so a scan starting at 0 reads the same as one at -pi.
        let mut a = s.angle_min + s.angle_increment * i as f32;
        if !(a > -pi && a <= pi) {
            a = pi - (pi - a).rem_euclid(tau);
        }
        // sin a by rotation, re-anchored every 32 beams to bound the drift.
        if i % 32 == 0 {
            (sa, ca) = a.sin_cos();
        } else {
            (sa, ca) = (sa * cos_inc + ca * sin_inc, ca * cos_inc - sa * sin_inc);
        }
        if a.abs() <= 15.0 * deg {
            front = front.min(r);
        }
        if (60.0 * deg..=120.0 * deg).contains(&a) {
            left = left.min(r);
        }
        if (-120.0 * deg..=-60.0 * deg).contains(&a) {
            right = right.min(r);
        }
        if (30.0 * deg..=150.0 * deg).contains(&a) {
            wl = wl.min(r * sa);
        }
        if (-150.0 * deg..=-30.0 * deg).contains(&a) {
            wr = wr.min(r * -sa);
        }
    }
    out[9] = front;
    out[10] = left;
    out[11] = right;
    out[12] = (wl + wr).min(2.0 * hi);
    out[13] = inp.prev_action[0];
    out[14] = inp.prev_action[1];
    let k = cfg.sectors;
    if k > 0 {
        let sec = &mut out[BASE_FEATURES..];
        sec.iter_mut().for_each(|v| *v = hi);
        for (i, &r) in s.ranges.iter().enumerate() {
            let j = (i * k / n.max(1)).min(k - 1);
            sec[j] = sec[j].min(clean(r, lo, hi));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan(ranges: &[f32]) -> ScanView<'_> {
        let n = ranges.len();
        ScanView { angle_min: -std::f32::consts::PI, angle_increment: std::f32::consts::TAU / n as f32, range_min: 0.1, range_max: 6.0, ranges }
    }

    #[test]
    fn the_carrot_margin_is_written_only_off_its_default() {
        let plain = serde_json::to_string(&ObsConfig::default()).unwrap();
        assert!(!plain.contains("carrot_margin"), "{plain}");
        assert_eq!(serde_json::from_str::<ObsConfig>(&plain).unwrap().carrot_margin, CARROT_MARGIN);
        let wide = ObsConfig { carrot_margin: 0.15, ..Default::default() };
        let text = serde_json::to_string(&wide).unwrap();
        assert!(text.contains("carrot_margin"), "{text}");
        assert_eq!(serde_json::from_str::<ObsConfig>(&text).unwrap(), wide);
    }

    #[test]
    fn frames_are_written_only_off_the_paper() {
        let paper = serde_json::to_string(&ObsConfig::default()).unwrap();
        assert!(!paper.contains("frames"), "{paper}");
        assert_eq!(serde_json::from_str::<ObsConfig>(&paper).unwrap().frames, PAPER_FRAMES);
        let deep = ObsConfig { frames: 4, ..Default::default() };
        let text = serde_json::to_string(&deep).unwrap();
        assert_eq!(serde_json::from_str::<ObsConfig>(&text).unwrap(), deep);
        assert_eq!(deep.stacked_dim(), 4 * deep.state_dim());
    }

    #[test]
    fn features_by_hand() {
        // 8 beams: -180, -135, -90, -45, 0, 45, 90, 135 degrees.
        let ranges = [5.0, 4.0, 1.0, f32::INFINITY, 2.0, f32::NAN, 3.0, f32::NEG_INFINITY];
        let cfg = ObsConfig { sectors: 4, ..Default::default() };
        let inp = ObsInput { pose: [1.0, 2.0, std::f32::consts::FRAC_PI_2], velocity: [0.5, -0.2], goal: [1.0, 5.0], target: [1.0, 5.0], scan: scan(&ranges), prev_action: [0.1, -0.3] };
        let mut s = vec![0.0; cfg.state_dim()];
        raw_state(&cfg, &inp, &mut s);
        // Heading +y, goal 3 m north: 3 m forward, nothing to the side.
        assert_eq!(&s[0..2], &[1.0, 2.0]);
        assert!((s[2] - 3.0).abs() < 1e-6 && s[3].abs() < 1e-6 && s[4] == 3.0, "{:?}", &s[0..5]);
        // Goal straight ahead: bearing 0.
        assert!(s[5].abs() < 1e-6 && (s[6] - 1.0).abs() < 1e-6);
        assert_eq!(&s[7..9], &[0.5, -0.2]);
        assert_eq!(s[9], 2.0, "front = beam at 0 deg");
        assert_eq!(s[10], 3.0, "left = beam at 90 deg");
        assert_eq!(s[11], 1.0, "right = beam at -90 deg");
        // Width: left side {45: NaN->0.1, 90: 3, 135: -inf->0.1} -> min r sin a = 0.1 sin 135;
        // right side {-135: 4, -90: 1, -45: inf->6} -> min = 1.
        let want_w = 0.1 * (135f32).to_radians().sin() + 1.0;
        assert!((s[12] - want_w).abs() < 1e-5, "{}", s[12]);
        assert_eq!(&s[13..15], &[0.1, -0.3]);
        // Sectors of two beams each (the NaN at 45 degrees reads as blocked).
        assert_eq!(&s[15..19], &[4.0, 1.0, 0.1, 0.1]);
        // With `goal = target` the goal features describe the final target instead.
        let far = ObsInput { target: [-3.0, 2.0], ..inp };
        let mut t = vec![0.0; cfg.state_dim()];
        raw_state(&ObsConfig { goal: GoalInput::Target, ..cfg.clone() }, &far, &mut t);
        assert!(t[2].abs() < 1e-6 && (t[3] - 4.0).abs() < 1e-6 && t[4] == 4.0, "{:?}", &t[0..5]);
        raw_state(&cfg, &far, &mut t);
        assert_eq!(t, s, "the carrot mode ignores the target");
    }

    #[test]
    fn hostile_angles_end_and_wrap() {
        // angle_min of 1e9 (or non-finite) must not make the wrap loop for ever.
        let ranges = [1.0; 8];
        let cfg = ObsConfig { sectors: 2, ..Default::default() };
        let mut s = vec![0.0; cfg.state_dim()];
        for (a0, inc) in [(1e9, 0.1), (-1e30, 1e30), (f32::NAN, 0.1), (0.0, f32::INFINITY)] {
            let sv = ScanView { angle_min: a0, angle_increment: inc, range_min: 0.0, range_max: 6.0, ranges: &ranges };
            let inp = ObsInput { pose: [0.0; 3], velocity: [0.0; 2], goal: [1.0, 0.0], target: [1.0, 0.0], scan: sv, prev_action: [0.0; 2] };
            raw_state(&cfg, &inp, &mut s);
        }
        // A scan starting at 2 pi reads as one starting at 0.
        let (mut a, mut b) = (vec![0.0; cfg.state_dim()], vec![0.0; cfg.state_dim()]);
        let r: Vec<f32> = (0..36).map(|i| 1.0 + (i % 7) as f32 * 0.5).collect();
        for (start, out) in [(0.0, &mut a), (std::f32::consts::TAU, &mut b)] {
            let sv = ScanView { angle_min: start, angle_increment: std::f32::consts::TAU / 36.0, range_min: 0.0, range_max: 6.0, ranges: &r };
            raw_state(&cfg, &ObsInput { pose: [0.0; 3], velocity: [0.0; 2], goal: [1.0, 0.0], target: [1.0, 0.0], scan: sv, prev_action: [0.0; 2] }, out);
        }
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-4, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn no_sectors_and_narrow_fov() {
        let ranges = [1.0, 2.0, 3.0];
        let cfg = ObsConfig { sectors: 0, ..Default::default() };
        let sv = ScanView { angle_min: -0.1, angle_increment: 0.1, range_min: 0.0, range_max: 6.0, ranges: &ranges };
        let inp = ObsInput { pose: [0.0; 3], velocity: [0.0; 2], goal: [1.0, 0.0], target: [1.0, 0.0], scan: sv, prev_action: [0.0; 2] };
        let mut s = vec![0.0; cfg.state_dim()];
        raw_state(&cfg, &inp, &mut s);
        assert_eq!(s.len(), BASE_FEATURES);
        assert_eq!((s[9], s[10], s[11]), (1.0, 6.0, 6.0));
        assert_eq!(s[12], 12.0);
    }
}
