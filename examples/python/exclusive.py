"""Exclusive control from plain Zenoh: one session takes control of a robot and drives
it; a second session's commands are refused with `not_controller` (an error event)
until the first lets go, which stops the robot. Prints one line per stage."""

import argparse
import json
import time

import fleetsim_zenoh as fleetsim

parser = fleetsim.add_args(argparse.ArgumentParser(description=__doc__))
parser.add_argument("--robot", default="diff")
args = parser.parse_args()

owner = fleetsim.World.connect(args.endpoint, args.world)
other = fleetsim.World.connect(args.endpoint, args.world)
owner.set_mode("realtime")
events = owner.subscribe(f"{owner.prefix}/events/*")
states = owner.subscribe(owner.robot_key(args.robot, "state"))


def wait_for(what, pred, seconds=20.0):
    """The first message of a subscriber (events or states) that satisfies `pred`."""
    sub = events if what == "event" else states
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        sample = sub.try_recv()
        if sample is None:
            time.sleep(0.01)
            continue
        msg = json.loads(sample.payload.to_string())
        if pred(msg):
            return msg
    raise TimeoutError(f"no {what} as expected within {seconds} s")


token = owner.take_control(args.robot)
# Once the server has seen the token, the other session's commands bounce.
deadline = time.monotonic() + 20.0
while True:
    other.command(args.robot, {"type": "twist", "vx": 0.1})
    try:
        refused = wait_for("event", lambda e: e.get("code") == "not_controller", 0.2)
        break
    except TimeoutError:
        if time.monotonic() > deadline:
            raise
print("refused:", refused["code"], refused["robot"])

owner.command(args.robot, {"type": "twist", "vx": 0.3})
moving = wait_for("state", lambda s: abs(s["twist"]["vx"] - 0.3) < 1e-9)
print("owner drives: vx", moving["twist"]["vx"])

token.undeclare()
stopped = wait_for("event", lambda e: e["kind"] == "stopped" and "controller" in e["message"])
print("released:", stopped["message"])

other.command(args.robot, {"type": "twist", "vx": 0.2})
taken = wait_for("state", lambda s: abs(s["twist"]["vx"] - 0.2) < 1e-9)
print("other drives: vx", taken["twist"]["vx"])
other.command(args.robot, {"type": "stop"})
owner.close()
other.close()
