#!/usr/bin/env python3
"""The baseline of issue 19: a hand-written numpy exact-arc step for differential robots.

100,000 differential-drive robots, each given new wheel speeds every step (two
precomputed sets, alternating, so that no step repeats the last one's inputs), stepped
by the lecture's exact arc (2.2.1: the pose turns about the ICC by ω·Δt), written the way
a numpy user would write it: whole-array expressions, the small-turn limit by np.where.
Only the pose (x, y, θ) is kept: no wheel angles, no limits, no flags. numpy's ufuncs
run on one thread.

    python bench/numpy_step.py [--robots 100000] [--steps 200] [--out target/bench/numpy.json]

Writes one figure (median of repeated runs, with its min and max) in the figure-record
schema of bench/report.py, which divides the commanded mixed fleet's one-thread rate
(sim/benches/figures.rs, the same bench/run) by it.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

# One thread, like the figure it is compared with (numpy's ufuncs use one anyway).
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

NAME = "numpy exact-arc step, {n} differential robots, new wheel speeds every step"
DT = 0.01
SEPARATION = 0.4


def step(x, y, th, vl, vr, dt):
    """One exact-arc step of every robot (lecture 2.2.1), in place."""
    v = 0.5 * (vl + vr)
    w = (vr - vl) / SEPARATION
    phi = w * dt
    small = np.abs(phi) < 1e-9
    safe = np.where(small, 1.0, phi)
    # Body-frame displacement: v·Δt·(sin φ/φ, (1 − cos φ)/φ), its limits at φ → 0.
    a = np.where(small, 1.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 * phi, (1.0 - np.cos(safe)) / safe)
    dx, dy = v * dt * a, v * dt * b
    c, s = np.cos(th), np.sin(th)
    x += c * dx - s * dy
    y += s * dx + c * dy
    th += phi


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robots", type=int, default=100_000)
    p.add_argument("--steps", type=int, default=200, help="steps per run")
    p.add_argument("--runs", type=int, default=9)
    p.add_argument("--out", default="target/bench/numpy.json")
    args = p.parse_args()
    n = args.robots

    rng = np.random.default_rng(7)
    x, y = np.arange(n) * 0.01, np.zeros(n)
    th = np.zeros(n)
    # Two sets of wheel speeds (m/s), alternating step by step.
    inputs = [
        (rng.uniform(0.1, 0.5, n), rng.uniform(0.1, 0.5, n)),
        (rng.uniform(0.1, 0.5, n), rng.uniform(0.1, 0.5, n)),
    ]
    step(x, y, th, *inputs[0], DT)  # warm up

    rates = []
    for _ in range(args.runs):
        t = time.perf_counter()
        for k in range(args.steps):
            step(x, y, th, *inputs[k & 1], DT)
        rates.append(n * args.steps / (time.perf_counter() - t))
    if not np.isfinite(x).all():
        print("error: the numpy step went non-finite", file=sys.stderr)
        return 1

    fig = {
        "name": NAME.format(n=n), "target": None, "median": statistics.median(rates),
        "min": min(rates), "max": max(rates), "unit": "robot-steps/s", "pass": None,
    }
    print(f"| {fig['name']} | | {fig['median']:.4e} | {fig['min']:.4e} – {fig['max']:.4e} "
          f"| robot-steps/s |")
    if os.path.dirname(args.out):
        os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"figures": [fig], "series": []}, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
