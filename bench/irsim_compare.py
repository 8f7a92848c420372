#!/usr/bin/env python3
"""Peer comparison of fleetsim against IR-SIM on the same mixed fleet.

Both simulators step the same fleet: N robots (default 30), in equal thirds
differential, omnidirectional and Ackermann, each driven with constant inputs
along a counter-clockwise circle of radius 1 m at 1 m/s, for 10 s at
dt = 0.01 s (1000 steps). The script

  * steps the fleet in IR-SIM, timing only the stepping loop, ``--repeats``
    times, and measures each robot's distance to the exact circle after 10 s;
  * reads the same figures for fleetsim from ``--fleetsim-json PATH`` or from
    the stdout of ``--fleetsim-cmd "..."`` (a fleetsim bench binary);
  * prints robot-steps/s of both and their ratio, and the largest position
    error per drive type of both and their ratio;
  * writes the figures to ``--out`` (default target/bench/irsim.json) in the
    figure-record schema that bench/report.py reads.

The JSON expected from fleetsim:

    {"robots": 30, "steps": 1000, "dt": 0.01,
     "robot_steps_per_s": {"median": f, "min": f, "max": f},
     "position_error": {"differential": f, "omni3": f, "ackermann": f}}

What IR-SIM does (read from its source, ir-sim 2.12.0):

  * Every model integrates with explicit (forward) Euler: the pose moves along
    the heading of the *start* of the step, then the heading advances by
    omega * dt (``irsim/lib/algorithm/kinematics.py``).
  * ``diff``: state [x, y, theta], input [v, omega].
  * ``omni``: input [forward, lateral] in the body frame and the heading never
    changes, so it cannot follow a circle with a constant body-frame input.
    ``omni_angular`` takes [forward, lateral, yaw_rate] in the body frame and
    integrates theta; that is the omnidirectional model used here.
  * ``acker`` (mode "steer", the default): state [x, y, theta, steer], input
    [v, steering angle]. The rates are x' = v cos(theta), y' = v sin(theta),
    theta' = v tan(steer) / wheelbase, i.e. the bicycle model with the
    reference point on the rear axle (the car's rectangle is drawn offset so
    that the state point sits on the rear axle). The steering angle used in a
    step is the one *stored in the state*; the commanded angle is written to
    the state at the end of the step, so a car starting with steer = 0 would
    drive the first step straight. We start the cars with steer already at the
    commanded angle, so the first step turns like every other one (and the
    comparison measures integration error, not a one-step actuation lag).
  * The wheelbase is that of the kinematics (default 1.0 m, ``--wheelbase``).
    For a rear-axle radius R the steering angle is atan(wheelbase / R); the
    yaw rate v tan(steer) / wheelbase = v / R does not depend on the
    wheelbase, so neither does the error.

How the run is kept to kinematics: the world is built headless (no figure,
no window, no keyboard or mouse), ``collision_mode: unobstructed`` (nothing
stops on contact), every robot ``unobstructed: true``, no sensors, no
behaviour, noise off, a goal far away so arrival never fires, and velocity
limits wide enough that no input is clipped. IR-SIM has no switch for the
bookkeeping its ``env.step`` still does each step (rebuilding its shapely
STRtree of object geometries and one batched collision query); that is part
of stepping a world in IR-SIM and is timed with it.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass

# Drive types, by the names fleetsim's JSON uses, in the order robots are dealt.
DRIVES = ("differential", "omni3", "ackermann")

# The IR-SIM kinematics standing in for each fleetsim drive type.
IRSIM_KINEMATICS = {"differential": "diff", "omni3": "omni_angular", "ackermann": "acker"}

# The circle every robot drives.
RADIUS = 1.0  # m
SPEED = 1.0  # m/s, so the yaw rate is SPEED / RADIUS = 1 rad/s

# A goal so far away that IR-SIM's arrival check never fires.
FAR_GOAL = [1.0e6, 1.0e6, 0.0]


@dataclass
class Robot:
    """One robot of the fleet: its drive type and start pose (theta0 = 0)."""

    drive: str
    x0: float
    y0: float


def make_fleet(n: int, spacing: float) -> list[Robot]:
    """N robots on a square grid `spacing` metres apart, drive types dealt in turn.

    Dealing round-robin gives equal thirds when 3 divides N (and thirds that
    differ by at most one robot otherwise). Circles of radius 1 m on a grid
    5 m apart never touch, so no two robots ever meet.
    """
    cols = max(1, math.ceil(math.sqrt(n)))
    return [
        Robot(DRIVES[i % len(DRIVES)], (i % cols) * spacing, (i // cols) * spacing)
        for i in range(n)
    ]


def analytic_position(robot: Robot, t: float) -> tuple[float, float]:
    """Exact position at time t on the counter-clockwise circle of radius 1 m.

    Start (x0, y0) with heading 0, centre (x0, y0 + R); the reference point is
    the robot centre (differential, omni) or the rear axle (Ackermann).
    """
    phi = SPEED / RADIUS * t
    return robot.x0 + RADIUS * math.sin(phi), robot.y0 + RADIUS * (1.0 - math.cos(phi))


def steering_angle(wheelbase: float) -> float:
    """Steering angle of a rear-axle-referenced bicycle model on radius RADIUS."""
    return math.atan(wheelbase / RADIUS)


# --------------------------------------------------------------------------
# IR-SIM side
# --------------------------------------------------------------------------


def import_irsim():
    """Import IR-SIM quietly.

    On import IR-SIM tries interactive matplotlib backends (TkAgg, Qt5Agg) and
    prints a line for each one that fails; headless, they all do. Nothing is
    ever drawn here, so Agg is asked for and those lines are swallowed.
    """
    os.environ.setdefault("MPLBACKEND", "Agg")
    with contextlib.redirect_stdout(io.StringIO()):
        import irsim
    return irsim


def irsim_world(fleet: list[Robot], dt: float, wheelbase: float) -> dict:
    """The IR-SIM world configuration (the content of its YAML file) for the fleet."""
    steer = steering_angle(wheelbase)
    span = max(max(r.x0 for r in fleet), max(r.y0 for r in fleet)) + 10.0
    robots = []
    for r in fleet:
        entry = {
            "number": 1,
            "kinematics": {"name": IRSIM_KINEMATICS[r.drive]},
            "goal": FAR_GOAL,
            "unobstructed": True,
        }
        if r.drive == "ackermann":
            # State [x, y, theta, steer], starting with the wheels already turned.
            entry["state"] = [r.x0, r.y0, 0.0, steer]
            entry["kinematics"]["mode"] = "steer"  # input [v, steering angle]
            entry["kinematics"]["wheelbase"] = wheelbase
            entry["shape"] = {
                "name": "rectangle",
                "length": wheelbase + 0.5,
                "width": 0.6,
                "wheelbase": wheelbase,
            }
            entry["vel_max"] = [2.0, 1.5]
            entry["vel_min"] = [-2.0, -1.5]
        else:
            entry["state"] = [r.x0, r.y0, 0.0]
            entry["shape"] = {"name": "circle", "radius": 0.2}
            dims = 3 if r.drive == "omni3" else 2
            entry["vel_max"] = [2.0] * dims
            entry["vel_min"] = [-2.0] * dims
        robots.append(entry)
    return {
        "world": {
            "height": span,
            "width": span,
            "offset": [-5.0, -5.0],
            "step_time": dt,
            "collision_mode": "unobstructed",
            "control_mode": "auto",
        },
        "robot": robots,
    }


def irsim_inputs(fleet: list[Robot], wheelbase: float):
    """The constant input of every robot, as the column vectors IR-SIM takes."""
    import numpy as np

    steer = steering_angle(wheelbase)
    omega = SPEED / RADIUS
    inputs = {
        "differential": [[SPEED], [omega]],  # [v, omega]
        "omni3": [[SPEED], [0.0], [omega]],  # body [forward, lateral, yaw rate]
        "ackermann": [[SPEED], [steer]],  # [v, steering angle]
    }
    return [np.array(inputs[r.drive], dtype=float) for r in fleet]


def run_irsim_once(world_file: str, fleet: list[Robot], steps: int, dt: float,
                   wheelbase: float) -> tuple[float, dict[str, float]]:
    """Build a fresh headless IR-SIM world, step it, return (seconds, max error per drive)."""
    env = import_irsim().make(world_file, headless=True, log_level="ERROR")
    robots = env.robot_list
    if len(robots) != len(fleet):
        raise RuntimeError(f"IR-SIM built {len(robots)} robots, expected {len(fleet)}")
    actions = irsim_inputs(fleet, wheelbase)
    first_id = robots[0].id  # robots are created first, with consecutive ids

    start = time.perf_counter()
    for _ in range(steps):
        # A list of actions with one id applies them to that object and the
        # ones after it, in order: one action per robot.
        env.step(actions, action_id=first_id)
    elapsed = time.perf_counter() - start

    t = steps * dt
    errors = {d: 0.0 for d in DRIVES}
    for robot, obj in zip(fleet, robots):
        x, y = float(obj.state[0, 0]), float(obj.state[1, 0])
        ax, ay = analytic_position(robot, t)
        errors[robot.drive] = max(errors[robot.drive], math.hypot(x - ax, y - ay))
    env.end(0)
    return elapsed, errors


def run_irsim(fleet: list[Robot], steps: int, dt: float, repeats: int,
              wheelbase: float) -> dict:
    """Repeat the IR-SIM run; robot-steps/s statistics and the position errors."""
    import yaml

    with tempfile.TemporaryDirectory(prefix="irsim-compare-") as tmp:
        world_file = os.path.join(tmp, "fleet.yaml")
        with open(world_file, "w") as f:
            yaml.safe_dump(irsim_world(fleet, dt, wheelbase), f)

        rates, seconds, errors = [], [], None
        for k in range(repeats):
            elapsed, errors = run_irsim_once(world_file, fleet, steps, dt, wheelbase)
            seconds.append(elapsed)
            rates.append(len(fleet) * steps / elapsed)
            print(f"  IR-SIM run {k + 1}/{repeats}: {elapsed:.3f} s, "
                  f"{rates[-1]:.4g} robot-steps/s", file=sys.stderr)

    return {
        "robot_steps_per_s": {
            "median": statistics.median(rates), "min": min(rates), "max": max(rates),
        },
        "seconds": {"median": statistics.median(seconds), "min": min(seconds),
                    "max": max(seconds)},
        "position_error": errors,
    }


# --------------------------------------------------------------------------
# fleetsim side
# --------------------------------------------------------------------------


def parse_fleetsim(text: str, origin: str) -> dict:
    """Parse and check fleetsim's JSON; `origin` names where it came from."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        # A command may print other lines too: take the last line that is a JSON object.
        data = None
        for line in reversed(text.strip().splitlines()):
            line = line.strip()
            if line.startswith("{"):
                try:
                    data = json.loads(line)
                    break
                except json.JSONDecodeError:
                    continue
        if data is None:
            raise SystemExit(f"error: no JSON object in {origin}")
    try:
        rate = data["robot_steps_per_s"]
        for key in ("median", "min", "max"):
            float(rate[key])
        for drive in DRIVES:
            float(data["position_error"][drive])
    except (KeyError, TypeError, ValueError) as e:
        raise SystemExit(f"error: {origin} lacks a field of the expected shape: {e!r}")
    return data


