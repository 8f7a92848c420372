"""Print what an .rrd recording holds as JSON lines, read back with rerun-sdk's own
reader: every robot position logged, {"entity", "tick", "id", "x", "y"}, every
odometry drift value logged with a tick, {"entity", "tick", "value"}, the static
obstacles, {"entity", "labels"}, each tick with stalled robots, {"entity", "tick",
"stalled"}, each tick's lidar returns, {"entity", "tick", "hits": [[x, y], ...]},
each tick's trail points of a drive type or of an odometry estimate, {"entity", "tick",
"trail": [[x, y], ...]}, and what the recording's layout (its blueprint) logs,
{"blueprint", "components": {name: values}}. A position row also carries "row", the
place of the logged batch it came from, counted over the recording."""

import json
import sys

from rerun.experimental import RrdReader

reader = RrdReader(sys.argv[1])
for store in reader.blueprints():
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        components = {name: batch.column(name).to_pylist() for name in batch.schema.names
                      if ":" in name}
        print(json.dumps({"blueprint": str(chunk.entity_path), "components": components},
                         default=str))

row = 0
for chunk in reader.stream():
    path = str(chunk.entity_path)
    batch = chunk.to_record_batch()
    column = lambda name: batch.column(name).to_pylist()
    if path.startswith("/odometry/") and "tick" in batch.schema.names:
        for tick, values in zip(column("tick"), column("Scalars:scalars")):
            print(json.dumps({"entity": path, "tick": tick, "value": values[0]}))
        continue
    if path == "/world/map/obstacles":
        for labels in column("LineStrips2D:labels"):
            print(json.dumps({"entity": path, "labels": labels}))
        continue
    if path == "/world/scans/lidar/hits":
        for tick, positions in zip(column("tick"), column("Points2D:positions")):
            print(json.dumps({"entity": path, "tick": tick, "hits": positions}))
        continue
    if path == "/world/robots/stalled":
        for tick, positions in zip(column("tick"), column("Points2D:positions")):
            if positions:
                print(json.dumps({"entity": path, "tick": tick, "stalled": len(positions)}))
        continue
    if path.startswith("/world/trails/") and "tick" in batch.schema.names:
        for tick, positions in zip(column("tick"), column("Points2D:positions")):
            print(json.dumps({"entity": path, "tick": tick, "trail": positions}))
        continue
    if not (path.startswith("/world/robots/") and path.endswith("/position")):
        continue
    for tick, labels, positions in zip(column("tick"), column("Points2D:labels"),
                                       column("Points2D:positions")):
        row += 1
        for rid, (x, y) in zip(labels or [], positions or []):
            print(json.dumps({"entity": path, "tick": tick, "id": rid, "x": x, "y": y,
                              "row": row}))
