"""Fixture recipes for the bsuite tasks (Catch, DeepSea, UmbrellaChain, DiscountingChain).

All four are integer worlds with float32 observations and rewards. Catch and deterministic
DeepSea are compared exactly; stochastic DeepSea (N(0, 1) reward noise added in float32) to
1e-6. UmbrellaChain's ``1 - time / chain_length`` and DiscountingChain's
``time / max_steps_in_episode`` are compared to 1e-7 (one float32 ulp): the recorder closes
over the params, so XLA folds them and computes ``time * (1 / L)`` (fused into ``1 - ...``),
e.g. -1.49e-8 instead of 0 at the chain's end; Gymnax's ``env.step`` with the params passed in,
and the port, divide correctly rounded. Random steps carry Gymnax's own
draws (``noise.*``), recomputed from the step key exactly as each ``step_env`` splits it.

Run as a script, this module also records the oracle data that the per-step fixtures cannot
hold (``tests/fixtures/bsuite/``): Gymnax 1.0.1's fixed DeepSea action maps for many sizes, and
whole DeepSea and DiscountingChain trajectories through Gymnax's own ``env.step`` (DeepSea's
override carries its bsuite metrics across the autoreset, which ``step_env`` alone cannot
show):

    .venv-gymnax/bin/python -m tools.gymnax_recipes.bsuite        # 1.0.1 data
    .venv-gymnax008/bin/python -m tools.gymnax_recipes.bsuite     # 0.0.x trajectories
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from tools.gymnax_recipes import Recipe

# ---- Gymnax's step draws, split as each step_env splits its key -------------------------


def catch_noise(columns: int = 5):
    def noise(key_step, state, action, params):
        import jax
        import jax.numpy as jnp

        # sample_init_state(key, rows, columns) draws only the ball column.
        draw = jax.vmap(lambda k: jax.random.randint(k, (), 0, columns, dtype=jnp.int32))
        return {"ball_x": np.asarray(draw(key_step))}

    return noise


def umbrella_noise(n_distractor: int = 0):
    def noise(key_step, state, action, params):
        import jax

        def draws(key):
            key_reward, key_distractor = jax.random.split(key)
            random_rew = 2 * jax.random.bernoulli(key_reward, p=0.5, shape=()) - 1
            distractor = jax.random.bernoulli(key_distractor, p=0.5, shape=(n_distractor,))
            return random_rew, distractor

        random_rew, distractor = jax.vmap(draws)(key_step)
        return {"random_rew": np.asarray(random_rew, np.int32), "distractor": np.asarray(distractor)}

    return noise


def deep_sea_noise(key_step, state, action, params):
    import jax

    def draws(key):
        key_reward, key_trans = jax.random.split(key)
        return jax.random.normal(key_reward, shape=()), jax.random.uniform(key_trans, shape=(), minval=0, maxval=1)

    rand_reward, rand_trans = jax.vmap(draws)(key_step)
    return {"rand_reward": np.asarray(rand_reward), "rand_trans": np.asarray(rand_trans)}


# ---- Policies that reach the rare states ------------------------------------------------


def deep_sea_policy(key, t, obs, state, params):
    """The first half of the envs take the "right" action of Gymnax's own map 95% of the time
    (reaching the bottom-right reward and the last column), the rest act uniformly."""
    import jax
    import jax.numpy as jnp

    n = state.row.shape[0]
    mapping = jnp.asarray(state.action_mapping, jnp.int32)
    right = jax.vmap(lambda m, r, c: m[r, c])(mapping, state.row, state.column)
    key_explore, key_action = jax.random.split(key)
    explore_prob = jnp.where(jnp.arange(n) < n // 2, 0.05, 1.0)
    explore = jax.random.uniform(key_explore, (n,)) < explore_prob
    return jnp.where(explore, jax.random.randint(key_action, (n,), 0, 2), right)


def catch_policy(key, t, obs, state, params):
    """Half the envs chase the ball (so both +1 and -1 endings are common), half act uniformly."""
    import jax
    import jax.numpy as jnp

    n = state.ball_x.shape[0]
    chase = jnp.sign(state.ball_x - state.paddle_x) + 1
    uniform = jax.random.randint(key, (n,), 0, 3)
    return jnp.where(jnp.arange(n) < n // 2, chase, uniform)


def deep_sea(name: str, size: int | None, line: str | None, **kw) -> Recipe:
    make = {} if size is None else {"size": size}
    return Recipe(
        name, "DeepSea-bsuite", num_envs=32, num_steps=4 * (size or 8) + 3, gymnax_make_kwargs=make,
        port_kwargs=dict(make), policy=deep_sea_policy, gymnax_line=line, **kw,
    )


def stochastic_deep_sea(name: str, size: int, line: str, **params) -> Recipe:
    recipe = deep_sea(name, size, line, atol=1e-6, noise=deep_sea_noise)
    recipe.params = {"deterministic": False, **params}
    recipe.port_kwargs.update(recipe.params)
    return recipe


# One float32 ulp at 1 (see the module docstring).
ULP = 1e-7

RECIPES = [
    # Catch: 9-step episodes; 60 steps cover 6 endings per env, both rewards.
    Recipe("Catch-bsuite", "Catch-bsuite", num_envs=32, num_steps=60, noise=catch_noise(),
           policy=catch_policy, gymnax_line="1.0"),
    Recipe("Catch-bsuite__gymnax0", "Catch-bsuite", num_envs=16, num_steps=40, noise=catch_noise(),
           policy=catch_policy, gymnax_line="0.0"),
    Recipe("Catch-bsuite__rows6_cols7", "Catch-bsuite", num_envs=16, num_steps=40,
           gymnax_make_kwargs={"rows": 6, "columns": 7}, port_kwargs={"rows": 6, "columns": 7},
           noise=catch_noise(7), policy=catch_policy, gymnax_line="1.0"),
    # Catch truncated mid-episode (max_steps 5 < 9 rows).
    Recipe("Catch-bsuite__max_steps5", "Catch-bsuite", num_envs=16, num_steps=20, noise=catch_noise(),
           params={"max_steps_in_episode": 5}, port_kwargs={"max_steps_in_episode": 5}, gymnax_line="1.0"),
    # DeepSea: the default size 8 and the paper's 15, both Gymnax lines (1.0.1's random
    # fixed map, 0.0.x's all-ones map), plus the stochastic variant and sampled maps.
    deep_sea("DeepSea-bsuite", None, "1.0"),
    deep_sea("DeepSea-bsuite__size15", 15, "1.0"),
    deep_sea("DeepSea-bsuite__gymnax0", None, "0.0"),
    deep_sea("DeepSea-bsuite__size15__gymnax0", 15, "0.0"),
    stochastic_deep_sea("DeepSea-bsuite__stochastic", 8, "1.0"),
    stochastic_deep_sea("DeepSea-bsuite__stochastic__gymnax0", 8, "0.0"),
    stochastic_deep_sea("DeepSea-bsuite__stochastic_sampled_map", 10, "1.0", sample_action_map=True),
    stochastic_deep_sea("DeepSea-bsuite__stochastic_sampled_map__gymnax0", 10, "0.0", sample_action_map=True),
    # UmbrellaChain: 10-step episodes, the random +-1 rewards injected.
    Recipe("UmbrellaChain-bsuite", "UmbrellaChain-bsuite", num_envs=32, num_steps=45,
           noise=umbrella_noise(), atol=ULP, gymnax_line="1.0"),
    Recipe("UmbrellaChain-bsuite__gymnax0", "UmbrellaChain-bsuite", num_envs=16, num_steps=25,
           noise=umbrella_noise(), atol=ULP, gymnax_line="0.0"),
    Recipe("UmbrellaChain-bsuite__chain4_max_steps3", "UmbrellaChain-bsuite", num_envs=8, num_steps=12,
           params={"chain_length": 4, "max_steps_in_episode": 3},
           port_kwargs={"chain_length": 4, "max_steps_in_episode": 3}, noise=umbrella_noise(),
           atol=ULP, gymnax_line="1.0"),
    # DiscountingChain: 100-step episodes (truncation only); 210 steps cover two ends.
    Recipe("DiscountingChain-bsuite", "DiscountingChain-bsuite", num_envs=16, num_steps=210,
           atol=ULP, gymnax_line="1.0"),
    Recipe("DiscountingChain-bsuite__gymnax0", "DiscountingChain-bsuite", num_envs=8, num_steps=105,
           atol=ULP, gymnax_line="0.0"),
    Recipe("DiscountingChain-bsuite__mapping_seed3", "DiscountingChain-bsuite", num_envs=16,
           num_steps=105, gymnax_make_kwargs={"mapping_seed": 3}, port_kwargs={"mapping_seed": 3},
           atol=ULP, gymnax_line="1.0"),
]


# ---- Oracle data beyond single steps ----------------------------------------------------

EXTRAS = Path(__file__).resolve().parent.parent.parent / "tests" / "fixtures" / "bsuite"
MAP_SIZES = [*range(1, 41), 50, 64, 100]


def record_action_maps() -> dict[str, np.ndarray]:
    from gymnax.environments.bsuite.deep_sea import DeepSea

    return {f"size{s}": np.asarray(DeepSea(size=s).action_mapping) for s in MAP_SIZES}


def record_episodes(gymnax_id: str, make_kwargs: dict, num_envs: int, num_steps: int, seed: int,
                    policy=None) -> dict[str, np.ndarray]:
    """``obs``, ``state.*`` after ``env.reset`` and after every ``env.step`` (Gymnax's own, with
    its autoreset), plus the actions, rewards and flags; shapes ``(steps[+1], envs, ...)``."""
    import dataclasses

    import gymnax
    import jax
    import jax.numpy as jnp

    env, params = gymnax.make(gymnax_id, **make_kwargs)
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
    key = jax.random.PRNGKey(seed)
    key, sub = jax.random.split(key)
    obs, state = reset(jax.random.split(sub, num_envs), params)
    out: dict[str, list] = {}

    def put(name, value):
        out.setdefault(name, []).append(np.asarray(value))

    def put_state(obs, state):
        put("obs", obs)
        for f in dataclasses.fields(state):
            put(f"state.{f.name}", getattr(state, f.name))

    put_state(obs, state)
    for t in range(num_steps):
        key, k_act, k_step = jax.random.split(key, 3)
        if policy is None:
            action = jax.random.randint(k_act, (num_envs,), 0, env.num_actions)
        else:
            action = jnp.asarray(policy(k_act, t, obs, state, params), jnp.int32)
        result = step(jax.random.split(k_step, num_envs), state, action, params)
        if len(result) == 5:  # 0.0.x: (obs, state, reward, done, info)
            obs, state, reward, done, _ = result
            put("done", done)
        else:
            obs, state, reward, terminated, truncated, info = result
            put("terminated", terminated)
            put("truncated", truncated)
            put("final_obs", info["final_observation"])
        put("action", action)
        put("reward", reward)
        put_state(obs, state)
    return {name: np.stack(values) for name, values in out.items()}


def main() -> int:
    from importlib.metadata import version

    import jax

    line = ".".join(version("gymnax").split(".")[:2])
    suffix = "__gymnax0" if line == "0.0" else ""
    EXTRAS.mkdir(parents=True, exist_ok=True)
    meta = {"gymnax_version": np.array(version("gymnax")), "jax_version": np.array(jax.__version__),
            "jax_threefry_partitionable": np.array(bool(jax.config.jax_threefry_partitionable))}
    files = {}
    if line != "0.0":
        files["deep_sea_action_maps"] = record_action_maps()
    files[f"deep_sea_episodes{suffix}"] = record_episodes(
        "DeepSea-bsuite", {}, num_envs=16, num_steps=41, seed=1, policy=deep_sea_policy)
    files[f"deep_sea_size15_episodes{suffix}"] = record_episodes(
        "DeepSea-bsuite", {"size": 15}, num_envs=16, num_steps=61, seed=2, policy=deep_sea_policy)
    files[f"discounting_chain_episodes{suffix}"] = record_episodes(
        "DiscountingChain-bsuite", {}, num_envs=8, num_steps=205, seed=3)
    for stem, arrays in files.items():
        path = EXTRAS / f"{stem}.npz"
        np.savez_compressed(path, **arrays, **{f"meta.{k}": v for k, v in meta.items()})
        print(f"{path}: {path.stat().st_size / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
