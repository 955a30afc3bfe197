"""Fixture recipes for Asterix-MinAtar and Freeway-MinAtar (integer worlds: exact).

Both games draw randomness every step and use it only sometimes; each recipe's ``noise``
recomputes Gymnax's own draws from the step key exactly as its ``step_env`` splits it, so
every transition, spawning and crossing ones included, is compared exactly:

* Asterix (``spawn_entity``): ``key_lr, key_gold, key_slot = split(key, 3)``;
  ``lr = choice(key_lr, [1, 0])``, ``is_gold = choice(key_gold, [1, 0], p=[1/3, 2/3])``,
  ``order = permutation(key_slot, arange(8))`` (recorded as ``slot_rank = argsort(order)``);
  used where ``spawn_timer == 0``.
* Freeway (``step_env``): ``key_speed, key_dirs = split(key)``;
  ``speeds = randint(key_speed, (8,), 1, 6)``, ``directions = choice(key_dirs, [-1, 1], (8,))``;
  used where the chicken reaches row 0.

Random Asterix play dies within tens of frames, so the long recipes use a look-ahead dodger
(it tries every action sequence a few frames deep with Gymnax's own ``step_env``) to reach the
ramped speeds, crowded rows (where the spawn-slot quirk overwrites live entities) and the
1000-step truncation. Freeway uses "always up" envs (many crossings, ~2500-step episodes)
beside envs that sometimes wait or step back.

Gymnax 0.0.8 cannot run these two games under ``jax.jit`` (its ``step`` is jitted, and
Asterix calls ``bool()`` on a traced array in ``step_entities``, Freeway ``.item()`` in
``step_agent``), so ``tools/record_gymnax_fixtures.py`` cannot record them. The ``__gymnax0``
fixtures come from ``record_unjitted`` below instead, which steps each env one at a time
under ``jax.disable_jit()`` and writes the recorder's format:

    .venv-gymnax008/bin/python -m tools.gymnax_recipes.minatar_asterix_freeway
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from functools import cache
from pathlib import Path

import numpy as np

from tools.gymnax_recipes import Recipe

# ---- Asterix ----------------------------------------------------------------------------


@cache
def _asterix_draws():
    import jax
    import jax.numpy as jnp

    def draws(key):
        key_lr, key_gold, key_slot = jax.random.split(key, 3)
        return {
            "lr": jax.random.choice(key_lr, jnp.array([1, 0])),
            "is_gold": jax.random.choice(key_gold, jnp.array([1, 0]), p=jnp.array([1 / 3, 2 / 3])),
            # The port takes the permutation as ranks: its inverse, argsort(permutation).
            "slot_rank": jnp.argsort(jax.random.permutation(key_slot, jnp.arange(8))),
        }

    return jax.jit(jax.vmap(draws))


def asterix_noise(key_step, state, action, params):
    return _asterix_draws()(key_step)


@cache
def _asterix_dodger(depth: int, make_key: tuple):
    """A jitted batched policy: among the actions after which some action sequence survives
    ``depth - 1`` more frames (simulated with a fresh key, so spawns are not foreseen), pick
    one that collects gold if any and keeps off the edge columns, at random otherwise."""
    import gymnax
    import jax
    import jax.numpy as jnp

    env = gymnax.make("Asterix-MinAtar", **dict(make_key))[0]
    actions = jnp.arange(env.num_actions)

    def survives(key, state, params, left):
        if left == 0:
            return jnp.bool_(True)

        def after(a):
            _, nxt, _, done, _ = env.step_env(key, state, a, params)
            return ~done & survives(key, nxt, params, left - 1)

        return jax.vmap(after)(actions).any()

    def choose(key, state, params):
        k_sim, k_pick = jax.random.split(key)

        def first(a):
            _, nxt, reward, done, _ = env.step_env(k_sim, state, a, params)
            return ~done & survives(k_sim, nxt, params, depth - 1), reward, nxt.player_x

        safe, reward, x = jax.vmap(first)(actions)
        # Spawns are not foreseen, and they land on columns 0 and 9 (and may step to 1 and 8).
        edge = (x <= 1) | (x >= 8)
        score = 10.0 * safe + 3.0 * reward - 4.0 * edge + 2.0 * jax.random.uniform(k_pick, actions.shape)
        return jnp.argmax(score).astype(jnp.int32)

    return jax.jit(jax.vmap(choose, in_axes=(0, 0, None)))


def asterix_dodger(depth: int = 3, **make_kwargs):
    make_key = tuple(sorted(make_kwargs.items()))

    def policy(key, t, obs, state, params):
        import jax

        n = state.player_x.shape[0]
        return _asterix_dodger(depth, make_key)(jax.random.split(key, n), state, params)

    return policy


# ---- Freeway ----------------------------------------------------------------------------


@cache
def _freeway_draws():
    import jax
    import jax.numpy as jnp

    def draws(key):
        key_speed, key_dirs = jax.random.split(key)
        return {
            "speeds": jax.random.randint(key_speed, shape=(8,), minval=1, maxval=6),
            "directions": jax.random.choice(key_dirs, jnp.array([-1, 1]), shape=(8,)),
        }

    return jax.jit(jax.vmap(draws))


def freeway_noise(key_step, state, action, params):
    return _freeway_draws()(key_step)


def freeway_climber(up: int, wait: float, back: float):
    """Envs ``[0, n / 2)`` always press up; the others press no-op w.p. ``wait``, down w.p.
    ``back`` and up otherwise (``up`` is the up action's index in the action set in use)."""
    down = 2 if up == 1 else 4

    def policy(key, t, obs, state, params):
        import jax
        import jax.numpy as jnp

        n = state.pos.shape[0]
        u = jax.random.uniform(key, (n,))
        mixed = jnp.where(u < wait, 0, jnp.where(u < wait + back, down, up))
        return jnp.where(jnp.arange(n) < n // 2, up, mixed).astype(jnp.int32)

    return policy


FULL = {"use_minimal_action_set": False}

RECIPES = [
    # Uniform play: early frames, spawns into empty rows, many deaths.
    Recipe("Asterix-MinAtar", "Asterix-MinAtar", num_envs=32, num_steps=200, seed=0,
           noise=asterix_noise, gymnax_line="1.0"),
    # Long episodes: every ramp, crowded rows (spawn-slot quirk), truncation at 1000.
    Recipe("Asterix-MinAtar__dodger", "Asterix-MinAtar", num_envs=12, num_steps=1100, seed=1,
           policy=asterix_dodger(), noise=asterix_noise, gymnax_line="1.0"),
    # Fast ramping from a move period of 2: Gymnax lowers move_speed to 0 (entities freeze).
    Recipe("Asterix-MinAtar__fast_ramp", "Asterix-MinAtar", num_envs=8, num_steps=300, seed=2,
           params={"ramp_interval": 4, "init_move_interval": 2},
           port_kwargs={"ramp_interval": 4, "init_move_interval": 2},
           policy=asterix_dodger(), noise=asterix_noise, gymnax_line="1.0"),
    Recipe("Asterix-MinAtar__full_actions", "Asterix-MinAtar", num_envs=16, num_steps=150, seed=3,
           gymnax_make_kwargs=FULL, port_kwargs=FULL, noise=asterix_noise, gymnax_line="1.0"),
    # Several crossings per env and the 2500-step truncation.
    Recipe("Freeway-MinAtar", "Freeway-MinAtar", num_envs=5, num_steps=2600, seed=0,
           policy=freeway_climber(up=1, wait=0.2, back=0.15), noise=freeway_noise, gymnax_line="1.0"),
    # A quicker chicken and a short time limit: many truncations, moves every frame or two.
    Recipe("Freeway-MinAtar__fast_chicken", "Freeway-MinAtar", num_envs=10, num_steps=400, seed=1,
           params={"player_speed": 1, "max_steps_in_episode": 150},
           port_kwargs={"player_speed": 1, "max_steps_in_episode": 150},
           policy=freeway_climber(up=1, wait=0.3, back=0.2), noise=freeway_noise, gymnax_line="1.0"),
    Recipe("Freeway-MinAtar__full_actions", "Freeway-MinAtar", num_envs=16, num_steps=150, seed=2,
           gymnax_make_kwargs=FULL, port_kwargs=FULL,
           policy=freeway_climber(up=2, wait=0.2, back=0.1), noise=freeway_noise, gymnax_line="1.0"),
]


# ---- Gymnax 0.0.8, without jit ----------------------------------------------------------


@dataclasses.dataclass
class UnjittedRecipe:
    name: str
    gymnax_id: str
    num_envs: int
    num_steps: int
    seed: int
    params: dict
    up_share: float  # Freeway: probability of pressing up (else uniform); Asterix: unused


UNJITTED = [
    UnjittedRecipe("Asterix-MinAtar__gymnax0", "Asterix-MinAtar", 2, 300, 4, {"max_steps_in_episode": 120}, 0.0),
    UnjittedRecipe("Freeway-MinAtar__gymnax0", "Freeway-MinAtar", 2, 400, 3, {"max_steps_in_episode": 150}, 0.8),
]


def record_unjitted(recipe: UnjittedRecipe) -> dict[str, np.ndarray]:
    """The recorder's arrays for ``recipe``, stepping Gymnax 0.0.x's ``step_env`` eagerly
    (keys split as ``Environment.step`` splits them; ``done`` includes the time limit)."""
    from importlib.metadata import version

    import gymnax
    import jax

    env, params = gymnax.make(recipe.gymnax_id)
    params = params.replace(**recipe.params)
    noise = asterix_noise if recipe.gymnax_id.startswith("Asterix") else freeway_noise
    rows: dict[str, list] = {}  # name -> [env][step] values

    def put(env_index: int, name: str, value) -> None:
        rows.setdefault(name, [[] for _ in range(recipe.num_envs)])[env_index].append(np.asarray(value))

    for i in range(recipe.num_envs):
        key = jax.random.fold_in(jax.random.PRNGKey(recipe.seed), i)
        with jax.disable_jit():
            key, sub = jax.random.split(key)
            _, state = env.reset_env(sub, params)
            for _ in range(recipe.num_steps):
                key, k_act, k_step = jax.random.split(key, 3)
                k_up, k_uniform = jax.random.split(k_act)
                action = int(jax.random.randint(k_uniform, (), 0, env.num_actions))
                if float(jax.random.uniform(k_up)) < recipe.up_share:
                    action = 1
                key_step, key_reset = jax.random.split(k_step)
                obs_st, state_st, reward, done, _ = env.step_env(key_step, state, action, params)
                for f in dataclasses.fields(state):
                    put(i, f"state.{f.name}", getattr(state, f.name))
                    put(i, f"next_state.{f.name}", getattr(state_st, f.name))
                put(i, "action", np.int32(action))
                put(i, "next_obs", obs_st)
                put(i, "reward", reward)
                put(i, "terminated", done)
                put(i, "truncated", False)
                put(i, "done", done)
                put(i, "key_step", key_step)
                state = env.reset_env(key_reset, params)[1] if bool(done) else state_st
    # [env][step] -> one flat axis of transitions, step-major (as the recorder).
    out = {name: np.stack([np.stack(per_env) for per_env in values], axis=1).reshape(
        recipe.num_steps * recipe.num_envs, *np.shape(values[0][0])) for name, values in rows.items()}
    # Gymnax's draws from every step key at once (jit is fine for the draws themselves).
    for name, value in noise(out.pop("key_step"), None, None, params).items():
        out[f"noise.{name}"] = np.asarray(value)
    out["truncated"] = out["truncated"].astype(bool)
    meta = {
        "gymnax_id": recipe.gymnax_id,
        "gymnax_version": version("gymnax"),
        "jax_version": jax.__version__,
        "jax_threefry_partitionable": bool(jax.config.jax_threefry_partitionable),
        "num_envs": recipe.num_envs,
        "num_steps": recipe.num_steps,
        "seed": recipe.seed,
        "params": {f.name: getattr(params, f.name) for f in dataclasses.fields(params)},
        "port_kwargs": {**recipe.params, "gymnax_compat": "0.0.x"},
        "atol": 0.0,
        "recorded_by": "tools/gymnax_recipes/minatar_asterix_freeway.py (eager, without jit)",
    }
    out["meta"] = np.array(json.dumps(meta, default=float))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description="Record the __gymnax0 fixtures without jit.")
    parser.add_argument("--out", type=Path, default=Path("tests/fixtures/gymnax"))
    args = parser.parse_args()
    from importlib.metadata import version

    if not version("gymnax").startswith("0.0."):
        print(f"needs gymnax 0.0.x, found {version('gymnax')}", file=sys.stderr)
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    for recipe in UNJITTED:
        arrays = record_unjitted(recipe)
        path = args.out / f"{recipe.name}.npz"
        np.savez_compressed(path, **arrays)
        print(f"{path}: {len(arrays['action'])} transitions, {path.stat().st_size / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
