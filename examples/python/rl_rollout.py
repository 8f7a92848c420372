"""Roll out episodes of a 100-robot fleet with fleetsim.gym's PettingZoo environment:
a scripted go-to-goal policy, or random actions (`--policy random`). Needs the fleetsim
package with its gym extra: `pip install "./python[gym]"`.

    python examples/python/rl_rollout.py --endpoint tcp/127.0.0.1:7447 --world demo
"""

import argparse
import math
import time

import numpy as np

import fleetsim
from fleetsim.gym import FleetEnv

ap = argparse.ArgumentParser(description=__doc__)
ap.add_argument("-e", "--endpoint", default=fleetsim.DEFAULT_ENDPOINT)
ap.add_argument("--world", default="demo")
ap.add_argument("--robots", type=int, default=100)
ap.add_argument("--episodes", type=int, default=3)
ap.add_argument("--max-steps", type=int, default=60)
ap.add_argument("--policy", choices=["scripted", "random"], default="scripted")
args = ap.parse_args()

world = fleetsim.connect(args.endpoint).world(args.world)
env = FleetEnv(world, n=args.robots, prefix="rl-", origin=(-300.0, 0.0),
               max_episode_steps=args.max_steps)


def act(agent, obs):
    if args.policy == "random":
        return env.action_space(agent).sample()
    gx, gy = float(obs[0]), float(obs[1])  # the goal in the robot frame
    a = np.array([min(1.0, 0.8 * math.hypot(gx, gy)), 3.0 * math.atan2(gy, gx)],
                 dtype=np.float32)
    return np.clip(a, env.action_space(agent).low, env.action_space(agent).high)


try:
    for episode in range(args.episodes):
        obs, infos = env.reset(seed=episode)
        returns = dict.fromkeys(env.agents, 0.0)
        reached, steps, t0 = 0, 0, time.monotonic()
        while env.agents:
            actions = {a: act(a, obs[a]) for a in env.agents}
            obs, rewards, terms, truncs, infos = env.step(actions)
            steps += 1
            for a, r in rewards.items():
                returns[a] += r
            reached += sum(1 for a in terms if terms[a])
        wall = time.monotonic() - t0
        print(f"episode {episode}: {reached}/{len(returns)} robots reached their goal in "
              f"{steps} actions, mean return {np.mean(list(returns.values())):.3f}, "
              f"{steps / wall:.1f} actions/s")
finally:
    env.close()
    world.set_mode("realtime")
