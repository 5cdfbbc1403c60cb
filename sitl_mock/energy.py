"""Energy accounting of the mock vehicle and the names of every project-specific telemetry value.

Power drawn from the battery while airborne (MODEL.md, "Propulsion" and "Computing"):

``P = P_prop(|v_h|) + W * max(v_up, 0) + P_tx * [transmitting] + kappa_U (C_U r)^3``

* ``P_prop`` is eq. 7 (:func:`ebtas_mav.physics.propulsion.propulsion_power`) at the horizontal speed flown.
* Climb term: lifting the weight ``W`` (``SystemParams.uav_weight_newtons``, Zeng 2019's 20 N) at ``v_up`` costs
  ``W v_up`` on top of the level-flight power (ideal rotor, the rate of potential energy).  Descending recovers
  nothing: the rotors still carry the weight, so a descent costs ``P_prop`` alone.
* Transmission ``P_tx = SystemParams.tx_power_w`` during the airtime, computing ``kappa_U f^3`` at the on-board rate
  used (eq. 5); both come from the data model, only with a scenario.
* On the ground (disarmed or armed and idle) the vehicle draws nothing.

Each step integrates with the midpoint rule at the step's mean speeds (exact for constant speed).  Battery
figures follow: ``energy_consumed`` [hJ], ``current_consumed`` [mAh] at the nominal voltage, ``battery_remaining``
[%] of the capacity — the vehicle profile's ``battery_wh`` (:func:`profile_battery`).
"""
from __future__ import annotations

from dataclasses import dataclass

from ebtas_mav.params import SystemParams
from ebtas_mav.physics.propulsion import flight_power

#: NAMED_VALUE_FLOAT names the vehicle streams (at most 10 characters each) and what they carry.  The GCS side
#: (fly report) reads values by these names; energies are exact float totals in J (no hJ rounding).
NAMED_VALUES: dict[str, str] = {
    "E_flight": "propulsion energy since boot, eq. 7 plus the climb term [J]",
    "E_tx": "transmission energy since boot, P * airtime [J]",
    "E_comp": "on-board computing energy since boot, kappa_U f^3 [J]",
    "E_total": "E_flight + E_tx + E_comp [J] (what BATTERY_STATUS.energy_consumed rounds to hJ)",
    "E_mission": "all energy spent inside the mission window [J]: from reaching the TAKEOFF altitude to reaching "
                 "the last NAV_WAYPOINT (the planned part; take-off climb and landing excluded)",
    "E_msn_fly": "propulsion part of E_mission [J]",
    "T_mission": "duration of the mission window so far [s of simulated time]",
    "link_mbps": "rate to the best GBS at the actual position, eq. 3 [Mbit/s] (what offloading uses)",
    "gbs_id": "index (0-based, scenario order) of that best (serving) GBS; -1 if the scenario has none",
    "bits_wait": "captured data not yet processed, on board or queued at a GBS [Mbit]",
    "proc_mbit": "cumulative data processed, on board plus at GBSs [Mbit]",
    "leg_idx": "event at each cruise-point (or final waypoint) arrival: index of the previous cruise point",
    "leg_proc": "event, right after leg_idx: Mbit of that point's data processed by this arrival",
    "leg_q": "event, right after leg_proc: that point's data volume Q [Mbit]",
}

#: Names of the periodic values (the leg_* ones are events).
PERIODIC_VALUES = ("E_flight", "E_tx", "E_comp", "E_total", "E_mission", "E_msn_fly", "T_mission")
DATA_VALUES = ("link_mbps", "gbs_id", "bits_wait", "proc_mbit")
LEG_EVENT_VALUES = ("leg_idx", "leg_proc", "leg_q")

assert all(len(name) <= 10 for name in NAMED_VALUES)


@dataclass(frozen=True)
class Battery:
    """Battery description: usable capacity [J] and the nominal voltage used for currents and mAh [V]."""

    capacity_j: float = 360_000.0     #: 100 Wh, enough for the paper's missions (about 110-250 kJ per UAV)
    nominal_voltage_v: float = 22.2   #: 6S Li-ion nominal

    def __post_init__(self) -> None:
        if not self.capacity_j > 0 or not self.nominal_voltage_v > 0:
            raise ValueError(f"battery: capacity_j and nominal_voltage_v must be > 0, got {self!r}")


def profile_battery(profile, capacity_j: float | None = None, nominal_voltage_v: float = 22.2) -> Battery:
    """The battery of a mock flying ``profile``: ``capacity_j`` if given, else the profile's usable energy
    (``battery_wh`` x 3600 J), else :class:`Battery`'s default."""
    if capacity_j is None:
        capacity_j = float(profile.battery_j) if profile is not None else Battery().capacity_j
    return Battery(capacity_j, nominal_voltage_v)


class EnergyMeter:
    """Integrates the power of the module docstring and keeps the mission-window totals."""

    def __init__(self, params: SystemParams, battery: Battery):
        self.params = params
        self.battery = battery
        self.e_flight = 0.0
        self.e_tx = 0.0
        self.e_comp = 0.0
        self.mission_open = False
        self.e_mission = 0.0
        self.e_mission_flight = 0.0
        self.t_mission = 0.0
        self.last_power_w = 0.0

    @property
    def e_total(self) -> float:
        return self.e_flight + self.e_tx + self.e_comp

    def flight_power(self, h_speed: float, v_up: float) -> float:
        """Propulsion power [W]: eq. 7 at the horizontal speed plus ``W * max(v_up, 0)``."""
        return float(flight_power(h_speed, v_up, self.params))

    def add_step(self, dt: float, airborne: bool, h_speed: float, v_up: float,
                 e_tx: float = 0.0, e_comp: float = 0.0) -> None:
        """Account one simulation step of length ``dt`` at the step's mean speeds, plus data-model energies."""
        e_fl = self.flight_power(h_speed, v_up) * dt if airborne else 0.0
        self.e_flight += e_fl
        self.e_tx += e_tx
        self.e_comp += e_comp
        self.last_power_w = (e_fl + e_tx + e_comp) / dt
        if self.mission_open:
            self.e_mission += e_fl + e_tx + e_comp
            self.e_mission_flight += e_fl
            self.t_mission += dt

    # --------------------------------------------------------------- battery figures
    @property
    def energy_consumed_hj(self) -> int:
        return int(round(self.e_total / 100.0))

    @property
    def current_consumed_mah(self) -> int:
        return int(round(self.e_total / self.battery.nominal_voltage_v / 3.6))

    @property
    def remaining_fraction(self) -> float:
        return max(0.0, 1.0 - self.e_total / self.battery.capacity_j)

    @property
    def battery_remaining_pct(self) -> int:
        return int(round(100.0 * self.remaining_fraction))

    @property
    def time_remaining_s(self) -> int:
        """Remaining energy at the present power draw [s]; 0 when not drawing."""
        if self.last_power_w <= 0:
            return 0
        return int(min(self.remaining_fraction * self.battery.capacity_j / self.last_power_w, 2 ** 31 - 1))

    @property
    def current_a(self) -> float:
        return self.last_power_w / self.battery.nominal_voltage_v

    def named_values(self) -> dict[str, float]:
        return {"E_flight": self.e_flight, "E_tx": self.e_tx, "E_comp": self.e_comp, "E_total": self.e_total,
                "E_mission": self.e_mission, "E_msn_fly": self.e_mission_flight, "T_mission": self.t_mission}
