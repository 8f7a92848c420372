"""The rerun logger live (issue 19, item 3): the release server on the 10,000-robot
example (`examples/fleet-10k.toml`: real time, 10 frames a second) and
`fleetsim-rerun --world big --hz 10 --duration D --save FILE` against it, as two
processes. A logger that keeps up logs every frame the server publishes while it runs,
10 a second; one that falls behind logs fewer in the same wall time (its backlog grows
in the subscription, or frames are dropped). Also the logger's CPU time (from its
resource usage) and peak memory, and the recording's bytes per robot and second.
Writes the figure-record JSON.

    python bench/logger_live.py --server target/release/fleetsim-server \
        --logger target/release/fleetsim-rerun --out target/bench/logger_live.json
"""

import argparse
import json
import os
import re
import socket
import subprocess
import sys
import tempfile
import time

ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
ap.add_argument("--server", default="target/release/fleetsim-server")
ap.add_argument("--logger", default="target/release/fleetsim-rerun")
ap.add_argument("--duration", type=float, default=30.0, help="seconds of logging")
ap.add_argument("--out", default="target/bench/logger_live.json")
args = ap.parse_args()

HERE = os.path.dirname(os.path.abspath(__file__))
EXAMPLE = os.path.join(HERE, "..", "examples", "fleet-10k.toml")
ROBOTS = 10_000
PUBLISH_HZ = 10


def free_port():
    # The server binds it at once; on a clash it exits and this script says so.
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


port = free_port()
with open(EXAMPLE) as f:
    text = f.read()
# The example as shipped, on a port of this run's own.
text, n = re.subn(r'listen = \["tcp/127\.0\.0\.1:\d+"\]', f'listen = ["tcp/127.0.0.1:{port}"]',
                  text)
if n != 1:
    sys.exit("error: examples/fleet-10k.toml has no listen line to move to another port")
if f"publish_hz = {PUBLISH_HZ}" not in text or 'name = "big"' not in text:
    sys.exit("error: examples/fleet-10k.toml no longer publishes world `big` at 10 Hz")

tmp = tempfile.mkdtemp()
cfg = os.path.join(tmp, "fleet-10k.toml")
with open(cfg, "w") as f:
    f.write(text)
rrd = os.path.join(tmp, "big.rrd")
env = dict(os.environ, RUST_LOG="warn")
server = subprocess.Popen([args.server, cfg], stdout=subprocess.DEVNULL,
                          stderr=subprocess.DEVNULL, env=env)
figures = []


def figure(name, target, value, unit, passed=None):
    figures.append({"name": name, "target": target, "median": value, "min": None,
                    "max": None, "unit": unit, "pass": passed(value) if passed else None})
    print(f"| {name} | {target or ''} | {value:.4g} | | {unit} |")


try:
    # The logger waits for the world's robots, then logs for --duration seconds.
    logger = subprocess.Popen(
        [args.logger, "--world", "big", "--hz", str(PUBLISH_HZ), "--duration",
         str(args.duration), "--save", rrd, "-e", f"tcp/127.0.0.1:{port}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    start = time.monotonic()
    _, status, usage = os.wait4(logger.pid, 0)
    wall = time.monotonic() - start
    out = logger.stdout.read()
    m = re.search(r"logged (\d+) frames", out)
    if os.waitstatus_to_exitcode(status) != 0 or not m:
        sys.exit(f"error: the logger failed:\n{out[-2000:]}")
    frames = int(m.group(1))
    print("| figure | target | median | min – max | unit |\n|---|---|---|---|---|")
    name = (f"logger live, {ROBOTS} robots (examples/fleet-10k.toml, {PUBLISH_HZ} frames/s "
            f"published), --hz {PUBLISH_HZ}: frames logged per second of logging")
    figure(name, f"≥ {0.95 * PUBLISH_HZ:g}", frames / args.duration, "frames/s",
           lambda v: v >= 0.95 * PUBLISH_HZ)
    cpu = usage.ru_utime + usage.ru_stime
    figure("the same: the logger's CPU time per second of its run", None, cpu / wall,
           "cores")
    figure("the same: the logger's peak resident memory", None, usage.ru_maxrss / 1024.0,
           "MB")
    size = os.path.getsize(rrd)
    figure("the same: .rrd bytes per robot per second of logging", None,
           size / ROBOTS / args.duration, "B/robot·s")
finally:
    server.terminate()
    server.wait(timeout=10)
    for name in os.listdir(tmp):
        os.unlink(os.path.join(tmp, name))
    os.rmdir(tmp)

os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
with open(args.out, "w") as f:
    json.dump({"figures": figures, "series": []}, f)
print(f"wrote {args.out}")
