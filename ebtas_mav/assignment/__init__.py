"""Task assignment (paper Section III-A): which cruise points each UAV visits.

Strategies share one shape (parameters and ``seed`` in the constructor, ``assign(scenario) -> Assignment``) and
are registered by name: ``ebtas`` (Algorithm 1 with restarts and a P1 local search), ``region`` and ``shortest``
(the paper's baselines) and ``kmeans`` (plain k-means on positions, a reference)::

    from ebtas_mav.assignment import get_strategy, p1_objective
    a = get_strategy("ebtas", seed=0).assign(scenario)
    p1_objective(scenario, a.groups)
"""
from .base import STRATEGIES, Assignment, AssignmentStrategy, check_assignable, get_strategy, register
from .features import AssignmentFeatures, assignment_features, neighbour_distance, neighbour_table
from .objective import labels_from_groups, p1_objective, p1_of_labels
from .ebtas import EbtasStrategy
from .baselines import KMeansStrategy, RegionStrategy, ShortestDistanceStrategy, solve_open_mtsp
from .exhaustive import exhaustive_assignment, exhaustive_two_groups

__all__ = [
    "Assignment", "AssignmentStrategy", "STRATEGIES", "get_strategy", "register", "check_assignable",
    "p1_objective", "p1_of_labels", "labels_from_groups",
    "AssignmentFeatures", "assignment_features", "neighbour_distance", "neighbour_table",
    "EbtasStrategy", "RegionStrategy", "ShortestDistanceStrategy", "KMeansStrategy", "solve_open_mtsp",
    "exhaustive_assignment", "exhaustive_two_groups",
]
