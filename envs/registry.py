"""Every ported task, under Gymnax's own name, in the ``ebo_bench`` Gymnasium namespace.

``gymnasium.make("ebo_bench/<GymnaxId>")`` builds a ``TaskEnv`` and
``gymnasium.make_vec("ebo_bench/<GymnaxId>", num_envs=N, vectorization_mode="vector_entry_point")``
a ``TaskVectorEnv``. Task modules are imported only when an env is made. No
``max_episode_steps`` is registered: the time limit is part of each task (it follows the task's
parameters, e.g. DeepSea's size), so Gymnasium's ``TimeLimit`` wrapper is not added.
"""

from __future__ import annotations

import gymnasium as gym

NAMESPACE = "ebo_bench"

# Gymnax id -> "module:Class" of its kernel, grouped as Gymnax groups them.
TASKS: dict[str, str] = {
    "CartPole-v1": "envs.classic.cartpole:CartPole",
    "Acrobot-v1": "envs.classic.acrobot:Acrobot",
    "MountainCar-v0": "envs.classic.mountain_car:MountainCar",
    "Asterix-MinAtar": "envs.minatar.asterix:Asterix",
    "Breakout-MinAtar": "envs.minatar.breakout:Breakout",
    "Freeway-MinAtar": "envs.minatar.freeway:Freeway",
    "SpaceInvaders-MinAtar": "envs.minatar.space_invaders:SpaceInvaders",
    "Catch-bsuite": "envs.bsuite.catch:Catch",
    "DeepSea-bsuite": "envs.bsuite.deep_sea:DeepSea",
    "UmbrellaChain-bsuite": "envs.bsuite.umbrella_chain:UmbrellaChain",
    "DiscountingChain-bsuite": "envs.bsuite.discounting_chain:DiscountingChain",
    "MNISTBandit-bsuite": "envs.bsuite.mnist_bandit:MNISTBandit",
    "FourRooms-misc": "envs.misc.four_rooms:FourRooms",
    "MetaMaze-misc": "envs.misc.meta_maze:MetaMaze",
    "BernoulliBandit-misc": "envs.misc.bernoulli_bandit:BernoulliBandit",
    "GaussianBandit-misc": "envs.misc.gaussian_bandit:GaussianBandit",
    "Pong-misc": "envs.misc.pong:Pong",
}


def env_id(gymnax_id: str) -> str:
    return f"{NAMESPACE}/{gymnax_id}"


def task_path(name: str) -> str:
    """The kernel path of a task given as ``"DeepSea-bsuite"`` or ``"ebo_bench/DeepSea-bsuite"``."""
    gymnax_id = name.removeprefix(f"{NAMESPACE}/")
    if gymnax_id not in TASKS:
        raise ValueError(f"unknown task {name!r}; valid tasks are {sorted(TASKS)}")
    return TASKS[gymnax_id]


def register_all() -> None:
    for gymnax_id, path in TASKS.items():
        if env_id(gymnax_id) in gym.registry:
            continue
        gym.register(
            id=env_id(gymnax_id),
            entry_point="envs.core:TaskEnv",
            vector_entry_point="envs.core:TaskVectorEnv",
            kwargs={"task": path},
        )


def make_task(name: str, **kwargs):
    """The kernel of a task, built with its parameters."""
    from envs.core import load_task

    return load_task(task_path(name), kwargs)