def load_fleetsim(args) -> dict:
    """fleetsim's figures from --fleetsim-json or from the stdout of --fleetsim-cmd."""
    if args.fleetsim_json:
        with open(args.fleetsim_json) as f:
            return parse_fleetsim(f.read(), args.fleetsim_json)
    print(f"running fleetsim: {args.fleetsim_cmd}", file=sys.stderr)
    done = subprocess.run(args.fleetsim_cmd, shell=True, stdout=subprocess.PIPE,
                          text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"error: fleetsim command exited with {done.returncode}")
    return parse_fleetsim(done.stdout, "the fleetsim command's output")


# --------------------------------------------------------------------------
# Comparison and output
# --------------------------------------------------------------------------


def ratio(num: float, den: float) -> float | None:
    """num / den, or None when den is zero (an unbounded ratio)."""
    return None if den == 0 else num / den


def fmt(x: float | None, unit: str = "") -> str:
    """A number with 4 significant digits (None printed as 'inf')."""
    if x is None:
        return "inf"
    s = f"{x:.4g}"
    return f"{s} {unit}".rstrip()


def fmt_ratio(x: float | None) -> str:
    """A ratio; an unbounded one or one beyond 1e9 is written '>1e9'."""
    if x is None or x > 1e9:
        return ">1e9" + ("" if x is None else f" ({x:.3g})")
    return f"{x:.4g}×"


