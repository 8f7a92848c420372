"""Frames and states as numpy structured arrays, from JSON or binary frames (PROTOCOL.md,
`frame/<server>` and "Binary frames")."""

from __future__ import annotations

import json
import math
import struct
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


#: The six numbers of a state a columnar frame carries as whole columns, in order.
COLUMNS = ("x", "y", "theta", "vx", "vy", "omega")
_COLUMN = {name: k for k, name in enumerate(COLUMNS)}


class Frame:
    """Every robot of one server at one tick (or the robots of a lockstep reply).

    ``states`` is one row per robot (:data:`STATE_DTYPE`). A columnar frame keeps its
    columns as they came and builds ``states`` only when it is first read, so a loop
    that needs arrays reads them with :meth:`column` (a view, no copy) or :attr:`pose`
    and never pays for the rows.
    """

    def __init__(self, server: str, step: int, time: float, states: np.ndarray | None = None,
                 scans: list[dict[str, Any]] | None = None) -> None:
        self.server = server
        self.step = step
        self.time = time
        #: Lidar scans (lockstep replies that asked for them), as JSON objects.
        self.scans: list[dict[str, Any]] = scans if scans is not None else []
        self._states = states
        self._columns: tuple[bytes, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._index: dict[str, int] | None = None

    @classmethod
    def from_columns(cls, server: str, step: int, time: float, ids_bytes: bytes,
                     columns: np.ndarray, flags: np.ndarray, drive: np.ndarray) -> "Frame":
        """A frame over a columnar frame's parts: `columns` is 6 × n (:data:`COLUMNS`)."""
        f = cls(server, step, time)
        f._columns = (ids_bytes, columns, flags, drive)
        return f

    def __len__(self) -> int:
        if self._columns is not None:
            return self._columns[1].shape[1]
        return len(self.states)

    @property
    def states(self) -> np.ndarray:
        """One row per robot, :data:`STATE_DTYPE` (built on first use from columns)."""
        if self._states is None:
            assert self._columns is not None
            ids_bytes, cols, flags, drive = self._columns
            out = _with_ids(ids_bytes, cols.shape[1])
            for k, name in enumerate(COLUMNS):
                out[name] = cols[k]
            out["saturated"] = (flags & 1) != 0
            out["stalled"] = (flags & 2) != 0
            out["drive"] = _DRIVE_NAMES[drive]
            self._states = out
        return self._states

    def column(self, name: str) -> np.ndarray:
        """One of :data:`COLUMNS` for every robot, in robot order (float64): a view of a
        columnar frame's bytes, else a column of :attr:`states`."""
        if self._columns is not None:
            return self._columns[1][_COLUMN[name]]
        return self.states[name]

    @property
    def pose(self) -> np.ndarray:
        """Every robot's `x`, `y`, `theta` as a 3 × n float64 array (a view of a columnar
        frame)."""
        if self._columns is not None:
            return self._columns[1][:3]
        return np.stack([self.states[k] for k in ("x", "y", "theta")])

    @property
    def twist(self) -> np.ndarray:
        """Every robot's `vx`, `vy`, `omega` as a 3 × n float64 array."""
        if self._columns is not None:
            return self._columns[1][3:]
        return np.stack([self.states[k] for k in ("vx", "vy", "omega")])

    @property
    def ids(self) -> list[str]:
        """The robot ids, in robot order."""
        if self._states is None and self._columns is not None:
            return _ids_list(self._columns[0], self._columns[1].shape[1])
        return [str(i) for i in self.states["id"]]

    def state(self, robot_id: str) -> np.void:
        """The row of robot `robot_id` (KeyError if absent), by an index of the ids
        built at the first call."""
        if self._index is None:
            self._index = {str(r): k for k, r in enumerate(self.states["id"])}
        return self.states[self._index[robot_id]]

    def __repr__(self) -> str:
        return f"Frame(server={self.server!r}, step={self.step}, time={self.time}, robots={len(self)})"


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


_ids_cache: dict[bytes, tuple[list[str], np.ndarray | None]] = {}


def _ids_entry(ids_bytes: bytes, count: int) -> tuple[list[str], np.ndarray | None]:
    """The ids of a columnar frame, kept for the last few id sections (a lockstep loop
    sees the same fleet every step)."""
    entry = _ids_cache.get(ids_bytes)
    if entry is None:
        entry = (ids_bytes.decode().split("\n")[:count], None)
        if len(_ids_cache) >= 4:
            _ids_cache.clear()
        _ids_cache[ids_bytes] = entry
    return entry


def _ids_list(ids_bytes: bytes, count: int) -> list[str]:
    return list(_ids_entry(ids_bytes, count)[0])


def _with_ids(ids_bytes: bytes, count: int) -> np.ndarray:
    """A new state array with its `id` column filled, copied from a template kept with
    the cached ids."""
    ids, template = _ids_entry(ids_bytes, count)
    if template is None:
        template = np.zeros(count, dtype=STATE_DTYPE)
        template["id"] = ids
        _ids_cache[ids_bytes] = (ids, template)
    return template.copy()


def decode_columns(buf: bytes) -> Frame:
    """A columnar frame (`FSC1`), without a loop over robots: the pose and twist
    columns are views of `buf` (``numpy.frombuffer``); :attr:`Frame.states` is built
    from them when first read."""
    step, time, server, count, at = _header(buf, b"FSC1", "columnar")
    (ids_len,) = struct.unpack_from("<I", buf, at)
    at += 4
    ids_bytes = buf[at:at + ids_len]
    at = (at + ids_len + 7) // 8 * 8
    cols = np.frombuffer(buf, dtype="<f8", count=6 * count, offset=at).reshape(6, count)
    at += 48 * count
    flags = np.frombuffer(buf, dtype=np.uint8, count=count, offset=at)
    drive = np.frombuffer(buf, dtype=np.uint8, count=count, offset=at + count)
    return Frame.from_columns(server, step, time, ids_bytes, cols, flags, drive)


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
