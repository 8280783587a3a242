//! The ROS 2 side of a navrl process (`[ros]` in the config file): its node, the
//! topics of a mobile robot, and the rmw_zenoh session.

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The ROS 2 side of `navrl robot --ros` and `navrl sim robot --ros`. Topic names
/// resolve as rcl resolves them: relative ones under the namespace.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RosConfig {
    pub node_name: String,
    /// The node's namespace; relative topic names resolve under it.
    pub namespace: String,
    pub scan_topic: String,
    pub odom_topic: String,
    pub plan_topic: String,
    pub goal_topic: String,
    pub cmd_topic: String,
    pub tf_topic: String,
    pub tf_static_topic: String,
    /// Publish `geometry_msgs/TwistStamped` instead of `Twist` (nav2 on Jazzy takes either).
    pub twist_stamped: bool,
    /// The robot's body frame: TwistStamped's frame and the scan's parent in TF.
    pub base_frame: String,
    /// The rmw_zenoh session: client of the robot's `rmw_zenohd` by default.
    pub mode: String,
    pub connect: Vec<String>,
    pub listen: Vec<String>,
    /// A Zenoh JSON5 configuration used as the base instead (e.g. rmw_zenoh's own).
    pub zenoh_config: Option<PathBuf>,
}

impl Default for RosConfig {
    fn default() -> Self {
        RosConfig {
            node_name: "navrl_robot".into(),
            namespace: "/".into(),
            scan_topic: "scan".into(),
            odom_topic: "odom".into(),
            plan_topic: "plan".into(),
            goal_topic: "goal_pose".into(),
            cmd_topic: "cmd_vel".into(),
            tf_topic: "/tf".into(),
            tf_static_topic: "/tf_static".into(),
            twist_stamped: false,
            base_frame: "base_link".into(),
            mode: "client".into(),
            connect: vec!["tcp/127.0.0.1:7447".into()],
            listen: vec![],
            zenoh_config: None,
        }
    }
}


impl RosConfig {
    /// Checks the node, namespace and every topic name.
    pub fn validate(&self) -> Result<(), String> {
        crate::names::check_node_name(&self.node_name).map_err(|e| format!("`ros.node_name`: {e}"))?;
        crate::names::check_namespace(&self.namespace).map_err(|e| format!("`ros.namespace`: {e}"))?;
        for (k, t) in [("scan_topic", &self.scan_topic), ("odom_topic", &self.odom_topic), ("plan_topic", &self.plan_topic), ("goal_topic", &self.goal_topic), ("cmd_topic", &self.cmd_topic), ("tf_topic", &self.tf_topic), ("tf_static_topic", &self.tf_static_topic)] {
            crate::names::resolve_topic(&self.namespace, &self.node_name, t).map_err(|e| format!("`ros.{k}`: {e}"))?;
        }
        if !matches!(self.mode.as_str(), "peer" | "client" | "router") {
            return Err(format!("`ros.mode` `{}` is not peer, client or router", self.mode));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_bad_names_are_named() {
        RosConfig::default().validate().unwrap();
        let bad = RosConfig { scan_topic: "bad topic".into(), ..Default::default() };
        assert!(bad.validate().unwrap_err().contains("ros.scan_topic"));
        let bad = RosConfig { namespace: "robot1".into(), ..Default::default() };
        assert!(bad.validate().unwrap_err().contains("ros.namespace"));
    }
}
