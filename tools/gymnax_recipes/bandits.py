"""Fixture recipes for the bandits: BernoulliBandit-misc, GaussianBandit-misc, MNISTBandit-bsuite.

The Bernoulli and Gaussian pulls are random; each recipe recomputes Gymnax's own draw from the
step key (``bernoulli(key, p)`` is ``uniform(key, (), float32) < p``; the Gaussian arm uses
``normal(key, ())``) so every transition is compared, draws injected: integers exactly, floats
to ``FLOAT_ATOL`` (one or two float32 ulps at these magnitudes). Gymnax itself is no steadier:
XLA CPU rewrites its float32 arithmetic (a division by a constant becomes a product with the
rounded reciprocal, so ``2 * t / 100 - 1`` is computed as ``fma(2 * t, float32(0.01), -1)``;
multiply-adds are fused), with jax 0.10 always and with jax 0.4.30 when the parameters are
compile-time constants, so its values move by an ulp between compilations. The port evaluates
the formulas as written, in IEEE float32.

MNISTBandit needs two changes to Gymnax *around* its code, made here when gymnax imports
(``patch_gymnax_mnist``), neither touching its rules:

* ``MNISTBandit(data_dir=...)`` points Gymnax's own ``load_mnist`` at a local folder (it
  otherwise downloads into /tmp/mnist), e.g. ``tests/fixtures/mnist_tiny``.
* Its ``EnvState`` gains ``image_index``, Gymnax's reset draw recomputed from the same key with
  the same call, because the port's state carries it (the image is not a function of Gymnax's
  state) and the conformance harness loads states field by field.

Gymnax's reset observations (the images, which the step fixtures do not contain) are recorded
separately into ``tests/fixtures/mnist_resets/``:

    .venv-gymnax/bin/python -m tools.gymnax_recipes.bandits --mnist-resets DATA_DIR OUT.npz [--num N]

``mnist_tiny.npz``: ``tests/fixtures/mnist_tiny``, ``--num 512`` (every one of its 64 images).
``fashion_mnist.npz``: Debian's ``dataset-fashion-mnist`` (``apt-get download`` + ``dpkg -x``;
``usr/share/datasets/fashion-mnist``, the same four IDX names), ``--num 24 --seed 1``. Real
MNIST was not at hand (no network), so no MNIST images are recorded.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from pathlib import Path

import numpy as np

from tools.gymnax_recipes import Recipe

MNIST_TINY = "tests/fixtures/mnist_tiny"
FLOAT_ATOL = 1e-6


def bernoulli_noise(key_step, state, action, params) -> dict[str, np.ndarray]:
    import jax
    import jax.numpy as jnp

    return {"uniform": np.asarray(jax.vmap(lambda k: jax.random.uniform(k, (), jnp.float32))(key_step))}


def gaussian_noise(key_step, state, action, params) -> dict[str, np.ndarray]:
    import jax
    import jax.numpy as jnp

    return {"normal": np.asarray(jax.vmap(lambda k: jax.random.normal(k, ()).astype(jnp.float32))(key_step))}


def patch_gymnax_mnist() -> None:
    """Let Gymnax's MNISTBandit read a local folder and carry the drawn image index (see above)."""
    try:
        import jax
        from flax import struct
        from gymnax.environments.bsuite import mnist
        from gymnax.utils import load_mnist
    except ImportError:  # not the reference environment: nothing to record with
        return
    bandit = mnist.MNISTBandit
    if getattr(bandit, "_ebo_bench_patched", False):
        return
    original_init, original_reset, original_step = bandit.__init__, bandit.reset_env, bandit.step_env

    @struct.dataclass
    class IndexedState(mnist.EnvState):
        image_index: jax.Array

    def __init__(self, fraction: float = 1.0, data_dir: str | None = None):
        if data_dir is None:
            return original_init(self, fraction)
        loader = load_mnist.load_mnist
        load_mnist.load_mnist = functools.partial(loader, directory=str(data_dir))
        try:
            original_init(self, fraction)
        finally:
            load_mnist.load_mnist = loader

    def reset_env(self, key, params):
        obs, state = original_reset(self, key, params)
        # The draw Gymnax's reset_env makes, with the same key and arguments.
        index = jax.random.randint(key, minval=0, maxval=self.num_data, shape=())
        return obs, IndexedState(correct_label=state.correct_label, regret=state.regret, time=state.time,
                                 image_index=index)

    def step_env(self, key, state, action, params):
        plain = mnist.EnvState(correct_label=state.correct_label, regret=state.regret, time=state.time)
        obs, nxt, reward, done, info = original_step(self, key, plain, action, params)
        nxt = IndexedState(correct_label=nxt.correct_label, regret=nxt.regret, time=nxt.time,
                           image_index=state.image_index)
        return obs, nxt, reward, done, info

    bandit.__init__, bandit.reset_env, bandit.step_env = __init__, reset_env, step_env
    bandit._ebo_bench_patched = True


patch_gymnax_mnist()


