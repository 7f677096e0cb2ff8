"""Shared fixtures: small, fast env options for the contract tests."""

from __future__ import annotations

import pytest

import tightpack

#: Fast options: two objects, small images. Contracts do not depend on size.
FAST = {"scenario": {"count": 2}, "image_size": 32}


@pytest.fixture(params=list(tightpack.ENV_IDS))
def env_id(request) -> str:
    """Every registered environment id."""
    return request.param
