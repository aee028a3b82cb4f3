"""Shared fixtures. Helpers live in tests/helpers.py (``from tests.helpers import ...``), the
reference goldens in reference/ (``from reference.golden import ...``); pytest puts the repository
root on the import path (pyproject: ``pythonpath``)."""

from __future__ import annotations

import pytest

from tests.helpers import tiny_net as _tiny_net


@pytest.fixture
def tiny_net():
    """``tiny_net(levels=4, mode="relative", seed=0)``: a small random M4DepthU in eval mode (64x64-friendly)."""
    return _tiny_net
