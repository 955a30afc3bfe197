"""Fixture recipes for Pong-misc (integer-valued world: compared exactly).

Random play almost never returns the ball, so it never leaves row 15 and the paddle-bounce rule
(where 1.0.1 and 0.0.x differ) is never exercised. The scripted policy keeps the agent's paddle
near the ball at an offset that changes over time, so the ball is hit with every paddle
distance, gains row speed, bounces off the bottom, leaves through the top, and is sometimes
missed; a share of random actions keeps the envs apart.
"""

from tools.gymnax_recipes import Recipe


def _chase(key, t, obs, state, params):
    import jax
    import jax.numpy as jnp

    n = obs.shape[0]
    k_random, k_mix = jax.random.split(key)
    env = jnp.arange(n)
    offset = (env + t // 23) % 7 - 3  # -3..3: +-3 tend to miss, the others hit
    # Every fourth env meets the ball off-centre on the side that speeds it up, up to the cap.
    vy = state.ball_velocity[:, 0]
    speed_up = jnp.where(vy > 0, -2, jnp.where(vy < 0, 2, 2 - 4 * (env // 4 % 2)))
    offset = jnp.where(env % 4 == 0, speed_up, offset)
    target = state.ball_position[:, 0] + offset
    center = state.paddle_centers[:, 0]
    chase = jnp.where(center > target, 1, jnp.where(center < target, 2, 0))
    random = jax.random.randint(k_random, (n,), 0, 3)
    return jnp.where(jax.random.uniform(k_mix, (n,)) < 0.15, random, chase).astype(jnp.int32)


_ODD_COURT = {"width": 21, "height": 15, "paddle_half_height": 3}
_SHORT = {"max_steps_in_episode": 60}
_NO_AI = {"use_ai_policy": False}
_FAST = {"ball_max_y_speed": 1, "ball_x_speed": 2, "paddle_y_speed": 2}

RECIPES = []
for _line, _suffix in (("1.0", ""), ("0.0", "__gymnax0")):
    RECIPES += [
        Recipe(f"Pong-misc{_suffix}", "Pong-misc", num_envs=16, num_steps=240, policy=_chase, gymnax_line=_line),
        # Short episodes: time-limit ends (reward 0 on them under 0.0.x).
        Recipe(f"Pong-misc__max_steps60{_suffix}", "Pong-misc", num_envs=16, num_steps=130, seed=1,
               params=_SHORT, port_kwargs=_SHORT, policy=_chase, gymnax_line=_line),
        # Odd height: centres start at a half row; paddle_half_height 3 makes thirds of a row.
        Recipe(f"Pong-misc__odd_court{_suffix}", "Pong-misc", num_envs=16, num_steps=130, seed=2,
               gymnax_make_kwargs=_ODD_COURT, port_kwargs=_ODD_COURT, policy=_chase, gymnax_line=_line),
        Recipe(f"Pong-misc__no_ai{_suffix}", "Pong-misc", num_envs=16, num_steps=130, seed=3,
               params=_NO_AI, port_kwargs=_NO_AI, policy=_chase, gymnax_line=_line),
        # A low row-speed cap (clipped on most bounces), a faster ball and faster paddles.
        Recipe(f"Pong-misc__fast{_suffix}", "Pong-misc", num_envs=16, num_steps=130, seed=4,
               params=_FAST, port_kwargs=_FAST, policy=_chase, gymnax_line=_line),
    ]
