"""Drive one robot along a 1 m square in real time, closing the loop on its published
state: forward 1 m, turn 90° in place, four times. Any drive that can turn in place
works (differential, synchronous, tricycle with α = ±90°, omni, mecanum)."""

import argparse
import json
import math
import time

import fleetsim_zenoh as fleetsim

parser = fleetsim.add_args(argparse.ArgumentParser(description=__doc__))
parser.add_argument("--robot", default="diff")
parser.add_argument("--side", type=float, default=1.0)
args = parser.parse_args()

world = fleetsim.World.connect(args.endpoint, args.world)
world.set_mode("realtime")
states = world.subscribe(world.robot_key(args.robot, "state"))


def latest():
    """The newest published state (waiting for one if none is queued)."""
    state = None
    deadline = time.monotonic() + 5.0
    while state is None or (sample := states.try_recv()) is not None:
        if state is not None:
            state = json.loads(sample.payload.to_string())
        else:
            sample = states.recv()
            state = json.loads(sample.payload.to_string())
        if time.monotonic() > deadline:
            break
    return state


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


start = latest()["pose"]
corners = []
heading = start["theta"]
x, y = start["x"], start["y"]
for side in range(4):
    # forward, re-sent at 20 Hz so that the command timeout never fires
    while True:
        p = latest()["pose"]
        if math.hypot(p["x"] - x, p["y"] - y) >= args.side - 0.01:
            break
        world.command(args.robot, {"type": "twist", "vx": 0.5, "omega": 0.0})
        time.sleep(0.05)
    world.command(args.robot, {"type": "stop"})
    heading = wrap(heading + math.pi / 2)
    while True:
        p = latest()["pose"]
        err = wrap(heading - p["theta"])
        if abs(err) < 0.01:
            break
        world.command(args.robot, {"type": "twist", "vx": 0.0,
                                   "omega": max(-1.0, min(1.0, 3.0 * err))})
        time.sleep(0.05)
    world.command(args.robot, {"type": "stop"})
    x, y = p["x"], p["y"]
    corners.append((round(x, 2), round(y, 2)))
    print(f"corner {side + 1}: ({x:.3f}, {y:.3f}) heading {math.degrees(p['theta']):.1f}°")

gap = math.hypot(x - start["x"], y - start["y"])
print(f"square done: back within {gap:.3f} m of the start")
world.close()
