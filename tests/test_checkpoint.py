"""The checkpoint codec and env state as data: what a shared results database may hold."""

from __future__ import annotations

import io
import os
import pickle

import numpy as np
import pytest
import torch

from ebo_bench import checkpoint
from ebo_bench.checkpoint import CheckpointError
from envs.core import TaskVectorEnv
from envs.random import BatchRandom, env_keys
from envs.registry import task_path


class Payload:
    """What an attacker plants: unpickling it runs a shell command that creates ``marker``."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def malicious_blobs(marker):
    """Blobs that run code when read by ``torch.load(weights_only=False)`` or ``pickle.loads``:
    with this format's header, in the format before it (a bare torch archive), and a raw pickle."""
    archive = io.BytesIO()
    torch.save({"format": 1, "tree": ("value", Payload(marker))}, archive)
    header = checkpoint.MAGIC + (1).to_bytes(2, "little")
    return {"with header": header + archive.getvalue(), "bare torch archive": archive.getvalue(),
            "raw pickle": pickle.dumps(Payload(marker))}


def test_the_payload_is_live(tmp_path):
    """The planted blobs really would run code, so the refusals below mean something."""
    marker = tmp_path / "ran"
    torch.load(io.BytesIO(malicious_blobs(marker)["bare torch archive"]), weights_only=False)
    assert marker.exists()


@pytest.mark.parametrize("kind", ["with header", "bare torch archive", "raw pickle"])
def test_unpack_refuses_code_and_runs_none(tmp_path, kind):
    marker = tmp_path / "ran"
    expected = {"with header": r"refused without running it \(.*GLOBAL posix.system",
                "bare torch archive": "not an ebo-bench checkpoint", "raw pickle": "not an ebo-bench checkpoint"}
    with pytest.raises(CheckpointError, match=expected[kind]):
        checkpoint.unpack(malicious_blobs(marker)[kind])
    assert not marker.exists()


def test_round_trip_keeps_types_dtypes_and_values():
    state = {
        "tensor": torch.arange(6, dtype=torch.float64).reshape(2, 3),
        "view": torch.arange(1000)[10:12],  # saved alone, not with its whole storage
        "arrays": [np.arange(5, dtype=np.uint64) * np.uint64(2**61), np.array([True, False]),
                   np.zeros((2, 0), np.float16), np.asfortranarray(np.arange(6, dtype=np.int32).reshape(2, 3)),
                   np.arange(3, dtype=">f8")],
        "scalar": np.float32(2.5),
        "plain": (None, True, 3, 2**100, -1.5, float("inf"), "text", b"\x00\xff"),
        7: {"nested": []},
    }
    blob = checkpoint.pack(state)
    out = checkpoint.unpack(blob)
    assert set(out) == {"tensor", "view", "arrays", "scalar", "plain", 7} and out[7] == {"nested": []}
    assert torch.equal(out["tensor"], state["tensor"]) and out["tensor"].dtype == torch.float64
    assert torch.equal(out["view"], torch.tensor([10, 11])) and len(blob) < 4000
    assert isinstance(out["arrays"], list) and isinstance(out["plain"], tuple) and out["plain"] == state["plain"]
    for mine, saved in zip(out["arrays"], state["arrays"], strict=True):
        assert isinstance(mine, np.ndarray) and mine.shape == saved.shape
        assert mine.dtype == saved.dtype.newbyteorder("=") and np.array_equal(mine, saved)
    assert type(out["scalar"]) is np.float32 and out["scalar"] == 2.5


@pytest.mark.parametrize("leaf, message", [
    (object(), r"state\['x'\]\[0\] is a builtins.object"),
    (np.array(["a"]), "dtype <U1"),
    (np.array([None], dtype=object), "dtype object"),
    ({(1, 2): 0}, "keys must be str or int"),
])
def test_pack_refuses_what_is_not_data(leaf, message):
    with pytest.raises(TypeError, match=message):
        checkpoint.pack({"x": [leaf]})


