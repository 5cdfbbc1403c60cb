"""The mock vehicle's simulated clock, run in lockstep with the work the vehicle gets done.

A mock asked for a speed-up of ``s`` runs ``s`` simulated seconds per wall second while the machine keeps up.
When it cannot (four vehicles in one Python process on a loaded 2-core machine), a clock tied to the wall would
owe the simulation more and more steps and the vehicle would catch up in bursts, silent on its link meanwhile.
ArduPilot's SITL and PX4's SIH in lockstep do the opposite: the simulation is the clock, and it simply runs
slower.  :class:`LockstepClock` does that: the vehicle never owes the wall clock more than ``max_lag_s`` wall
seconds of simulation; beyond that the clock slips (its anchor moves forward) and the lost time is not caught up.
It also measures the speed-up achieved, which is what a flight report states.
"""
from __future__ import annotations

#: Wall seconds of simulation a vehicle may fall behind its asked speed-up and still catch up; beyond it the
#: simulated clock slips instead (a short hiccup, e.g. a garbage collection, is caught up; a machine too slow for
#: the speed-up makes the simulation run slower).
MAX_LAG_WALL_S = 0.1


class LockstepClock:
    """Where the simulation should stand at a wall time, for a vehicle stepping its world in fixed steps.

    ``speedup``: simulated seconds per wall second asked for.  :meth:`start` anchors simulated time 0 at a wall
    time; :meth:`target` is the simulated time the vehicle should have reached at ``wall_now`` (and moves the
    anchor when the vehicle is more than ``max_lag_s`` behind); :meth:`wall_at` is the wall time at which a
    simulated time falls due (how long the vehicle may wait for input).
    """

    def __init__(self, speedup: float, max_lag_s: float = MAX_LAG_WALL_S):
        if not speedup > 0:
            raise ValueError(f"speedup: must be > 0, got {speedup!r}")
        if not max_lag_s >= 0:
            raise ValueError(f"max_lag_s: must be >= 0, got {max_lag_s!r}")
        self.speedup = float(speedup)
        self.max_lag_s = float(max_lag_s)
        self.started_at: float | None = None  #: wall time of simulated time 0
        self._anchor = 0.0                    #: wall time of simulated time 0 after the slips
        self.slipped_s = 0.0                  #: wall seconds the clock has given up on so far

    def start(self, wall_now: float) -> None:
        self.started_at = self._anchor = float(wall_now)
        self.slipped_s = 0.0

    def target(self, wall_now: float, sim_time: float) -> float:
        """The simulated time due at ``wall_now``; slips the clock when ``sim_time`` lags more than the limit."""
        due = (wall_now - self._anchor) * self.speedup
        allowed = self.max_lag_s * self.speedup
        if due - sim_time > allowed:
            slip = (due - sim_time - allowed) / self.speedup
            self._anchor += slip
            self.slipped_s += slip
            due = sim_time + allowed
        return due

    def wall_at(self, sim_time: float) -> float:
        """The wall time at which ``sim_time`` falls due (with the slips so far)."""
        return self._anchor + sim_time / self.speedup

    def achieved(self, wall_now: float, sim_time: float) -> float:
        """Simulated seconds per wall second since :meth:`start` (the asked speed-up before any time passed)."""
        if self.started_at is None or wall_now <= self.started_at:
            return self.speedup
        return sim_time / (wall_now - self.started_at)
