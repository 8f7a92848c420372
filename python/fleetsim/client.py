"""Sessions, worlds and robots: the typed client of PROTOCOL.md over plain Zenoh."""

from __future__ import annotations

import json
import os
import queue
import time
from typing import Any, Mapping, Sequence

import numpy as np
import zenoh

from .batch import BATCH_ENCODING, Batch
from .errors import (FleetsimError, NonFiniteError, NoServerError, NotControllerError,
                     UnknownRobotError, from_reply)
from .frames import Frame, decode_frame, frame_from_json, states_from_json

Json = dict[str, Any]

#: The endpoint a server listens on by default.
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def zenoh_config(connect: Sequence[str] | None = None, mode: str | None = None,
                 listen: Sequence[str] | None = None, config: str | None = None,
                 multicast_scouting: bool = False) -> zenoh.Config:
    """The `zenoh.Config` of the options every fleetsim tool shares (`--mode`,
    `--connect`, `--listen`, `--zenoh-config`, `--multicast-scouting`), as the Rust tools
    build it: without a `config` file, a peer that connects to `connect` (default
    `tcp/127.0.0.1:7447`) and listens on `listen` (default nowhere); with one, its own
    mode and endpoints, which only a `mode`, `connect` or `listen` given here override.
    Multicast scouting is off unless asked for, file or not."""
    conf = zenoh.Config.from_file(config) if config else zenoh.Config()
    if mode is not None or not config:
        conf.insert_json5("mode", json.dumps(mode or "peer"))
    if connect is not None or not config:
        endpoints = (DEFAULT_ENDPOINT,) if connect is None else connect
        conf.insert_json5("connect/endpoints", json.dumps(list(endpoints)))
    if listen is not None or not config:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen or ())))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(multicast_scouting))
    return conf


def connect(*endpoints: str, mode: str | None = None, listen: Sequence[str] | None = None,
            config: str | None = None, multicast_scouting: bool = False,
            timeout: float = 5.0) -> "Client":
    """Open a Zenoh session to fleetsim: `connect("tcp/127.0.0.1:7447")`, or
    `connect(config="client.json5")` (:func:`zenoh_config` says which wins)."""
    _refuse_after_fork()
    conf = zenoh_config(endpoints or None, mode, listen, config, multicast_scouting)
    session = zenoh.open(conf)
    global _session_pid
    _session_pid = os.getpid()
    return Client(session, timeout)


# The process that opened a Zenoh session, if any: a session does not survive a fork,
# and a child of that process that opens another hangs for good (Zenoh's runtime
# threads are not forked), so it is refused with a clear error instead.
_session_pid: int | None = None


def _refuse_after_fork() -> None:
    if _session_pid is not None and _session_pid != os.getpid():
        raise RuntimeError(
            "fleetsim.connect in a process forked after a Zenoh session was opened: Zenoh "
            "cannot run in it (it would hang). Start worker processes with 'spawn' or "
            "'forkserver' (multiprocessing.set_start_method, or gymnasium's "
            "AsyncVectorEnv(..., context='spawn')), or open no session before forking.")


