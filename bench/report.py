#!/usr/bin/env python3
"""Write the benchmark report, docs/bench.md, and its plot, docs/bench.png.

Every bench writes one JSON file into target/bench/ in the figure-record
schema:

    {"figures": [{"name": str, "target": str | null, "median": float | null,
                  "min": float | null, "max": float | null, "unit": str,
                  "pass": true | false | null}, ...],
     "series":  [{"robots": int, "threads": int, "median": float,
                  "min": float, "max": float}, ...]}      (optional)

This script reads them all and writes

  * the markdown report: how to reproduce, the machine, and one table of
    every figure, grouped by source file (figures.json, network.json,
    irsim.json, then the others alphabetically);
  * the plot: robot-steps/s against fleet size, log-log, one line per thread
    count with min–max error bars and the 2e8 robot-steps/s target dashed,
    from the "series" entries of any file. The report embeds it by a
    relative link.
"""

from __future__ import annotations

import argparse
import datetime as dt
import glob
import json
import math
import os
import platform
import subprocess
import sys

# Files whose figures come first, in this order; the others follow alphabetically.
FIXED_ORDER = ("figures.json", "network.json", "irsim.json")

# The stepping target drawn on the plot (issue 7: 1M robots on 2 threads).
STEP_TARGET = 2e8
# The commanded-fleet target drawn beside it (issue 19: 100k robots, 2 threads, a new
# command for every robot every step).
COMMANDED_TARGET = 1.5e8


# --------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------


def source_order(path: str) -> tuple[int, str]:
    """Sort key: the fixed files first, in their order, then by name."""
    name = os.path.basename(path)
    if name in FIXED_ORDER:
        return FIXED_ORDER.index(name), ""
    return len(FIXED_ORDER), name


def read_records(in_dir: str) -> list[tuple[str, dict]]:
    """(file name, record) of every readable figure-record JSON in in_dir, in report order."""
    records = []
    for path in sorted(glob.glob(os.path.join(in_dir, "*.json")), key=source_order):
        try:
            with open(path) as f:
                record = json.load(f)
        except (OSError, json.JSONDecodeError) as e:
            print(f"warning: skipping {path}: {e}", file=sys.stderr)
            continue
        if not isinstance(record, dict) or not isinstance(record.get("figures", []), list):
            print(f"warning: skipping {path}: not a figure record", file=sys.stderr)
            continue
        records.append((os.path.basename(path), record))
    return records


# --------------------------------------------------------------------------
# The machine
# --------------------------------------------------------------------------


def cpu_model() -> str:
    """The CPU model named in /proc/cpuinfo (or what platform knows)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() in ("model name", "Model", "Hardware") and value.strip():
                    return value.strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def total_memory() -> str:
    """MemTotal from /proc/meminfo, in GiB."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemTotal:"):
                    kib = int(line.split()[1])
                    return f"{kib / 2**20:.1f} GiB"
    except (OSError, ValueError, IndexError):
        pass
    return "unknown"


