"""Shared fixtures: small, fast env options for the contract tests."""

from __future__ import annotations

import pytest

import tightpack

#: Fast options: two objects, small images (SB3's NatureCNN needs >= 36 px).
FAST = {"scenario": {"count": 2}, "image_size": 40}


@pytest.fixture(params=list(tightpack.ENV_IDS))
def env_id(request) -> str:
    """Every registered environment id."""
    return request.param
