"""Spawn a small mixed fleet (every drive type) and drive it in lockstep: one round trip
per step, each carrying the commands to apply. Prints each robot's final pose."""

import argparse
import math

import fleetsim_zenoh as fleetsim

parser = fleetsim.add_args(argparse.ArgumentParser(description=__doc__))
parser.add_argument("--steps", type=int, default=200)
args = parser.parse_args()

DRIVES = {
    "differential": {"wheel_separation": 0.4, "wheel_radius": 0.05},
    "diff_dynamics": {"wheel_separation": 0.4, "wheel_radius": 0.05, "mass": 10.0,
                      "inertia": 0.2, "wheel_inertia": 0.002, "friction": 0.05,
                      "max_torque": 0.5},
    "synchronous": {"wheel_radius": 0.05},
    "tricycle": {"wheelbase": 0.5, "wheel_radius": 0.1},
    "ackermann": {"wheelbase": 0.6, "track": 0.4, "wheel_radius": 0.08},
    "omni3": {"wheel_radius": 0.03, "base_radius": 0.15},
    "mecanum": {"wheel_radius": 0.05, "half_length": 0.2, "half_width": 0.15},
}

world = fleetsim.World.connect(args.endpoint, args.world)
world.set_mode("lockstep")
ids = [f"py-{kind}" for kind in DRIVES]
existing = {r["spec"]["id"] for r in world.robots("id=py-*")}
if existing:
    world.despawn(*existing)
world.spawn(*[{"id": f"py-{kind}", "drive": {"type": kind, **params},
               "pose": {"x": 2.0 * i, "y": 10.0, "theta": 0.0}}
              for i, (kind, params) in enumerate(DRIVES.items())])

native = {
    "py-differential": {"type": "wheels", "left": 0.2, "right": 0.3},
    "py-diff_dynamics": {"type": "torques", "left": 0.01, "right": 0.012},
    "py-synchronous": {"type": "synchronous", "v": 0.3, "omega": 0.2},
    "py-tricycle": {"type": "tricycle", "v": 0.4, "steer": 0.3},
    "py-ackermann": {"type": "ackermann", "v": 0.5, "steer": 0.4},
    "py-omni3": {"type": "omni3", "wheels": [0.1, 0.2, -0.15]},
    "py-mecanum": {"type": "mecanum", "wheels": [0.2, 0.3, 0.3, 0.2]},
}
states = world.step(1, native)
for _ in range(args.steps - 1):
    states = world.step(1)
dt = 1.0 / world.stats()[0]["clock"]["step_hz"]

for rid in ids:
    s = states[rid]
    p = s["pose"]
    print(f"{rid:18s} t={s['time']:6.2f}  x={p['x']:8.4f}  y={p['y']:8.4f}  θ={p['theta']:7.4f}")

# The differential robot against the lecture's closed form (**), from (0, 10, 0).
vl, vr, d, t = 0.2, 0.3, 0.4, args.steps * dt
r = d / 2 * (vr + vl) / (vr - vl)
x, y = r * math.sin(t * (vr - vl) / d), r - r * math.cos(t * (vr - vl) / d) + 10.0
p = states["py-differential"]["pose"]
err = math.hypot(p["x"] - x, p["y"] - y)
print(f"differential vs closed form: {err:.2e} m")
assert err < 1e-9, err
world.despawn(*ids)
world.close()