def _versions(name: str, gymnax_id: str, **kwargs) -> list[Recipe]:
    """The recipe for gymnax 1.0.x and its ``__gymnax0`` twin for 0.0.x (same rules there)."""
    return [
        Recipe(name, gymnax_id, gymnax_line="1.0", **kwargs),
        Recipe(f"{name}__gymnax0", gymnax_id, gymnax_line="0.0", **kwargs),
    ]


RECIPES = [
    # 250 steps: two full 100-pull episodes (truncations) and half of a third.
    *_versions("BernoulliBandit-misc", "BernoulliBandit-misc", num_envs=32, num_steps=250, noise=bernoulli_noise,
               atol=FLOAT_ATOL),
    Recipe("BernoulliBandit-misc__p0.3_rawtime_T40", "BernoulliBandit-misc", num_envs=16, num_steps=90,
           params={"reward_prob": 0.3, "normalize_time": False, "max_steps_in_episode": 40.0},
           port_kwargs={"reward_prob": 0.3, "normalize_time": False, "max_steps_in_episode": 40.0},
           noise=bernoulli_noise, atol=FLOAT_ATOL, gymnax_line="1.0"),
    Recipe("BernoulliBandit-misc__limits_T60", "BernoulliBandit-misc", num_envs=16, num_steps=130,
           params={"min_lim": 0.0, "max_lim": 3.0, "t_max": 60, "max_steps_in_episode": 60.0},
           port_kwargs={"min_lim": 0.0, "max_lim": 3.0, "t_max": 60, "max_steps_in_episode": 60.0},
           noise=bernoulli_noise, atol=FLOAT_ATOL, gymnax_line="1.0"),
    *_versions("GaussianBandit-misc", "GaussianBandit-misc", num_envs=32, num_steps=250, noise=gaussian_noise,
               atol=FLOAT_ATOL),
    Recipe("GaussianBandit-misc__mu0.5_sigmas2_0.5_rawtime_T30", "GaussianBandit-misc", num_envs=16, num_steps=70,
           params={"mean_mu": 0.5, "sigma_p": 2.0, "sigma_l": 0.5, "normalize_time": False,
                   "max_steps_in_episode": 30},
           port_kwargs={"mean_mu": 0.5, "sigma_p": 2.0, "sigma_l": 0.5, "normalize_time": False,
                        "max_steps_in_episode": 30},
           noise=gaussian_noise, atol=FLOAT_ATOL, gymnax_line="1.0"),
    # Every step ends an episode: 64 envs x 40 steps = 2560 one-pull episodes on the tiny data.
    *_versions("MNISTBandit-bsuite", "MNISTBandit-bsuite", num_envs=64, num_steps=40,
               gymnax_make_kwargs={"data_dir": MNIST_TINY}, port_kwargs={"data_dir": MNIST_TINY}),
    Recipe("MNISTBandit-bsuite__optimal_return3_fraction0.5", "MNISTBandit-bsuite", num_envs=64, num_steps=20,
           gymnax_make_kwargs={"data_dir": MNIST_TINY, "fraction": 0.5}, params={"optimal_return": 3},
           port_kwargs={"data_dir": MNIST_TINY, "fraction": 0.5, "optimal_return": 3}, gymnax_line="1.0"),
]


def record_mnist_resets(data_dir: str, num: int, seed: int = 0, fraction: float = 1.0) -> dict[str, np.ndarray]:
    """Gymnax's reset observations: ``num`` resets from keys ``split(PRNGKey(seed), num)``, kept
    once per image index (image_index, correct_label, obs)."""
    import gymnax
    import jax

    env, params = gymnax.make("MNISTBandit-bsuite", data_dir=data_dir, fraction=fraction)
    obs, state = jax.jit(jax.vmap(lambda k: env.reset_env(k, params)))(jax.random.split(jax.random.PRNGKey(seed), num))
    index = np.asarray(state.image_index)
    _, first = np.unique(index, return_index=True)
    first = np.sort(first)
    meta = {
        "gymnax_version": gymnax_version(),
        "jax_version": jax.__version__,
        "data_dir": data_dir,
        "fraction": fraction,
        "num_data": int(env.num_data),
        "seed": seed,
        "num_resets": num,
    }
    return {
        "image_index": index[first],
        "correct_label": np.asarray(state.correct_label)[first],
        "obs": np.asarray(obs)[first],
        "meta": np.array(json.dumps(meta)),
    }


def gymnax_version() -> str:
    from importlib.metadata import version

    return version("gymnax")


def main() -> int:
    parser = argparse.ArgumentParser(description="Record Gymnax MNISTBandit reset observations")
    parser.add_argument("--mnist-resets", nargs=2, metavar=("DATA_DIR", "OUT"), required=True)
    parser.add_argument("--num", type=int, default=512)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    data_dir, out = args.mnist_resets
    arrays = record_mnist_resets(data_dir, args.num, args.seed)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, **arrays)
    print(f"{out}: {len(arrays['image_index'])} images, {Path(out).stat().st_size / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