def test_damaged_blobs_are_clear_errors():
    blob = checkpoint.pack({"weights": torch.randn(100, 100)})
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        checkpoint.unpack(blob[: len(blob) // 2])
    with pytest.raises(CheckpointError, match="not an ebo-bench checkpoint"):
        checkpoint.unpack(b"garbage")
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        checkpoint.unpack(checkpoint.MAGIC + b"\x01\x00" + b"garbage" * 10)
    with pytest.raises(CheckpointError, match="format 9 is newer"):
        checkpoint.unpack(checkpoint.MAGIC + b"\x09\x00" + blob[10:])
    with pytest.raises(CheckpointError, match="is bytes"):
        checkpoint.unpack("text")


def test_a_well_formed_archive_with_a_bad_tree_is_refused():
    archive = io.BytesIO()
    torch.save({"format": 1, "tree": ("dict", (("a", ("weird", 1)),))}, archive)
    with pytest.raises(CheckpointError, match=r"state\['a'\] has unknown tag 'weird'"):
        checkpoint.unpack(checkpoint.MAGIC + b"\x01\x00" + archive.getvalue())


# ---- env state as data ------------------------------------------------------------------


@pytest.mark.parametrize("task", ["CartPole-v1", "DeepSea-bsuite", "SpaceInvaders-MinAtar", "MetaMaze-misc"])
def test_env_state_through_a_checkpoint_continues_the_same_trajectory(task):
    """An env rebuilt from its state (through pack/unpack) steps exactly as the original goes on."""
    def make():
        return TaskVectorEnv(task_path(task), num_envs=6)

    original = make()
    original.reset(seed=[3, 1, 4, 1, 5, 9])
    actions = np.random.default_rng(0).integers(0, original.single_action_space.n, size=(60, 6))
    for a in actions[:20]:
        original.step(a)
    rebuilt = make()
    rebuilt.set_state(checkpoint.unpack(checkpoint.pack(original.get_state())))
    for a in actions[20:]:
        ours, theirs = original.step(a), rebuilt.step(a)
        for x, y in zip(ours[:4], theirs[:4], strict=True):
            np.testing.assert_array_equal(x, y)
    original.reset()  # no seed: Gymnasium's np_random draws the next seed, restored too
    rebuilt.reset()
    np.testing.assert_array_equal(original.step(actions[0])[0], rebuilt.step(actions[0])[0])


def test_env_state_that_does_not_fit_is_a_clear_error():
    env = TaskVectorEnv(task_path("CartPole-v1"), num_envs=4)
    env.reset(seed=0)
    state = env.get_state()
    with pytest.raises(ValueError, match="'CartPole-v1' with 4 envs; this env is 'CartPole-v1' with 2"):
        TaskVectorEnv(task_path("CartPole-v1"), num_envs=2).set_state(state)
    bad = {**state, "kernel": {**state["kernel"], "x": state["kernel"]["x"].astype(np.float64)}}
    with pytest.raises(ValueError, match="field 'x' must be a float32 array of shape"):
        env.set_state(bad)
    with pytest.raises(ValueError, match="must have fields"):
        env.set_state({**state, "kernel": {"x": state["kernel"]["x"]}})
    with pytest.raises(ValueError, match="'counters' must be a uint64 array of shape"):
        env.set_state({**state, "random": {**state["random"], "counters": np.zeros(4, np.int64)}})
    with pytest.raises(ValueError, match="np_random state must name one of"):
        env.set_state({**state, "np_random": {"bit_generator": "os.system", "state": {}}})


# ---- reset arguments and seeds ----------------------------------------------------------


@pytest.mark.parametrize("kwargs, message", [
    ({"seed": 1.5}, "reset seed must be None, an integer in"),
    ({"seed": "x"}, "reset seed must be None, an integer in"),
    ({"seed": -1}, "reset seed must be None, an integer in"),
    ({"seed": 2**64}, "reset seed must be None, an integer in"),
    ({"seed": [1, 2]}, "got 2 seeds for 3 envs"),
    ({"seed": [1, 2, 1.5]}, "element 1.5 is not an integer"),
    ({"options": [1, 2]}, "reset options must be a dict"),
    ({"options": {"mask": 1}}, r"reset options \['mask'\] are not understood"),
])
def test_bad_reset_arguments_are_clear_errors(kwargs, message):
    env = TaskVectorEnv(task_path("CartPole-v1"), num_envs=3)
    with pytest.raises(ValueError, match=message):
        env.reset(**kwargs)


def test_seeds_are_not_taken_modulo_2_64():
    np.testing.assert_array_equal(env_keys(2**64 - 1, 2), BatchRandom(2**64 - 1, 2).get_state()["keys"])
    with pytest.raises(ValueError, match=r"in \[0, 2\*\*64\), got 18446744073709551617"):
        env_keys(2**64 + 1, 2)
    env = TaskVectorEnv(task_path("CartPole-v1"), num_envs=2)
    assert env.reset(seed=np.uint64(7))[0].shape == (2, 4)  # a numpy integer is a seed too


@pytest.mark.parametrize("params, message", [
    ({"gravity": float("nan")}, "CartPole-v1: gravity must be a finite number, got nan"),
    ({"gravity": float("inf")}, "CartPole-v1: gravity must be a finite number, got inf"),
    ({"max_steps_in_episode": 1.5}, "max_steps_in_episode must be a whole number of steps, got 1.5"),
])
def test_task_parameters_that_are_not_numbers_of_the_task_are_refused(params, message):
    with pytest.raises(ValueError, match=message):
        TaskVectorEnv(task_path("CartPole-v1"), num_envs=2, **params)
