"""Shared fixtures: small, fast env options for the contract tests."""

from __future__ import annotations

import pytest

import tightpack
from tightpack import _core

#: Fast options: two objects, small images (SB3's NatureCNN needs >= 36 px).
FAST = {"scenario": {"count": 2}, "image_size": 40}

#: Ids whose step is a whole primitive (pick, carry, place: 0.1-0.5 s of CPU
#: each) rather than a control period; the contract tests take fewer steps
#: on them.
EVENT_IDS = frozenset(i for i in tightpack.ENV_IDS if _core.env_spec(i, "{}")["step_period_s"] == 0.0)


def n_steps(env_id: str, control: int, event: int) -> int:
    """``control`` steps for control-rate ids, ``event`` for the others."""
    return event if env_id in EVENT_IDS else control


@pytest.fixture(params=list(tightpack.ENV_IDS))
def env_id(request) -> str:
    """Every registered environment id."""
    return request.param
