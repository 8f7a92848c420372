"""Print every robot position logged in an .rrd recording as JSON lines
{"entity", "tick", "id", "x", "y"}, read back with rerun-sdk's own reader."""

import json
import sys

from rerun.experimental import RrdReader

for chunk in RrdReader(sys.argv[1]).stream():
    path = str(chunk.entity_path)
    if not (path.startswith("/world/robots/") and path.endswith("/position")):
        continue
    batch = chunk.to_record_batch()
    column = lambda name: batch.column(name).to_pylist()
    for tick, labels, positions in zip(column("tick"), column("Points2D:labels"),
                                       column("Points2D:positions")):
        for rid, (x, y) in zip(labels, positions):
            print(json.dumps({"entity": path, "tick": tick, "id": rid, "x": x, "y": y}))
