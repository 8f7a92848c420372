"""Gymnasium and PettingZoo environments over a lockstep world (needs `gymnasium`, and
`pettingzoo` for :class:`FleetEnv`: `pip install "./python[gym]"`).

- :class:`RobotEnv` (``gymnasium.Env``): one robot drives to a goal.
- :class:`FleetEnv` (``pettingzoo.ParallelEnv``): every robot of a fleet, each to its
  goal, all stepped by one lockstep ``step`` per action.

**Observation** (``float32``): the goal's position in the robot frame (x ahead, y to
the left, m), the robot's body twist (v_x, v_y, ω), then, for a robot with a lidar, its
first lidar's ranges (no return → ``range_max``; too near, nearer than ``range_min`` →
0).

Each environment owns the robots it names: it spawns them at ``reset`` (despawning any of
the same ids first). ``reset`` does not reset the world's time. Each action is one
lockstep ``step`` of the **whole world**: two environments on one world step each other's
robots too (on their held commands), so give each environment a world of its own (its
own server) for independent episodes.

**Action**: the universal body twist, ``[v_x, ω]`` for a drive that cannot move sideways,
``[v_x, v_y, ω]`` for an omnidirectional one, within the ``twist_max`` the server reports
for the robot (its drive's own inverse kinematics and limits), clipped into them; an
action of another shape, or with a NaN or infinite component, is a ``ValueError``. Each
action holds for ``steps_per_action`` steps.

An environment given an ``endpoint`` (no ``world``) opens its own session, and ``close``
closes it.

**Reward and termination** are callbacks ``reward_fn(info) -> float`` and
``termination_fn(info) -> bool`` of the step's ``info`` (``distance``, ``progress``
(distance gained this action), ``reached`` (``distance`` ≤ ``goal_tolerance``),
``stalled``, ``state``). The defaults: reward =
``progress − 0.01``, plus 1 on reaching the goal; terminated once ``distance`` ≤
``goal_tolerance``. Truncated after ``max_episode_steps`` actions.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import gymnasium
import numpy as np
from gymnasium import spaces

from .client import DEFAULT_ENDPOINT, World, connect

Info = dict[str, Any]

DIFFERENTIAL = {"type": "differential", "wheel_separation": 0.4, "wheel_radius": 0.05,
                "max_wheel_speed": 1.0}


def default_reward(info: Info) -> float:
    """Distance gained toward the goal, −0.01 per action, +1 on arrival."""
    return float(info["progress"]) - 0.01 + (1.0 if info["reached"] else 0.0)


def default_termination(info: Info) -> bool:
    """The goal is reached."""
    return bool(info["reached"])


class _Agent:
    """One robot of an environment: its spec, goal, spaces and last distance."""

    def __init__(self, world: World, spec: dict, goal: tuple[float, float],
                 goal_tolerance: float):
        self.world, self.spec, self.goal = world, spec, goal
        self.goal_tolerance = goal_tolerance
        self.id = spec["id"]
        lidars = [s for s in spec.get("sensors", []) if s.get("type") == "lidar"]
        self.lidar = lidars[0] if lidars else None
        self.distance = 0.0
        self.twist_max: dict | None = None
        self._action_space: spaces.Box | None = None

    def spawn(self, pose: dict) -> None:
        _respawn(self.world, [(self, pose)])

    @property
    def holonomic(self) -> bool:
        return bool(self.twist_max and self.twist_max["vy"] > 0.0)

    def action_space(self) -> spaces.Box:
        """The box of `twist_max` (kept once the server has reported it)."""
        if self._action_space is not None:
            return self._action_space
        m = self.twist_max or {"vx": 1.0, "vy": 0.0, "omega": 1.0}
        high = [m["vx"], m["vy"], m["omega"]] if self.holonomic else [m["vx"], m["omega"]]
        exact = np.array(high, dtype=np.float64)
        high = exact.astype(np.float32)
        # Rounded to float32 no higher than the limit: the edge of the space is a twist
        # the robot can drive without saturating.
        over = high.astype(np.float64) > exact
        high[over] = np.nextafter(high[over], np.float32(0))
        space = spaces.Box(-high, high, dtype=np.float32)
        if self.twist_max is not None:
            self._action_space = space
        return space

    def observation_space(self) -> spaces.Box:
        beams = int(self.lidar["beams"]) if self.lidar else 0
        return spaces.Box(-np.inf, np.inf, shape=(5 + beams,), dtype=np.float32)

    def command(self, action: np.ndarray) -> dict:
        space = self.action_space()
        a = np.asarray(action, dtype=np.float64)
        if a.shape != space.shape:
            raise ValueError(f"the action for {self.id!r} has shape {a.shape}; "
                             f"its action space's is {space.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"the action for {self.id!r} is not finite: {a.tolist()}")
        a = np.clip(a, space.low, space.high)
        if self.holonomic:
            return {"type": "twist", "vx": float(a[0]), "vy": float(a[1]), "omega": float(a[2])}
        return {"type": "twist", "vx": float(a[0]), "omega": float(a[1])}

    def observe(self, frame, scans: dict, fresh: bool = False) -> tuple[np.ndarray, Info]:
        """The observation and info at `frame`; `fresh` (after a reset): no progress."""
        s = frame.state(self.id)
        dx, dy = self.goal[0] - s["x"], self.goal[1] - s["y"]
        c, sn = math.cos(s["theta"]), math.sin(s["theta"])
        obs = [c * dx + sn * dy, -sn * dx + c * dy, s["vx"], s["vy"], s["omega"]]
        if self.lidar:
            scan = scans.get((self.id, self.lidar["id"]))
            rmax = float(self.lidar["range_max"])
            ranges = [rmax] * int(self.lidar["beams"]) if scan is None else [
                rmax if r is None else max(0.0, float(r)) for r in scan["ranges"]]
            obs.extend(ranges)
        distance = math.hypot(dx, dy)
        if fresh:
            self.distance = distance
        info = {"distance": distance, "progress": self.distance - distance,
                "reached": distance <= self.goal_tolerance,
                "stalled": bool(s["stalled"]), "state": s}
        self.distance = distance
        return np.asarray(obs, dtype=np.float32), info


def _respawn(world: World, placed: list[tuple["_Agent", dict]]) -> None:
    """Each agent's robot at its pose, afresh: every one that exists despawned in one
    request, then all spawned in one (so that a robot's new start may be where another
    stood, and one refused spawn leaves none half done); each agent's `twist_max` read
    once."""
    ids = [a.id for a, _ in placed]
    if not ids:
        return  # (an empty `id` filter would match every robot)
    existing = [r["spec"]["id"] for r in world.robots(id=",".join(ids))]
    if existing:
        world.despawn(*existing)
    world.spawn(*[dict(a.spec, pose=pose) for a, pose in placed])
    if any(a.twist_max is None for a, _ in placed):
        limits = {r["spec"]["id"]: r["twist_max"] for r in world.robots(id=",".join(ids))}
        for a, _ in placed:
            a.twist_max = a.twist_max or limits.get(a.id)


def _scans(frame) -> dict:
    """The frame's scans by (robot, sensor)."""
    return {(s["robot"], s["sensor"]): s for s in frame.scans}


