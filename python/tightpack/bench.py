"""Steps/s of the vector envs against the raw Rust batch (``tightpack bench``).

Both sides run the same batch (same seeds, the mid-range action every step,
autoreset on); the Rust figure times ``GymBatch::step`` into Rust-owned
buffers, the Python figure times ``TightpackVectorEnv.step`` (action checks,
the GIL released around the batch, observation copies and info dicts).
Figures are env-steps per second (``num_envs × steps / wall time``), for
every id at every batch size and thread count. Ids whose step is a whole
primitive (``step_period_s == 0``: PackPlace, PackPrimitive, PackResidual —
a pick, carry and placement each) run ``event_steps`` steps per measurement
instead of ``steps``.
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
    threads: Sequence[int] = (1, 2),
    env_kwargs: dict[str, Any] | None = None,
    seed: int = 0,
    event_steps: int = 2,
) -> dict[str, Any]:
    """Measure every id at every batch size and thread count (0 = one
    thread per core); returns the figures as a dict."""
    env_kwargs = dict(env_kwargs or {})
    results = []
    for env_id in env_ids or ENV_IDS:
        for num_threads in threads:
            for n in sizes:
                venv = TightpackVectorEnv(env_id, num_envs=int(n), num_threads=int(num_threads), **env_kwargs)
                period = float(venv._core.spec["step_period_s"])
                k = int(steps if period > 0 else event_steps)
                rust = _core.bench_raw(env_id, int(n), k, int(num_threads), json.dumps(env_kwargs), seed)
                venv.reset(seed=seed)
                mid = ((venv.single_action_space.low + venv.single_action_space.high) / 2).astype(np.float32)
                actions = np.tile(mid, (int(n), 1))
                t0 = time.perf_counter()
                for _ in range(k):
                    venv.step(actions)
                py = n * k / (time.perf_counter() - t0)
                venv.close()
                results.append(
                    {
                        "env_id": env_id,
                        "num_envs": int(n),
                        "threads": int(num_threads) or (os.cpu_count() or 1),
                        "steps": k,
                        "python_steps_per_s": py,
                        "rust_steps_per_s": rust,
                        "python_overhead": max(0.0, rust / py - 1.0),
                    }
                )
    return {"cpu_count": os.cpu_count(), "env_kwargs": env_kwargs, "results": results}
