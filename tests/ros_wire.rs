//! navrl's ROS 2 CDR and type hashes against rosbags, an independent pure-Python
//! implementation (tests/ros/cdr_cases.py): for LaserScan, Odometry, Path,
//! PoseStamped, Twist, TwistStamped and TFMessage, edge cases included (empty and
//! odd-length arrays, odd and long frame ids, +-inf and NaN ranges):
//! - navrl encodes each case to the bytes rosbags writes for it;
//! - navrl decodes rosbags' bytes to that case;
//! - rosbags reads navrl's bytes as the case and writes them back identically;
//! - navrl's RIHS01 hashes equal rosbags' `hash_rihs01`.

mod util;

use navrl_ros2::msg::*;
use navrl_ros2::{decode, encode, typehash::rihs01, RosMessage};
use std::path::Path as FsPath;

fn header(sec: i32, nanosec: u32, frame: &str) -> Header {
    Header { stamp: Time { sec, nanosec }, frame_id: frame.into() }
}

fn v3(x: f64, y: f64, z: f64) -> Vector3 {
    Vector3 { x, y, z }
}

fn pose(x: f64, y: f64, yaw: f64) -> Pose {
    Pose { position: Point { x, y, z: 0.25 }, orientation: Quaternion { x: 0.0, y: 0.0, z: (yaw / 2.0).sin(), w: (yaw / 2.0).cos() } }
}

fn twist(v: f64, w: f64) -> Twist {
    Twist { linear: v3(v, -0.0, 1e-300), angular: v3(0.5, -2.0, w) }
}

/// The cases of cdr_cases.py, built independently here.
fn cases() -> Vec<(&'static str, Vec<u8>, Box<dyn Fn(&[u8]) -> Vec<u8>>)> {
    fn case<M: RosMessage + 'static>(name: &'static str, m: M) -> (&'static str, Vec<u8>, Box<dyn Fn(&[u8]) -> Vec<u8>>) {
        // Re-encoding what navrl decoded: equal bytes mean equal values, bit for bit.
        (name, encode(&m), Box::new(|b: &[u8]| encode(&decode::<M>(b, 1 << 20).unwrap_or_else(|e| panic!("navrl cannot decode rosbags' bytes: {e}")))))
    }
    let pi = std::f64::consts::PI;
    let scan = |h: Header, a: [f64; 7], ranges: Vec<f32>, intensities: Vec<f32>| LaserScan {
        header: h,
        angle_min: a[0] as f32,
        angle_max: a[1] as f32,
        angle_increment: a[2] as f32,
        time_increment: a[3] as f32,
        scan_time: a[4] as f32,
        range_min: a[5] as f32,
        range_max: a[6] as f32,
        ranges,
        intensities,
    };
    let cov: Vec<f64> = (0..36).map(|i| 0.01 * i as f64).collect();
    let c36 = |v: &[f64]| Covariance(v.try_into().unwrap());
    let rev: Vec<f64> = cov.iter().rev().copied().collect();
    let ps = |h: Header, p: Pose| PoseStamped { header: h, pose: p };
    let tr = |p: &str, c: &str, x: f64, yaw: f64| TransformStamped { header: header(8, 9, p), child_frame_id: c.into(), transform: Transform { translation: v3(x, -x, 0.0), rotation: pose(0.0, 0.0, yaw).orientation } };
    vec![
        case("scan_360", scan(header(1_700_000_000, 123_456_789, "laser"), [-pi, pi, 2.0 * pi / 360.0, 1e-5, 0.05, 0.12, 8.0], (0..360).map(|i| (0.5 + 0.01 * i as f64) as f32).collect(), (0..360).map(|i| (i % 7) as f32).collect())),
        case("scan_empty", scan(header(0, 0, ""), [0.0; 7], vec![], vec![])),
        case("scan_rep117_odd", scan(header(5, 999_999_999, "odd"), [-0.5, 0.5, 0.5, 0.0, 0.1, 0.1, 6.0], vec![f32::INFINITY, f32::NEG_INFINITY, f32::NAN], vec![1.0])),
        case("scan_long_frame", scan(header(7, 1, &("robot_with_a_rather_long_name/".repeat(11) + "laser_x")), [-1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0], vec![0.25, 0.75, 1.0], vec![])),
        case("odom", Odometry { header: header(12, 34, "odom"), child_frame_id: "base_footprint".into(), pose: PoseWithCovariance { pose: pose(1.5, -2.25, 0.7), covariance: c36(&cov) }, twist: TwistWithCovariance { twist: twist(0.4, -0.3), covariance: c36(&rev) } }),
        case("odom_odd_frames", Odometry { header: header(1, 2, "o"), child_frame_id: "bl".into(), pose: PoseWithCovariance { pose: pose(0.0, 0.0, 0.0), covariance: Covariance::default() }, twist: TwistWithCovariance { twist: twist(0.0, 0.0), covariance: Covariance::default() } }),
        case("path_empty", Path { header: header(3, 4, "map"), poses: vec![] }),
        case("path_5", Path { header: header(3, 4, "map"), poses: (0..5).map(|i| ps(header(3, i, &"m".repeat(i as usize + 1)), pose(0.5 * i as f64, 0.1 * i as f64 * i as f64, 0.2 * i as f64))).collect() }),
        case("goal", ps(header(99, 100, "map"), pose(10.0, -4.0, 3.0))),
        case("twist", twist(0.8, -1.25)),
        case("twist_stamped", TwistStamped { header: header(2_147_483_647, 5, "base_link"), twist: twist(-0.1, 2.0) }),
        case("tf", TfMessage { transforms: vec![tr("map", "odom", 1.0, 0.3), tr("odom", "base_link", 2.5, -1.0)] }),
        case("tf_empty", TfMessage { transforms: vec![] }),
    ]
}

#[test]
fn cdr_and_type_hashes_match_rosbags() {
    let py = util::ros_python();
    let dir = tempfile::tempdir().unwrap();
    let script = FsPath::new(env!("CARGO_MANIFEST_DIR")).join("tests/ros/cdr_cases.py");
    let out = std::process::Command::new(&py).arg(&script).arg("emit").arg(dir.path()).output().unwrap();
    assert!(out.status.success(), "emit: {}", String::from_utf8_lossy(&out.stderr));
    for (name, ours, roundtrip) in cases() {
        let theirs = std::fs::read(dir.path().join(format!("{name}.cdr"))).unwrap();
        assert_eq!(ours, theirs, "{name}: navrl's bytes differ from rosbags'");
        assert_eq!(roundtrip(&theirs), ours, "{name}: navrl decodes rosbags' bytes to another value");
        std::fs::write(dir.path().join(format!("{name}.navrl.cdr")), &ours).unwrap();
    }
    let out = std::process::Command::new(&py).arg(&script).arg("check").arg(dir.path()).output().unwrap();
    let msg = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    eprintln!("{}", msg.trim());
    assert!(out.status.success(), "rosbags refused navrl's CDR: {msg}");
    let hashes: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("hashes.json")).unwrap()).unwrap();
    for (ty, h) in hashes.as_object().unwrap() {
        assert_eq!(rihs01(ty).unwrap(), h.as_str().unwrap(), "{ty}");
    }
    assert_eq!(hashes.as_object().unwrap().len(), 7);
}
