"""Command batches (PROTOCOL.md, "Command batches"): many robots' commands in one
binary message, robots named once, then packed f64 columns per command type. Put one
with :meth:`fleetsim.World.put_batch`, or step with one: :meth:`fleetsim.World.step_batch`.
"""

from __future__ import annotations

import struct
from typing import Sequence

import numpy as np

#: The Zenoh encoding of a batch and of a binary step.
BATCH_ENCODING = "application/octet-stream;fleetsim-batch/1"

#: Command type → (index in the format, its fields in order).
KINDS: dict[str, tuple[int, tuple[str, ...]]] = {
    "stop": (0, ()),
    "twist": (1, ("vx", "vy", "omega")),
    "wheels": (2, ("left", "right")),
    "torques": (3, ("left", "right")),
    "synchronous": (4, ("v", "omega")),
    "tricycle": (5, ("v", "steer")),
    "ackermann": (6, ("v", "steer")),
    "ackermann_rate": (7, ("v", "steer_rate")),
    "omni3": (8, ("w1", "w2", "w3")),
    "mecanum": (9, ("w1", "w2", "w3", "w4")),
}

_names_cache: dict[tuple[str, ...], bytes] = {}


def _names(ids: tuple[str, ...]) -> bytes:
    """The names section, kept for the last few id lists (a loop sends the same ones)."""
    b = _names_cache.get(ids)
    if b is None:
        parts = [struct.pack("<I", len(ids))]
        for i in ids:
            e = i.encode()
            parts.append(bytes([len(e)]) + e)
        b = b"".join(parts)
        if len(_names_cache) > 8:
            _names_cache.clear()
        _names_cache[ids] = b
    return b


class Batch:
    """Commands for many robots; each method adds one command type for `ids`, its
    values scalars or arrays of `len(ids)`:

        b = Batch().twist(ids, vx=np.full(n, 0.3), omega=w).stop(["idle"])
    """

    def __init__(self) -> None:
        self._blocks: list[tuple[int, tuple[str, ...], list[np.ndarray]]] = []

    def add(self, kind: str, ids: Sequence[str], **values) -> "Batch":
        index, fields = KINDS[kind]
        ids = tuple(ids)
        # Copies: a caller's array (an action buffer reused between batches) may change
        # before the batch is sent.
        cols = [np.broadcast_to(np.array(values.get(f, 0.0), dtype="<f8"), (len(ids),))
                for f in fields]
        self._blocks.append((index, ids, cols))
        return self

    def stop(self, ids: Sequence[str]) -> "Batch":
        return self.add("stop", ids)

    def twist(self, ids: Sequence[str], vx=0.0, vy=0.0, omega=0.0) -> "Batch":
        return self.add("twist", ids, vx=vx, vy=vy, omega=omega)

    def wheels(self, ids: Sequence[str], left, right) -> "Batch":
        return self.add("wheels", ids, left=left, right=right)

    def torques(self, ids: Sequence[str], left, right) -> "Batch":
        return self.add("torques", ids, left=left, right=right)

    def synchronous(self, ids: Sequence[str], v, omega) -> "Batch":
        return self.add("synchronous", ids, v=v, omega=omega)

    def tricycle(self, ids: Sequence[str], v, steer) -> "Batch":
        return self.add("tricycle", ids, v=v, steer=steer)

    def ackermann(self, ids: Sequence[str], v, steer) -> "Batch":
        return self.add("ackermann", ids, v=v, steer=steer)

    def ackermann_rate(self, ids: Sequence[str], v, steer_rate) -> "Batch":
        return self.add("ackermann_rate", ids, v=v, steer_rate=steer_rate)

    def omni3(self, ids: Sequence[str], wheels) -> "Batch":
        """`wheels`: one row of 3 wheel speeds per robot, shape (len(ids), 3)."""
        w = _rows(wheels, len(ids), 3)
        return self.add("omni3", ids, w1=w[:, 0], w2=w[:, 1], w3=w[:, 2])

    def mecanum(self, ids: Sequence[str], wheels) -> "Batch":
        """`wheels`: one row of 4 wheel speeds per robot, shape (len(ids), 4)."""
        w = _rows(wheels, len(ids), 4)
        return self.add("mecanum", ids, w1=w[:, 0], w2=w[:, 1], w3=w[:, 2], w4=w[:, 3])

    def __len__(self) -> int:
        return sum(len(ids) for _, ids, _ in self._blocks)

    def _body(self) -> bytes:
        if len(self._blocks) == 1:
            names = self._blocks[0][1]
        else:
            names = tuple(i for _, ids, _ in self._blocks for i in ids)
        out = [_names(names)]
        start = 0
        for index, ids, cols in self._blocks:
            n = len(ids)
            out.append(struct.pack("<BI", index, n))
            out.append(np.arange(start, start + n, dtype="<u4").tobytes())
            out.extend(np.ascontiguousarray(c, dtype="<f8").tobytes() for c in cols)
            start += n
        return b"".join(out)

    def encode(self) -> bytes:
        """The batch put (`FSB1`)."""
        return b"FSB1" + self._body()

    def encode_step(self, steps: int) -> bytes:
        """A binary lockstep step of `steps` steps with these commands (`FSQ1`)."""
        if not 0 <= steps < 2**32:
            raise ValueError(f"steps = {steps}: a step count is 0 to 2³² − 1 "
                             "(the server takes 1 to 1,000,000)")
        return b"FSQ1" + struct.pack("<I", steps) + self._body()


def _rows(values, n: int, k: int) -> np.ndarray:
    """`values` as `n` rows of `k` (one row, for `n` = 1, may be given flat)."""
    w = np.array(values, dtype="<f8")  # a copy, as in Batch.add
    if w.shape == (k,) and n == 1:
        w = w.reshape(1, k)
    if w.shape != (n, k):
        raise ValueError(f"wheel speeds of shape {w.shape}; expected ({n}, {k}), "
                         f"one row of {k} per robot")
    return w
