"""The Python loop figures of issue 17, side by side in one run, against a release
server process this script starts (lockstep, columnar frames, 10,000 differential
robots): the lockstep loop with a new twist for every robot every step through binary
batches (observations back as numpy), the same loop through JSON, and one client
driving a realtime world through batch puts (commands applied per second, and every
command accounted for in `stats`). Writes the figure-record JSON.

    python bench/python_loop.py --server target/release/fleetsim-server --out target/bench/python.json
"""

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "python"))
import fleetsim  # noqa: E402

ap = argparse.ArgumentParser(description=__doc__)
ap.add_argument("--server", default="target/release/fleetsim-server")
ap.add_argument("--robots", type=int, default=10_000)
ap.add_argument("--out", default="target/bench/python.json")
args = ap.parse_args()
N = args.robots


def free_port():
    # The server binds it at once; on a clash it exits and this script says so.
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


port = free_port()
config = f"""
[world]
name = "pyloop"
step_hz = 100
publish_hz = 10
clock = "lockstep"
command_timeout = 0.0
publish_states = false
publish_odometry = false
frame_encoding = "columns"
threads = 1
[zenoh]
listen = ["tcp/127.0.0.1:{port}"]
multicast_scouting = false
[[fleet]]
prefix = "r"
count = {N}
drive = {{ type = "differential", wheel_separation = 0.4, wheel_radius = 0.05, max_wheel_speed = 2.0 }}
layout = {{ type = "grid", spacing = 1.0 }}
"""
cfg = tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False)
cfg.write(config)
cfg.close()
server = subprocess.Popen([args.server, cfg.name], stdout=subprocess.DEVNULL,
                          stderr=subprocess.DEVNULL, env=dict(os.environ, RUST_LOG="warn"))
figures = []


def figure(name, target, values, unit, passed=None):
    m, lo, hi = statistics.median(values), min(values), max(values)
    figures.append({"name": name, "target": target, "median": m, "min": lo, "max": hi,
                    "unit": unit, "pass": passed(m) if passed else None})
    print(f"| {name} | {target or ''} | {m:.4g} | {lo:.4g} – {hi:.4g} | {unit} |")


try:
    client = fleetsim.connect(f"tcp/127.0.0.1:{port}", timeout=30.0)
    world = client.world("pyloop", wait=60.0)
    ids = [f"r{i:0{len(str(N - 1))}d}" for i in range(N)]  # the fleet pads its indices
    rng = np.random.default_rng(0)
    world.step_batch(1)  # warm up

    def batch_loop(steps):
        t0 = time.perf_counter()
        for _ in range(steps):
            vx, w = rng.uniform(-0.5, 0.5, N), rng.uniform(-1.0, 1.0, N)
            frame = world.step_batch(1, fleetsim.Batch().twist(ids, vx=vx, omega=w))
            obs = frame.pose  # x, y, theta of every robot: a view of the reply
            assert obs.shape == (3, N) and np.isfinite(obs).all()
        return steps / (time.perf_counter() - t0)

    def json_loop(steps):
        t0 = time.perf_counter()
        for _ in range(steps):
            vx, w = rng.uniform(-0.5, 0.5, N), rng.uniform(-1.0, 1.0, N)
            cmds = {i: {"type": "twist", "vx": float(a), "omega": float(b)}
                    for i, a, b in zip(ids, vx, w)}
            frame = world.step(1, cmds)
            assert len(frame.states) == N
        return steps / (time.perf_counter() - t0)

    print("| figure | target | median | min – max | unit |\n|---|---|---|---|---|")
    batch = [batch_loop(50) for _ in range(5)]
    figure(f"Python lockstep loop, {N} robots, a new twist each per step, batches + columns",
           "≥ 100", batch, "steps/s", lambda m: m >= 100)
    figure("the same, robot-steps", "≥ 1e6", [b * N for b in batch], "robot-steps/s",
           lambda m: m >= 1e6)
    js = [json_loop(5) for _ in range(3)]
    figure("the same loop through JSON (step with a command object per robot)", None, js,
           "steps/s")
    figure("batches / JSON", None, [statistics.median(batch) / j for j in js], "ratio")

    # Realtime: one client puts batches as fast as it can for 5 s.
    world.set_mode("realtime")
    s0 = world.stats()[0]
    puts, t0 = 0, time.perf_counter()
    twist = fleetsim.Batch().twist(ids, vx=0.1, omega=0.1)
    while time.perf_counter() - t0 < 5.0:
        world.put_batch(twist)
        puts += 1
    sent_wall = time.perf_counter() - t0
    time.sleep(1.0)  # let the last batches arrive and be drained
    s1 = world.stats()[0]
    d = {k: s1["inbound"][k] - s0["inbound"][k] for k in s1["inbound"]}
    applied = s1["commands"] - s0["commands"]
    refused = s1["errors_total"] - s0["errors_total"]
    sent = puts * N
    accounted = applied + d["commands_superseded"] + d["commands_dropped"] + refused
    figure("one Python client, realtime batch puts: commands sent per second", None,
           [sent / sent_wall], "commands/s")
    figure("the same: commands applied per second", "≥ 1e6", [applied / sent_wall],
           "commands/s", lambda m: m >= 1e6)
    figure("the same: commands received by the server / sent", None,
           [d["commands_received"] / sent], "ratio")
    figure("the same: received − (applied + superseded + dropped + refused)", "0",
           [d["commands_received"] - accounted], "commands", lambda m: m == 0)
finally:
    server.terminate()
    server.wait(timeout=10)
    os.unlink(cfg.name)

os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
with open(args.out, "w") as f:
    json.dump({"figures": figures, "series": []}, f)
print(f"wrote {args.out}")
