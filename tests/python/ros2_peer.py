"""A ROS 2 peer written from rmw_zenoh's design document and sources, not from fleetsim:
it reads the graph from the `@ros2_lv` liveliness tokens, announces itself as a node,
publishes geometry_msgs/Twist on a robot's cmd_vel and receives Odometry, TFMessage,
LaserScan and Clock — CDR by `rosbags`, GIDs by `xxhash`, attachments by `zenoh.ext`.

It drives a lockstep fleetsim world through fleetsim's own JSON protocol
(examples/python/fleetsim_zenoh.py), so that it can compare what ROS 2 receives with the
state the server reports for the same step, and prints one JSON object.
"""

import argparse
import json
import math
import os
import sys
import threading
import time

import xxhash
import zenoh
from rosbags.typesys import Stores, get_typestore
from zenoh.ext import Int64, z_serialize

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "examples", "python"))
import fleetsim_zenoh as fleetsim  # noqa: E402

TS = get_typestore(Stores.ROS2_JAZZY)
KINDS = {"NN": "node", "MP": "publisher", "MS": "subscription", "SS": "service", "SC": "client"}


def dds(ros_type):
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def data_key(domain, topic, ros_type):
    return f"{domain}/{topic.strip('/')}/{dds(ros_type)}/{TS.hash_rihs01(ros_type)}"


def unmangle(s):
    return s.replace("%", "/")


def parse_qos(q):
    parts = q.split(":")
    if len(parts) != 6:
        raise ValueError(f"QoS {q!r} has {len(parts)} fields, not 6")
    hist = parts[2].split(",")
    return {"reliability": parts[0], "durability": parts[1], "history": hist[0],
            "depth": hist[1] if len(hist) > 1 else ""}


def parse_token(key):
    """One liveliness token, as rmw_zenoh's graph cache reads it (Entity::make)."""
    p = key.split("/")
    if len(p) < 9 or p[0] != "@ros2_lv" or any(x == "" for x in p) or p[5] not in KINDS:
        raise ValueError(f"not an rmw_zenoh token: {key}")
    e = {"key": key, "domain": int(p[1]), "zid": p[2], "nid": int(p[3]), "eid": int(p[4]),
         "kind": KINDS[p[5]], "enclave": unmangle(p[6]), "namespace": unmangle(p[7]),
         "node": unmangle(p[8])}
    ns = e["namespace"]
    e["fqn"] = ("/" if ns == "/" else ns + "/") + e["node"]
    if e["kind"] != "node":
        if len(p) < 13:
            raise ValueError(f"an endpoint token with {len(p)} parts: {key}")
        e.update(topic=unmangle(p[9]), type=p[10], hash=p[11], qos=parse_qos(p[12]))
    return e


def graph(session, domain):
    entities, bad = [], []
    for reply in session.liveliness().get(f"@ros2_lv/{domain}/**", timeout=5.0):
        if reply.ok is None:
            continue
        key = str(reply.ok.key_expr)
        try:
            entities.append(parse_token(key))
        except ValueError as err:
            bad.append(str(err))
    return entities, bad


class Topic:
    """Every sample of one data key: payload and attachment."""

    def __init__(self, session, key):
        self.samples, self.lock = [], threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        att = sample.attachment.to_bytes() if sample.attachment is not None else b""
        with self.lock:
            self.samples.append((sample.payload.to_bytes(), att))

    def taken(self):
        with self.lock:
            return list(self.samples)


def attachment_report(samples, gids):
    """Checks on rmw_zenoh attachments: 33 bytes, GID of a known publisher, seq + 1 each."""
    out = {"count": len(samples), "all_33": True, "gid_known": True, "contiguous": True,
           "first_seq": None}
    last = None
    for _, att in samples:
        if len(att) != 33 or att[16] != 16:
            out["all_33"] = False
            continue
        seq = int.from_bytes(att[0:8], "little", signed=True)
        gid = att[17:33]
        if gid not in gids:
            out["gid_known"] = False
        if out["first_seq"] is None:
            out["first_seq"] = seq
        if last is not None and seq != last + 1:
            out["contiguous"] = False
        last = seq
    return out


