"""MetaMaze-misc (Miconi et al. 2019, "Backpropamine") as Gymnax writes it: a 9x9 maze with
walls on every other cell of the odd rows, surrounded by walls (an 11x11 grid for the 3x3
receptive field). The agent starts at the centre (5, 5); the goal is uniform over the open
cells. Stepping onto the goal pays ``reward`` (10) and teleports the agent to a uniform open
cell; the episode *terminates* only when that cell is the goal, otherwise it runs the
200-step limit. Bumping into a wall costs ``punishment`` (0 by default).

Observation (float32, ``rf_size**2 + 6``): the ``rf_size x rf_size`` wall patch around the
agent (1 = wall), the one-hot last action, the last reward and the time step (raw by default;
``normalize_time`` maps it to ``2 t / 100 - 1`` as Gymnax does, whatever the time limit).

Gymnax source: ``gymnax/environments/misc/meta_maze.py`` (1.0.1). ``maze_size`` and
``rf_size`` are constructor options there and Params fields here. Gymnax's centre formula
puts the start one cell off the true centre when ``rf_size > 3`` (for maze 9, rf 5 inside a
wall); that is kept.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np

from envs.core import Task
from envs.random import BatchRandom

# Actions 0 up, 1 right, 2 down, 3 left, as (dy, dx).
DIRECTIONS = np.array([[-1, 0], [0, 1], [1, 0], [0, -1]], dtype=np.int32)


def maze_layout(maze_size: int, rf_size: int) -> np.ndarray:
    """True where the agent may stand, as Gymnax's ``generate_maze_layout``."""
    rf_offset = (rf_size - 1) // 2
    wall_row = rf_offset * [(maze_size + 2 * rf_offset) * "x"]
    row_with_walls = rf_offset * "x" + (maze_size + 1) // 2 * " x" + (rf_offset - 1) * "x"
    row_without_walls = rf_offset * "x" + maze_size * " " + rf_offset * "x"
    rows = wall_row + [row_with_walls if r % 2 else row_without_walls for r in range(maze_size)] + wall_row
    return np.array([[c == " " for c in row] for row in rows])


def time_normalization(t: np.ndarray) -> np.ndarray:
    """Gymnax's ``time_normalization`` with its defaults (range [-1, 1], t_max 100): ``2 t / 100 - 1``.

    Under jit XLA rewrites ``2 * t / 100 - 1`` as one fused ``t * float32(0.02) - 1``; the
    float32 product is exact in float64, so this rounds once, as the fused op does (checked
    against jitted Gymnax for every integer t below 10**6).
    """
    return (np.asarray(t, np.float64) * np.float64(np.float32(0.02)) - 1.0).astype(np.float32)


def cell_keys(cells: np.ndarray) -> np.ndarray:
    """(n, 2) int32 (y, x) pairs seen as one int64 key each (no copy): a cell then moves,
    compares and is looked up in one array operation instead of one per coordinate."""
    return np.ascontiguousarray(cells, dtype=np.int32).view(np.int64).reshape(-1)


def cells_of(keys: np.ndarray) -> np.ndarray:
    """The (n, 2) int32 (y, x) pairs of cell keys (no copy)."""
    return keys.view(np.int32).reshape(-1, 2)


@dataclasses.dataclass(frozen=True)
class Params:
    reward: float = 10.0
    punishment: float = 0.0
    normalize_time: bool = False
    max_steps_in_episode: int = 200
    # Gymnax constructor options.
    maze_size: int = 9
    rf_size: int = 3


@dataclasses.dataclass(frozen=True)
class State:
    last_action: np.ndarray  # int32 (n,)
    last_reward: np.ndarray  # float32 (n,)
    pos: np.ndarray  # int32 (n, 2): (y, x)
    goal: np.ndarray  # int32 (n, 2)
    time: np.ndarray  # float32 (n,)


@dataclasses.dataclass(frozen=True)
class Noise:
    respawn_index: np.ndarray  # int (n,): index into the open cells, used on a goal hit


