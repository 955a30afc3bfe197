"""Replay recorded Gymnax transitions through a port, all at once as one batch.

A fixture (``tools/record_gymnax_fixtures.py``) holds, per transition, Gymnax's state before
it, the action, its pre-reset successor state and observation, the reward and the flags, and
optionally Gymnax's own random draws (``noise.*``). The port loads every recorded state into
one batch, applies every action in a single ``step`` and must reproduce the successor.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from envs.random import BatchRandom
from envs.registry import make_task

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures" / "gymnax"


def fixture_paths() -> list[Path]:
    return sorted(FIXTURES.glob("*.npz"))


def load(path: Path) -> dict:
    with np.load(path) as data:
        arrays = {name: data[name] for name in data.files}
    arrays["meta"] = json.loads(str(arrays["meta"]))
    return arrays


def group(arrays: dict, prefix: str) -> dict[str, np.ndarray]:
    return {name[len(prefix) + 1:]: value for name, value in arrays.items() if name.startswith(prefix + ".")}


def load_state(task, recorded: dict[str, np.ndarray]):
    """A port state from recorded Gymnax fields, in the port's own dtypes."""
    template = task.reset(BatchRandom(0, 1))
    names = {f.name for f in dataclasses.fields(template)}
    if names != set(recorded):
        raise AssertionError(
            f"{task.gymnax_id}: state fields differ from Gymnax's: port-only {sorted(names - set(recorded))}, "
            f"gymnax-only {sorted(set(recorded) - names)}"
        )
    return type(template)(**{
        name: np.asarray(recorded[name]).astype(getattr(template, name).dtype) for name in names
    })


def assert_close(name: str, ours: np.ndarray, theirs: np.ndarray, atol: float, where: np.ndarray) -> None:
    ours, theirs = np.asarray(ours), np.asarray(theirs)
    assert ours.shape == theirs.shape, f"{name}: shape {ours.shape} != Gymnax {theirs.shape}"
    if np.issubdtype(theirs.dtype, np.floating) or np.issubdtype(ours.dtype, np.floating):
        bad = ~np.isclose(ours.astype(np.float64), theirs.astype(np.float64), rtol=0.0, atol=atol)
    else:
        bad = ours != theirs
    bad = bad.reshape(len(bad), -1).any(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise AssertionError(
            f"{name}: {int(bad.sum())} of {len(bad)} transitions differ; first at transition "
            f"{int(where[i])}: port {ours[i]!r} vs Gymnax {theirs[i]!r}"
        )


def replay(path: Path) -> int:
    """Check every comparable transition of a fixture; returns how many were checked."""
    arrays = load(path)
    meta = arrays["meta"]
    task = make_task(meta["gymnax_id"], **meta["port_kwargs"])
    where = np.flatnonzero(arrays["comparable"]) if "comparable" in arrays else np.arange(len(arrays["action"]))
    pick = {name: value[where] for name, value in arrays.items() if name != "meta"}
    state = load_state(task, group(pick, "state"))
    noise_fields = group(pick, "noise")
    noise = task.Noise(**noise_fields) if noise_fields else None
    next_state, reward, terminated = task.step(state, pick["action"].astype(np.int64), noise)
    truncated = task.truncated(next_state)
    atol = meta["atol"]

    for name, theirs in group(pick, "next_state").items():
        assert_close(f"next_state.{name}", getattr(next_state, name), theirs, atol, where)
    obs = task.observe(next_state)
    assert obs.dtype == pick["next_obs"].dtype, f"obs dtype {obs.dtype} != Gymnax {pick['next_obs'].dtype}"
    assert_close("next_obs", obs, pick["next_obs"], atol, where)
    assert reward.dtype == pick["reward"].dtype, f"reward dtype {reward.dtype} != Gymnax {pick['reward'].dtype}"
    assert_close("reward", reward, pick["reward"], atol, where)
    terminated, truncated = task.flags(terminated, truncated)
    if task.gymnax_compat == "0.0.x":
        assert_close("done", terminated, pick["done"], 0.0, where)
    else:
        assert_close("terminated", terminated, pick["terminated"], 0.0, where)
        assert_close("truncated", truncated, pick["truncated"], 0.0, where)
    return len(where)
