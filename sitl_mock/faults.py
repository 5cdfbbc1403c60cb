"""Seeded link faults: packet loss, latency, duplicates and a link cut window (DESIGN.md: the fault injector sits
on the link, between the MAVLink services and the socket).

Every decision draws from one :class:`random.Random` seeded per link and direction, so a run with the same message
sequence drops the same packets.  Faults act on whole MAVLink frames (one frame per UDP datagram or TCP write).
"""
from __future__ import annotations

import heapq
import random
from dataclasses import dataclass


@dataclass(frozen=True)
class FaultConfig:
    """What the link does to frames, each direction alike.

    ``loss`` and ``duplicate`` are probabilities per frame; ``latency_s`` delays every frame by that many wall-clock
    seconds (frames keep their order); ``link_cut`` is a window ``(start_s, end_s)`` of *simulated* time since the
    vehicle booted (MAVLink ``time_boot_ms``) during which nothing passes in either direction.
    """

    loss: float = 0.0
    latency_s: float = 0.0
    duplicate: float = 0.0
    link_cut: tuple[float, float] | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate"):
            value = getattr(self, name)
            if not 0.0 <= value < 1.0:
                raise ValueError(f"fault {name}: a probability in [0, 1) is needed, got {value!r}")
        if self.latency_s < 0:
            raise ValueError(f"fault latency_s: must be >= 0, got {self.latency_s!r}")
        if self.link_cut is not None:
            start, end = self.link_cut
            if not end > start >= 0:
                raise ValueError(f"fault link_cut: need 0 <= start < end, got {self.link_cut!r}")

    @property
    def active(self) -> bool:
        return bool(self.loss or self.latency_s or self.duplicate or self.link_cut)


@dataclass
class FaultCounters:
    """How many frames each fault touched (per direction)."""

    passed: int = 0
    dropped: int = 0
    duplicated: int = 0
    cut: int = 0


class FaultInjector:
    """One direction of a faulty link.

    :meth:`submit` takes a frame and returns nothing; :meth:`due` returns the frames whose delivery time has come,
    in order (a duplicate follows its original).  With no faults configured frames pass straight through.
    """

    def __init__(self, config: FaultConfig, stream: int):
        self.config = config
        self.rng = random.Random(config.seed * 1_000_003 + stream)
        self.counters = FaultCounters()
        self._queue: list[tuple[float, int, object]] = []
        self._order = 0

    def in_cut(self, sim_time_s: float) -> bool:
        cut = self.config.link_cut
        return cut is not None and cut[0] <= sim_time_s < cut[1]

    def submit(self, frame: object, wall_now: float, sim_time_s: float) -> list[object]:
        """Apply loss, cut and duplication; return the frames to deliver now (latency 0) or queue them."""
        cfg = self.config
        if self.in_cut(sim_time_s):
            self.counters.cut += 1
            return []
        if cfg.loss and self.rng.random() < cfg.loss:
            self.counters.dropped += 1
            return []
        copies = [frame]
        if cfg.duplicate and self.rng.random() < cfg.duplicate:
            self.counters.duplicated += 1
            copies.append(frame)
        self.counters.passed += 1
        if not cfg.latency_s:
            return copies
        for c in copies:
            heapq.heappush(self._queue, (wall_now + cfg.latency_s, self._order, c))
            self._order += 1
        return []

    def due(self, wall_now: float) -> list[object]:
        out = []
        while self._queue and self._queue[0][0] <= wall_now:
            out.append(heapq.heappop(self._queue)[2])
        return out

    def next_due(self) -> float | None:
        return self._queue[0][0] if self._queue else None
