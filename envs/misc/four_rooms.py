"""FourRooms-misc (Sutton, Precup, Singh 1999) as Gymnax writes it: the 13x13 four-rooms map,
moves up/right/down/left that a wall blocks, and with probability ``fail_prob * 4 / 3``
(= 4/9 by default) the action is replaced by a uniformly random one, so the intended move
happens with probability 2/3. Reward 1 and termination on reaching the goal; start (4, 1) and
goal (8, 9) are fixed unless ``resample_init_pos`` / ``resample_goal_pos``; 500-step limit.
Observation: int32 ``[pos_y, pos_x, goal_y, goal_x]`` (or, with ``use_visual_obs``, a
(13, 13, 2) float32 image of walls and agent, the agent drawn at the *transposed* position as
Gymnax draws it).

Gymnax source: ``gymnax/environments/misc/rooms.py`` (1.0.1). ``use_visual_obs``,
``goal_fixed`` and ``pos_fixed`` are constructor options there and Params fields here.
The rules are the same in Gymnax 0.0.x, except that 0.0.x returns the reward as a bool; this
port pays float32 0/1 under both ``gymnax_compat`` settings (a Gymnasium reward is a number).
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np

from envs.core import Task
from envs.random import BatchRandom

FOUR_ROOMS_MAP = """
xxxxxxxxxxxxx
x     x     x
x     x     x
x           x
x     x     x
x     x     x
xx xxxx     x
x     xxx xxx
x     x     x
x     x     x
x           x
x     x     x
xxxxxxxxxxxxx"""

# True where the agent may stand, as Gymnax's ``string_to_bool_map``.
ENV_MAP = np.array([[c == " " for c in row] for row in FOUR_ROOMS_MAP.split("\n")[1:]])
# Open cells in row-major order: Gymnax's ``coords`` (and ``available_goals``).
COORDS = np.argwhere(ENV_MAP).astype(np.int32)
# Actions 0 up, 1 right, 2 down, 3 left, as (dy, dx).
DIRECTIONS = np.array([[-1, 0], [0, 1], [1, 0], [0, -1]], dtype=np.int32)


def cell_keys(cells: np.ndarray) -> np.ndarray:
    """(n, 2) int32 (y, x) pairs seen as one int64 key each (no copy): a cell then moves,
    compares and is looked up in one array operation instead of one per coordinate."""
    return np.ascontiguousarray(cells, dtype=np.int32).view(np.int64).reshape(-1)


def cells_of(keys: np.ndarray) -> np.ndarray:
    """The (n, 2) int32 (y, x) pairs of cell keys (no copy)."""
    return keys.view(np.int32).reshape(-1, 2)


@dataclasses.dataclass(frozen=True)
class Params:
    fail_prob: float = 1.0 / 3
    resample_init_pos: bool = False
    resample_goal_pos: bool = False
    max_steps_in_episode: int = 500
    # Gymnax constructor options.
    use_visual_obs: bool = False
    goal_fixed: tuple[int, int] = (8, 9)
    pos_fixed: tuple[int, int] = (4, 1)


@dataclasses.dataclass(frozen=True)
class State:
    pos: np.ndarray  # int32 (n, 2): (y, x)
    goal: np.ndarray  # int32 (n, 2)
    time: np.ndarray  # int32 (n,)


@dataclasses.dataclass(frozen=True)
class Noise:
    slip: np.ndarray  # bool (n,): the action is replaced by ``random_action``
    random_action: np.ndarray  # int (n,) in 0..3


class FourRooms(Task):
    gymnax_id = "FourRooms-misc"
    Params = Params
    State = State
    Noise = Noise
    num_actions = 4
    observation_shape = (4,)
    observation_dtype = np.int32
    observation_low = int(COORDS.min())
    observation_high = int(COORDS.max())

    def __init__(self, gymnax_compat: str = "1.0.1", **params):
        super().__init__(gymnax_compat, **params)
        p = self.params
        # Without slips or resampling nothing is random.
        self.deterministic = p.fail_prob == 0 and not (p.resample_init_pos or p.resample_goal_pos)
        if p.use_visual_obs:
            self.observation_shape = (*ENV_MAP.shape, 2)
            self.observation_dtype = np.float32
        height, width = ENV_MAP.shape
        self._width = width
        # _next_key[(y * width + x) * 4 + a]: the cell action a leads to from (y, x), as a
        # cell key; a wall keeps the agent where it is.
        cells = np.stack(np.divmod(np.arange(height * width), width), axis=1).astype(np.int32)
        target = np.clip(cells[:, None, :] + DIRECTIONS[None, :, :], 0, [height - 1, width - 1])
        open_target = ENV_MAP[target[..., 0], target[..., 1]]
        next_pos = np.where(open_target[..., None], target, cells[:, None, :]).astype(np.int32)
        self._next_key = cell_keys(next_pos.reshape(-1, 2))
        self._goal_fixed = np.array([p.goal_fixed], dtype=np.int32)
        self._pos_fixed = np.array([p.pos_fixed], dtype=np.int32)
        # A slip when the top 53 bits of a word, as a fraction of 2**53, fall below fail_prob*4/3.
        self._slip_below = np.uint64(min(p.fail_prob * 4 / 3, 1.0) * (1 << 53))
        self._occupied = (~ENV_MAP).astype(np.float32)

    def check_params(self) -> None:
        super().check_params()
        p, name = self.params, self.gymnax_id
        if isinstance(p.fail_prob, bool) or not isinstance(p.fail_prob, (int, float, np.integer, np.floating)) \
                or not 0 <= p.fail_prob <= 0.75:
            raise ValueError(
                f"{name}: fail_prob must be in [0, 0.75] (the action is resampled with probability "
                f"fail_prob * 4 / 3), got {p.fail_prob!r}"
            )
        for flag in ("resample_init_pos", "resample_goal_pos", "use_visual_obs"):
            if not isinstance(getattr(p, flag), (bool, np.bool_)):
                raise ValueError(f"{name}: {flag} must be True or False, got {getattr(p, flag)!r}")
        for cell in ("goal_fixed", "pos_fixed"):
            value = getattr(p, cell)
            ok = (
                isinstance(value, (tuple, list, np.ndarray))
                and len(value) == 2
                and all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in value)
                and 0 <= value[0] < ENV_MAP.shape[0]
                and 0 <= value[1] < ENV_MAP.shape[1]
                and ENV_MAP[value[0], value[1]]
            )
            if not ok:
                raise ValueError(
                    f"{name}: {cell} must be an open cell (y, x) of the 13x13 map, got {value!r}; "
                    f"open cells are {[tuple(c) for c in COORDS.tolist()]}"
                )

    def observation_space(self) -> gym.spaces.Box:
        if self.params.use_visual_obs:
            return gym.spaces.Box(0.0, 1.0, self.observation_shape, np.float32)
        return super().observation_space()

    def reset(self, rng: BatchRandom) -> State:
        p, n = self.params, rng.num_envs
        goal = self._goal_fixed.repeat(n, axis=0)
        if p.resample_goal_pos:
            goal = COORDS.take(rng.integers(len(COORDS)), axis=0)
        pos = self._pos_fixed.repeat(n, axis=0)
        if p.resample_init_pos:
            # Gymnax draws among all but the last cell and swaps a hit on the goal for the last
            # cell: uniform over the open cells other than the goal.
            index = rng.integers(len(COORDS) - 1)
            on_goal = cell_keys(COORDS).take(index) == cell_keys(goal)
            index[on_goal] = len(COORDS) - 1
            pos = COORDS.take(index, axis=0)
        return State(pos=pos, goal=goal, time=np.zeros(n, np.int32))

    def sample_noise(self, rng: BatchRandom) -> Noise:
        # One 64-bit word per env: the top 53 bits decide the slip, the lowest two the action.
        word = rng.bits()
        slip = (word >> np.uint64(11)) < self._slip_below
        return Noise(slip=slip, random_action=(word & np.uint64(3)).astype(np.int64))

    def step(self, state: State, action: np.ndarray, noise: Noise) -> tuple[State, np.ndarray, np.ndarray]:
        action = np.where(noise.slip, noise.random_action, action)
        cell = state.pos[:, 0] * self._width + state.pos[:, 1]
        pos = self._next_key.take(cell * 4 + action)
        at_goal = pos == cell_keys(state.goal)
        next_state = State(pos=cells_of(pos), goal=state.goal, time=state.time + np.int32(1))
        return next_state, at_goal.astype(np.float32), at_goal

    def observe(self, state: State) -> np.ndarray:
        if not self.params.use_visual_obs:
            obs = np.empty((len(state.pos), 2), np.int64)
            obs[:, 0] = cell_keys(state.pos)
            obs[:, 1] = cell_keys(state.goal)
            return obs.view(np.int32)  # [pos_y, pos_x, goal_y, goal_x]
        n = len(state.pos)
        obs = np.zeros((n, *self.observation_shape), np.float32)
        obs[..., 0] = self._occupied
        # Gymnax writes the agent at [pos_x, pos_y].
        obs[np.arange(n), state.pos[:, 1], state.pos[:, 0], 1] = 1.0
        return obs
