"""The time-parametrised horizontal path of one UAV (:class:`TimedPath`), the type shared by
:mod:`mission_export.timing` (which makes, simplifies and times it) and :mod:`mission_export.items` (which turns it
into MAVLink items).

It lives in its own module so that the imports run one way only: ``timing -> items -> timed_path`` and
``timing -> timed_path``; neither ``items`` nor this module imports ``timing``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TimedPath:
    """A horizontal path with time: vertices, the hold at each vertex, and the time and speed of each piece.

    ``xy`` (M, 2) east/north [m]; ``hold_s`` (M,) waited at vertex k on arrival; ``durations_s`` (M-1,) flight
    time of piece k (vertex k -> k+1); ``speed_mps`` (M-1,) its constant speed (length / duration; for a mission
    path the commanded speed); ``node_ids`` the route node id of a vertex (start, cruise point, end) or ``None``
    for a shape point; ``planned_arrival_s`` (M,) the plan's arrival time at each vertex; ``leg_index`` (M-1,) the
    route leg each piece belongs to.
    """

    xy: np.ndarray
    hold_s: np.ndarray
    durations_s: np.ndarray
    speed_mps: np.ndarray
    node_ids: tuple[str | None, ...]
    planned_arrival_s: np.ndarray
    leg_index: np.ndarray

    def __post_init__(self):
        m = len(self.xy)
        shapes = {"hold_s": (m,), "durations_s": (m - 1,), "speed_mps": (m - 1,), "planned_arrival_s": (m,),
                  "leg_index": (m - 1,)}
        for name, shape in shapes.items():
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"TimedPath.{name}: shape {np.shape(getattr(self, name))}, expected {shape}")
        if len(self.node_ids) != m:
            raise ValueError(f"TimedPath.node_ids: {len(self.node_ids)} ids for {m} vertices")

    # ------------------------------------------------------------------ derived
    @property
    def lengths_m(self) -> np.ndarray:
        """Length of each piece [m]."""
        return np.linalg.norm(np.diff(self.xy, axis=0), axis=1)

    @property
    def length_m(self) -> float:
        return float(self.lengths_m.sum())

    @property
    def arrival_s(self) -> np.ndarray:
        """Arrival time at each vertex when flown as described (holds + piece durations) [s]."""
        steps = self.hold_s[:-1] + self.durations_s
        return np.concatenate([[0.0], np.cumsum(steps)])

    @property
    def flight_time_s(self) -> float:
        """Time from the first vertex until the hold at the last one ends, holds included [s] (the plan's
        ``time_s``)."""
        return float(self.arrival_s[-1] + self.hold_s[-1]) if len(self.xy) else 0.0

    @property
    def route_vertex_indices(self) -> np.ndarray:
        """Indices of the vertices that are route nodes, in order."""
        return np.array([k for k, n in enumerate(self.node_ids) if n is not None], dtype=int)

    @property
    def n_legs(self) -> int:
        return len(self.route_vertex_indices) - 1

    def leg_times_s(self) -> np.ndarray:
        """Time of each leg: the hold at its first node plus its flight time, interior holds included [s]."""
        arr = self.arrival_s
        r = self.route_vertex_indices
        return arr[r[1:]] - arr[r[:-1]]

    def planned_leg_times_s(self) -> np.ndarray:
        r = self.route_vertex_indices
        return self.planned_arrival_s[r[1:]] - self.planned_arrival_s[r[:-1]]

    def speed_change_indices(self) -> np.ndarray:
        """Pieces where the speed differs from the previous piece's (piece 0 always counts)."""
        s = self.speed_mps
        if len(s) == 0:
            return np.zeros(0, dtype=int)
        return np.concatenate([[0], np.nonzero(s[1:] != s[:-1])[0] + 1]).astype(int)