class MetaMaze(Task):
    gymnax_id = "MetaMaze-misc"
    Params = Params
    State = State
    Noise = Noise
    num_actions = 4
    observation_shape = (15,)

    def __init__(self, gymnax_compat: str = "1.0.1", **params):
        super().__init__(gymnax_compat, **params)
        p = self.params
        self.env_map = maze_layout(p.maze_size, p.rf_size)
        height, width = self.env_map.shape
        self._width = width
        rf_off = (p.rf_size - 1) // 2
        self.observation_shape = (p.rf_size**2 + self.num_actions + 2,)
        # Gymnax's formula: int((height - 1) / 2 + rf_off - 1).
        center = int((height - 1) / 2 + rf_off - 1)
        self.center_position = np.array([center, center], np.int32)
        # Open cells in row-major order: Gymnax's ``coords`` (and ``available_goals``).
        self.coords = np.argwhere(self.env_map).astype(np.int32)

        self._coord_keys = cell_keys(self.coords)

        # Per (cell, action), at index (y * width + x) * 4 + a: the cell moved to (a wall
        # keeps the agent in place) and the wall penalty paid.
        cells = np.stack(np.divmod(np.arange(height * width), width), axis=1).astype(np.int32)
        target = np.clip(cells[:, None, :] + DIRECTIONS[None, :, :], 0, [height - 1, width - 1])
        in_map = self.env_map[target[..., 0], target[..., 1]]
        next_pos = np.where(in_map[..., None], target, cells[:, None, :]).astype(np.int32)
        self._next_key = cell_keys(next_pos.reshape(-1, 2))
        self._penalty = np.where(in_map, np.float32(0), np.float32(p.punishment)).astype(np.float32).reshape(-1)
        self._reward = np.float32(p.reward)
        self._punishes = p.punishment != 0
        # Per (cell, last action): the wall patch (dynamic_slice clamps its corner into the
        # grid), the one-hot action, and two slots for last reward and time.
        occupied = (~self.env_map).astype(np.float32)
        corner_y = np.clip(cells[:, 0] - rf_off, 0, height - p.rf_size)
        corner_x = np.clip(cells[:, 1] - rf_off, 0, width - p.rf_size)
        offsets = np.arange(p.rf_size)
        patch = occupied[
            (corner_y[:, None, None] + offsets[None, :, None]),
            (corner_x[:, None, None] + offsets[None, None, :]),
        ].reshape(len(cells), -1)
        one_hot = np.eye(self.num_actions, dtype=np.float32)
        self._obs_table = np.concatenate((
            np.repeat(patch, self.num_actions, axis=0),
            np.tile(one_hot, (len(cells), 1)),
            np.zeros((len(cells) * self.num_actions, 2), np.float32),
        ), axis=1)
        self._center = self.center_position[None, :]

    def check_params(self) -> None:
        super().check_params()
        p, name = self.params, self.gymnax_id
        for size, least in (("maze_size", 1), ("rf_size", 3)):
            value = getattr(p, size)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least \
                    or value % 2 == 0:
                raise ValueError(f"{name}: {size} must be an odd integer >= {least}, got {value!r}")
        for amount in ("reward", "punishment"):
            value = getattr(p, amount)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                    or not np.isfinite(value):
                raise ValueError(f"{name}: {amount} must be a finite number, got {value!r}")
        if not isinstance(p.normalize_time, (bool, np.bool_)):
            raise ValueError(f"{name}: normalize_time must be True or False, got {p.normalize_time!r}")

    def observation_space(self) -> gym.spaces.Box:
        p = self.params
        head = self.observation_shape[0] - 2
        rewards = [0.0, p.reward, p.punishment, p.reward + p.punishment]
        time_range = [0.0, float(p.max_steps_in_episode)]
        if p.normalize_time:
            time_range = [float(time_normalization(np.float32(t))) for t in time_range]
        low = np.array([0.0] * head + [min(rewards), time_range[0]], np.float32)
        high = np.array([1.0] * head + [max(rewards), time_range[1]], np.float32)
        return gym.spaces.Box(low, high, dtype=np.float32)

    def reset(self, rng: BatchRandom) -> State:
        n = rng.num_envs
        return State(
            last_action=np.zeros(n, np.int32),
            last_reward=np.zeros(n, np.float32),
            pos=self._center.repeat(n, axis=0),
            goal=cells_of(self._coord_keys.take(rng.integers(len(self.coords)))),
            time=np.zeros(n, np.float32),
        )

    def sample_noise(self, rng: BatchRandom) -> Noise:
        # Lemire's multiply-shift maps 32 random bits onto {0, ..., len(coords) - 1}.
        high = rng.bits() >> np.uint64(32)
        high *= np.uint64(len(self.coords))
        return Noise(respawn_index=(high >> np.uint64(32)).astype(np.int64))

    def step(self, state: State, action: np.ndarray, noise: Noise) -> tuple[State, np.ndarray, np.ndarray]:
        cell_action = (state.pos[:, 0] * self._width + state.pos[:, 1]) * self.num_actions + action
        pos = self._next_key.take(cell_action)
        goal = cell_keys(state.goal)
        goal_reached = pos == goal
        reward = goal_reached * self._reward
        if self._punishes:
            reward += self._penalty.take(cell_action)
        # A goal hit teleports the agent to a uniform open cell; only landing on the goal
        # itself ends the episode.
        hit = np.flatnonzero(goal_reached)
        pos[hit] = self._coord_keys.take(noise.respawn_index[hit])
        terminated = pos == goal
        next_state = State(
            last_action=action.astype(np.int32),
            last_reward=reward,
            pos=cells_of(pos),
            goal=state.goal,
            time=state.time + np.float32(1),
        )
        return next_state, reward.copy(), terminated

    def observe(self, state: State) -> np.ndarray:
        cell = state.pos[:, 0] * self._width + state.pos[:, 1]
        obs = self._obs_table.take(cell * self.num_actions + state.last_action, axis=0)
        obs[:, -2] = state.last_reward
        obs[:, -1] = time_normalization(state.time) if self.params.normalize_time else state.time
        return obs
