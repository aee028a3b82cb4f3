"""Helpers live in tests/helpers.py (``from tests.helpers import ...``), the reference goldens in
reference/ (``from reference.golden import ...``); pytest puts the repository root on the import
path (pyproject: ``pythonpath``)."""