def _open(world: World | None, endpoint: str, world_name: str):
    """`world`, or a world on a session of the environment's own (returned to close)."""
    if world is not None:
        return world, None
    client = connect(endpoint)
    try:
        return client.world(world_name), client
    except BaseException:
        client.close()
        raise


class RobotEnv(gymnasium.Env):
    """One robot drives to `goal` in a lockstep world (see the module's documentation).
    The robot (`spec`, default a differential drive) is spawned at `start` plus a
    uniform offset of ±`start_noise` m drawn from the environment's seed."""

    metadata = {"render_modes": []}

    def __init__(self, world: World | None = None, *, endpoint: str = DEFAULT_ENDPOINT,
                 world_name: str = "demo", spec: dict | None = None,
                 robot_id: str = "gym-0", start: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 start_noise: float = 0.5, goal: tuple[float, float] = (2.0, 0.0),
                 goal_tolerance: float = 0.1, steps_per_action: int = 10,
                 max_episode_steps: int = 200,
                 reward_fn: Callable[[Info], float] = default_reward,
                 termination_fn: Callable[[Info], bool] = default_termination):
        self.world, self._client = _open(world, endpoint, world_name)
        spec = dict(spec or {"drive": DIFFERENTIAL}, id=robot_id)
        self.agent = _Agent(self.world, spec, goal, goal_tolerance)
        self.start, self.start_noise = start, start_noise
        self.steps_per_action = steps_per_action
        self.max_episode_steps = max_episode_steps
        self.reward_fn, self.termination_fn = reward_fn, termination_fn
        self.world.set_mode("lockstep")
        self.agent.spawn(self._start_pose(np.random.default_rng(0)))
        self.action_space = self.agent.action_space()
        self.observation_space = self.agent.observation_space()
        self._actions = 0

    def _start_pose(self, rng: np.random.Generator) -> dict:
        x, y, th = self.start
        n = self.start_noise
        return {"x": x + rng.uniform(-n, n), "y": y + rng.uniform(-n, n), "theta": th}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.world.set_mode("lockstep")
        self.agent.spawn(self._start_pose(self.np_random))
        self._actions = 0
        frame = self.world.step(1, {self.agent.id: {"type": "stop"}},
                                scans=[self.agent.id] if self.agent.lidar else ())
        return self.agent.observe(frame, _scans(frame), fresh=True)

    def step(self, action):
        frame = self.world.step(self.steps_per_action, {self.agent.id: self.agent.command(action)},
                                scans=[self.agent.id] if self.agent.lidar else ())
        self._actions += 1
        obs, info = self.agent.observe(frame, _scans(frame))
        reward = float(self.reward_fn(info))
        terminated = bool(self.termination_fn(info))
        truncated = self._actions >= self.max_episode_steps and not terminated
        if terminated or truncated:
            # The episode is over: the robot stops (a put, applied before whatever
            # steps the world next), rather than keep its last action.
            self.world.robot(self.agent.id).stop()
        return obs, reward, terminated, truncated, info

    def close(self):
        try:
            self.world.despawn(self.agent.id)
        except Exception:  # noqa: BLE001 — closing must not fail on a gone server
            pass
        _close(self)


