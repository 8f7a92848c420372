"""Dead reckoning of your own from a robot's raw encoder counts (PROTOCOL.md,
`robot/<id>/odom`), beside the server's estimate and the ground truth.

Spawns a differential robot whose encoders publish their counts and whose assumed wheel
radii are off by ∓1 %, drives it in lockstep along a curve, and integrates the counts
with the differential drive's forward kinematics (lecture 2.2.1) as exact arcs. Prints
how far this estimate is from the server's, and how far both drifted from the truth."""

import argparse
import json
import math
import time

import fleetsim_zenoh as fleetsim

parser = fleetsim.add_args(argparse.ArgumentParser(description=__doc__))
parser.add_argument("--steps", type=int, default=300)
args = parser.parse_args()

RID = "py-odom"
D, R, C = 0.4, 0.05, 4096          # wheel separation, wheel radius, counts per revolution
EPS = [-0.01, 0.01]                # the radius errors the odometry assumes, left and right

world = fleetsim.World.connect(args.endpoint, args.world)
world.set_mode("lockstep")
if world.robots(f"id={RID}"):
    world.despawn(RID)
world.spawn({"id": RID,
             "drive": {"type": "differential", "wheel_separation": D, "wheel_radius": R},
             "odometry": {"counts_per_rev": C, "radius_error": EPS, "encoders": True}})
odom = world.subscribe(world.robot_key(RID, "odom"))


def next_odom(t: float) -> dict:
    """The odometry message of sim time t (published before the step's reply)."""
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        sample = odom.try_recv()
        if sample is None:
            time.sleep(0.001)
            continue
        msg = json.loads(sample.payload.to_string())
        if abs(msg["time"] - t) < 1e-9:
            return msg
    raise TimeoutError(f"no odometry for t = {t}")


def arc(pose, d, dtheta):
    """Move (x, y, θ) along an arc of length d turning by dθ (exact; a line for dθ → 0)."""
    x, y, th = pose
    if abs(dtheta) < 1e-9:
        return (x + d * math.cos(th + dtheta / 2), y + d * math.sin(th + dtheta / 2),
                th + dtheta)
    k = d / dtheta
    return (x + k * (math.sin(th + dtheta) - math.sin(th)),
            y - k * (math.cos(th + dtheta) - math.cos(th)), th + dtheta)


mine = (0.0, 0.0, 0.0)
last = [0, 0]
msg = None
for k in range(args.steps):
    cmd = {RID: {"type": "wheels", "left": 0.3, "right": 0.3 + 0.1 * math.sin(k / 50)}}
    state = world.step(1, cmd)[RID]
    msg = next_odom(state["time"])
    counts = msg["encoders"]["wheels"]
    # d_i = 2π·ΔN_i·R_e/C_e with the radius the odometry assumes (lecture 2.2.2)
    d = [2 * math.pi * (counts[i] - last[i]) / C * R * (1 + EPS[i]) for i in range(2)]
    last = counts
    mine = arc(mine, (d[0] + d[1]) / 2, (d[1] - d[0]) / D)

est, truth = msg["pose"], msg["truth"]
print(f"own estimate vs server estimate: "
      f"{math.hypot(mine[0] - est['x'], mine[1] - est['y']):.3e} m")
print(f"server estimate vs truth: {msg['position_error']:.4f} m, "
      f"heading {msg['heading_error']:.4f} rad")
print(f"truth: ({truth['x']:.3f}, {truth['y']:.3f}, {truth['theta']:.3f})")
world.despawn(RID)
world.close()
