"""fleetsim: the Python client of the Zenoh-networked multi-robot simulator.

    import fleetsim
    world = fleetsim.connect("tcp/127.0.0.1:7447").world("demo")
    world.set_mode("lockstep")
    frame = world.step(10, {"diff": {"type": "twist", "vx": 0.3}})
    frame.state("diff")["x"]

Every key and message is in PROTOCOL.md; server error codes raise the
:class:`FleetsimError` subclasses of :mod:`fleetsim.errors`.
"""

from .batch import Batch
from .client import (DEFAULT_ENDPOINT, Client, Controller, Robot, Subscription, World, connect,
                     zenoh_config)
from .errors import BY_CODE, FleetsimError, NoServerError, from_event, from_reply
from .errors import *  # noqa: F401,F403  (one exception class per error code)
from .frames import COLUMNS, DRIVES, STATE_DTYPE, Frame, decode_binary, decode_columns, decode_frame

__all__ = ["connect", "zenoh_config", "Client", "World", "Robot", "Controller", "Subscription",
           "Frame", "from_event", "from_reply",
           "STATE_DTYPE", "COLUMNS", "DRIVES", "decode_frame", "decode_binary", "decode_columns", "Batch", "FleetsimError",
           "NoServerError", "BY_CODE", "DEFAULT_ENDPOINT"]
