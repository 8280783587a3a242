//! The whole robot path, the real binaries, nothing mocked. Over ROS 2: `navrl sim
//! robot --ros` (the simulator as a robot, and its Zenoh router, where rmw_zenohd
//! would be), `navrl robot --ros` driving it with the shipped robot policy (trained on
//! the scan's carrot, as the robot takes it), and an independent ROS 2 node
//! (tests/ros/ros_node.py: eclipse-zenoh and rosbags, written from rmw_zenoh's design
//! document) watching the graph. The policy must drive the simple world to its goals;
//! the node must see `/cmd_vel` at 20 Hz with valid attachments and increasing sequence
//! numbers, and parse every liveliness token.

mod util;

use std::path::Path;
use std::time::Duration;
use util::{free_port, navrl, Proc};

#[test]
fn a_policy_drives_a_ros2_robot_over_rmw_zenohs_wire() {
    let py = util::ros_python();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let mut sim = navrl();
    sim.args(["sim", "robot", "--ros", "--rounds", "1", "--wait-s", "60", "--listen", &ep]).arg("--world").arg(root.join("worlds/robot-test.yaml"));
    let mut sim = Proc::start(sim);
    std::thread::sleep(Duration::from_millis(500));
    let mut robot = navrl();
    robot.args(["robot", "--ros", "--seconds", "180", "--ros-connect", &ep]).arg("--weights").arg(root.join("deploy/policies/navrl-robot.safetensors"));
    let mut robot = Proc::start(robot);
    // The ROS node watches for 10 s while the robot drives its first leg.
    let out = std::process::Command::new(&py).arg(root.join("tests/ros/ros_node.py")).arg(&ep).arg("10").output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "ros_node.py failed: {}{}", text, String::from_utf8_lossy(&out.stderr));
    let node: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    let cmd = &node["topics"]["/cmd_vel"];
    eprintln!("ROS node saw /cmd_vel: {cmd}");
    assert_eq!(cmd["problem_count"], 0, "attachments, sequence numbers and CDR of /cmd_vel: {cmd}");
    let rate = cmd["rate_hz"].as_f64().unwrap();
    assert!((15.0..=25.0).contains(&rate), "/cmd_vel at 20 Hz, saw {rate:.1} Hz");
    assert!(cmd["samples"].as_u64().unwrap() >= 150, "{cmd}");
    for t in ["/scan", "/odom", "/plan"] {
        assert_eq!(node["topics"][t]["problem_count"], 0, "{t}: {}", node["topics"][t]);
        assert!(node["topics"][t]["samples"].as_u64().unwrap() > 0, "{t}");
    }
    // The graph as `ros2 node list` and `ros2 topic list` would see it.
    assert_eq!(node["token_errors"].as_array().unwrap().len(), 0, "{node}");
    let nodes: Vec<&str> = node["nodes"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
    assert!(nodes.contains(&"/navrl_robot") && nodes.contains(&"/navrl_sim_robot"), "{nodes:?}");
    let twist_hash = node["expected_hashes"]["geometry_msgs/msg/Twist"].as_str().unwrap();
    assert!(
        node["publishers"].as_array().unwrap().iter().any(|p| p["node"] == "navrl_robot" && p["topic"] == "/cmd_vel" && p["type"] == "geometry_msgs::msg::dds_::Twist_" && p["hash"] == twist_hash),
        "navrl robot's /cmd_vel publisher token: {}",
        node["publishers"]
    );
    for t in ["/scan", "/odom", "/plan", "/tf"] {
        assert!(node["subscriptions"].as_array().unwrap().iter().any(|s| s["node"] == "navrl_robot" && s["topic"] == t), "navrl robot's {t} subscription token");
    }
    // The simulated robot reaches both goals.
    assert!(sim.finish(Duration::from_secs(120)).success(), "navrl sim robot failed");
    let last: serde_json::Value = serde_json::from_str(sim.seen.last().unwrap()).unwrap();
    eprintln!("sim robot: {last}");
    assert_eq!(last["episodes"], 2, "{last}");
    assert_eq!(last["sim_robot"]["success_rate"], 1.0, "the policy drove both legs to their goals over ROS 2: {last}");
    robot.signal(libc::SIGTERM);
    assert!(robot.finish(Duration::from_secs(15)).success(), "navrl robot failed");
    let r = robot.json("role", "robot");
    assert!(r["summary"]["stats"]["decisions"].as_u64().unwrap() > 100, "{r}");
    // It drove behind the shield (the default), and says how often it stepped in.
    assert!(r["summary"]["stats"]["shield_replaced"].as_u64().unwrap() <= r["summary"]["stats"]["decisions"].as_u64().unwrap(), "{r}");
}

/// The same path over navrl's own sensor and command keys (pose, velocity and the
/// simulator's carrot in each frame), with the shipped policy of the map's carrot.
#[test]
fn a_policy_drives_the_robot_over_navrls_keys() {
    drive_over_navrls_keys("navrl-full.safetensors", &[]);
}

/// The policy trained on the scan's carrot, with `navrl sim robot --scan-carrot`
/// sending that carrot in each frame.
#[test]
fn a_scan_carrot_policy_drives_the_robot_over_navrls_keys_with_the_scans_carrot() {
    drive_over_navrls_keys("navrl-robot.safetensors", &["--scan-carrot"]);
}

fn drive_over_navrls_keys(policy: &str, sim_args: &[&str]) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let mut sim = navrl();
    sim.args(["sim", "robot", "--rounds", "1", "--wait-s", "60", "--run", "native", "--id", "r7", "--listen", &ep]).args(sim_args).arg("--world").arg(root.join("worlds/robot-test.yaml"));
    let mut sim = Proc::start(sim);
    let mut robot = navrl();
    robot.args(["robot", "--seconds", "180", "--run", "native", "--id", "r7", "--connect", &ep]).arg("--weights").arg(root.join("deploy/policies").join(policy));
    let mut robot = Proc::start(robot);
    assert!(sim.finish(Duration::from_secs(120)).success(), "navrl sim robot failed");
    let last: serde_json::Value = serde_json::from_str(sim.seen.last().unwrap()).unwrap();
    assert_eq!(last["sim_robot"]["success_rate"], 1.0, "{policy}: {last}");
    // The robot's own stats reached the simulator: latency as the robot measured it.
    assert!(last["robot"]["decide_p50_us"].as_f64().unwrap() > 0.0, "{last}");
    robot.signal(libc::SIGTERM);
    assert!(robot.finish(Duration::from_secs(15)).success());
}