def _plain(value: Any) -> Any:
    """A numpy scalar or array as the Python number or list JSON takes (a policy's
    actions are often `np.float32`)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"Object of type {type(value).__name__} is not JSON serializable")


def _json(payload: Any) -> str:
    """`payload` as JSON, numpy numbers as numbers; a NaN or infinite number is refused
    here, as the server would refuse it (:class:`~fleetsim.errors.NonFiniteError`)."""
    try:
        return json.dumps(payload, allow_nan=False, default=_plain)
    except ValueError as e:
        raise NonFiniteError(f"{e} (in {payload!r:.200})") from None


class Client:
    """A Zenoh session; :meth:`world` opens a world on it. A context manager."""

    def __init__(self, session: zenoh.Session, timeout: float = 5.0):
        self.session = session
        self.timeout = timeout
        #: This session's controller tag: the attachment of every command put.
        self.tag = str(session.zid())

    def world(self, name: str = "demo", wait: float = 20.0) -> "World":
        """World `name`, once one of its servers answers (at most `wait` s)."""
        w = World(self, name)
        w.wait(wait)
        return w

    def close(self) -> None:
        self.session.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class World:
    """One world: its queries (spawn, despawn, robots, control, stats), lockstep steps,
    frames and robots. Replies of every server are merged."""

    def __init__(self, client: Client, name: str):
        self.client = client
        self.session = client.session
        self.name = name
        self.prefix = f"fleetsim/{name}"

    # -- keys (PROTOCOL.md §3)
    def robot_key(self, robot_id: str, topic: str) -> str:
        return f"{self.prefix}/robot/{robot_id}/{topic}"

    # -- queries
    def servers(self) -> set[str]:
        """The ids of the world's live `server/<id>` tokens."""
        replies = self.session.liveliness().get(f"{self.prefix}/server/*",
                                                timeout=self.client.timeout)
        return {str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None}

    def query(self, verb: str, payload: Any = None, params: str = "",
              server: str = "*", timeout: float | None = None) -> list[Json]:
        """Every live server's reply to `verb` within `timeout` s (default the client's);
        the first error reply raises its :class:`~fleetsim.errors.FleetsimError`
        subclass."""
        selector = f"{self.prefix}/{verb}/{server}" + (f"?{params}" if params else "")
        kwargs: dict[str, Any] = {}
        if payload is not None:
            kwargs["payload"] = _json(payload)
        wait = timeout or self.client.timeout
        began = time.monotonic()
        replies = list(self.session.get(selector, target=zenoh.QueryTarget.ALL,
                                        consolidation=zenoh.ConsolidationMode.NONE,
                                        timeout=wait, **kwargs))
        waited = time.monotonic() - began
        live = self.servers()
        out: list[Json] = []
        error: FleetsimError | None = None
        for r in replies:
            if r.ok is not None:
                if str(r.ok.key_expr).rsplit("/", 1)[-1] in live:
                    out.append(json.loads(r.ok.payload.to_bytes()))
            elif error is None:
                try:
                    error = from_reply(json.loads(r.err.payload.to_bytes()))
                except (ValueError, AttributeError):
                    pass  # Zenoh's own error (a timeout): no answer
        if error is not None:
            raise error
        if not out:
            # Said as it happened: the query ends at once when no server is there, and
            # runs out its time when one took it and did not answer in time.
            if waited < 0.9 * wait:
                raise NoServerError(
                    f"no fleetsim server answered {selector} (is one running, and are the "
                    "Zenoh endpoints right?)")
            raise NoServerError(
                f"no fleetsim server answered {selector} within {wait:g} s (a server that "
                "took the request still carries it out: a long step keeps stepping)")
        return out

    def wait(self, timeout: float = 20.0) -> None:
        """Wait (bounded) until a server of the world answers `stats`."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.stats()
                return
            except NoServerError as e:
                if time.monotonic() > deadline:
                    raise NoServerError(f"no fleetsim server of world {self.name!r} answered "
                                        f"within {timeout:g} s ({e})") from None
                time.sleep(0.1)

    def spawn(self, *specs: Json) -> list[str]:
        """Spawn robots from specs (PROTOCOL.md, `spawn`); their ids."""
        return [i for r in self.query("spawn", list(specs)) for i in r["spawned"]]

    def despawn(self, *ids: str) -> list[str]:
        return [i for r in self.query("despawn", {"ids": list(ids)}) for i in r["despawned"]]

    def robots(self, id: str | None = None, drive: str | None = None) -> list[Json]:
        """`{"spec", "state"}` of every robot, by id; `id` a pattern with `*`, `drive`
        a comma-separated list of drive types."""
        # Zenoh selector parameters are separated by `;` (PROTOCOL.md, robots/<server>).
        params = ";".join(f"{k}={v}" for k, v in (("id", id), ("drive", drive)) if v)
        return sorted((r for rep in self.query("robots", params=params) for r in rep["robots"]),
                      key=lambda r: r["spec"]["id"])

    def states(self, id: str | None = None) -> np.ndarray:
        """The robots' current states as a structured array (:data:`STATE_DTYPE`)."""
        return states_from_json([r["state"] for r in self.robots(id=id)])

    def stats(self) -> list[Json]:
        return self.query("stats")

    def control(self, request: Json, timeout: float | None = None) -> list[Json]:
        """A control request (PROTOCOL.md, `control`): each server's reply."""
        return self.query("control", request, timeout=timeout)

    def set_mode(self, mode: str) -> list[Json]:
        """`realtime`, `fast` or `lockstep`."""
        return self.control({"op": "set_mode", "mode": mode})

    def pause(self) -> list[Json]:
        return self.control({"op": "pause"})

    def resume(self) -> list[Json]:
        return self.control({"op": "resume"})

    def reset(self) -> list[Json]:
        return self.control({"op": "reset"})

    def step(self, steps: int = 1, commands: Mapping[str, Json] | None = None,
             scans: Sequence[str] = (), timeout: float | None = None) -> Frame:
        """Lockstep: apply `commands` (robot id → command), take `steps` steps, and
        return every server's robots (and the latest scans of the robots `scans` names)
        as one :class:`Frame`. A step that takes longer than the client's timeout (many
        steps of a large fleet) needs a `timeout` of its own."""
        req: Json = {"op": "step", "steps": steps, "commands": dict(commands or {})}
        if scans:
            req["scans"] = list(scans)
        frames = [frame_from_json(f) for f in self.control(req, timeout)]
        return Frame(",".join(f.server for f in frames), max(f.step for f in frames),
                     max(f.time for f in frames),
                     np.concatenate([f.states for f in frames]),
                     [s for f in frames for s in f.scans])

    def step_batch(self, steps: int, batch: Batch | None = None,
                   timeout: float | None = None) -> Frame:
        """Lockstep, binary both ways: apply `batch`, take `steps` steps, and return every
        server's robots from replies in the world's frame encoding (a `columns` world's
        are read without a loop). No scans. `timeout` as for :meth:`step`."""
        payload = (batch or Batch()).encode_step(steps)
        replies = list(self.session.get(f"{self.prefix}/control/*", payload=payload,
                                        encoding=BATCH_ENCODING,
                                        target=zenoh.QueryTarget.ALL,
                                        consolidation=zenoh.ConsolidationMode.NONE,
                                        timeout=timeout or self.client.timeout))
        frames: list[Frame] = []
        for r in replies:
            if r.ok is not None:
                frames.append(decode_frame(r.ok.payload.to_bytes(), str(r.ok.encoding)))
            else:
                try:
                    raise from_reply(json.loads(r.err.payload.to_bytes()))
                except (ValueError, AttributeError):
                    continue
        if not frames:
            raise NoServerError(
                f"no fleetsim server answered a step of {self.prefix} within "
                f"{timeout or self.client.timeout:g} s (a server that took the request "
                "still carries it out: a long step keeps stepping)")
        if len(frames) == 1:
            return frames[0]
        return Frame(",".join(f.server for f in frames), max(f.step for f in frames),
                     max(f.time for f in frames), np.concatenate([f.states for f in frames]))

    # -- puts and subscriptions
    def put_batch(self, batch: Batch) -> None:
        """Put a command batch on `cmd_batch`: every server applies its robots'
        commands, each as a `robot/<id>/cmd` put would be (latest per robot, the
        controller interlock, counted in `stats`). Congestion control BLOCK: a client
        faster than the link waits instead of losing batches on the way."""
        self.session.put(f"{self.prefix}/cmd_batch", batch.encode(), encoding=BATCH_ENCODING,
                         attachment=self.client.tag,
                         congestion_control=zenoh.CongestionControl.BLOCK)

    def robot(self, robot_id: str) -> "Robot":
        return Robot(self, robot_id)

    def frames(self, server: str = "*", maxsize: int = 64) -> "Subscription":
        """Frames as they are published (JSON or binary), from the moment this returns;
        the newest kept when the reader falls behind by `maxsize`. Iterate it, or
        :meth:`Subscription.get` with a timeout."""
        return Subscription(self.session, f"{self.prefix}/frame/{server}",
                            lambda s: decode_frame(s.payload.to_bytes(), str(s.encoding)),
                            maxsize)

    def events(self, server: str = "*", maxsize: int = 256) -> "Subscription":
        """Events as they are published (PROTOCOL.md, `events/<server>`), as dicts, from
        the moment this returns: spawns, despawns, stops, contacts, and the command
        puts a server refused (`kind == "error"`). A put gets no reply: this is where
        its error arrives; :func:`fleetsim.errors.from_event` makes it the exception of
        its code. The newest kept when the reader falls behind by `maxsize`."""
        return Subscription(self.session, f"{self.prefix}/events/{server}",
                            lambda s: json.loads(s.payload.to_bytes()), maxsize)


