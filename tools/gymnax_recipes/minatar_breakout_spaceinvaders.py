"""Fixture recipes for Breakout-MinAtar and SpaceInvaders-MinAtar (integer worlds: exact).

Both step functions are deterministic (Breakout only draws its start side at reset), so every
transition is comparable. Random play ends episodes within tens of frames, so besides a
uniform-random recipe each game has long recipes whose envs follow a scripted policy, env ``i``
of ``n`` taking a uniform action instead with probability ``top_rate * i / (n - 1)``. The
scripted envs reach the late-episode rules: Breakout's brick refill, the strike debounce and
the 1000-step truncation; SpaceInvaders' wave refills, the ramped ``enemy_move_interval``
(down to its floor of 6 with a faster gun), aliens on the lower rows and the truncation.

The policies take the array module (``numpy`` or ``jax.numpy``) as ``xp`` so that they can drive
the port as well as Gymnax.
"""

from __future__ import annotations

from collections.abc import Callable

from tools.gymnax_recipes import Recipe


def breakout_tracker(xp, state):
    """Even envs keep the paddle under the ball's column, odd envs under the column it moves
    to next (actions 0 n, 1 l, 2 r)."""
    n = state.pos.shape[0]
    dx = xp.where((state.ball_dir == 1) | (state.ball_dir == 2), 1, -1)
    lead = xp.clip(state.ball_x + dx, 0, 9)
    target = xp.where(xp.arange(n) % 2 == 0, state.ball_x, lead)
    return xp.where(target < state.pos, 1, xp.where(target > state.pos, 2, 0))


def space_invaders_gunner(xp, state):
    """Fire when a bullet fired now would meet an alien on its way up (the aliens' march
    predicted from their timer, walls ignored), otherwise walk to the nearest column where one
    would; keep out of the columns where enemy bullets land within two frames and off the
    cells aliens are about to reach
    (actions 0 n, 1 l, 2 r, 3 f)."""
    n = state.pos.shape[0]
    columns = xp.arange(10)
    envs = xp.arange(n)
    aliens = state.alien_map > 0
    count = aliens.reshape(n, 100).sum(axis=1)
    period = xp.maximum(xp.minimum(count, state.enemy_move_interval), 1)
    timer = state.alien_move_timer
    meets = []
    for row in range(9):
        frames = 9 - row  # a bullet fired now reaches `row` after this many frames
        moves = xp.where(frames >= timer + 1, (frames - timer - 1) // period + 1, 0)
        source = columns[None] - state.alien_dir[:, None] * moves[:, None]
        inside = (source >= 0) & (source <= 9)
        meets.append(xp.take_along_axis(aliens[:, row, :], xp.clip(source, 0, 9), axis=1) & inside)
    hit = xp.stack(meets, axis=1).any(axis=1)  # (n, 10): columns a bullet fired now would score from
    offset = xp.abs(columns[None] - state.pos[:, None])
    nearest_hit = xp.argmin(xp.where(hit, offset, 99) * 10 + columns[None], axis=1)
    nearest_alien = xp.argmin(xp.where(aliens.any(axis=1), offset, 99) * 10 + columns[None], axis=1)
    target = xp.where(hit.any(axis=1), nearest_hit, nearest_alien)
    walk = xp.where(target < state.pos, 1, xp.where(target > state.pos, 2, 0))
    # A lone alien moves as fast as the cannon: wait for it to come back rather than chase it.
    walk = xp.where((period == 1) & ((target - state.pos) * state.alien_dir > 0), 0, walk)
    greedy = xp.where((state.shot_timer == 0) & hit[envs, state.pos], 3, walk)

    def danger(column):
        column = xp.clip(column, 0, 9)
        # Rows 7 and 8: Gymnax 0.0.x tests the hit where the cannon stood before it moved.
        bullets = state.e_bullet_map[envs, 7, column] + state.e_bullet_map[envs, 8, column]
        return (bullets + state.alien_map[envs, 9, column]) > 0

    escape = xp.where(~danger(state.pos), 0, xp.where(~danger(state.pos - 1) & (state.pos > 0), 1, 2))
    after = xp.clip(state.pos - (greedy == 1) + (greedy == 2), 0, 9)
    return xp.where(danger(after), escape, greedy)


def explored(policy: Callable, num_actions: int, top_rate: float) -> Callable:
    """A recorder policy: ``policy`` with env ``i`` of ``n`` exploring at rate
    ``top_rate * i / (n - 1)``."""

    def act(key, t, obs, state, params):
        import jax
        import jax.numpy as jnp

        n = state.pos.shape[0]
        k_explore, k_action = jax.random.split(key)
        rate = jnp.linspace(0.0, top_rate, n)
        uniform = jax.random.randint(k_action, (n,), 0, num_actions)
        explore = jax.random.uniform(k_explore, (n,)) < rate
        return jnp.where(explore, uniform, policy(jnp, state)).astype(jnp.int32)

    return act


TRACKER = explored(breakout_tracker, 3, 0.1)
GUNNER = explored(space_invaders_gunner, 4, 0.1)

RECIPES = [
    Recipe("Breakout-MinAtar", "Breakout-MinAtar", num_envs=32, num_steps=100, seed=0,
           gymnax_line="1.0"),
    Recipe("Breakout-MinAtar__tracker", "Breakout-MinAtar", num_envs=12, num_steps=1500, seed=1,
           policy=TRACKER, gymnax_line="1.0"),
    Recipe("Breakout-MinAtar__full_action_set", "Breakout-MinAtar", num_envs=16, num_steps=100,
           seed=3, gymnax_make_kwargs={"use_minimal_action_set": False},
           port_kwargs={"use_minimal_action_set": False}, gymnax_line="1.0"),
    Recipe("Breakout-MinAtar__tracker__gymnax0", "Breakout-MinAtar", num_envs=6, num_steps=1100,
           seed=2, policy=TRACKER, gymnax_line="0.0"),
    Recipe("SpaceInvaders-MinAtar", "SpaceInvaders-MinAtar", num_envs=32, num_steps=100, seed=0,
           gymnax_line="1.0"),
    Recipe("SpaceInvaders-MinAtar__gunner", "SpaceInvaders-MinAtar", num_envs=8, num_steps=1500,
           seed=1, policy=GUNNER, gymnax_line="1.0"),
    # A faster gun clears waves sooner: enemy_move_interval reaches its floor (6) and stays.
    Recipe("SpaceInvaders-MinAtar__gunner__shot_cool_down2", "SpaceInvaders-MinAtar", num_envs=6,
           num_steps=1500, seed=4, params={"shot_cool_down": 2}, port_kwargs={"shot_cool_down": 2},
           policy=GUNNER, gymnax_line="1.0"),
    Recipe("SpaceInvaders-MinAtar__full_action_set", "SpaceInvaders-MinAtar", num_envs=16,
           num_steps=100, seed=3, gymnax_make_kwargs={"use_minimal_action_set": False},
           port_kwargs={"use_minimal_action_set": False}, gymnax_line="1.0"),
    Recipe("SpaceInvaders-MinAtar__gymnax0", "SpaceInvaders-MinAtar", num_envs=32, num_steps=100,
           seed=5, gymnax_line="0.0"),
    Recipe("SpaceInvaders-MinAtar__gunner__gymnax0", "SpaceInvaders-MinAtar", num_envs=6,
           num_steps=1500, seed=2, policy=GUNNER, gymnax_line="0.0"),
]
