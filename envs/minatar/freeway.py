"""Freeway-MinAtar (Young & Tian 2019, MinAtar) as Gymnax writes it.

A chicken in column 4 crosses 8 lanes of traffic from row 9 to row 0. It moves only when its
move timer has run out (every ``player_speed`` frames at most). Reaching row 0 pays +1, puts
the chicken back on row 9 and re-draws every car's speed (1-5) and direction. A car that
meets the chicken sends it back to row 9. Each car advances one column every ``|speed|``
frames and wraps at the edges. No sticky actions (as Gymnax). The episode never terminates;
it is truncated after ``max_steps_in_episode`` frames. Observation channels: 0 chicken,
1 car, 2-6 the trail cell behind a car of speed 1-5.

Gymnax draws the new speeds and directions every step and uses them only on a crossing;
``Noise`` carries those draws so tests can inject Gymnax's own.

Gymnax source: ``gymnax/environments/minatar/freeway.py`` (1.0.1). 0.0.x has the same rules but
its ``terminal`` field is the time-limit flag.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from envs.core import Task
from envs.minatar.asterix import require_integer
from envs.random import BatchRandom

GRID = 10
CARS = 8
CHANNELS = 7
CHICKEN_X = 4
# cars[:, car] = [x, y (= car + 1), countdown to the next move, signed speed]
X, Y, COUNTDOWN, SPEED = range(4)
# MinAtar action codes ['n', 'l', 'u', 'r', 'd', 'f']; the minimal set is ['n', 'u', 'd'].
FULL_ACTION_SET = np.array([0, 1, 2, 3, 4, 5])
MINIMAL_ACTION_SET = np.array([0, 2, 4])
UP, DOWN = 2, 4


@dataclasses.dataclass(frozen=True)
class Params:
    player_speed: int = 3
    max_steps_in_episode: int = 2500
    use_minimal_action_set: bool = True  # Gymnax constructor option


@dataclasses.dataclass(frozen=True)
class State:
    pos: np.ndarray  # int32 (n,): the chicken's row
    cars: np.ndarray  # int32 (n, 8, 4)
    move_timer: np.ndarray  # int32 (n,)
    time: np.ndarray  # int32 (n,)
    terminal: np.ndarray  # bool (n,)


@dataclasses.dataclass(frozen=True)
class Noise:
    """Gymnax's car draws, made every step and used where the chicken crosses."""

    speeds: np.ndarray  # int (n, 8): uniform on 1..5
    directions: np.ndarray  # int (n, 8): -1 or +1 with probability 1/2


