"""ROS 2 CDR cases, checked with rosbags (an independent, pure-Python implementation).

    cdr_cases.py emit DIR    writes rosbags' CDR of every case (<case>.cdr) and what each
                             case holds (<case>.json, floats as bit patterns), plus
                             hashes.json: rosbags' RIHS01 hash of every type.
    cdr_cases.py check DIR   reads navrl's CDR (<case>.navrl.cdr) of the same cases,
                             deserialises it with rosbags, checks every field against
                             <case>.json and checks that rosbags re-serialises it to the
                             same bytes. Exits 1 on the first mismatch.
"""

import json
import math
import struct
import sys
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
TYPES = [
    "sensor_msgs/msg/LaserScan",
    "nav_msgs/msg/Odometry",
    "nav_msgs/msg/Path",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/Twist",
    "geometry_msgs/msg/TwistStamped",
    "tf2_msgs/msg/TFMessage",
]


def f32(x):
    return struct.unpack("<I", struct.pack("<f", x))[0]


def f64(x):
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def header(sec, nsec, frame):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame)


def vec3(x, y, z):
    return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def pose(x, y, yaw):
    q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    return T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.25), orientation=q)


def twist(v, w):
    return T["geometry_msgs/msg/Twist"](linear=vec3(v, -0.0, 1e-300), angular=vec3(0.5, -2.0, w))


def cases():
    """(case name, type, message)."""
    ls = T["sensor_msgs/msg/LaserScan"]
    f = lambda xs: np.array(xs, dtype=np.float32)
    yield "scan_360", "sensor_msgs/msg/LaserScan", ls(header=header(1700000000, 123456789, "laser"), angle_min=-math.pi, angle_max=math.pi, angle_increment=2 * math.pi / 360, time_increment=1e-5, scan_time=0.05, range_min=0.12, range_max=8.0, ranges=f([0.5 + 0.01 * i for i in range(360)]), intensities=f([float(i % 7) for i in range(360)]))
    yield "scan_empty", "sensor_msgs/msg/LaserScan", ls(header=header(0, 0, ""), angle_min=0.0, angle_max=0.0, angle_increment=0.0, time_increment=0.0, scan_time=0.0, range_min=0.0, range_max=0.0, ranges=f([]), intensities=f([]))
    yield "scan_rep117_odd", "sensor_msgs/msg/LaserScan", ls(header=header(5, 999999999, "odd"), angle_min=-0.5, angle_max=0.5, angle_increment=0.5, time_increment=0.0, scan_time=0.1, range_min=0.1, range_max=6.0, ranges=f([math.inf, -math.inf, math.nan]), intensities=f([1.0]))
    yield "scan_long_frame", "sensor_msgs/msg/LaserScan", ls(header=header(7, 1, "robot_with_a_rather_long_name/" * 11 + "laser_x"), angle_min=-1.0, angle_max=1.0, angle_increment=1.0, time_increment=0.0, scan_time=0.0, range_min=0.0, range_max=1.0, ranges=f([0.25, 0.75, 1.0]), intensities=f([]))
    od = T["nav_msgs/msg/Odometry"]
    cov = np.array([0.01 * i for i in range(36)], dtype=np.float64)
    yield "odom", "nav_msgs/msg/Odometry", od(header=header(12, 34, "odom"), child_frame_id="base_footprint", pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose(1.5, -2.25, 0.7), covariance=cov), twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist(0.4, -0.3), covariance=cov[::-1].copy()))
    yield "odom_odd_frames", "nav_msgs/msg/Odometry", od(header=header(1, 2, "o"), child_frame_id="bl", pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose(0.0, 0.0, 0.0), covariance=np.zeros(36)), twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist(0.0, 0.0), covariance=np.zeros(36)))
    ps = T["geometry_msgs/msg/PoseStamped"]
    path = T["nav_msgs/msg/Path"]
    yield "path_empty", "nav_msgs/msg/Path", path(header=header(3, 4, "map"), poses=[])
    yield "path_5", "nav_msgs/msg/Path", path(header=header(3, 4, "map"), poses=[ps(header=header(3, i, "m" * (i + 1)), pose=pose(0.5 * i, 0.1 * i * i, 0.2 * i)) for i in range(5)])
    yield "goal", "geometry_msgs/msg/PoseStamped", ps(header=header(99, 100, "map"), pose=pose(10.0, -4.0, 3.0))
    yield "twist", "geometry_msgs/msg/Twist", twist(0.8, -1.25)
    yield "twist_stamped", "geometry_msgs/msg/TwistStamped", T["geometry_msgs/msg/TwistStamped"](header=header(2147483647, 5, "base_link"), twist=twist(-0.1, 2.0))
    ts = T["geometry_msgs/msg/TransformStamped"]
    tr = lambda p, c, x, yaw: ts(header=header(8, 9, p), child_frame_id=c, transform=T["geometry_msgs/msg/Transform"](translation=vec3(x, -x, 0.0), rotation=pose(0, 0, yaw).orientation))
    yield "tf", "tf2_msgs/msg/TFMessage", T["tf2_msgs/msg/TFMessage"](transforms=[tr("map", "odom", 1.0, 0.3), tr("odom", "base_link", 2.5, -1.0)])
    yield "tf_empty", "tf2_msgs/msg/TFMessage", T["tf2_msgs/msg/TFMessage"](transforms=[])


def describe(m):
    """A message as JSON: floats as bit patterns (f32 arrays and f32 fields of LaserScan
    as 32-bit, everything else 64-bit), strings and integers as they are."""
    name = type(m).__name__
    out = {}
    for field in m.__dataclass_fields__:
        if field == "__msgtype__":
            continue
        v = getattr(m, field)
        if isinstance(v, np.ndarray):
            out[field] = [f32(x) for x in v] if v.dtype == np.float32 else [f64(x) for x in v]
        elif isinstance(v, list):
            out[field] = [describe(x) for x in v]
        elif isinstance(v, float):
            scan32 = name.startswith("sensor_msgs__msg__LaserScan")
            out[field] = f32(v) if scan32 else f64(v)
        elif hasattr(v, "__dataclass_fields__"):
            out[field] = describe(v)
        else:
            out[field] = v
    return out


def emit(d):
    d.mkdir(parents=True, exist_ok=True)
    for name, typ, m in cases():
        (d / f"{name}.cdr").write_bytes(bytes(TS.serialize_cdr(m, typ)))
        (d / f"{name}.json").write_text(json.dumps({"type": typ, "value": describe(m)}))
    (d / "hashes.json").write_text(json.dumps({t: TS.hash_rihs01(t) for t in TYPES}))


def check(d):
    n = 0
    for name, typ, m in cases():
        raw = (d / f"{name}.navrl.cdr").read_bytes()
        got = TS.deserialize_cdr(raw, typ)
        want = describe(m)
        if describe(got) != want:
            print(f"{name}: rosbags reads navrl's bytes as {describe(got)}, expected {want}")
            sys.exit(1)
        again = bytes(TS.serialize_cdr(got, typ))
        if again != raw:
            print(f"{name}: rosbags writes {again.hex()}, navrl wrote {raw.hex()}")
            sys.exit(1)
        n += 1
    print(f"rosbags read and re-wrote navrl's CDR of {n} cases identically")


if __name__ == "__main__":
    {"emit": emit, "check": check}[sys.argv[1]](Path(sys.argv[2]))
