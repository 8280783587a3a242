//! What `navrl robot` is configured with: `[robot]` (control, watchdog, limits) of the
//! config file; `[ros]` (node, topics, the rmw_zenoh session) is `navrl_ros2::RosConfig`.

use navrl_sim::shield::ShieldConfig;
use serde::{Deserialize, Serialize};

pub use navrl_ros2::RosConfig;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// Control period (s): 20 Hz on the paper's platform. The watchdog and the stop
    /// commands run at this rate; the velocity increments are scaled by it.
    pub control_period: f32,
    /// A scan or odometry not received for this long (ms), or a scan stamped this far
    /// behind the robot's clock, stops the robot.
    pub stale_ms: u64,
    /// A dynamic transform (`/tf`) older than this against the robot's clock (ms)
    /// cannot place the robot in its plan's frame.
    pub tf_stale_ms: u64,
    /// A return (or a NaN reading) closer than this within `emergency_half_angle`
    /// of straight ahead stops forward motion (m).
    pub emergency_distance: f32,
    pub emergency_half_angle_deg: f32,
    /// Limits the increments are scaled by: the training robot's accelerations, but no
    /// reverse on a real robot (its scan does not see behind it) and the field test's
    /// 0.8 m/s top speed.
    pub v_min: f32,
    pub v_max: f32,
    pub w_max: f32,
    pub a_max: f32,
    pub alpha_max: f32,
    /// Carrot distance along the plan (m), as the simulator's `env.lookahead`.
    pub lookahead: f32,
    /// Within this distance of the plan's end the robot stops: goal reached (m).
    pub goal_tolerance: f32,
    /// Body radius (m): the carrot must be visible with this clearance plus 5 cm.
    pub radius: f32,
    /// Drive the policy behind the safety shield (`navrl_sim::shield`): an action
    /// from which the robot could not brake to a standstill before its body came
    /// within `shield_margin` of a return is replaced by the nearest one it could.
    pub shield: bool,
    pub shield_margin: f32,
    /// The speed (m/s) at which the shield assumes a return may come closer.
    pub shield_unseen_speed: f32,
    /// Largest inputs accepted: beams per scan, poses per plan, transforms per message.
    pub max_beams: usize,
    pub max_plan_poses: usize,
    pub max_transforms: usize,
    /// `SCHED_FIFO` priority of the watchdog (the control loop one below); 0 keeps
    /// the normal scheduler. Refused without CAP_SYS_NICE, with a warning.
    pub realtime_priority: u8,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            control_period: 0.05,
            stale_ms: 150,
            tf_stale_ms: 1000,
            emergency_distance: 0.25,
            emergency_half_angle_deg: 30.0,
            v_min: 0.0,
            v_max: 0.8,
            w_max: 2.0,
            a_max: 1.5,
            alpha_max: 6.0,
            lookahead: 1.5,
            goal_tolerance: 0.3,
            radius: 0.2,
            shield: true,
            shield_margin: ShieldConfig::default().margin,
            shield_unseen_speed: ShieldConfig::default().unseen_speed,
            max_beams: 16_384,
            max_plan_poses: 100_000,
            max_transforms: 1_024,
            realtime_priority: 50,
        }
    }
}

impl RobotConfig {
    /// Range checks, each naming its key.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |k: &str, v: f32| if v.is_finite() && v > 0.0 { Ok(()) } else { Err(format!("`robot.{k}` must be positive and finite, got {v}")) };
        pos("control_period", self.control_period)?;
        if self.control_period > 10.0 {
            return Err(format!("`robot.control_period` of {} s is not a control period", self.control_period));
        }
        pos("v_max", self.v_max)?;
        pos("w_max", self.w_max)?;
        pos("a_max", self.a_max)?;
        pos("alpha_max", self.alpha_max)?;
        pos("lookahead", self.lookahead)?;
        pos("goal_tolerance", self.goal_tolerance)?;
        pos("radius", self.radius)?;
        if !(self.v_min.is_finite() && self.v_min <= 0.0) {
            return Err(format!("`robot.v_min` must be finite and at most 0, got {}", self.v_min));
        }
        if !(self.emergency_distance.is_finite() && self.emergency_distance >= 0.0) {
            return Err(format!("`robot.emergency_distance` must be finite and >= 0, got {}", self.emergency_distance));
        }
        if !(self.emergency_half_angle_deg.is_finite() && (0.0..=180.0).contains(&self.emergency_half_angle_deg)) {
            return Err(format!("`robot.emergency_half_angle_deg` must be in 0..=180, got {}", self.emergency_half_angle_deg));
        }
        if self.stale_ms == 0 {
            return Err("`robot.stale_ms` must be at least 1".into());
        }
        for (k, v) in [("max_beams", self.max_beams), ("max_plan_poses", self.max_plan_poses), ("max_transforms", self.max_transforms)] {
            if v == 0 || v > 1 << 20 {
                return Err(format!("`robot.{k}` must be in 1..=1048576, got {v}"));
            }
        }
        self.shield_config().validate_as(|field| format!("`robot.shield_{field}`"))?;
        if self.realtime_priority > 99 {
            return Err(format!("`robot.realtime_priority` must be in 0..=99 (0: off), got {}", self.realtime_priority));
        }
        Ok(())
    }

    /// The shield's settings.
    pub fn shield_config(&self) -> ShieldConfig {
        ShieldConfig { margin: self.shield_margin, unseen_speed: self.shield_unseen_speed, ..ShieldConfig::default() }
    }

    /// The limits in the simulator's terms, as the shield takes them.
    pub fn limits(&self) -> navrl_sim::robot::RobotConfig {
        navrl_sim::robot::RobotConfig { radius: self.radius, v_min: self.v_min, v_max: self.v_max, w_max: self.w_max, a_max: self.a_max, alpha_max: self.alpha_max }
    }

    /// The period as a duration.
    pub fn period(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f32(self.control_period)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_are_named() {
        RobotConfig::default().validate().unwrap();
        for (c, key) in [
            (RobotConfig { control_period: 0.0, ..Default::default() }, "control_period"),
            (RobotConfig { v_min: 0.5, ..Default::default() }, "v_min"),
            (RobotConfig { stale_ms: 0, ..Default::default() }, "stale_ms"),
            (RobotConfig { max_beams: 0, ..Default::default() }, "max_beams"),
            (RobotConfig { emergency_distance: f32::NAN, ..Default::default() }, "emergency_distance"),
            (RobotConfig { realtime_priority: 100, ..Default::default() }, "realtime_priority"),
            (RobotConfig { shield_margin: -0.1, ..Default::default() }, "`robot.shield_margin`"),
        ] {
            assert!(c.validate().unwrap_err().contains(key), "{key}");
        }
    }
}
