"""The patrol data the vehicle carries (only with a scenario): capture, on-board computing, offloading.

MODEL.md, "Computing" and "Channel":

* Reaching a NAV_WAYPOINT that lies on a cruise point (within the acceptance radius + 1 m, positions in the
  scenario's east/north frame) captures that point's ``Q`` bits, once per point.
* Every step of ``dt`` the UAV processes waiting bits on board at up to ``f_U / C_U`` (eq. 5; computing energy
  ``kappa_U C_U^3 I^3 / dt^2``) and transmits the rest to the best GBS at the actual position at the eq. 3 rate
  (TDMA, one GBS at a time; energy ``P * airtime``).  The channel uses the model's fixed altitude ``H_U``.
* Each GBS processes what it has received at up to ``f_g / C_U`` with its own FIFO backlog.  It works on bits
  received in earlier steps only, so processed never exceeds received (causality, eq. 4).
* Data is processed oldest point first (FIFO on the UAV and at every GBS), so each point's progress is known.
* Latency rule: when the next cruise point (or the final waypoint) is reached, the previous point's data should be
  processed; :meth:`DataModel.leg_report` says how much was, and the vehicle warns when some is still waiting.

The greedy policy (full on-board rate plus full-rate offload whenever data waits) is what the vehicle *does*, not
the plan's DVFS optimum; it processes at least as fast as any plan that flies the same path.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from ebtas_mav.params import SystemParams
from ebtas_mav.physics.channel import best_gbs_rate
from ebtas_mav.physics.computing import computing_energy, transmission_energy

#: Data left below this many bits counts as fully processed (float round-off of the per-step sums).
BITS_TOLERANCE = 1e-3


@dataclass(frozen=True)
class StepResult:
    """What one data step cost and did."""

    e_tx: float = 0.0            #: transmission energy [J]
    e_comp: float = 0.0          #: computing energy [J]
    rate_bps: float = 0.0        #: offload rate used [bit/s] (0 when not transmitting)
    gbs: int = -1                #: serving GBS index, -1 when not transmitting


@dataclass(frozen=True)
class LegReport:
    """The previous cruise point's data at the arrival that closes its leg."""

    point_index: int
    point_id: str
    q_bits: float
    processed_bits: float
    arrived_at: str

    @property
    def waiting_bits(self) -> float:
        return max(0.0, self.q_bits - self.processed_bits)

    @property
    def complete(self) -> bool:
        return self.waiting_bits <= BITS_TOLERANCE


