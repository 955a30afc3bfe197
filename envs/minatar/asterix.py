"""Asterix-MinAtar (Young & Tian 2019, MinAtar) as Gymnax writes it.

The player moves on a 10x10 grid (rows 1-8); enemies and gold spawn at the left or right
edge of one of 8 rows and cross the screen. Touching gold pays +1 and removes it, touching
an enemy ends the episode. Difficulty ramps: every ``ramp_interval + 2`` frames the spawn
period shrinks by one (down to 1) and, on every other ramp, so does the move period. No
sticky actions (as Gymnax). Observation channels: 0 player, 1 enemy, 2 trail, 3 gold.

Gymnax rules kept on purpose, although MinAtar differs:

* The free-slot search walks a random permutation of the 8 rows starting at its *second*
  element; when it finds no free row it still writes an *unoccupied* entity into the last
  row it examined, deleting whatever lived there.
* A ramp lowers ``move_speed`` whenever it is non-zero (MinAtar: when it is > 1), so with
  non-default parameters it can reach 0 and entities stop moving.

Gymnax source: ``gymnax/environments/minatar/asterix.py`` (1.0.1; 0.0.x has the same rules).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from envs.core import Task
from envs.random import BatchRandom

GRID = 10
SLOTS = 8
CHANNELS = 4
# entities[:, row] = [x, y (= row + 1), lr (1: moves right), is_gold, occupied]
X, Y, LR, GOLD, OCCUPIED = range(5)
# MinAtar action codes ['n', 'l', 'u', 'r', 'd', 'f']; the minimal set drops 'f'.
FULL_ACTION_SET = np.array([0, 1, 2, 3, 4, 5])
MINIMAL_ACTION_SET = np.array([0, 1, 2, 3, 4])
LEFT, UP, RIGHT, DOWN = 1, 2, 3, 4


@dataclasses.dataclass(frozen=True)
class Params:
    ramping: bool = True
    ramp_interval: int = 100
    init_spawn_speed: int = 10
    init_move_interval: int = 5
    shot_cool_down: int = 5  # unused by the rules, kept as Gymnax has it
    max_steps_in_episode: int = 1000
    use_minimal_action_set: bool = True  # Gymnax constructor option


@dataclasses.dataclass(frozen=True)
class State:
    player_x: np.ndarray  # int32 (n,)
    player_y: np.ndarray
    shot_timer: np.ndarray
    spawn_speed: np.ndarray
    spawn_timer: np.ndarray
    move_speed: np.ndarray
    move_timer: np.ndarray
    ramp_timer: np.ndarray
    ramp_index: np.ndarray
    entities: np.ndarray  # int32 (n, 8, 5)
    time: np.ndarray  # int32 (n,)
    terminal: np.ndarray  # bool (n,)


@dataclasses.dataclass(frozen=True)
class Noise:
    """Gymnax's spawn draws, made every step and used where ``spawn_timer == 0``."""

    lr: np.ndarray  # int (n,): 1 = enters on the left moving right, 0 = on the right moving left
    is_gold: np.ndarray  # int (n,): 1 with probability 1/3
    # int (n, 8), distinct per env: the search visits the rows in increasing slot_rank, i.e.
    # Gymnax's permutation ``order_to_go_through`` is argsort(slot_rank) (and slot_rank is
    # its inverse permutation). Ranks need not be 0..7: i.i.d. random words give a uniform order.
    slot_rank: np.ndarray


