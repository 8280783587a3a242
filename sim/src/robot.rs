//! Differential-drive robot with a circular body. An action is a pair of velocity
//! increments, normalised to [-1, 1] and scaled by the acceleration limits times the
//! control period; each period is then integrated exactly as a circular arc.

use serde::{Deserialize, Serialize};

/// Body, velocity and acceleration limits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// Body radius (m).
    pub radius: f32,
    /// Linear velocity limits (m/s). A little reverse is allowed: with v_min = 0 an
    /// action "slow down" at standstill does nothing, a dead zone in which a learned
    /// policy can freeze (the critic sees no difference, the actor gets no gradient).
    pub v_min: f32,
    pub v_max: f32,
    /// Angular velocity limit (rad/s), symmetric.
    pub w_max: f32,
    /// Linear acceleration limit (m/s^2): a full action changes v by `a_max * dt`.
    pub a_max: f32,
    /// Angular acceleration limit (rad/s^2).
    pub alpha_max: f32,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig { radius: 0.2, v_min: -0.2, v_max: 1.0, w_max: 2.0, a_max: 1.5, alpha_max: 6.0 }
    }
}

/// Pose and velocity.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct RobotState {
    pub x: f32,
    pub y: f32,
    /// Heading, counter-clockwise from +x (rad), kept in (-pi, pi].
    pub theta: f32,
    pub v: f32,
    pub w: f32,
}

impl RobotConfig {
    /// Applies a normalised action `[dv, dw]` in [-1, 1]^2 (clipped), then integrates
    /// one control period `dt` with the new constant velocities.
    pub fn step(&self, s: &RobotState, action: [f32; 2], dt: f32) -> RobotState {
        let dv = action[0].clamp(-1.0, 1.0) * self.a_max * dt;
        let dw = action[1].clamp(-1.0, 1.0) * self.alpha_max * dt;
        let v = (s.v + dv).clamp(self.v_min, self.v_max);
        let w = (s.w + dw).clamp(-self.w_max, self.w_max);
        let (x, y, theta) = integrate_arc(s.x, s.y, s.theta, v, w, dt);
        RobotState { x, y, theta, v, w }
    }
}

/// Exact pose after moving for `dt` at constant `(v, w)`: a circular arc of radius
/// v / w, or a straight line when w is (numerically) zero.
#[inline]
pub fn integrate_arc(x: f32, y: f32, theta: f32, v: f32, w: f32, dt: f32) -> (f32, f32, f32) {
    // Written as the chord of the arc: length v dt sinc(phi / 2) along theta + phi / 2.
    // Unlike r (sin th1 - sin th0) it does not cancel catastrophically as w -> 0.
    let half = 0.5 * w * dt;
    let sinc = if half.abs() < 1e-3 { 1.0 - half * half / 6.0 } else { half.sin() / half };
    let chord = v * dt * sinc;
    let (s, c) = (theta + half).sin_cos();
    (x + chord * c, y + chord * s, crate::geom::wrap_angle(theta + w * dt))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arc_matches_circle_geometry() {
        // Quarter circle of radius 2 starting at the origin heading +x, turning left.
        let (x, y, th) = integrate_arc(0.0, 0.0, 0.0, 1.0, 0.5, std::f32::consts::PI);
        assert!((x - 2.0).abs() < 1e-5 && (y - 2.0).abs() < 1e-5, "{x} {y}");
        assert!((th - std::f32::consts::FRAC_PI_2).abs() < 1e-5);
    }

    #[test]
    fn arc_matches_fine_euler_integration() {
        let (v, w, dt) = (0.8f64, -1.3f64, 0.1f64);
        let (mut x, mut y, mut th) = (1.0f64, 2.0f64, 0.7f64);
        let n = 100_000;
        for _ in 0..n {
            // Midpoint rule: second order, converges to the arc.
            let thm = th + w * dt / n as f64 * 0.5;
            x += v * dt / n as f64 * thm.cos();
            y += v * dt / n as f64 * thm.sin();
            th += w * dt / n as f64;
        }
        let (ax, ay, ath) = integrate_arc(1.0, 2.0, 0.7, v as f32, w as f32, dt as f32);
        assert!((ax as f64 - x).abs() < 1e-5 && (ay as f64 - y).abs() < 1e-5);
        assert!((ath as f64 - th).abs() < 1e-5);
    }

    #[test]
    fn straight_line_limit_is_continuous() {
        let a = integrate_arc(0.0, 0.0, 0.3, 1.0, 1e-7, 0.1);
        let b = integrate_arc(0.0, 0.0, 0.3, 1.0, 1e-4, 0.1);
        assert!((a.0 - b.0).abs() < 1e-5 && (a.1 - b.1).abs() < 1e-5);
    }

    #[test]
    fn actions_respect_limits() {
        let cfg = RobotConfig::default();
        let mut s = RobotState::default();
        s = cfg.step(&s, [5.0, -5.0], 0.1);
        assert!((s.v - cfg.a_max * 0.1).abs() < 1e-6);
        assert!((s.w + cfg.alpha_max * 0.1).abs() < 1e-6);
        for _ in 0..100 {
            s = cfg.step(&s, [1.0, 1.0], 0.1);
        }
        assert_eq!(s.v, cfg.v_max);
        assert_eq!(s.w, cfg.w_max);
        for _ in 0..100 {
            s = cfg.step(&s, [-1.0, 0.0], 0.1);
        }
        assert_eq!(s.v, cfg.v_min, "reversing stops at v_min");
    }
}