class DataModel:
    """Bits captured, held, queued at GBSs and processed, per cruise point of one scenario."""

    def __init__(self, point_xy: np.ndarray, q_bits: np.ndarray, gbs_xy: np.ndarray, params: SystemParams,
                 point_ids: tuple[str, ...] | None = None):
        self.point_xy = np.asarray(point_xy, dtype=float).reshape(-1, 2)
        self.q_bits = np.asarray(q_bits, dtype=float)
        self.gbs_xy = np.asarray(gbs_xy, dtype=float).reshape(-1, 2)
        self.params = params
        self.point_ids = point_ids or tuple(str(i) for i in range(len(self.q_bits)))
        k = len(self.q_bits)
        self.captured = np.zeros(k, dtype=bool)
        self.processed = np.zeros(k)          #: bits of each point processed (on board + GBSs)
        self.processed_on_board = 0.0
        self.processed_at_gbs = 0.0
        self.offloaded = 0.0
        self._held: deque[list] = deque()     #: [point index, bits] on the UAV, oldest first
        self._gbs_queue: list[deque[list]] = [deque() for _ in range(len(self.gbs_xy))]
        self._last_point: int | None = None
        self.last_step = StepResult()

    # --------------------------------------------------------------- queries
    @property
    def bits_on_board(self) -> float:
        return float(sum(b for _, b in self._held))

    @property
    def bits_waiting(self) -> float:
        """Captured and not yet processed, on the UAV or at a GBS [bit]."""
        return float(self.q_bits[self.captured].sum() - self.processed[self.captured].sum())

    @property
    def bits_processed(self) -> float:
        return float(self.processed.sum())

    def channel(self, east: float, north: float) -> tuple[float, int]:
        """Best-GBS rate [bit/s] and its index at ``(east, north)`` (eq. 3, TDMA); ``(0, -1)`` without GBSs."""
        if not len(self.gbs_xy):
            return 0.0, -1
        r, g = best_gbs_rate(np.array([east, north]), self.gbs_xy, self.params)
        return float(r), int(g)

    def match_point(self, east: float, north: float, radius_m: float) -> int | None:
        """The cruise point within ``radius_m + 1`` m of ``(east, north)``, nearest first; ``None`` if none."""
        if not len(self.point_xy):
            return None
        d = np.hypot(self.point_xy[:, 0] - east, self.point_xy[:, 1] - north)
        i = int(np.argmin(d))
        return i if d[i] <= radius_m + 1.0 else None

    # --------------------------------------------------------------- events
    def arrive(self, point: int | None, label: str) -> LegReport | None:
        """Arrival at cruise point ``point`` (or, with ``None``, at the final waypoint).

        Returns the report of the previous point's leg (``None`` if there was none) and captures the new point's
        data unless it was captured before.
        """
        report = None
        if self._last_point is not None and point != self._last_point:
            k = self._last_point
            report = LegReport(k, self.point_ids[k], float(self.q_bits[k]), float(self.processed[k]), label)
        if point is not None and not self.captured[point]:
            self.captured[point] = True
            if self.q_bits[point] > 0:
                self._held.append([point, float(self.q_bits[point])])
            self._last_point = point
        elif point is None:
            self._last_point = None
        return report

    # --------------------------------------------------------------- time step
    def step(self, dt: float, east: float, north: float) -> StepResult:
        """Advance the data by ``dt`` seconds with the UAV at ``(east, north)``."""
        p = self.params
        # GBSs first: they work on bits received in earlier steps (causality).
        gbs_budget = p.gbs_bits_per_s_max * dt
        for queue in self._gbs_queue:
            self.processed_at_gbs += self._consume(queue, gbs_budget)
        if not self._held:
            self.last_step = StepResult()
            return self.last_step
        on_board = self._consume(self._held, p.uav_bits_per_s_max * dt)
        self.processed_on_board += on_board
        e_comp = float(computing_energy(on_board, dt, p))
        e_tx, rate, gbs = 0.0, 0.0, -1
        if self._held and len(self.gbs_xy):
            r, g = best_gbs_rate(np.array([east, north]), self.gbs_xy, p)
            rate, gbs = float(r), int(g)
            if rate > 0:
                sent = self._move(self._held, self._gbs_queue[gbs], rate * dt)
                self.offloaded += sent
                e_tx = float(transmission_energy(sent / rate, p))
        self.last_step = StepResult(e_tx, e_comp, rate if e_tx else 0.0, gbs if e_tx else -1)
        return self.last_step

    def _consume(self, queue: deque, budget: float) -> float:
        """Process up to ``budget`` bits from the front of ``queue``, crediting each point."""
        done = 0.0
        while queue and budget > 0:
            item = queue[0]
            take = min(item[1], budget)
            item[1] -= take
            budget -= take
            done += take
            self.processed[item[0]] += take
            if item[1] <= BITS_TOLERANCE:
                self.processed[item[0]] += item[1]
                queue.popleft()
        return done

    @staticmethod
    def _move(source: deque, target: deque, budget: float) -> float:
        """Move up to ``budget`` bits from the front of ``source`` to the back of ``target``."""
        moved = 0.0
        while source and budget > 0:
            item = source[0]
            take = min(item[1], budget)
            item[1] -= take
            budget -= take
            moved += take
            if target and target[-1][0] == item[0]:
                target[-1][1] += take
            else:
                target.append([item[0], take])
            if item[1] <= BITS_TOLERANCE:
                if item[1] > 0:
                    target[-1][1] += item[1]
                    moved += item[1]
                source.popleft()
        return moved
