"""Leg trajectory optimisation (problem P3): discretisation, SCA (joint blocks, or BCD), and an independent evaluator.

``optimise_segment`` solves one leg; ``evaluate_segment`` checks it on a fine time grid from the physics alone.
``optimise_segment`` (module :mod:`.sca`) is imported on first use; it solves with Clarabel directly and loads
cvxpy only for the reference backend (``TrajectoryOptions(backend="cvxpy")``).
"""
from __future__ import annotations

from typing import Any

from .evaluate import SegmentEvaluation, evaluate_segment
from .options import TrajectoryOptions
from .result import SegmentTrajectory

__all__ = ["SegmentEvaluation", "SegmentTrajectory", "TrajectoryOptions", "evaluate_segment", "optimise_segment"]


def __getattr__(name: str) -> Any:
    if name == "optimise_segment":
        from .sca import optimise_segment

        return optimise_segment
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