class Asterix(Task):
    gymnax_id = "Asterix-MinAtar"
    Params = Params
    State = State
    Noise = Noise
    num_actions = 5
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
        for name in ("ramping", "use_minimal_action_set"):
            if not isinstance(getattr(p, name), (bool, np.bool_)):
                raise ValueError(f"{self.gymnax_id}: {name} must be a bool, got {getattr(p, name)!r}")
        for name, low in (("ramp_interval", 0), ("init_spawn_speed", 1), ("init_move_interval", 1),
                          ("shot_cool_down", 0), ("max_steps_in_episode", 1)):
            require_integer(self.gymnax_id, name, getattr(p, name), low)

    # ---- reset ------------------------------------------------------------------------

    def reset(self, rng: BatchRandom) -> State:
        # Deterministic: player in the middle, no entities, first spawn after init_spawn_speed frames.
        p, n = self.params, rng.num_envs

        def full(value: int) -> np.ndarray:
            return np.full(n, value, np.int32)

        return State(
            player_x=full(5),
            player_y=full(5),
            shot_timer=full(0),
            spawn_speed=full(p.init_spawn_speed),
            spawn_timer=full(p.init_spawn_speed),
            move_speed=full(p.init_move_interval),
            move_timer=full(p.init_move_interval),
            ramp_timer=full(p.ramp_interval),
            ramp_index=full(0),
            entities=np.zeros((n, SLOTS, 5), np.int32),
            time=full(0),
            terminal=np.zeros(n, bool),
        )

    # ---- step -------------------------------------------------------------------------

    def sample_noise(self, rng: BatchRandom) -> Noise:
        words = rng.bits((5,))
        side_and_gold = words[:, 0]
        lr = (side_and_gold & np.uint64(1)).astype(np.int32)
        # The top 53 bits against 2^53 / 3: gold with probability 1/3, independent of the side bit.
        is_gold = ((side_and_gold >> np.uint64(11)) < np.uint64(2**53 // 3)).astype(np.int32)
        # Eight i.i.d. 32-bit ranks: a uniform order of the rows (a tie has probability < 1e-8).
        slot_rank = words[:, 1:].view(np.uint32)
        return Noise(lr=lr, is_gold=is_gold, slot_rank=slot_rank)

    def step(self, state: State, action: np.ndarray, noise: Noise) -> tuple[State, np.ndarray, np.ndarray]:
        p = self.params
        entities = state.entities

        # 1. Spawn where the spawn timer has run out.
        spawn_now = state.spawn_timer == 0
        if spawn_now.any():
            entities = entities.copy()
            rows = np.flatnonzero(spawn_now)
            entities[rows] = spawn_entity(
                entities[rows], noise.lr[rows], noise.is_gold[rows], noise.slot_rank[rows]
            )
        spawn_timer = np.where(spawn_now, state.spawn_speed, state.spawn_timer)

        # 2. Move the player.
        player_x, player_y = step_agent(state.player_x, state.player_y, self.action_set[action])

        # 3. Collide, move the entities every move_speed frames, collide again.
        entities, reward, hit = collide(entities, player_x, player_y)
        time_to_move = state.move_timer == 0
        move_timer = np.where(time_to_move, state.move_speed, state.move_timer)
        if time_to_move.any():
            rows = np.flatnonzero(time_to_move)
            moved, moved_reward, moved_hit = move_entities(entities[rows], player_x[rows], player_y[rows])
            entities[rows] = moved
            reward[rows] += moved_reward
            hit[rows] |= moved_hit

        # 4. Timers and difficulty ramping.
        ramp_cond = p.ramping & ((state.spawn_speed > 1) | (state.move_speed > 1))
        timer_cond = ramp_cond & (state.ramp_timer >= 0)
        ramp_now = ramp_cond & ~timer_cond
        next_state = State(
            player_x=player_x,
            player_y=player_y,
            shot_timer=state.shot_timer,
            # Gymnax tests move_speed for being non-zero, MinAtar for > 1.
            move_speed=state.move_speed - (ramp_now & (state.move_speed != 0) & (state.ramp_index % 2 == 1)),
            spawn_speed=state.spawn_speed - (ramp_now & (state.spawn_speed > 1)),
            spawn_timer=spawn_timer - np.int32(1),
            move_timer=move_timer - np.int32(1),
            ramp_timer=np.where(timer_cond, state.ramp_timer - np.int32(1), np.int32(p.ramp_interval)),
            ramp_index=state.ramp_index + ramp_now,
            entities=entities,
            time=state.time + np.int32(1),
            terminal=hit,
        )
        # A separate array: the vector env may write reset rows into next_state in place.
        return next_state, reward.astype(np.float32), hit.copy()

    # ---- observation ------------------------------------------------------------------

    def observe(self, state: State) -> np.ndarray:
        n = len(state.player_x)
        offsets = self._obs_offsets.get(n)
        if offsets is None:
            offsets = self._obs_offsets[n] = np.arange(n, dtype=np.int64)[:, None] * (GRID * GRID * CHANNELS)
        e = state.entities
        player = offsets + (state.player_y[:, None] * GRID + state.player_x[:, None]) * CHANNELS
        x, lr = e[..., X], e[..., LR]
        occupied = e[..., OCCUPIED] != 0
        cell = offsets + (e[..., Y] * GRID + x) * CHANNELS
        # Cells Gymnax does not draw (unoccupied rows, off-screen trails) are written to the
        # player's cell instead, which is 1 anyway.
        body = np.where(occupied, cell + 1 + 2 * (e[..., GOLD] != 0), player)
        # The trail is the cell the entity came from: one column behind it.
        back_x = x + 1 - 2 * lr
        trail = np.where(occupied & (back_x >= 0) & (back_x <= GRID - 1), cell + 6 - 8 * lr, player)
        flat = np.zeros(n * GRID * GRID * CHANNELS, np.float32)
        flat[body] = 1.0
        flat[trail] = 1.0
        flat[player] = 1.0
        return flat.reshape(n, GRID, GRID, CHANNELS)


# --------------------------------------------------------------------------------------
# The rules, as pure functions over batched arrays.


def free_slot_search(occupied: np.ndarray, slot_rank: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gymnax's ``while_sample_slots`` over the order argsort(slot_rank): the first free row
    after the order's first element (which is never examined), else the order's last row; and
    whether that row is free."""
    rank = slot_rank.astype(np.int64)
    rows = np.arange(len(rank))
    free = occupied == 0
    free[rows, rank.argmin(axis=1)] = False
    found = free.any(axis=1)
    first_free = np.where(free, rank, np.iinfo(np.int64).max).argmin(axis=1)
    return np.where(found, first_free, rank.argmax(axis=1)), found


def spawn_entity(entities: np.ndarray, lr: np.ndarray, is_gold: np.ndarray, slot_rank: np.ndarray) -> np.ndarray:
    """``entities`` with one new enemy or gold written into the row the search picks (an
    unoccupied one when the search found no free row, as Gymnax)."""
    slot, found = free_slot_search(entities[..., OCCUPIED], slot_rank)
    out = entities.copy()
    out[np.arange(len(slot)), slot] = np.stack([(1 - lr) * (GRID - 1), slot + 1, lr, is_gold, found], axis=1)
    return out


def step_agent(player_x: np.ndarray, player_y: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Move one cell left/right (columns 0-9) or up/down (rows 1-8)."""
    player_x = np.where(action == LEFT, np.maximum(0, player_x - 1),
                        np.where(action == RIGHT, np.minimum(GRID - 1, player_x + 1), player_x))
    player_y = np.where(action == UP, np.maximum(1, player_y - 1),
                        np.where(action == DOWN, np.minimum(SLOTS, player_y + 1), player_y))
    return player_x.astype(np.int32), player_y.astype(np.int32)


def collide(entities: np.ndarray, player_x: np.ndarray, player_y: np.ndarray):
    """Gold on the player's cell is collected (+1, row cleared); an enemy there ends the
    episode. Returns new arrays."""
    at_player = (
        (entities[..., X] == player_x[:, None])
        & (entities[..., Y] == player_y[:, None])
        & (entities[..., OCCUPIED] != 0)
    )
    gold = entities[..., GOLD] != 0
    collected = at_player & gold
    entities = entities.copy()
    if collected.any():
        entities[collected] = 0
    return entities, collected.sum(axis=1, dtype=np.int32), (at_player & ~gold).any(axis=1)


def move_entities(entities: np.ndarray, player_x: np.ndarray, player_y: np.ndarray):
    """Every entity steps one column in its direction; rows that leave the screen, rows not
    occupied (Gymnax clears them too) and gold the player now stands on are cleared. Returns
    new arrays."""
    occupied = entities[..., OCCUPIED] != 0
    x = entities[..., X] + 2 * entities[..., LR] - 1
    at_player = (x == player_x[:, None]) & (entities[..., Y] == player_y[:, None]) & occupied
    gold = entities[..., GOLD] != 0
    collected = at_player & gold
    # x in 0..9 as one unsigned comparison (-1 wraps to a huge value).
    keep = occupied & (x.astype(np.uint32) <= GRID - 1) & ~collected
    moved = entities * keep[..., None]
    moved[..., X] = x * keep
    return moved, collected.sum(axis=1, dtype=np.int32), (at_player & ~gold).any(axis=1)


def require_integer(task_id: str, name: str, value, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{task_id}: {name} must be an integer >= {low}, got {value!r}")
