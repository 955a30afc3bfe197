"""Record Gymnax transitions into ``tests/fixtures/gymnax/<recipe>.npz``.

Needs the ``reference`` extra (jax, gymnax, six); run it with gymnax 1.0.1 for the default
fixtures and with gymnax 0.0.8 (jax 0.4.30, numpy<2) for the ``__gymnax0`` ones:

    python tools/record_gymnax_fixtures.py [--only NAME ...] [--out tests/fixtures/gymnax]

Each transition records the state before it, the action, Gymnax's *pre-reset* successor
state and observation (from ``step_env``, keyed exactly as ``Environment.step`` keys it),
the reward, the flags, and optionally Gymnax's own random draws (``noise.*``). The episode
then continues from the state Gymnax's ``step`` would return (reset where done).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import pkgutil
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tools import gymnax_recipes  # noqa: E402
from tools.gymnax_recipes import Recipe  # noqa: E402


def all_recipes() -> list[Recipe]:
    recipes = []
    for module in pkgutil.iter_modules(gymnax_recipes.__path__):
        recipes += importlib.import_module(f"tools.gymnax_recipes.{module.name}").RECIPES
    return recipes


def gymnax_version() -> str:
    from importlib.metadata import version

    return version("gymnax")


def fields(state) -> dict:
    return {f.name: getattr(state, f.name) for f in dataclasses.fields(state)}


def record(recipe: Recipe) -> dict[str, np.ndarray]:
    import gymnax
    import jax
    import jax.numpy as jnp

    line = ".".join(gymnax_version().split(".")[:2])
    old = line == "0.0"
    env, params = gymnax.make(recipe.gymnax_id, **recipe.gymnax_make_kwargs)
    if recipe.params:
        params = params.replace(**recipe.params)
    n = recipe.num_envs

    def step_one(key, state, action):
        key_step, key_reset = jax.random.split(key)
        out = env.step_env(key_step, state, action, params)
        obs_st, state_st, reward, flag, info = out
        if old:  # 0.0.x: flag is done = terminated or time limit
            done = flag
            terminated = flag
            truncated = jnp.zeros_like(flag)
        else:
            terminated = flag
            truncated = state_st.time >= params.max_steps_in_episode
            done = terminated | truncated
        obs_re, state_re = env.reset_env(key_reset, params)
        nxt = jax.tree_util.tree_map(lambda a, b: jax.lax.select(done, a, b), state_re, state_st)
        obs = jax.lax.select(done, obs_re, obs_st)
        return obs_st, state_st, reward, terminated, truncated, done, nxt, obs, key_step

    step_batch = jax.jit(jax.vmap(step_one))
    reset_batch = jax.jit(jax.vmap(lambda k: env.reset_env(k, params)))
    key = jax.random.PRNGKey(recipe.seed)
    key, sub = jax.random.split(key)
    obs, state = reset_batch(jax.random.split(sub, n))
    rows: dict[str, list] = {}

    def put(name, value):
        rows.setdefault(name, []).append(np.asarray(value))

    for t in range(recipe.num_steps):
        key, k_act, k_step = jax.random.split(key, 3)
        if recipe.policy is None:
            action = jax.random.randint(k_act, (n,), 0, env.num_actions)
        else:
            action = jnp.asarray(recipe.policy(k_act, t, obs, state, params), jnp.int32)
        keys = jax.random.split(k_step, n)
        obs_st, state_st, reward, terminated, truncated, done, nxt, obs_next, key_steps = step_batch(
            keys, state, action
        )
        for name, value in fields(state).items():
            put(f"state.{name}", value)
        for name, value in fields(state_st).items():
            put(f"next_state.{name}", value)
        put("action", action)
        put("next_obs", obs_st)
        put("reward", reward)
        put("terminated", terminated)
        put("truncated", truncated)
        put("done", done)
        if recipe.comparable is not None:
            put("comparable", recipe.comparable(state, action, state_st, None, params))
        if recipe.noise is not None:
            for name, value in recipe.noise(key_steps, state, action, params).items():
                put(f"noise.{name}", value)
        state, obs = nxt, obs_next

    # (steps, envs, ...) -> one flat axis of transitions, step-major.
    out = {name: np.stack(values).reshape(recipe.num_steps * n, *values[0].shape[1:])
           for name, values in rows.items()}
    meta = {
        "gymnax_id": recipe.gymnax_id,
        "gymnax_version": gymnax_version(),
        "jax_version": jax.__version__,
        "jax_threefry_partitionable": bool(jax.config.jax_threefry_partitionable),
        "num_envs": n,
        "num_steps": recipe.num_steps,
        "seed": recipe.seed,
        "params": {k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in fields(params).items()},
        "port_kwargs": {**recipe.port_kwargs, **({"gymnax_compat": "0.0.x"} if old else {})},
        "atol": recipe.atol,
    }
    out["meta"] = np.array(json.dumps(meta, default=float))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", help="recipe names to record (default: all)")
    parser.add_argument("--out", type=Path, default=Path("tests/fixtures/gymnax"))
    args = parser.parse_args()
    line = ".".join(gymnax_version().split(".")[:2])
    args.out.mkdir(parents=True, exist_ok=True)
    for recipe in all_recipes():
        if args.only and recipe.name not in args.only:
            continue
        if recipe.gymnax_line is not None and recipe.gymnax_line != line:
            continue
        arrays = record(recipe)
        path = args.out / f"{recipe.name}.npz"
        np.savez_compressed(path, **arrays)
        print(f"{path}: {len(arrays['action'])} transitions, {path.stat().st_size / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
