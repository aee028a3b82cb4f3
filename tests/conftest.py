"""Helpers live in tests/helpers.py (``from tests.helpers import ...``), the reference goldens in
reference/ (``from reference.golden import ...``); pytest puts the repository root on the import
path (pyproject: ``pythonpath``)."""

import pytest
import torch


@pytest.fixture(autouse=True)
def _restore_torch_threads():
    """``cpu_threads=auto`` (train.py, eval.py, the Predictor) changes torch's process-wide thread
    count; a test must not leave the next one with fewer threads."""
    before = torch.get_num_threads()
    yield
    if torch.get_num_threads() != before:
        torch.set_num_threads(before)
