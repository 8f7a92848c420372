"""Print a fleet's frames: one line per frame (server, step, time, robot count) and the
first robots' poses."""

import argparse
import json

import fleetsim_zenoh as fleetsim

parser = fleetsim.add_args(argparse.ArgumentParser(description=__doc__))
parser.add_argument("--count", type=int, default=5, help="frames to print (0: forever)")
args = parser.parse_args()

world = fleetsim.World.connect(args.endpoint, args.world)
# A world in lockstep publishes a frame only after a step: say so, not wait in silence.
lockstep = [s["server"] for s in world.stats() if s["clock"]["mode"] == "lockstep"]
if lockstep:
    print(f"servers {', '.join(lockstep)} of world {args.world!r} are in lockstep: frames come "
          "only with steps (`fleetsim mode realtime` to watch them run)")
frames = world.subscribe(f"{world.prefix}/frame/*")
seen = 0
for sample in frames:
    frame = json.loads(sample.payload.to_string())
    robots = frame["robots"]
    head = ", ".join(f"{r['id']}=({r['pose']['x']:.2f},{r['pose']['y']:.2f})" for r in robots[:3])
    print(f"frame server={frame['server']} step={frame['step']} t={frame['time']:.2f} "
          f"robots={len(robots)}  {head}")
    seen += 1
    if args.count and seen >= args.count:
        break
world.close()
