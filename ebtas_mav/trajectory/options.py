"""Solver knobs of the leg optimiser (the physics stays in :class:`~ebtas_mav.params.SystemParams`)."""
from __future__ import annotations

from dataclasses import dataclass

from ..errors import ScenarioError


@dataclass(frozen=True)
class TrajectoryOptions:
    """How a leg is discretised and solved (MODEL.md, "Trajectory per segment").

    ``max_gbs``: GBSs considered on a leg (the nearest to it); ``None`` takes ``params.gbs_per_slot``.
    ``delta_max_m``: largest slot length; ``None`` takes ``params.delta_max_m``.
    ``slot_fill``: the straight line uses slots of ``slot_fill * Delta_max`` so that the path may lengthen by
    ``1/slot_fill`` without more slots; legs whose straight flight cannot process Q also get slots for a detour
    of twice their distance to the nearest considered GBS (``detour=True``).
    ``quantise_slots``: round the slot count up to a short ladder of sizes, so that legs share compiled problems.
    ``rel_tol`` / ``max_iterations``: the iterations stop when the true objective changes by less than ``rel_tol``
    (relative) between iterations, or after ``max_iterations``.
    ``time_budget_s``: optional upper bound on the leg's flight time (a leg that cannot process Q within it is
    infeasible and raises).
    ``shortcut_zero_data``: a leg with Q = 0 is the straight line at ``min(V_mr, V_max)`` without a solve.
    ``dpp_max_slots``: legs of up to this many slots use problems compiled once with parameters (DPP) and cached
    per shape; longer legs re-canonicalise each solve, since DPP's one-off compile grows faster than the slot
    count (measured: path block 0.07 s at 32 slots, 0.35 s at 64, 1.9 s at 128) and long legs converge in few
    iterations.
    ``backend``: ``"conic"`` states each block directly as a Clarabel program (:mod:`.conic`); ``"cvxpy"``
    builds the same blocks with cvxpy (the reference the conic one is tested against).
    ``coarse_factor`` / ``coarse_min_slots``: a leg of at least ``coarse_min_slots`` slots is first solved on
    slots ``coarse_factor`` times longer, then refined (``sca._coarse_to_fine``); a factor of 1 solves on the
    fine slots only.  ``coarse_levels``: how many coarser levels (each ``coarse_factor`` times coarser, while a
    level has at least ``coarse_min_slots`` slots); ``coarse_rel_tol`` (``None``: ``rel_tol``) stops them.
    (With BCD, on the trajectory benchmark's 40 legs, ``benchmarks/trajectory.py``: against the fine slots alone,
    6.8x faster in median and 7.7 % less energy in total.)  ``coarse_max_iterations`` (``None``:
    ``max_iterations``) caps the iterations of every coarser level: a coarse solution only has to start the next.
    ``blocks``: ``"joint"`` iterates one SCA block over path, durations and airtime together; ``"bcd"`` is the
    paper's block coordinate descent, a schedule block then a path block per iteration (``sca`` module docstring).
    ``level_schedule``: with joint blocks, where a schedule block runs, the one step that can give airtime to a
    GBS the iterate does not use yet (besides a level starting without airtime): ``"priced"`` on the finest level
    when, after its first joint block, that block's duals say airtime to an unused GBS would pay
    (``sca._LegSolver.unused_gbs_would_pay``); ``"final"`` first on the finest level; ``"all"`` first on every
    level; ``"none"``.  ``stop_rule``: ``"step"`` stops when an iteration improves by
    less than the tolerance; ``"geometric"`` also when the last two steps shrink so fast that all the rest
    would (``sca.changed_little``).
    The defaults were chosen on the benchmark's legs and checked on whole plans (``benchmarks/planning.py``); see
    the table in ``docs/DECISIONS.md`` ("Leg iterations").
    """

    max_gbs: int | None = None
    delta_max_m: float | None = None
    slot_fill: float = 0.8
    min_slots: int = 4
    max_slots: int = 160
    quantise_slots: bool = True
    detour: bool = True
    max_iterations: int = 30
    rel_tol: float = 1e-3
    solver: str = "CLARABEL"
    time_budget_s: float | None = None
    shortcut_zero_data: bool = True
    dpp_max_slots: int = 64
    backend: str = "conic"
    coarse_factor: int = 4
    coarse_min_slots: int = 8
    coarse_levels: int = 3
    coarse_rel_tol: float | None = 1e-2
    blocks: str = "joint"
    stop_rule: str = "geometric"
    level_schedule: str = "priced"
    coarse_max_iterations: int | None = 2

    def __post_init__(self) -> None:
        if self.max_gbs is not None and self.max_gbs < 1:
            raise ScenarioError(f"TrajectoryOptions.max_gbs: must be >= 1, got {self.max_gbs!r}")
        if self.delta_max_m is not None and not self.delta_max_m > 0:
            raise ScenarioError(f"TrajectoryOptions.delta_max_m: must be > 0, got {self.delta_max_m!r}")
        if not 0 < self.slot_fill <= 1:
            raise ScenarioError(f"TrajectoryOptions.slot_fill: must be in (0, 1], got {self.slot_fill!r}")
        if not 1 <= self.min_slots <= self.max_slots:
            raise ScenarioError(f"TrajectoryOptions: need 1 <= min_slots <= max_slots, got "
                                f"{self.min_slots!r}, {self.max_slots!r}")
        if self.backend not in ("conic", "cvxpy"):
            raise ScenarioError(f"TrajectoryOptions.backend: 'conic' or 'cvxpy', got {self.backend!r}")
        if self.backend == "conic" and self.solver != "CLARABEL":
            raise ScenarioError(f"TrajectoryOptions: the conic backend solves with Clarabel; solver "
                                f"{self.solver!r} needs backend='cvxpy'")
        if self.coarse_factor < 1 or self.coarse_min_slots < 1 or self.coarse_levels < 0:
            raise ScenarioError(f"TrajectoryOptions: coarse_factor and coarse_min_slots must be >= 1 and "
                                f"coarse_levels >= 0, got {self.coarse_factor!r}, {self.coarse_min_slots!r}, "
                                f"{self.coarse_levels!r}")
        if self.blocks not in ("joint", "bcd"):
            raise ScenarioError(f"TrajectoryOptions.blocks: 'joint' or 'bcd', got {self.blocks!r}")
        if self.stop_rule not in ("geometric", "step"):
            raise ScenarioError(f"TrajectoryOptions.stop_rule: 'geometric' or 'step', got {self.stop_rule!r}")
        if self.level_schedule not in ("priced", "final", "all", "none"):
            raise ScenarioError(f"TrajectoryOptions.level_schedule: 'priced', 'final', 'all' or 'none', got "
                                f"{self.level_schedule!r}")
        if self.coarse_max_iterations is not None and self.coarse_max_iterations < 1:
            raise ScenarioError(f"TrajectoryOptions.coarse_max_iterations: must be >= 1 or None, got "
                                f"{self.coarse_max_iterations!r}")
        if self.max_iterations < 1:
            raise ScenarioError(f"TrajectoryOptions.max_iterations: must be >= 1, got {self.max_iterations!r}")
        if not self.rel_tol > 0:
            raise ScenarioError(f"TrajectoryOptions.rel_tol: must be > 0, got {self.rel_tol!r}")
        if self.time_budget_s is not None and not self.time_budget_s > 0:
            raise ScenarioError(f"TrajectoryOptions.time_budget_s: must be > 0, got {self.time_budget_s!r}")