class Subscription:
    """Decoded messages of one Zenoh subscriber, declared when made; the newest
    `maxsize` kept when the reader falls behind. Iterate it (blocking) or :meth:`get`;
    :meth:`close` (or leaving a `with` block) undeclares it."""

    def __init__(self, session: zenoh.Session, key: str, decode, maxsize: int):
        # The callback holds the queue, not this object: Zenoh keeps a callback
        # subscriber running until it is undeclared, and this object undeclares it when
        # it is dropped (a `for f in world.frames(): break` leaves nothing behind).
        q: queue.Queue = queue.Queue(maxsize)
        self._q = q

        def on(sample: zenoh.Sample) -> None:
            try:
                item = decode(sample)
            except (ValueError, KeyError):
                return
            while True:
                try:
                    q.put_nowait(item)
                    return
                except queue.Full:
                    try:
                        q.get_nowait()
                    except queue.Empty:
                        pass

        self._sub = session.declare_subscriber(key, on)

    def get(self, timeout: float | None = None) -> Any:
        """The next message; `queue.Empty` after `timeout` seconds (None: wait)."""
        return self._q.get(timeout=timeout)

    def __iter__(self) -> "Subscription":
        return self

    def __next__(self) -> Any:
        return self._q.get()

    def close(self) -> None:
        sub, self._sub = self._sub, None
        if sub is not None:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 — the session already closed
                pass

    def __del__(self) -> None:
        self.close()

    def __enter__(self) -> "Subscription":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Robot:
    """One robot: its commands (PROTOCOL.md §4 for each drive's native ones)."""

    def __init__(self, world: World, robot_id: str):
        self.world = world
        self.id = robot_id

    def command(self, command: Json) -> None:
        """Put one command, with this session's controller tag as attachment."""
        self.world.session.put(self.world.robot_key(self.id, "cmd"), _json(command),
                               attachment=self.world.client.tag)

    def twist(self, vx: float = 0.0, vy: float = 0.0, omega: float = 0.0) -> None:
        """The universal body twist: every drive takes it."""
        self.command({"type": "twist", "vx": vx, "vy": vy, "omega": omega})

    def stop(self) -> None:
        self.command({"type": "stop"})

    def wheels(self, left: float, right: float) -> None:
        self.command({"type": "wheels", "left": left, "right": right})

    def torques(self, left: float, right: float) -> None:
        self.command({"type": "torques", "left": left, "right": right})

    def synchronous(self, v: float, omega: float) -> None:
        self.command({"type": "synchronous", "v": v, "omega": omega})

    def tricycle(self, v: float, steer: float) -> None:
        self.command({"type": "tricycle", "v": v, "steer": steer})

    def ackermann(self, v: float, steer: float) -> None:
        self.command({"type": "ackermann", "v": v, "steer": steer})

    def ackermann_rate(self, v: float, steer_rate: float) -> None:
        self.command({"type": "ackermann_rate", "v": v, "steer_rate": steer_rate})

    def omni3(self, wheels: Sequence[float]) -> None:
        self.command({"type": "omni3", "wheels": list(wheels)})

    def mecanum(self, wheels: Sequence[float]) -> None:
        self.command({"type": "mecanum", "wheels": list(wheels)})

    def state(self) -> np.void:
        """The robot's current state (a :data:`STATE_DTYPE` row)."""
        states = self.world.states(id=self.id)
        if len(states) == 0:
            raise UnknownRobotError(f"no robot {self.id!r} in world {self.world.name!r}")
        return states[0]

    def control(self) -> "Controller":
        """Exclusive control while the returned context lives: a liveliness token
        `robot/<id>/controller/<tag>` makes the server refuse other sessions' commands
        (`not_controller`), and stop the robot when the token goes. A robot another
        session controls (the `robots` reply's `controllers`) raises
        :class:`NotControllerError`."""
        infos = self.world.robots(id=self.id)
        if not infos:
            raise UnknownRobotError(f"no robot {self.id!r} in world {self.world.name!r}")
        held = [t for t in infos[0].get("controllers", []) if t != self.world.client.tag]
        if held:
            raise NotControllerError(
                f"robot {self.id!r} is controlled by another session (token "
                f"{','.join(held)}): it has the robot to itself until it lets go",
                "not_controller")
        return Controller(self)


class Controller(Robot):
    """A robot under this session's controller token; a context manager."""

    def __init__(self, robot: Robot):
        super().__init__(robot.world, robot.id)
        self._token = self.world.session.liveliness().declare_token(
            f"{self.world.robot_key(self.id, 'controller')}/{self.world.client.tag}")

    def release(self) -> None:
        """Undeclare the token (the server stops the robot)."""
        if self._token is not None:
            self._token.undeclare()
            self._token = None

    def __enter__(self) -> "Controller":
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