try:
    from pettingzoo import ParallelEnv
except ImportError:  # pragma: no cover - FleetEnv needs pettingzoo
    ParallelEnv = object  # type: ignore[misc,assignment]


class FleetEnv(ParallelEnv):
    """Every robot of a fleet drives to its own goal (a PettingZoo ``ParallelEnv``).
    `specs` (default: `n` differential robots in a column from `origin`, 2 m apart) are
    spawned with ids `<prefix><i>`; each robot's goal is `goal_offset` from its start."""

    metadata = {"name": "fleetsim_fleet_v0", "render_modes": []}

    def __init__(self, world: World | None = None, *, endpoint: str = DEFAULT_ENDPOINT,
                 world_name: str = "demo", n: int = 4, specs: list[dict] | None = None,
                 prefix: str = "fleet-", origin: tuple[float, float] = (0.0, 0.0),
                 goal_offset: tuple[float, float] = (2.0, 0.0), start_noise: float = 0.3,
                 goal_tolerance: float = 0.1, steps_per_action: int = 10,
                 max_episode_steps: int = 200,
                 reward_fn: Callable[[Info], float] = default_reward,
                 termination_fn: Callable[[Info], bool] = default_termination):
        self.world, self._client = _open(world, endpoint, world_name)
        specs = specs or [{"drive": DIFFERENTIAL} for _ in range(n)]
        self._starts: dict[str, tuple[float, float, float]] = {}
        self._agents: dict[str, _Agent] = {}
        for i, s in enumerate(specs):
            rid = f"{prefix}{i}"
            start = (origin[0], origin[1] + 2.0 * i, 0.0)
            goal = (start[0] + goal_offset[0], start[1] + goal_offset[1])
            self._starts[rid] = start
            self._agents[rid] = _Agent(self.world, dict(s, id=rid), goal, goal_tolerance)
        self.possible_agents = list(self._agents)
        self.agents: list[str] = []
        self.start_noise = start_noise
        self.steps_per_action, self.max_episode_steps = steps_per_action, max_episode_steps
        self.reward_fn, self.termination_fn = reward_fn, termination_fn
        self.world.set_mode("lockstep")
        rng = np.random.default_rng(0)
        _respawn(self.world, [(a, self._pose(rid, rng)) for rid, a in self._agents.items()])
        # The episodes' generator: seeded by `reset(seed=…)`, continued by `reset()`.
        self._rng: np.random.Generator | None = None
        self._action_spaces = {r: a.action_space() for r, a in self._agents.items()}
        self._observation_spaces = {r: a.observation_space() for r, a in self._agents.items()}
        self._actions = 0
        self._stopping = []

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    def _pose(self, rid: str, rng: np.random.Generator) -> dict:
        x, y, th = self._starts[rid]
        n = self.start_noise
        return {"x": x + rng.uniform(-n, n), "y": y + rng.uniform(-n, n), "theta": th}

    def _lidars(self) -> list[str]:
        return [r for r in self.agents if self._agents[r].lidar]

    def reset(self, seed: int | None = None, options: dict | None = None):
        # As gymnasium's `np_random`: a seed starts the generator afresh, no seed goes on
        # with it (fresh entropy only before the first seed).
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        self.world.set_mode("lockstep")
        _respawn(self.world,
                 [(a, self._pose(rid, self._rng)) for rid, a in self._agents.items()])
        self.agents = list(self.possible_agents)
        self._actions = 0
        self._stopping: list[str] = []
        frame = self.world.step(1, {r: {"type": "stop"} for r in self.agents},
                                scans=self._lidars())
        scans = _scans(frame)
        obs, infos = {}, {}
        for r in self.agents:
            obs[r], infos[r] = self._agents[r].observe(frame, scans, fresh=True)
        return obs, infos

    def step(self, actions: dict):
        commands = {r: {"type": "stop"} for r in self._stopping}
        self._stopping = []
        commands.update(
            {r: self._agents[r].command(actions[r]) for r in self.agents if r in actions})
        frame = self.world.step(self.steps_per_action, commands, scans=self._lidars())
        self._actions += 1
        scans = _scans(frame)
        obs, rewards, terms, truncs, infos = {}, {}, {}, {}, {}
        for r in self.agents:
            obs[r], info = self._agents[r].observe(frame, scans)
            infos[r] = info
            rewards[r] = float(self.reward_fn(info))
            terms[r] = bool(self.termination_fn(info))
            truncs[r] = self._actions >= self.max_episode_steps and not terms[r]
        done = [r for r in self.agents if terms[r] or truncs[r]]
        self.agents = [r for r in self.agents if r not in done]
        if self.agents:
            self._stopping = done  # finished robots get a stop with the next step
        else:
            # The episode is over and no step may follow: stop them now (puts, applied
            # before whatever steps the world next).
            for r in done:
                self.world.robot(r).stop()
        return obs, rewards, terms, truncs, infos

    def close(self):
        try:
            # Those that exist (a despawn is all or nothing).
            ids = ",".join(self.possible_agents)
            there = [r["spec"]["id"] for r in self.world.robots(id=ids)] if ids else []
            if there:
                self.world.despawn(*there)
        except Exception:  # noqa: BLE001 — closing must not fail on a gone server
            pass
        _close(self)


def _close(env) -> None:
    """Close the session an environment opened itself (none when it was given a world)."""
    client, env._client = env._client, None
    if client is not None:
        try:
            client.close()
        except Exception:  # noqa: BLE001 — a session already closed
            pass
