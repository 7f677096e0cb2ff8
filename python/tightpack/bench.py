"""Steps/s of the vector envs against the raw Rust batch (``tightpack bench``).

Both sides run the same batch (same seeds, the mid-range action every step,
autoreset on); the Rust figure times ``GymBatch::step`` into Rust-owned
buffers, the Python figure times ``TightpackVectorEnv.step`` (action checks,
the GIL released around the batch, observation copies and info dicts).
Figures are env-steps per second (``num_envs × steps / wall time``).
"""

from __future__ import annotations

import json
import os
import time
from typing import Any, Sequence

import numpy as np

from tightpack import _core
from tightpack.envs import ENV_IDS, TightpackVectorEnv

__all__ = ["bench"]


def bench(
    env_ids: Sequence[str] | None = None,
    sizes: Sequence[int] = (1, 16, 64),
    steps: int = 50,
    num_threads: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Measure every id at every batch size; returns the figures as a dict."""
    env_kwargs = dict(env_kwargs or {})
    results = []
    for env_id in env_ids or ENV_IDS:
        for n in sizes:
            rust = _core.bench_raw(env_id, int(n), int(steps), int(num_threads), json.dumps(env_kwargs), seed)
            venv = TightpackVectorEnv(env_id, num_envs=int(n), num_threads=num_threads, **env_kwargs)
            venv.reset(seed=seed)
            mid = ((venv.single_action_space.low + venv.single_action_space.high) / 2).astype(np.float32)
            actions = np.tile(mid, (int(n), 1))
            t0 = time.perf_counter()
            for _ in range(steps):
                venv.step(actions)
            py = n * steps / (time.perf_counter() - t0)
            venv.close()
            results.append(
                {
                    "env_id": env_id,
                    "num_envs": int(n),
                    "steps": int(steps),
                    "python_steps_per_s": py,
                    "rust_steps_per_s": rust,
                    "python_overhead": max(0.0, rust / py - 1.0),
                }
            )
    return {"threads": num_threads or os.cpu_count(), "env_kwargs": env_kwargs, "results": results}
