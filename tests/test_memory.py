"""A configuration that cannot fit in memory is refused before anything is allocated, in one line
that says how much it needs and how much there is (issue 17, item 6); the estimate is a lower
bound of what an agent really allocates, so nothing that fits is refused."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ebo_bench import cli, memory
from ebo_bench.agents import default_config, make_agent
from ebo_bench.presets import paper_preset
from envs.core import TaskVectorEnv
from envs.registry import task_path


@pytest.mark.parametrize("arguments", [
    ["--set", "hidden_size=100000000"],
    ["--algo", "dqn", "--set", "replay_capacity=100000000000"],
    ["--algo", "bootdqn", "--env", "DeepSea-bsuite", "--env-set", "size=256", "--set", "replay_capacity=1000000000"],
], ids=["hidden_size", "replay_capacity", "deepsea-256"])
def test_a_configuration_too_big_for_the_machine_is_refused_in_one_line(tmp_path, capsys, arguments):
    db = tmp_path / "r.db"
    code = cli.main(["train", *arguments, "--db", str(db), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ebo-bench train: "), err
    assert "needs at least" in err and "this machine has" in err and "Traceback" not in err
    assert not db.exists()  # refused before the database, as any bad setting


def _agent_and_estimate(algo, env, overrides, seeds=(0, 1)):
    preset = paper_preset(env)

    def make_env(n):
        return TaskVectorEnv(task_path(preset.env), num_envs=n, gymnax_compat=preset.gymnax_compat,
                             **preset.env_kwargs)

    overrides = {"total_timesteps": 2 * 8192, **overrides}
    one = make_env(1)
    space = one.single_observation_space
    found = memory.estimate(default_config(algo, preset.env).replace(**overrides), len(seeds), tuple(space.shape),
                            int(one.single_action_space.n), bool(one.task.binary_observation),
                            np.dtype(space.dtype).itemsize)
    return make_agent(algo, make_env, list(seeds), overrides), found


@pytest.mark.parametrize(("algo", "env", "overrides"), [
    ("dqn", "CartPole-v1", {"replay_capacity": 2000}),
    ("bootdqn", "Breakout-MinAtar", {"replay_capacity": 512, "mask_prob": 0.5}),  # bit-packed, with masks
    ("bootdqn", "DeepSea-bsuite", {"replay_capacity": 1000, "reward_noise": 0.1}),
])
def test_the_replay_estimate_is_what_the_replay_buffer_allocates(algo, env, overrides):
    agent, found = _agent_and_estimate(algo, env, overrides)
    allocated = sum(array.nbytes for array in agent.replay.arrays.values())
    assert found.parts["replay"][0] == allocated


@pytest.mark.parametrize(("algo", "env", "overrides"), [
    ("ppo", "CartPole-v1", {}),
    ("ecppo", "Breakout-MinAtar", {}),
    ("dqn", "CartPole-v1", {"replay_capacity": 64}),
    ("bootdqn", "Breakout-MinAtar", {"replay_capacity": 64}),  # conv torso, priors, target
])
def test_the_network_estimate_is_at_most_the_parameters_allocated(algo, env, overrides):
    agent, found = _agent_and_estimate(algo, env, overrides)
    assert found.parts["networks"][0] <= tensor_bytes(agent)


def tensor_bytes(root) -> int:
    """Bytes of every distinct torch storage reachable from ``root``'s attributes (parameters, their
    gradients, optimiser moments, target and prior networks)."""
    storages: dict[int, int] = {}
    seen: set[int] = set()
    stack = [root]
    while stack:
        node = stack.pop()
        if id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, torch.Tensor):
            storages[node.untyped_storage().data_ptr()] = node.untyped_storage().nbytes()
            if node.grad is not None:
                stack.append(node.grad)
        elif isinstance(node, torch.nn.Module):
            stack.extend([*node.parameters(), *node.buffers()])
        elif isinstance(node, dict):
            stack.extend(node.values())
        elif isinstance(node, (list, tuple)):
            stack.extend(node)
        elif type(node).__module__.split(".")[0] in ("algorithms", "ebo_bench", "torch") and hasattr(node, "__dict__"):
            stack.extend(vars(node).values())
    return sum(storages.values())


def test_machine_memory_is_read():
    total, available = memory.machine_memory()
    assert total is not None and total > 2**27 and (available is None or 0 <= available <= total)