def wait(cond, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.01)
    raise SystemExit(f"timed out waiting for {what}")


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--endpoint", required=True)
    ap.add_argument("--world", required=True)
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--robot", required=True, help="robot to drive through cmd_vel")
    ap.add_argument("--lidar-robot", help="robot whose first lidar to compare")
    ap.add_argument("--vx", type=float, default=0.4)
    ap.add_argument("--wz", type=float, default=0.3)
    ap.add_argument("--steps", type=int, default=20)
    args = ap.parse_args()
    d, ns = args.domain, f"/{args.robot}"

    world = fleetsim.World.connect(args.endpoint, args.world)
    session = world.session
    zid = str(session.info.zid())

    # 1. The graph, as `ros2 node list` / `ros2 topic list -t` would build it.
    wait(lambda: any(e["fqn"] == f"{ns}/fleetsim" for e in graph(session, d)[0]), 20,
         f"node {ns}/fleetsim")
    entities, bad = graph(session, d)
    publisher_gids = {xxhash.xxh3_128_intdigest(e["key"].encode()).to_bytes(16, "little")
                      for e in entities if e["kind"] == "publisher"}

    # 2. This peer as a node: NN, its cmd_vel publisher and its subscriptions.
    qos = ":2:,10:,:,:,,"
    me = f"@ros2_lv/{d}/{zid}/0"
    tokens = [session.liveliness().declare_token(f"{me}/0/NN/%/%/teleop")]
    pub_token = (f"{me}/1/MP/%/%/teleop/%{args.robot}%cmd_vel/{dds('geometry_msgs/msg/Twist')}/"
                 f"{TS.hash_rihs01('geometry_msgs/msg/Twist')}/{qos}")
    tokens.append(session.liveliness().declare_token(pub_token))
    subs = {
        "odom": Topic(session, data_key(d, f"{ns}/odom", "nav_msgs/msg/Odometry")),
        "ground_truth": Topic(session, data_key(d, f"{ns}/ground_truth", "nav_msgs/msg/Odometry")),
        "tf": Topic(session, data_key(d, "/tf", "tf2_msgs/msg/TFMessage")),
        "clock": Topic(session, data_key(d, "/clock", "rosgraph_msgs/msg/Clock")),
    }
    if args.lidar_robot:
        subs["scan"] = Topic(session, data_key(d, f"/{args.lidar_robot}/scan",
                                               "sensor_msgs/msg/LaserScan"))
    time.sleep(0.2)  # let the subscriptions reach the server (no handshake exists)

    # 3. Twist on cmd_vel, with rmw_zenoh's attachment, until the server applies it.
    Twist, Vector3 = TS.types["geometry_msgs/msg/Twist"], TS.types["geometry_msgs/msg/Vector3"]
    twist = Twist(linear=Vector3(x=args.vx, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=args.wz))
    payload = bytes(TS.serialize_cdr(twist, "geometry_msgs/msg/Twist"))
    gid = xxhash.xxh3_128_intdigest(pub_token.encode()).to_bytes(16, "little")
    cmd_key = data_key(d, f"{ns}/cmd_vel", "geometry_msgs/msg/Twist")
    seq = 0
    applied = False
    world.set_mode("lockstep")
    for _ in range(200):
        seq += 1
        att = z_serialize((Int64(seq), Int64(time.time_ns()), gid)).to_bytes()
        session.put(cmd_key, payload, attachment=att)
        states = world.step(1)
        if abs(states[args.robot]["twist"]["vx"]) > 1e-9:
            applied = True
            break
        time.sleep(0.02)
    if not applied:
        raise SystemExit("the Twist on cmd_vel was never applied")

    # 4. Steps; each reply's state is fleetsim's own truth for that sim time.
    truth, scans = {}, {}
    for _ in range(args.steps):
        st, sc = world.step_scans(1, None, [args.lidar_robot] if args.lidar_robot else [])
        s = st[args.robot]
        truth[round(s["time"] * 1e9)] = s
        for (robot, _sensor), scan in sc.items():
            if robot == args.lidar_robot:
                scans[round(scan["time"] * 1e9)] = scan
    last_ns = max(truth)

    def stamp_ns(h):
        return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec

    def clock_ns(p):
        c = TS.deserialize_cdr(p, "rosgraph_msgs/msg/Clock").clock
        return c.sec * 1_000_000_000 + c.nanosec

    wait(lambda: any(stamp_ns(TS.deserialize_cdr(p, "nav_msgs/msg/Odometry").header) == last_ns
                     for p, _ in subs["odom"].taken()), 10, "odom of the last step")
    wait(lambda: any(clock_ns(p) == last_ns for p, _ in subs["clock"].taken()), 10,
         "/clock of the last step")

    def yaw(q):
        return 2.0 * math.atan2(q.z, q.w)

    def wrap(a):
        return math.atan2(math.sin(a), math.cos(a))

    result = {"zid": zid, "entities": entities, "bad_tokens": bad, "applied_after_puts": seq,
              "topics": {}}
    for name, topic in subs.items():
        taken = topic.taken()
        rep = attachment_report(taken, publisher_gids)
        rep["reserialized_equal"] = True
        rep["sizes"] = sorted({len(p) for p, _ in taken})
        result["topics"][name] = rep
    for name in ("odom", "ground_truth"):
        errs, matched, frames = [], 0, set()
        for p, _ in subs[name].taken():
            m = TS.deserialize_cdr(p, "nav_msgs/msg/Odometry")
            if bytes(TS.serialize_cdr(m, "nav_msgs/msg/Odometry")) != p:
                result["topics"][name]["reserialized_equal"] = False
            frames.add((m.header.frame_id, m.child_frame_id))
            s = truth.get(stamp_ns(m.header))
            if s is None:
                continue
            matched += 1
            pos = m.pose.pose.position
            errs.append(max(abs(pos.x - s["pose"]["x"]), abs(pos.y - s["pose"]["y"]),
                            abs(wrap(yaw(m.pose.pose.orientation) - s["pose"]["theta"])),
                            abs(m.twist.twist.linear.x - s["twist"]["vx"]),
                            abs(m.twist.twist.angular.z - s["twist"]["omega"])))
        result["topics"][name].update(matched=matched, max_error=max(errs) if errs else None,
                                      frames=sorted(frames))
    last = None
    tf_errs, tf_frames = [], set()
    for p, _ in subs["tf"].taken():
        m = TS.deserialize_cdr(p, "tf2_msgs/msg/TFMessage")
        if bytes(TS.serialize_cdr(m, "tf2_msgs/msg/TFMessage")) != p:
            result["topics"]["tf"]["reserialized_equal"] = False
        for t in m.transforms:
            tf_frames.add((t.header.frame_id, t.child_frame_id))
            s = truth.get(stamp_ns(t.header))
            if t.child_frame_id == f"{args.robot}/base_link" and s is not None:
                tr = t.transform.translation
                tf_errs.append(max(abs(tr.x - s["pose"]["x"]), abs(tr.y - s["pose"]["y"]),
                                   abs(wrap(yaw(t.transform.rotation) - s["pose"]["theta"]))))
    result["topics"]["tf"].update(matched=len(tf_errs), max_error=max(tf_errs) if tf_errs else None,
                                  frames=sorted(tf_frames))
    clocks = [clock_ns(p) for p, _ in subs["clock"].taken()]
    result["topics"]["clock"].update(first_ns=min(clocks), last_ns=max(clocks),
                                     monotonic=clocks == sorted(clocks), step_ns=sorted(truth))
    if "scan" in subs:
        diffs, matched = [], 0
        for p, _ in subs["scan"].taken():
            m = TS.deserialize_cdr(p, "sensor_msgs/msg/LaserScan")
            if bytes(TS.serialize_cdr(m, "sensor_msgs/msg/LaserScan")) != p:
                result["topics"]["scan"]["reserialized_equal"] = False
            ref = scans.get(stamp_ns(m.header))
            if ref is None:
                continue
            matched += 1
            want = [math.inf if r is None else (-math.inf if r == -1 else r) for r in ref["ranges"]]
            got = [float(r) for r in m.ranges]
            same = len(got) == len(want) and all(
                (math.isinf(a) and a == b) or abs(a - b) <= 1e-6 * max(1.0, abs(b))
                for a, b in zip(got, want))
            diffs.append(same)
            result["topics"]["scan"]["frame"] = m.header.frame_id
            result["topics"]["scan"]["beams"] = len(got)
            result["topics"]["scan"]["angle_min"] = float(m.angle_min)
        result["topics"]["scan"].update(matched=matched, all_equal=all(diffs) and bool(diffs))
    result["final"] = truth[last_ns]
    for t in tokens:
        t.undeclare()
    print(json.dumps(result))


if __name__ == "__main__":
    main()