class Freeway(Task):
    gymnax_id = "Freeway-MinAtar"
    Params = Params
    State = State
    Noise = Noise
    num_actions = 3
    observation_shape = (GRID, GRID, CHANNELS)
    observation_low = 0.0
    observation_high = 1.0
    binary_observation = True

    def __init__(self, gymnax_compat: str = "1.0.1", **params):
        super().__init__(gymnax_compat, **params)
        self.action_set = MINIMAL_ACTION_SET if self.params.use_minimal_action_set else FULL_ACTION_SET
        self.num_actions = len(self.action_set)
        self._obs_offsets: dict[int, np.ndarray] = {}

    def check_params(self) -> None:
        super().check_params()
        p = self.params
        if not isinstance(p.use_minimal_action_set, (bool, np.bool_)):
            raise ValueError(
                f"{self.gymnax_id}: use_minimal_action_set must be a bool, got {p.use_minimal_action_set!r}"
            )
        require_integer(self.gymnax_id, "player_speed", p.player_speed, 0)
        require_integer(self.gymnax_id, "max_steps_in_episode", p.max_steps_in_episode, 1)

    # ---- reset ------------------------------------------------------------------------

    def reset(self, rng: BatchRandom) -> State:
        # Every car at column 0 of its lane, with a fresh speed and direction.
        n = rng.num_envs
        noise = self.sample_noise(rng)
        cars = np.zeros((n, CARS, 4), np.int32)
        cars[..., Y] = np.arange(1, CARS + 1, dtype=np.int32)
        cars[..., COUNTDOWN] = noise.speeds
        cars[..., SPEED] = noise.speeds * noise.directions
        return State(
            pos=np.full(n, GRID - 1, np.int32),
            cars=cars,
            move_timer=np.full(n, self.params.player_speed, np.int32),
            time=np.zeros(n, np.int32),
            terminal=np.zeros(n, bool),
        )

    # ---- step -------------------------------------------------------------------------

    def sample_noise(self, rng: BatchRandom) -> Noise:
        words = rng.bits((3,))
        # Two words as eight 16-bit fields f: 1 + floor(5 f / 2^16) is within 2^-16 of uniform on 1..5.
        fields = words[:, :2].view(np.uint16).astype(np.int32)
        speeds = 1 + ((fields * 5) >> 16)
        # The third word's eight bytes: the top bit of each gives the direction.
        directions = (words[:, 2:].view(np.uint8) >> 7).astype(np.int32) * 2 - 1
        return Noise(speeds=speeds, directions=directions)

    def step(self, state: State, action: np.ndarray, noise: Noise) -> tuple[State, np.ndarray, np.ndarray]:
        p = self.params

        # 1. The chicken moves if its timer has run out; reaching row 0 pays and restarts it.
        pos, move_timer = step_agent(state.pos, state.move_timer, self.action_set[action], p.player_speed)
        crossed = pos == 0
        pos = np.where(crossed, GRID - 1, pos)

        # 2. A crossing re-draws every car's speed and direction (positions stay).
        cars = state.cars
        if crossed.any():
            rows = np.flatnonzero(crossed)
            signed = noise.directions[rows] * noise.speeds[rows]
            cars = cars.copy()
            cars[rows, :, COUNTDOWN] = np.abs(signed)
            cars[rows, :, SPEED] = signed

        # 3. Cars move; a car on the chicken (before or after its move) sends it back to row 9.
        cars, hit = step_cars(cars, pos)
        pos = np.where(hit, GRID - 1, pos)

        time = state.time + np.int32(1)
        if self.gymnax_compat == "0.0.x":
            terminal = time >= p.max_steps_in_episode  # 0.0.x stores its is_terminal, the time limit
        else:
            terminal = np.zeros(len(pos), bool)
        next_state = State(
            pos=pos,
            cars=cars,
            move_timer=move_timer - (move_timer > 0),
            time=time,
            terminal=terminal,
        )
        return next_state, crossed.astype(np.float32), np.zeros(len(pos), bool)

    # ---- observation ------------------------------------------------------------------

    def observe(self, state: State) -> np.ndarray:
        n = len(state.pos)
        offsets = self._obs_offsets.get(n)
        if offsets is None:
            offsets = self._obs_offsets[n] = np.arange(n, dtype=np.int64)[:, None] * (GRID * GRID * CHANNELS)
        cars = state.cars.astype(np.int64)
        x, y, speed = cars[..., X], cars[..., Y], cars[..., SPEED]
        row = offsets + y * (GRID * CHANNELS)
        # The trail is the cell behind the car, wrapped; its channel encodes |speed| (Gymnax
        # falls back to channel 0 for a speed outside 1..5, which never occurs).
        back_x = np.where(speed > 0, x - 1, x + 1) % GRID
        magnitude = np.abs(speed)
        channel = np.where((magnitude >= 1) & (magnitude <= 5), magnitude + 1, 0)
        flat = np.zeros(n * GRID * GRID * CHANNELS, np.float32)
        flat[(row + x * CHANNELS + 1).ravel()] = 1.0
        flat[(row + back_x * CHANNELS + channel).ravel()] = 1.0
        flat[offsets[:, 0] + (state.pos * GRID + CHICKEN_X) * CHANNELS] = 1.0
        return flat.reshape(n, GRID, GRID, CHANNELS)


# --------------------------------------------------------------------------------------
# The rules, as pure functions over batched arrays.


def step_agent(pos: np.ndarray, move_timer: np.ndarray, action: np.ndarray, player_speed: int):
    """Up/down by one row (clamped to 0..9) where the move timer is 0; a move restarts it."""
    ready = move_timer == 0
    up = ready & (action == UP)
    down = ready & (action == DOWN)
    pos = pos - (up & (pos > 0)) + (down & (pos < GRID - 1))
    return pos, np.where(up | down, np.int32(player_speed), move_timer)


def step_cars(cars: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cars whose countdown is 0 step one column (wrapping) and restart it at ``|speed|``; the
    others count down. Also whether a car met the chicken in column 4, before or after moving.
    Returns a new array."""
    x, y, countdown, speed = cars[..., X], cars[..., Y], cars[..., COUNTDOWN], cars[..., SPEED]
    due = countdown == 0
    # Positions stay in 0..9, so Gymnax's single wrap (-1 -> 9, 10 -> 0) is a modulo.
    new_x = np.where(due, (x + np.where(speed > 0, 1, -1)) % GRID, x)
    hit = (y == pos[:, None]) & ((x == CHICKEN_X) | (due & (new_x == CHICKEN_X)))
    moved = cars.copy()
    moved[..., X] = new_x
    moved[..., COUNTDOWN] = np.where(due, np.abs(speed), countdown - 1)
    return moved, hit.any(axis=1)
