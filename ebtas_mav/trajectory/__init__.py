"""Leg trajectory optimisation (problem P3): discretisation, SCA + BCD in cvxpy, and an independent evaluator.

``optimise_segment`` solves one leg; ``evaluate_segment`` checks it on a fine time grid from the physics alone.
Importing this package loads cvxpy (the rest of :mod:`ebtas_mav` stays light).
"""
from .evaluate import SegmentEvaluation, evaluate_segment
from .options import TrajectoryOptions
from .result import SegmentTrajectory
from .sca import optimise_segment

__all__ = ["SegmentEvaluation", "SegmentTrajectory", "TrajectoryOptions", "evaluate_segment", "optimise_segment"]
