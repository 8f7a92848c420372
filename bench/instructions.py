#!/usr/bin/env python3
"""Instructions per robot-step of the commanded step, counted by callgrind.

Timings on this shared host move by a quarter from one minute to the next; the count of
instructions a step executes does not. For each drive type of the benchmark fleet, and
for the mixed fleet, the `commanded` bench (sim/benches/commanded.rs) steps 100k robots
that get a new twist before every step, under `valgrind --tool=callgrind` counting only
its measured steps (the function `commanded::measured`: the world's step, not the
commands); and, once, the instructions per command of the batches applied before the
steps (`World::command_handles`). At the about 4 instructions a cycle this host runs the
step at (at its 2.45 GHz), ~10 instructions are a nanosecond.

    python bench/instructions.py [--steps 10] [--out target/bench/instructions.json] [--bin B]

Needs valgrind (Debian: `apt-get install valgrind`); without it, it says so and writes
nothing. Writes its figures in the figure-record schema of bench/report.py.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile

DRIVES = ["mixed", "differential", "diff_dynamics", "synchronous", "tricycle",
          "ackermann", "omni3", "mecanum"]
ROBOTS = 100_000
# Steps with new commands before the measured ones (past the first transients).
WARMUP = 20


def bench_binary() -> str:
    """Build the `commanded` bench and return its executable."""
    out = subprocess.run(
        ["cargo", "bench", "-p", "fleetsim-sim", "--features", "parallel",
         "--bench", "commanded", "--no-run", "--message-format=json"],
        check=True, stdout=subprocess.PIPE, text=True).stdout
    for line in out.splitlines():
        msg = json.loads(line)
        if msg.get("reason") == "compiler-artifact" and msg.get("executable") \
                and msg["target"]["name"] == "commanded":
            return msg["executable"]
    raise SystemExit("error: cargo built no `commanded` bench")


def count(binary: str, drive: str, steps: int, what: str = "commanded::measured") -> int:
    """Instructions callgrind counted in one run, in the calls of function `what`."""
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.run(
            ["valgrind", "--tool=callgrind", "--collect-atstart=no",
             f"--toggle-collect={what}",
             f"--callgrind-out-file={os.path.join(tmp, 'out')}",
             binary, "--drive", drive, "--robots", str(ROBOTS), "--warmup", str(WARMUP),
             "--steps", str(steps)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    m = re.search(r"Collected\s*:\s*(\d+)", proc.stdout)
    if proc.returncode != 0 or not m:
        raise SystemExit(f"error: callgrind on `{drive}` failed:\n{proc.stdout[-2000:]}")
    return int(m.group(1))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=10, help="measured steps per drive (≥ 1)")
    p.add_argument("--out", default="target/bench/instructions.json")
    p.add_argument("--bin", help="count this build of the `commanded` bench (another "
                   "commit's from 4e84a1b on, which has the bench, to compare) instead of building it here")
    args = p.parse_args()
    if args.steps < 1:
        p.error("--steps must be at least 1")
    if shutil.which("valgrind") is None:
        print("instructions: no valgrind on PATH; skipped", file=sys.stderr)
        return 0
    binary = args.bin or bench_binary()
    figures = []
    print("| figure | target | median | min – max | unit |")
    print("|---|---|---|---|---|")
    for drive in DRIVES:
        per = count(binary, drive, args.steps) / (ROBOTS * args.steps)
        what = "mixed fleet" if drive == "mixed" else f"{drive} robots"
        name = (f"instructions per robot-step, 100000 {what}, a new command every step "
                "(callgrind)")
        figures.append({"name": name, "target": None, "median": per, "min": per,
                        "max": per, "unit": "instructions", "pass": None})
        print(f"| {name} | | {per:.1f} | | instructions |", flush=True)
    # The commands applied before each step (every batch, the warm-up's too). The exact
    # name: a pattern would also toggle on any closure of it compiled on its own.
    per = count(binary, "mixed", args.steps, "fleetsim_sim::world::World::command_handles") / (
        ROBOTS * (WARMUP + args.steps))
    name = ("instructions per command applied (a batch of 100000 twists by handle, "
            "mixed fleet; callgrind)")
    figures.append({"name": name, "target": None, "median": per, "min": per,
                    "max": per, "unit": "instructions", "pass": None})
    print(f"| {name} | | {per:.1f} | | instructions |", flush=True)
    if os.path.dirname(args.out):
        os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"figures": figures, "series": []}, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
