"""Fixture recipes for the grid-world misc tasks, FourRooms-misc and MetaMaze-misc.

Both step randomly; each recipe's ``noise`` recomputes Gymnax's own draws from the step key
exactly as its ``step_env`` splits it, so every transition is compared exactly:

* FourRooms: ``key_random, key_action = split(key)``; ``slip = uniform(key_random) <
  fail_prob * 4 / 3``; ``random_action = Discrete(4).sample(key_action)``.
* MetaMaze: ``respawn_index = randint(key, (), 0, len(coords))`` (``reset_pos``), drawn every
  step and used on a goal hit.

The policies mix uniform actions with a shortest-path walk to the goal so that goal hits
(FourRooms terminations, MetaMaze respawns and the rare respawn onto the goal) show up often
enough, while the uniform envs run into the time limit.
"""

from __future__ import annotations

from collections import deque
from functools import cache

import numpy as np

from tools.gymnax_recipes import Recipe

DIRECTIONS = np.array([[-1, 0], [0, 1], [1, 0], [0, -1]])


@cache
def _gymnax_env(gymnax_id: str, make_kwargs: tuple):
    import gymnax

    return gymnax.make(gymnax_id, **dict(make_kwargs))[0]


def shortest_path_actions(env_map: np.ndarray) -> np.ndarray:
    """``best[goal_y, goal_x, y, x]``: an action on a shortest path from (y, x) to the goal
    (breadth-first search from every open goal cell; 0 where undefined)."""
    height, width = env_map.shape
    best = np.zeros((height, width, height, width), np.int32)
    for gy, gx in np.argwhere(env_map):
        dist = np.full((height, width), -1)
        dist[gy, gx] = 0
        queue = deque([(gy, gx)])
        while queue:
            y, x = queue.popleft()
            for dy, dx in DIRECTIONS:
                ny, nx = y + dy, x + dx
                if 0 <= ny < height and 0 <= nx < width and env_map[ny, nx] and dist[ny, nx] < 0:
                    dist[ny, nx] = dist[y, x] + 1
                    queue.append((ny, nx))
        for y, x in np.argwhere(dist > 0):
            for a, (dy, dx) in enumerate(DIRECTIONS):
                if dist[y + dy, x + dx] == dist[y, x] - 1:
                    best[gy, gx, y, x] = a
                    break
    return best


def mixed_policy(gymnax_id: str, make_kwargs: dict, greedy_share: float, epsilon: float):
    """Envs ``[0, greedy_share * n)`` walk to the goal (uniform with probability ``epsilon``),
    the others act uniformly."""
    make_key = tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in make_kwargs.items()))

    def policy(key, t, obs, state, params):
        env = _gymnax_env(gymnax_id, make_key)
        best = _best_actions(gymnax_id, make_key)
        seed = int(np.asarray(key).ravel()[-1])
        rng = np.random.default_rng(seed)
        pos, goal = np.asarray(state.pos), np.asarray(state.goal)
        n = len(pos)
        greedy = best[goal[:, 0], goal[:, 1], pos[:, 0], pos[:, 1]]
        uniform = rng.integers(0, env.num_actions, n)
        use_greedy = (np.arange(n) < greedy_share * n) & (rng.random(n) >= epsilon)
        return np.where(use_greedy, greedy, uniform).astype(np.int32)

    return policy


@cache
def _best_actions(gymnax_id: str, make_key: tuple) -> np.ndarray:
    return shortest_path_actions(np.asarray(_gymnax_env(gymnax_id, make_key).env_map))


def four_rooms_noise(key_step, state, action, params) -> dict:
    import jax
    from gymnax.environments import spaces

    def draws(key):
        key_random, key_action = jax.random.split(key)
        slip = jax.random.uniform(key_random, ()) < params.fail_prob * 4 / 3
        return slip, spaces.Discrete(4).sample(key_action)

    slip, random_action = jax.vmap(draws)(key_step)
    return {"slip": np.asarray(slip), "random_action": np.asarray(random_action)}


