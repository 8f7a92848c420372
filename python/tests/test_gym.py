"""fleetsim.gym against a real server: gymnasium's and PettingZoo's own checkers, and a
scripted policy that reaches its goal."""

import math
import os

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
pettingzoo = pytest.importorskip("pettingzoo")

import fleetsim  # noqa: E402
from fleetsim.gym import FleetEnv, RobotEnv  # noqa: E402

ENDPOINT = os.environ.get("FLEETSIM_ENDPOINT", fleetsim.DEFAULT_ENDPOINT)
WORLD = os.environ.get("FLEETSIM_WORLD", "demo")


@pytest.fixture(scope="module")
def world():
    with fleetsim.connect(ENDPOINT) as c:
        w = c.world(WORLD)
        yield w
        w.set_mode("realtime")


def test_robot_env_passes_gymnasiums_checker(world):
    from gymnasium.utils.env_checker import check_env
    env = RobotEnv(world, robot_id="gym-check", start=(200.0, 0.0, 0.0), goal=(202.0, 0.0),
                   max_episode_steps=20)
    try:
        check_env(env, skip_render_check=True)
        assert env.action_space.shape == (2,)  # a differential drive: [vx, omega]
        assert env.action_space.high.tolist() == [1.0, 5.0]  # twist_max from the server
    finally:
        env.close()


def test_a_scripted_policy_reaches_the_goal(world):
    env = RobotEnv(world, robot_id="gym-go", start=(210.0, 0.0, 0.0), start_noise=0.0,
                   goal=(212.0, 0.5), max_episode_steps=100)
    try:
        obs, info = env.reset(seed=3)
        total, terminated, truncated = 0.0, False, False
        while not (terminated or truncated):
            gx, gy = obs[0], obs[1]  # the goal in the robot frame
            action = np.array([min(1.0, 0.8 * math.hypot(gx, gy)), 3.0 * math.atan2(gy, gx)])
            obs, reward, terminated, truncated, info = env.step(action)
            total += reward
        assert terminated and info["distance"] <= 0.1, info
        # Over: the robot stands still at the next world step.
        assert world.step(1).state("gym-go")["vx"] == 0.0
        assert total > 1.0  # about the 2 m gained, plus the arrival bonus, minus the costs
        # The same seed starts the same episode.
        a, _ = env.reset(seed=3)
        b, _ = env.reset(seed=3)
        assert np.array_equal(a, b)
    finally:
        env.close()


def test_fleet_env_passes_pettingzoos_parallel_api_test(world):
    from pettingzoo.test import parallel_api_test
    env = FleetEnv(world, n=3, prefix="pz-", origin=(220.0, 0.0), max_episode_steps=15)
    try:
        parallel_api_test(env, num_cycles=40)
        assert env.possible_agents == ["pz-0", "pz-1", "pz-2"]
    finally:
        env.close()


def test_a_fleet_whose_episode_ends_stands_still(world):
    env = FleetEnv(world, n=2, prefix="fe-", origin=(230.0, 0.0), start_noise=0.0,
                   max_episode_steps=5)
    try:
        env.reset(seed=0)
        while env.agents:
            env.step({a: np.array([0.5, 0.0], dtype=np.float32) for a in env.agents})
        frame = world.step(1)
        assert [frame.state(a)["vx"] for a in env.possible_agents] == [0.0, 0.0]
    finally:
        env.close()


def test_a_fleet_resets_where_one_robot_stands_on_anothers_start(world):
    # Contact on for these robots: a reset that respawned them one by one would put
    # fleet-0 on fleet-1, still standing on fleet-0's new start, and fail for good.
    specs = [{"drive": fleetsim.gym.DIFFERENTIAL, "collisions": "stop"} for _ in range(2)]
    env = FleetEnv(world, specs=specs, prefix="swap-", origin=(240.0, 0.0), start_noise=0.0)
    try:
        env.reset(seed=0)
        env._starts["swap-0"], env._starts["swap-1"] = env._starts["swap-1"], env._starts["swap-0"]
        obs, _ = env.reset(seed=0)
        assert sorted(obs) == ["swap-0", "swap-1"]
        frame = world.step(1)
        assert frame.state("swap-0")["y"] == 2.0 and frame.state("swap-1")["y"] == 0.0
    finally:
        env.close()
    assert not world.robots(id="swap-*"), "close despawned both"


def test_a_fleet_seeded_once_repeats_its_run_of_episodes(world):
    env = FleetEnv(world, n=2, prefix="seed-", origin=(250.0, 0.0), start_noise=0.5)
    try:
        def run():
            first, _ = env.reset(seed=3)
            return [first] + [env.reset()[0] for _ in range(2)]
        a, b = run(), run()
        for x, y in zip(a, b):
            assert all(np.array_equal(x[r], y[r]) for r in x)
        assert not np.array_equal(a[0]["seed-0"], a[1]["seed-0"]), "each reset draws afresh"
    finally:
        env.close()


def test_a_lidar_robot_observes_its_first_lidars_ranges(world):
    lidar = {"type": "lidar", "pose": [0.0, 0.0, 0.0], "fov": 1.0, "range_min": 0.05,
             "rate_hz": 100.0}
    # Two lidars: the observation holds the first one's 5 ranges, not the second's 7.
    spec = {"drive": {"type": "omni3", "wheel_radius": 0.03, "base_radius": 0.15},
            "sensors": [dict(lidar, id="front", beams=5, range_max=4.0),
                        dict(lidar, id="rear", beams=7, range_max=3.0)]}
    env = RobotEnv(world, spec=spec, robot_id="gym-lidar", start=(230.0, 0.0, 0.0),
                   start_noise=0.0, goal=(231.0, 0.0))
    try:
        obs, _ = env.reset(seed=0)
        assert env.observation_space.shape == (10,) and env.action_space.shape == (3,)
        assert obs.shape == (10,) and obs[5:].tolist() == [4.0] * 5  # nothing in range
        obs, *_ = env.step(np.zeros(3, dtype=np.float32))
        assert env.observation_space.contains(obs), obs.shape
    finally:
        env.close()


def test_a_bad_action_is_a_value_error(world):
    env = RobotEnv(world, robot_id="gym-bad", start=(240.0, 0.0, 0.0), goal=(242.0, 0.0))
    try:
        env.reset(seed=0)
        for action in (np.array([0.7]), 0.7, np.zeros(3), np.zeros((2, 1))):
            with pytest.raises(ValueError, match="shape"):
                env.step(action)
        with pytest.raises(ValueError, match="not finite"):
            env.step(np.array([np.nan, 0.0]))
    finally:
        env.close()


def test_an_environment_closes_the_session_it_opened():
    env = RobotEnv(endpoint=ENDPOINT, world_name=WORLD, robot_id="gym-own",
                   start=(250.0, 0.0, 0.0), goal=(252.0, 0.0))
    client = env._client
    assert client is not None
    env.close()
    assert client.session.is_closed()
    # One given a world leaves its session open.
    with fleetsim.connect(ENDPOINT) as c:
        env = RobotEnv(c.world(WORLD), robot_id="gym-given", start=(255.0, 0.0, 0.0),
                       goal=(257.0, 0.0))
        env.close()
        assert not c.session.is_closed()
        c.world(WORLD).set_mode("realtime")
