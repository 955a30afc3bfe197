"""Checkpoint codec speed on a value-based agent's replay buffer: pack and unpack of ~100 MB of
numpy arrays, beside plain ``torch.save`` / ``torch.load(weights_only=True)`` of the same
tensors (the codec's floor). Run: ``python tests/benchmarks/checkpoint_speed.py``."""

from __future__ import annotations

import io
import statistics
import time

import numpy as np
import torch

from ebo_bench import checkpoint


def replay_buffer(rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {"obs": rng.integers(0, 2, (200_000, 400), dtype=np.uint8),  # 80 MB of byte observations
            "rewards": rng.random(3_000_000, dtype=np.float32), "actions": rng.integers(0, 6, 1_000_000),
            "dones": np.zeros(1_000_000, bool)}


def main(repeats: int = 5) -> None:
    arrays = replay_buffer(np.random.default_rng(0))
    tensors = {name: torch.from_numpy(a) for name, a in arrays.items()}
    times: dict[str, list[float]] = {"torch.save": [], "torch.load": [], "pack": [], "unpack": []}
    for _ in range(repeats):
        start = time.perf_counter()
        buffer = io.BytesIO()
        torch.save(tensors, buffer)
        raw = buffer.getvalue()
        times["torch.save"].append(time.perf_counter() - start)
        start = time.perf_counter()
        torch.load(io.BytesIO(raw), weights_only=True)
        times["torch.load"].append(time.perf_counter() - start)
        start = time.perf_counter()
        blob = checkpoint.pack(arrays)
        times["pack"].append(time.perf_counter() - start)
        start = time.perf_counter()
        out = checkpoint.unpack(blob)
        times["unpack"].append(time.perf_counter() - start)
    assert all(np.array_equal(out[name], a) for name, a in arrays.items())
    size = sum(a.nbytes for a in arrays.values()) / 1e6
    print(f"{size:.0f} MB of arrays, median of {repeats}: " + ", ".join(
        f"{name} {statistics.median(values):.3f} s" for name, values in times.items()))


if __name__ == "__main__":
    main()