def meta_maze_noise(make_kwargs: dict):
    def noise(key_step, state, action, params) -> dict:
        import jax
        from gymnax.environments.misc import meta_maze

        coords = _gymnax_env("MetaMaze-misc", tuple(sorted(make_kwargs.items()))).coords
        index = jax.vmap(lambda key: jax.random.randint(key, (), 0, coords.shape[0]))(key_step)
        # The index is what Gymnax's reset_pos turns into the respawn cell.
        respawn = jax.vmap(lambda key: meta_maze.reset_pos(key, coords))(key_step)
        assert (np.asarray(coords)[np.asarray(index)] == np.asarray(respawn)).all()
        return {"respawn_index": np.asarray(index)}

    return noise


def four_rooms(name: str, num_envs: int, num_steps: int, seed: int = 0, make: dict | None = None,
               params: dict | None = None, greedy_share: float = 0.5, epsilon: float = 0.2) -> Recipe:
    make, params = make or {}, params or {}
    return Recipe(
        name, "FourRooms-misc", num_envs=num_envs, num_steps=num_steps, seed=seed,
        gymnax_make_kwargs=make, params=params, port_kwargs={**make, **params},
        policy=mixed_policy("FourRooms-misc", make, greedy_share, epsilon), noise=four_rooms_noise,
        gymnax_line="1.0",  # 0.0.x pays a bool reward; see envs/misc/four_rooms.py
    )


def meta_maze(name: str, num_envs: int, num_steps: int, seed: int = 0, make: dict | None = None,
              params: dict | None = None, gymnax_line: str | None = "1.0") -> Recipe:
    make, params = make or {}, params or {}
    return Recipe(
        name, "MetaMaze-misc", num_envs=num_envs, num_steps=num_steps, seed=seed,
        gymnax_make_kwargs=make, params=params, port_kwargs={**make, **params},
        policy=mixed_policy("MetaMaze-misc", make, greedy_share=0.5, epsilon=0.1),
        noise=meta_maze_noise(make), gymnax_line=gymnax_line,
    )


RECIPES = [
    # Defaults: fixed start and goal; the uniform half runs into the 500-step limit.
    four_rooms("FourRooms-misc", num_envs=24, num_steps=520),
    # Gymnax's resampling options, a custom slip rate.
    four_rooms("FourRooms-misc__resample", num_envs=32, num_steps=160, seed=1,
               params={"resample_init_pos": True, "resample_goal_pos": True, "fail_prob": 0.2}),
    # Constructor options: other fixed cells, the (transposed) visual observation.
    four_rooms("FourRooms-misc__visual", num_envs=16, num_steps=60, seed=2,
               make={"use_visual_obs": True, "goal_fixed": [2, 10], "pos_fixed": [10, 2]},
               params={"fail_prob": 0.0}),
    # Defaults: goal hits, respawns, the odd respawn onto the goal, 200-step truncations.
    meta_maze("MetaMaze-misc", num_envs=48, num_steps=420),
    # Wall punishment, normalised time, a smaller maze with a 5x5 receptive field.
    meta_maze("MetaMaze-misc__maze7_rf5", num_envs=16, num_steps=220, seed=1,
              make={"maze_size": 7, "rf_size": 5}, params={"punishment": -0.5, "reward": 2.5,
                                                          "normalize_time": True}),
    # Maze 9 with rf 5: Gymnax's centre formula starts the agent inside a wall.
    meta_maze("MetaMaze-misc__maze9_rf5", num_envs=8, num_steps=60, seed=2, make={"rf_size": 5}),
    # Gymnax 0.0.8: the time limit is reported as done.
    meta_maze("MetaMaze-misc__gymnax0", num_envs=32, num_steps=420, gymnax_line="0.0"),
]
