"""Frames and states as numpy structured arrays, from JSON or binary frames (PROTOCOL.md,
`frame/<server>` and "Binary frames")."""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: One robot's state: pose `world_from_robot`, body twist, flags and drive type.
STATE_DTYPE = np.dtype([
    ("id", "U64"), ("x", "f8"), ("y", "f8"), ("theta", "f8"),
    ("vx", "f8"), ("vy", "f8"), ("omega", "f8"),
    ("saturated", "?"), ("stalled", "?"), ("drive", "U16"),
])

#: Drive types in the binary frame's index order, with the count of their state numbers.
DRIVES = ("differential", "diff_dynamics", "synchronous", "tricycle", "ackermann", "omni3",
          "mecanum")
_DRIVE_NUMBERS = (4, 6, 3, 3, 7, 6, 8)

FRAME_BINARY_ENCODING = "application/octet-stream;fleetsim-frame/1"
FRAME_COLUMNS_ENCODING = "application/octet-stream;fleetsim-columns/1"
_DRIVE_NAMES = np.array(DRIVES)


@dataclass
class Frame:
    """Every robot of one server at one tick (or the robots of a lockstep reply)."""

    server: str
    step: int
    time: float
    #: One row per robot, :data:`STATE_DTYPE`.
    states: np.ndarray
    #: Lidar scans (lockstep replies that asked for them), as JSON objects.
    scans: list[dict[str, Any]] = field(default_factory=list)

    def state(self, robot_id: str) -> np.void:
        """The row of robot `robot_id` (KeyError if absent)."""
        rows = self.states[self.states["id"] == robot_id]
        if len(rows) == 0:
            raise KeyError(robot_id)
        return rows[0]


def states_from_json(robots: list[dict[str, Any]]) -> np.ndarray:
    """RobotState JSON objects as a :data:`STATE_DTYPE` array."""
    out = np.empty(len(robots), dtype=STATE_DTYPE)
    for i, r in enumerate(robots):
        p, t = r["pose"], r["twist"]
        out[i] = (r["id"], p["x"], p["y"], p.get("theta", 0.0), t["vx"], t["vy"], t["omega"],
                  r.get("saturated", False), r.get("stalled", False), r["drive"]["type"])
    return out


def frame_from_json(obj: dict[str, Any]) -> Frame:
    return Frame(obj["server"], obj["step"], obj["time"], states_from_json(obj["robots"]),
                 obj.get("scans", []))


def _header(buf: bytes, magic: bytes, what: str) -> tuple[int, float, str, int, int]:
    """The header binary and columnar frames share: step, time, server, the robot
    count, and where the robots start."""
    if buf[:4] != magic:
        raise ValueError(f"not a {what} fleetsim frame (magic {magic.decode()})")
    step, time = struct.unpack_from("<Qd", buf, 4)
    n = buf[20]
    server = buf[21:21 + n].decode()
    (count,) = struct.unpack_from("<I", buf, 21 + n)
    return step, time, server, count, 25 + n


def decode_binary(buf: bytes) -> Frame:
    """A binary frame (`FSF1`)."""
    step, time, server, count, at = _header(buf, b"FSF1", "binary")
    out = np.empty(count, dtype=STATE_DTYPE)
    fixed = struct.Struct("<6dBB")
    for i in range(count):
        n = buf[at]
        rid = buf[at + 1:at + 1 + n].decode()
        at += 1 + n
        x, y, th, vx, vy, om, flags, drive = fixed.unpack_from(buf, at)
        at += fixed.size + 8 * _DRIVE_NUMBERS[drive]
        out[i] = (rid, x, y, th, vx, vy, om, bool(flags & 1), bool(flags & 2), DRIVES[drive])
    return Frame(server, step, time, out)


_ids_cache: dict[bytes, np.ndarray] = {}


def _with_ids(ids_bytes: bytes, count: int) -> np.ndarray:
    """A new state array with its `id` column filled: copied from a template when the
    same ids came before (a lockstep loop sees the same fleet every step)."""
    template = _ids_cache.get(ids_bytes)
    if template is None:
        template = np.zeros(count, dtype=STATE_DTYPE)
        template["id"] = ids_bytes.decode().split("\n")[:count]
        if len(_ids_cache) >= 4:
            _ids_cache.clear()
        _ids_cache[ids_bytes] = template
    return template.copy()


def decode_columns(buf: bytes) -> Frame:
    """A columnar frame (`FSC1`), without a loop over robots: the pose and twist
    columns are read with `numpy.frombuffer`."""
    step, time, server, count, at = _header(buf, b"FSC1", "columnar")
    (ids_len,) = struct.unpack_from("<I", buf, at)
    at += 4
    ids_bytes = buf[at:at + ids_len]
    at = (at + ids_len + 7) // 8 * 8
    cols = np.frombuffer(buf, dtype="<f8", count=6 * count, offset=at).reshape(6, count)
    at += 48 * count
    flags = np.frombuffer(buf, dtype=np.uint8, count=count, offset=at)
    drive = np.frombuffer(buf, dtype=np.uint8, count=count, offset=at + count)
    out = _with_ids(ids_bytes, count)
    for k, name in enumerate(("x", "y", "theta", "vx", "vy", "omega")):
        out[name] = cols[k]
    out["saturated"] = (flags & 1) != 0
    out["stalled"] = (flags & 2) != 0
    out["drive"] = _DRIVE_NAMES[drive]
    return Frame(server, step, time, out)


def decode_frame(payload: bytes, encoding: str) -> Frame:
    """A frame sample (or a binary step's reply), by its Zenoh encoding: JSON, binary
    (`FSF1`) or columns (`FSC1`)."""
    if encoding.startswith(FRAME_COLUMNS_ENCODING):
        return decode_columns(payload)
    if encoding.startswith(FRAME_BINARY_ENCODING):
        return decode_binary(payload)
    return frame_from_json(json.loads(payload))


def wrap(angle: float) -> float:
    """An angle wrapped to (−π, π]."""
    a = math.atan2(math.sin(angle), math.cos(angle))
    return math.pi if a == -math.pi else a