def rustc_version() -> str:
    """`rustc --version`, or a note that rustc is not on PATH."""
    try:
        done = subprocess.run(["rustc", "--version"], capture_output=True, text=True,
                              timeout=30, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return "not found"
    return done.stdout.strip() or "not found"


def machine_lines() -> list[str]:
    """The machine section, as markdown list items."""
    u = os.uname()
    now = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return [
        f"- CPU: {cpu_model()}",
        f"- cores: {os.cpu_count()}",
        f"- memory: {total_memory()}",
        f"- kernel: {u.sysname} {u.release} ({u.machine})",
        f"- rustc: {rustc_version()}",
        f"- date: {now}",
    ]


# --------------------------------------------------------------------------
# The table
# --------------------------------------------------------------------------


def fmt_num(x) -> str:
    """A number with 4 significant digits; scientific (1.082e7) when large or small."""
    if x is None:
        return ""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return str(x)
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "∞" if x > 0 else "−∞"
    if x == 0:
        return "0"
    if 1e-3 <= abs(x) < 1e4:
        return f"{x:.4g}"
    mantissa, exponent = f"{x:.3e}".split("e")
    if "." in mantissa:  # 2.500e6 -> 2.5e6, as the fixed notation drops them too
        mantissa = mantissa.rstrip("0").rstrip(".")
    return f"{mantissa}e{int(exponent)}"


def fmt_pass(p) -> str:
    """yes / **no** / empty for true / false / null."""
    if p is True:
        return "yes"
    if p is False:
        return "**no**"
    return ""


def cell(text) -> str:
    """Table-cell text with the markdown column separator escaped."""
    return str(text if text is not None else "").replace("|", "\\|").replace("\n", " ")


def table_lines(records: list[tuple[str, dict]]) -> list[str]:
    """One markdown table of every figure, a bold row naming each source file."""
    lines = [
        "| figure | target | measured median | min – max | unit | met? |",
        "|---|---|---|---|---|---|",
    ]
    for name, record in records:
        figures = record.get("figures", [])
        if not figures:
            continue
        lines.append(f"| **{cell(name)}** | | | | | |")
        for fig in figures:
            if not isinstance(fig, dict):
                continue
            lo, hi = fig.get("min"), fig.get("max")
            span = f"{fmt_num(lo)} – {fmt_num(hi)}" if lo is not None and hi is not None else ""
            lines.append("| " + " | ".join([
                cell(fig.get("name", "")),
                cell(fig.get("target") or ""),
                # a null median: not measured, or an unbounded ratio
                cell(fmt_num(fig.get("median")) if fig.get("median") is not None else "—"),
                cell(span),
                cell(fig.get("unit", "")),
                fmt_pass(fig.get("pass")),
            ]) + " |")
    return lines


def find_figure(records: list[tuple[str, dict]], file: str, name: str) -> dict | None:
    """The figure called `name` in the record of `file`, if any."""
    for fname, record in records:
        if fname == file:
            for fig in record.get("figures", []):
                if isinstance(fig, dict) and fig.get("name") == name:
                    return fig
    return None


# The commanded-fleet step against the numpy step, both on one thread (issue 19, item 1).
COMMANDED_ONE = "step, 100000 robots, 1 thread(s), a new command every step"
NUMPY_ONE = "numpy exact-arc step, 100000 differential robots, new wheel speeds every step"
NUMPY_RATIO_TARGET = 10.0


def derived_figures(records: list[tuple[str, dict]]) -> list[dict]:
    """Figures computed from two files of the same bench/run: the commanded mixed fleet
    on one thread over the numpy step of differential robots (medians, and the worst
    and best pairing of their ranges)."""
    ours = find_figure(records, "figures.json", COMMANDED_ONE)
    theirs = find_figure(records, "numpy.json", NUMPY_ONE)
    if not ours or not theirs:
        return []
    try:
        med = float(ours["median"]) / float(theirs["median"])
        lo = float(ours["min"]) / float(theirs["max"])
        hi = float(ours["max"]) / float(theirs["min"])
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return []
    return [{
        "name": "commanded mixed fleet (100k, 1 thread) / numpy exact-arc step "
                "(100k differential, 1 thread), same run",
        "target": f"≥ {NUMPY_RATIO_TARGET:g}", "median": med, "min": lo, "max": hi,
        "unit": "×", "pass": med >= NUMPY_RATIO_TARGET,
    }]


def target_lines(records: list[tuple[str, dict]]) -> list[str]:
    """Every figure with a target, its median and whether it is met, for the terminal."""
    lines = ["figures with a target:"]
    for name, record in records:
        for fig in record.get("figures", []):
            if isinstance(fig, dict) and fig.get("target"):
                median = fig.get("median")
                lines.append(
                    f"  [{fmt_pass(fig.get('pass')).strip('*') or '?'}] {name}: {fig.get('name', '')}: "
                    f"{fmt_num(median) if median is not None else '—'} {fig.get('unit', '')} "
                    f"(target {fig['target']})")
    return lines


# --------------------------------------------------------------------------
# The plot
# --------------------------------------------------------------------------


def collect_series(records: list[tuple[str, dict]]) -> dict[tuple[str, int], list[dict]]:
    """Series points of every file, by (kind, thread count), each list sorted by fleet
    size. A point's kind is "held" (commands held, the cached step) unless it says
    otherwise ("commanded": a new command for every robot every step)."""
    by_threads: dict[tuple[str, int], list[dict]] = {}
    for name, record in records:
        for point in record.get("series", []) or []:
            try:
                threads, robots = int(point["threads"]), int(point["robots"])
                median = float(point["median"])
                kind = str(point.get("kind", "held"))
            except (KeyError, TypeError, ValueError):
                print(f"warning: {name}: skipping series point {point!r}", file=sys.stderr)
                continue
            by_threads.setdefault((kind, threads), []).append({
                "robots": robots, "median": median,
                "min": point.get("min"), "max": point.get("max"),
            })
    for points in by_threads.values():
        points.sort(key=lambda p: p["robots"])
    return dict(sorted(by_threads.items()))


def write_plot(series: dict[tuple[str, int], list[dict]], png: str) -> None:
    """robot-steps/s against fleet size, one line per kind and thread count, to png:
    held commands solid, commanded (a new command every step) dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.8), dpi=120)
    for (kind, threads), points in series.items():
        xs = [p["robots"] for p in points]
        ys = [p["median"] for p in points]
        # Error bars from the median down to min and up to max (none when unknown).
        below = [p["median"] - float(p["min"]) if p["min"] is not None else 0.0
                 for p in points]
        above = [float(p["max"]) - p["median"] if p["max"] is not None else 0.0
                 for p in points]
        ax.errorbar(xs, ys, yerr=[below, above], capsize=4,
                    marker="o" if kind == "held" else "s",
                    linestyle="-" if kind == "held" else ":",
                    label=f"{kind}, {threads} thread{'s' if threads != 1 else ''}")
    ax.axhline(STEP_TARGET, linestyle="--", color="grey",
               label=f"held target {fmt_num(STEP_TARGET)} (1M robots, 2 threads)")
    ax.axhline(COMMANDED_TARGET, linestyle="-.", color="silver",
               label=f"commanded target {fmt_num(COMMANDED_TARGET)} (100k, 2 threads)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("fleet size (robots)")
    ax.set_ylabel("robot-steps/s")
    ax.set_title("fleetsim stepping throughput (median, min–max)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    if os.path.dirname(png):
        os.makedirs(os.path.dirname(png), exist_ok=True)
    fig.savefig(png)
    plt.close(fig)


# --------------------------------------------------------------------------
# The report
# --------------------------------------------------------------------------


def report_lines(records, png_link: str | None, notes: str | None) -> list[str]:
    """The whole markdown report."""
    lines = [
        "# Benchmarks",
        "",
        "How to reproduce: one command, `bench/run`, runs every bench, writes its "
        "figures to `target/bench/*.json` and this page and its plot from them.",
        "",
        "## Machine",
        "",
        *machine_lines(),
        "",
        "## Figures",
        "",
    ]
    if records:
        lines += table_lines(records)
    else:
        lines.append("No figures: no readable `*.json` in the input directory.")
    lines.append("")
    if png_link:
        lines += [
            "## Stepping throughput",
            "",
            f"![robot-steps/s against fleet size, one line per thread count]({png_link})",
            "",
        ]
    if notes:
        lines += [notes.rstrip(), ""]
    return lines


def main() -> int:
    p = argparse.ArgumentParser(
        description="Write docs/bench.md and docs/bench.png from the figure records "
        "(target/bench/*.json) that the benches write.")
    p.add_argument("--in", dest="in_dir", default="target/bench",
                   help="directory of the figure-record JSON files (default target/bench)")
    p.add_argument("--md", default="docs/bench.md",
                   help="markdown report to write (default docs/bench.md)")
    p.add_argument("--png", default="docs/bench.png",
                   help="plot to write (default docs/bench.png)")
    p.add_argument("--notes", metavar="PATH",
                   help="markdown file appended to the report as it is (optional)")
    args = p.parse_args()

    if not os.path.isdir(args.in_dir):
        p.error(f"no such directory: {args.in_dir}")
    records = read_records(args.in_dir)
    derived = derived_figures(records)
    if derived:
        records.append(("derived (from the files above)", {"figures": derived}))

    notes = None
    if args.notes:
        with open(args.notes) as f:
            notes = f.read()

    png_link = None
    series = collect_series(records)
    if series:
        try:
            write_plot(series, args.png)
        except ImportError:
            print("error: matplotlib is not installed; pip install -r bench/requirements.txt",
                  file=sys.stderr)
            return 2
        md_dir = os.path.dirname(os.path.abspath(args.md))
        png_link = os.path.relpath(os.path.abspath(args.png), md_dir)
        print(f"wrote {args.png}", file=sys.stderr)
    else:
        print("no series in any file: no plot", file=sys.stderr)

    md_dir = os.path.dirname(args.md)
    if md_dir:
        os.makedirs(md_dir, exist_ok=True)
    with open(args.md, "w") as f:
        f.write("\n".join(report_lines(records, png_link, notes)).rstrip("\n") + "\n")
    print(f"wrote {args.md} ({sum(len(r.get('figures', [])) for _, r in records)} figures "
          f"from {len(records)} files)", file=sys.stderr)
    print("\n".join(target_lines(records)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
