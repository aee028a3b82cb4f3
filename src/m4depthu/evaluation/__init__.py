"""Evaluation protocol (evaluation.md §1, §4); eval.py lives elsewhere."""

from m4depthu.evaluation.protocol import EvaluationProtocol

__all__ = ["EvaluationProtocol"]
