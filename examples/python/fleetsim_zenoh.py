"""A minimal fleetsim client written from PROTOCOL.md: only `eclipse-zenoh` and the
standard library. The example scripts beside it import it; copy it freely. (The full
client is the `fleetsim` package: `pip install ./python`.)

    import fleetsim_zenoh as fleetsim
    world = fleetsim.World.connect("tcp/127.0.0.1:7447", "demo")
    world.spawn({"id": "r1", "drive": {"type": "differential",
                 "wheel_separation": 0.4, "wheel_radius": 0.05}})
    world.set_mode("lockstep")
    frame = world.step(100, {"r1": {"type": "wheels", "left": 0.2, "right": 0.3}})
"""

import argparse
import json
import time

import zenoh


class FleetsimError(Exception):
    """An error reply or event from a server: `code` is the stable error code."""

    def __init__(self, code, message):
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message


def add_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument("-e", "--endpoint", default="tcp/127.0.0.1:7447",
                        help="Zenoh endpoint of a fleetsim server")
    parser.add_argument("--world", default="demo", help="world name")
    return parser


def open_session(endpoint: str) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


class World:
    def __init__(self, session: zenoh.Session, name: str, timeout: float = 5.0):
        self.session = session
        self.name = name
        self.prefix = f"fleetsim/{name}"
        self.timeout = timeout
        # This session's controller tag: the attachment of every command put and the
        # last chunk of its controller tokens (PROTOCOL.md, robot/<id>/controller/<tag>).
        self.tag = str(session.zid())

    @classmethod
    def connect(cls, endpoint: str, name: str, wait: float = 20.0) -> "World":
        world = cls(open_session(endpoint), name)
        world.wait_for_server(wait)
        return world

    def close(self):
        self.session.close()

    # -- keys (PROTOCOL.md, "Keys")
    def robot_key(self, robot_id: str, topic: str) -> str:
        return f"{self.prefix}/robot/{robot_id}/{topic}"

    def query_key(self, verb: str, server: str = "*") -> str:
        return f"{self.prefix}/{verb}/{server}"

    # -- queries
    def query(self, verb: str, payload=None, params: str = "", server: str = "*"):
        """Every server's reply to `verb`, decoded; raises FleetsimError on an error reply."""
        selector = self.query_key(verb, server) + (f"?{params}" if params else "")
        kwargs = {}
        if payload is not None:
            kwargs["payload"] = json.dumps(payload)
        replies = self.session.get(selector, target=zenoh.QueryTarget.ALL,
                                   consolidation=zenoh.ConsolidationMode.NONE,
                                   timeout=self.timeout, **kwargs)
        replies = list(replies)
        # Only servers with a live server/<id> token count (asked after the query).
        servers = self.servers()
        out, error = [], None
        for reply in replies:
            if reply.ok is not None:
                if str(reply.ok.key_expr).rsplit("/", 1)[-1] in servers:
                    out.append(json.loads(reply.ok.payload.to_string()))
            else:
                try:
                    err = json.loads(reply.err.payload.to_string())
                    error = error or FleetsimError(err["code"], err["message"])
                except (ValueError, KeyError):
                    pass  # Zenoh's own error (a timeout): no answer
        if error:
            raise error
        if not out:
            raise TimeoutError(f"no fleetsim server answered {selector}")
        return out

    def servers(self):
        """The ids of the world's live `server/<id>` tokens."""
        replies = self.session.liveliness().get(f"{self.prefix}/server/*",
                                                timeout=self.timeout)
        return {str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None}

    def wait_for_server(self, wait: float):
        deadline = time.monotonic() + wait
        while True:
            try:
                return self.stats()
            except TimeoutError:
                if time.monotonic() > deadline:
                    raise

    def spawn(self, *specs):
        return [i for r in self.query("spawn", list(specs)) for i in r["spawned"]]

    def despawn(self, *ids):
        return [i for r in self.query("despawn", {"ids": list(ids)}) for i in r["despawned"]]

    def robots(self, params: str = ""):
        return sorted((r for rep in self.query("robots", params=params) for r in rep["robots"]),
                      key=lambda r: r["spec"]["id"])

    def stats(self):
        return self.query("stats")

    def control(self, request: dict):
        return self.query("control", request)

    def set_mode(self, mode: str):
        return self.control({"op": "set_mode", "mode": mode})

    def step(self, steps: int = 1, commands=None) -> dict:
        """Lockstep: apply commands, take `steps` steps; the states of every server's
        robots by id."""
        frames = self.control({"op": "step", "steps": steps, "commands": commands or {}})
        return {r["id"]: r for f in frames for r in f["robots"]}

    def step_scans(self, steps: int = 1, commands=None, scans=("*",)):
        """Lockstep: as `step`, and the latest scans of the robots `scans` names (ids or
        `*` patterns): (states by id, scans by (robot, sensor)). A range of None is no
        return, -1 too near."""
        frames = self.control({"op": "step", "steps": steps, "commands": commands or {},
                               "scans": list(scans)})
        states = {r["id"]: r for f in frames for r in f["robots"]}
        return states, {(s["robot"], s["sensor"]): s for f in frames for s in f.get("scans", [])}

    # -- puts and subscriptions
    def command(self, robot_id: str, command: dict):
        self.session.put(self.robot_key(robot_id, "cmd"), json.dumps(command),
                         attachment=self.tag)

    def take_control(self, robot_id: str):
        """Declare this session the robot's controller; keep the returned token. While it
        lives, other sessions' commands are refused (`not_controller`); undeclaring it,
        or closing the session, stops the robot."""
        return self.session.liveliness().declare_token(
            f"{self.robot_key(robot_id, 'controller')}/{self.tag}")

    def subscribe(self, key: str):
        return self.session.declare_subscriber(key)