def figure(name: str, median, unit: str, lo=None, hi=None) -> dict:
    """One record of the figure schema; these figures have no target."""
    return {"name": name, "target": None, "median": median, "min": lo, "max": hi,
            "unit": unit, "pass": None}


def build_figures(n: int, irsim: dict, fleet: dict) -> list[dict]:
    """The irsim.json figures."""
    ir_rate, fs_rate = irsim["robot_steps_per_s"], fleet["robot_steps_per_s"]
    figs = [
        figure(f"IR-SIM step, {n} robots", ir_rate["median"], "robot-steps/s",
               ir_rate["min"], ir_rate["max"]),
        figure(f"fleetsim step, {n} robots (same fleet)", float(fs_rate["median"]),
               "robot-steps/s", float(fs_rate["min"]), float(fs_rate["max"])),
        figure("ratio fleetsim/IR-SIM robot-steps/s",
               ratio(float(fs_rate["median"]), ir_rate["median"]), "×"),
    ]
    for drive in DRIVES:
        ir_err = irsim["position_error"][drive]
        fs_err = float(fleet["position_error"][drive])
        figs += [
            figure(f"IR-SIM position error after 10 s, {drive}", ir_err, "m"),
            figure(f"fleetsim position error after 10 s, {drive}", fs_err, "m"),
            figure(f"ratio of position error IR-SIM/fleetsim, {drive}",
                   ratio(ir_err, fs_err), "×"),
        ]
    return figs


