"""A database writer for the concurrency test, importable by spawned processes without torch."""

from __future__ import annotations

import numpy as np

from ebo_bench.sweep import open_store


def write_rows(db: str, worker: int, updates: int) -> int:
    with open_store(db) as store:
        job_id, run_ids = store.create_job("ppo", "CartPole-v1", [0, 1], {"agent": {}}, f"w{worker}",
                                           {"device": "cpu", "torch_threads": 1}, updates, {})
        for u in range(updates):
            store.record_update(job_id, run_ids, u, {"paper_metric": np.array([u, u]), "env_steps": np.array([u, u])})
        store.finish_job(job_id, "finished")
    return job_id
