"""A ROS 2 node written from rmw_zenoh's design document, on eclipse-zenoh and rosbags
(no ROS install, no navrl code): it joins the graph as rmw_zenoh would, watches what
navrl puts on the wire, and reports.

    ros_node.py ENDPOINT SECONDS [DOMAIN]

It declares its own liveliness tokens (a node, and subscriptions to /cmd_vel, /scan,
/odom, /plan), subscribes to those topics on their exact typed keys, and checks:
- every sample carries rmw_zenoh's 33-byte attachment: i64 sequence number, i64
  source timestamp (ns), 0x10, a 16-byte GID; sequence numbers increase per GID;
- every payload deserialises with rosbags as its type;
- the liveliness tokens parse as rmw_zenoh's (node, publishers, subscriptions).

The last line printed is one JSON object with what it saw.
"""

import json
import struct
import sys
import threading
import time

import zenoh
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_JAZZY)
TOPICS = {
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/scan": "sensor_msgs/msg/LaserScan",
    "/odom": "nav_msgs/msg/Odometry",
    "/plan": "nav_msgs/msg/Path",
}


def dds(ty):
    pkg, kind, name = ty.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def key(domain, topic, ty):
    return f"{domain}/{topic.strip('/')}/{dds(ty)}/{TS.hash_rihs01(ty)}"


def parse_token(k):
    """rmw_zenoh's liveliness token: a dict, or an error string."""
    p = k.split("/")
    if len(p) < 9 or p[0] != "@ros2_lv" or any(x == "" for x in p[:9]):
        return f"not a token: {k}"
    tok = {"domain": int(p[1]), "zid": p[2], "nid": int(p[3]), "eid": int(p[4]), "kind": p[5], "enclave": p[6].replace("%", "/"), "namespace": p[7].replace("%", "/"), "node": p[8]}
    if tok["kind"] not in ("NN", "MP", "MS"):
        return f"unknown entity kind {tok['kind']}: {k}"
    if tok["kind"] != "NN":
        if len(p) < 13:
            return f"endpoint token without topic, type, hash and QoS: {k}"
        tok.update({"topic": p[9].replace("%", "/"), "type": p[10], "hash": p[11], "qos": p[12]})
        q = p[12].split(":")
        if len(q) < 6 or len(q[2].split(",")) < 2 or len(q[5].split(",")) < 3:
            return f"QoS {p[12]} does not parse: {k}"
    return tok


class Topic:
    def __init__(self, name, ty):
        self.name, self.ty = name, ty
        self.samples = 0
        self.bad = []
        self.last_seq = {}
        self.arrivals = []
        self.lock = threading.Lock()

    def on(self, sample):
        now = time.time_ns()
        with self.lock:
            self.samples += 1
            self.arrivals.append(now)
            att = sample.attachment
            if att is None:
                self.bad.append("no attachment")
                return
            b = att.to_bytes()
            if len(b) != 33 or b[16] != 0x10:
                self.bad.append(f"attachment {b.hex()} is not rmw_zenoh's 33 bytes")
                return
            seq, stamp = struct.unpack("<qq", b[:16])
            gid = b[17:].hex()
            if gid in self.last_seq and seq <= self.last_seq[gid]:
                self.bad.append(f"sequence number {seq} after {self.last_seq[gid]}")
            self.last_seq[gid] = seq
            if abs(now - stamp) > 5_000_000_000:
                self.bad.append(f"source timestamp {stamp} is {abs(now - stamp) / 1e9:.1f} s off")
            try:
                TS.deserialize_cdr(sample.payload.to_bytes(), self.ty)
            except Exception as e:
                self.bad.append(f"rosbags cannot read the payload: {e}")

    def report(self):
        with self.lock:
            gaps = [(b - a) / 1e6 for a, b in zip(self.arrivals, self.arrivals[1:])]
            span = (self.arrivals[-1] - self.arrivals[0]) / 1e9 if len(self.arrivals) > 1 else 0.0
            return {"samples": self.samples, "rate_hz": (len(self.arrivals) - 1) / span if span > 0 else 0.0, "max_gap_ms": max(gaps) if gaps else None, "publishers": len(self.last_seq), "first_seq": min(self.last_seq.values()) if self.last_seq else None, "problems": self.bad[:10], "problem_count": len(self.bad)}


def main():
    endpoint, seconds = sys.argv[1], float(sys.argv[2])
    domain = int(sys.argv[3]) if len(sys.argv) > 3 else 0
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    zid = str(session.info.zid())
    tokens_seen = {}
    lock = threading.Lock()

    def on_token(s):
        with lock:
            tokens_seen[str(s.key_expr)] = s.kind == zenoh.SampleKind.PUT

    lv = session.liveliness().declare_subscriber(f"@ros2_lv/{domain}/**", on_token, history=True)
    own = [session.liveliness().declare_token(f"@ros2_lv/{domain}/{zid}/0/0/NN/%/%/ros_test_node")]
    topics, subs = {}, []
    for i, (name, ty) in enumerate(TOPICS.items(), start=1):
        t = Topic(name, ty)
        topics[name] = t
        own.append(session.liveliness().declare_token(f"@ros2_lv/{domain}/{zid}/0/{i}/MS/%/%/ros_test_node/{name.replace('/', '%')}/{dds(ty)}/{TS.hash_rihs01(ty)}/::,10:,:,:,,"))
        subs.append(session.declare_subscriber(key(domain, name, ty), t.on))
    time.sleep(seconds)
    with lock:
        live = [k for k, up in tokens_seen.items() if up]
    parsed = [parse_token(k) for k in live]
    errors = [p for p in parsed if isinstance(p, str)]
    ents = [p for p in parsed if isinstance(p, dict)]
    nodes = sorted({(e["namespace"], e["node"]) for e in ents if e["kind"] == "NN"})
    pubs = sorted({(e["node"], e["topic"], e["type"], e["hash"]) for e in ents if e["kind"] == "MP"})
    subs_t = sorted({(e["node"], e["topic"], e["type"]) for e in ents if e["kind"] == "MS"})
    report = {
        "topics": {n: t.report() for n, t in topics.items()},
        "nodes": [f"{ns.rstrip('/')}/{n}" for ns, n in nodes],
        "publishers": [{"node": n, "topic": t, "type": ty, "hash": h} for n, t, ty, h in pubs],
        "subscriptions": [{"node": n, "topic": t, "type": ty} for n, t, ty in subs_t],
        "token_errors": errors,
        "expected_hashes": {ty: TS.hash_rihs01(ty) for ty in TOPICS.values()},
    }
    for s in subs:
        s.undeclare()
    lv.undeclare()
    for t in own:
        t.undeclare()
    session.close()
    print(json.dumps(report))


if __name__ == "__main__":
    main()