def print_comparison(n: int, steps: int, dt: float, irsim: dict, fleet: dict) -> None:
    """The human-readable comparison, on stdout."""
    ir_rate, fs_rate = irsim["robot_steps_per_s"], fleet["robot_steps_per_s"]
    print(f"\nfleetsim vs IR-SIM: {n} robots ({', '.join(DRIVES)} in equal thirds), "
          f"{steps} steps at dt = {dt} s, circle of radius {RADIUS} m at {SPEED} m/s")
    print(f"IR-SIM: one run took {fmt(irsim['seconds']['median'], 's')} (median)\n")
    w = 24  # width of a value column
    print(f"{'robot-steps/s':<31}{'fleetsim':>{w}}{'IR-SIM':>{w}}   fleetsim/IR-SIM")
    print(f"{'  median':<31}{fmt(float(fs_rate['median'])):>{w}}"
          f"{fmt(ir_rate['median']):>{w}}"
          f"   {fmt_ratio(ratio(float(fs_rate['median']), ir_rate['median']))}")
    print(f"{'  min – max':<31}"
          f"{fmt(float(fs_rate['min'])) + ' – ' + fmt(float(fs_rate['max'])):>{w}}"
          f"{fmt(ir_rate['min']) + ' – ' + fmt(ir_rate['max']):>{w}}")
    print(f"\n{'max position error after 10 s':<31}{'fleetsim':>{w}}{'IR-SIM':>{w}}"
          f"   IR-SIM/fleetsim")
    for drive in DRIVES:
        ir_err = irsim["position_error"][drive]
        fs_err = float(fleet["position_error"][drive])
        print(f"{'  ' + drive:<31}{fmt(fs_err, 'm'):>{w}}{fmt(ir_err, 'm'):>{w}}"
              f"   {fmt_ratio(ratio(ir_err, fs_err))}")


