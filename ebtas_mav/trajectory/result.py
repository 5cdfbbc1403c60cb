"""The optimised leg: :class:`SegmentTrajectory` (frozen, picklable; the planner runs legs in worker processes)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True, eq=False)
class SegmentTrajectory:
    """One leg of a UAV's route, solved by P3 (MODEL.md, "Trajectory per segment").

    Slot ``n`` runs from ``waypoints[n]`` to ``waypoints[n+1]`` in a straight line at constant speed for
    ``durations[n]`` seconds.  TDMA inside a slot: GBS ``g`` gets the share ``airtime[n, g] / durations[n]`` of
    every (short) TDMA frame and receives ``bits_offloaded[n, g]`` bits at a constant average rate over the slot;
    it processes ``bits_gbs_processed[n, g]`` bits in the slot, also at a constant rate.  The UAV processes
    ``bits_onboard[n]`` bits on board at a constant CPU frequency.  ``gbs_indices`` index the scenario's GBS
    array (the columns of the per-GBS arrays).

    Energies [J] are recomputed from the physics (eq. 7 flight, ``P * airtime`` transmission, DVFS computing) at
    the final iterate; hover time at the points is not included (the planner adds it).  ``stats`` holds the
    solver's record: ``iterations``, ``objective_history_j`` (true objective after each iteration),
    ``surrogate_history_j`` (convex model's objective of each block solve), ``model_energy_j`` (the convex
    model's energy at the end), ``solve_time_s``, ``compile_time_s``, ``solver_time_s``, ``status``,
    ``n_slots``, ``shortcut``.
    """

    from_id: str
    to_id: str
    q_bits: float
    waypoints: np.ndarray          #: (n+1, 2) east/north [m]; first and last rows are exactly the leg's ends
    durations: np.ndarray          #: (n,) [s]
    gbs_indices: np.ndarray        #: (G,) into the scenario's GBS array
    airtime: np.ndarray            #: (n, G) [s]
    bits_onboard: np.ndarray       #: (n,) [bit]
    bits_offloaded: np.ndarray     #: (n, G) [bit] received by each GBS in each slot
    bits_gbs_processed: np.ndarray  #: (n, G) [bit] processed by each GBS in each slot
    processed_bits: float          #: on board plus GBS-processed [bit]
    energy_flight_j: float
    energy_transmission_j: float
    energy_computing_j: float
    energy_j: float
    time_s: float
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def n_slots(self) -> int:
        return int(len(self.durations))

    @property
    def slot_lengths(self) -> np.ndarray:
        """Length of each slot [m]."""
        return np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1)

    @property
    def speeds(self) -> np.ndarray:
        """Speed in each slot [m/s] (zero for a slot of zero duration)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self.durations > 0, self.slot_lengths / self.durations, 0.0)

    @property
    def length_m(self) -> float:
        """Flown path length [m]."""
        return float(self.slot_lengths.sum())

    @property
    def straight_length_m(self) -> float:
        """Straight-line distance between the leg's ends [m]."""
        return float(np.linalg.norm(self.waypoints[-1] - self.waypoints[0]))

    @property
    def times(self) -> np.ndarray:
        """Time at each waypoint from the leg's start [s], shape (n+1,)."""
        return np.concatenate([[0.0], np.cumsum(self.durations)])

    @property
    def bits_offloaded_total(self) -> float:
        return float(self.bits_offloaded.sum())

    @property
    def bits_onboard_total(self) -> float:
        return float(self.bits_onboard.sum())
