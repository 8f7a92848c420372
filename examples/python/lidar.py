"""Closed loop on a lidar: a robot drives at another one until its lidar reads 0.5 m
ahead, in lockstep, each round trip returning the step's states and the latest scan.
Also counts the scans put on robot/<id>/scan/<sensor> meanwhile."""

import argparse
import json
import math

import fleetsim_zenoh as fleetsim

parser = fleetsim.add_args(argparse.ArgumentParser(description=__doc__))
parser.add_argument("--stop-at", type=float, default=0.5, help="range to stop at (m)")
args = parser.parse_args()

world = fleetsim.World.connect(args.endpoint, args.world)
world.set_mode("lockstep")
existing = {r["spec"]["id"] for r in world.robots("id=py-lidar-*")}
if existing:
    world.despawn(*existing)
Y = -50.0
world.spawn(
    {"id": "py-lidar-scout", "pose": {"x": 0.0, "y": Y, "theta": 0.0},
     "drive": {"type": "differential", "wheel_separation": 0.4, "wheel_radius": 0.05},
     "sensors": [{"type": "lidar", "id": "front", "pose": [0.1, 0.0, 0.0], "fov": 0.5,
                  "beams": 11, "range_min": 0.05, "range_max": 10.0, "rate_hz": 50.0}]},
    # The target: a 0.4 m × 1 m box footprint whose near face is at x = 2.8.
    {"id": "py-lidar-block", "pose": {"x": 3.0, "y": Y, "theta": 0.0},
     "drive": {"type": "omni3", "wheel_radius": 0.03, "base_radius": 0.15},
     "footprint": {"type": "box", "length": 0.4, "width": 1.0}},
)

received = []
sub = world.session.declare_subscriber(world.robot_key("py-lidar-scout", "scan/front"),
                                       lambda s: received.append(json.loads(s.payload.to_bytes())))
go = {"py-lidar-scout": {"type": "twist", "vx": 0.3}}
ahead, steps = math.inf, 0
while steps < 2000:
    states, scans = world.step_scans(1, go, ["py-lidar-scout"])
    steps += 1
    scan = scans.get(("py-lidar-scout", "front"))
    if scan is None:
        continue
    middle = scan["ranges"][len(scan["ranges"]) // 2]
    ahead = math.inf if middle is None else middle
    if ahead <= args.stop_at:
        world.step(1, {"py-lidar-scout": {"type": "stop"}})
        break
x = states["py-lidar-scout"]["pose"]["x"]
print(f"stopped after {steps} steps: lidar {ahead:.4f} m ahead, true gap {2.8 - (x + 0.1):.4f} m")
print(f"scans on the key: {len(received)}")
sub.undeclare()
world.despawn("py-lidar-scout", "py-lidar-block")