def main() -> int:
    p = argparse.ArgumentParser(
        description="Step the same mixed fleet (differential, omni, Ackermann) in IR-SIM "
        "and compare robot-steps/s and position error on a 1 m circle with fleetsim's.",
        epilog="fleetsim's figures come from a JSON file or a command printing it: "
        '{"robots": N, "steps": S, "dt": DT, "robot_steps_per_s": {"median", "min", "max"}, '
        '"position_error": {"differential", "omni3", "ackermann"}}.')
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--fleetsim-json", metavar="PATH",
                     help="JSON file written by the fleetsim bench binary")
    src.add_argument("--fleetsim-cmd", metavar="CMD",
                     help="shell command printing that JSON on stdout; run after IR-SIM")
    p.add_argument("--robots", type=int, default=30,
                   help="fleet size, dealt in equal thirds (default 30)")
    p.add_argument("--repeats", type=int, default=5,
                   help="timed IR-SIM runs (default 5)")
    p.add_argument("--steps", type=int, default=1000, help="steps per run (default 1000)")
    p.add_argument("--dt", type=float, default=0.01, help="step in seconds (default 0.01)")
    p.add_argument("--spacing", type=float, default=5.0,
                   help="grid spacing of the start positions in m (default 5)")
    p.add_argument("--wheelbase", type=float, default=1.0,
                   help="Ackermann wheelbase in m (default 1.0, IR-SIM's default)")
    p.add_argument("--out", default="target/bench/irsim.json",
                   help="figure-record JSON to write (default target/bench/irsim.json)")
    args = p.parse_args()
    if args.robots < 1 or args.repeats < 1 or args.steps < 1 or args.dt <= 0:
        p.error("--robots, --repeats and --steps must be positive, --dt > 0")
    if args.fleetsim_json and not os.path.isfile(args.fleetsim_json):
        p.error(f"no such file: {args.fleetsim_json}")

    try:
        irsim = import_irsim()
    except ImportError:
        print("error: IR-SIM is not installed; pip install -r bench/requirements.txt",
              file=sys.stderr)
        return 2

    fleet = make_fleet(args.robots, args.spacing)
    print(f"IR-SIM {irsim.__version__}: {args.robots} robots × {args.steps} steps, "
          f"{args.repeats} runs", file=sys.stderr)
    irsim_res = run_irsim(fleet, args.steps, args.dt, args.repeats, args.wheelbase)
    fleet_res = load_fleetsim(args)

    # The two sides should have stepped the same fleet for as long.
    for key, ours in (("robots", args.robots), ("steps", args.steps), ("dt", args.dt)):
        theirs = fleet_res.get(key)
        if theirs is not None and not math.isclose(float(theirs), float(ours)):
            print(f"warning: fleetsim ran {key} = {theirs}, IR-SIM {ours}", file=sys.stderr)

    print_comparison(args.robots, args.steps, args.dt, irsim_res, fleet_res)

    record = {"figures": build_figures(args.robots, irsim_res, fleet_res)}
    out_dir = os.path.dirname(args.out)
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(record, f, indent=2, allow_nan=False)
        f.write("\n")
    print(f"\nwrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
