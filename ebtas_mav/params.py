"""Every constant of the system model (``shared/MODEL.md``) in one place.

Nothing else in the project holds these literals: physics functions, the optimiser, the mock vehicle and the
exporter all take a :class:`SystemParams`.  Values are SI unless the field name carries the unit
(``_db``, ``_dbm``).  A scenario file may override any field by name (``[params]`` table).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields, replace
from typing import Any, Mapping

from .errors import ScenarioError

#: Line-of-sight curve presets in the paper's form (eq. 3): ``(chi1, chi2)``; ``chi3 = 0``, ``chi4 = 1``.
#: Derived from Al-Hourani's (a, b) as ``chi1 = -(a*b + ln a)``, ``chi2 = b`` (MODEL.md, "Channel").
CHANNEL_PRESETS: dict[str, tuple[float, float]] = {
    "suburban": (-3.684, 0.43),
    "urban": (-3.800, 0.16),
    "dense-urban": (-3.820, 0.11),
}


@dataclass(frozen=True)
class SystemParams:
    """The physical and planning constants, defaults from MODEL.md.

    Geometry: ``h_uav_m`` (H_U, 100 m) and ``h_gbs_m`` (H_G, 25 m) follow ref27, not the paper's swapped Table III.
    """

    # --- geometry ---
    h_uav_m: float = 100.0          #: UAV flight altitude above ground H_U [m]
    h_gbs_m: float = 25.0           #: GBS antenna height H_G [m]
    # --- channel, paper eq. 3 ---
    bandwidth_hz: float = 1.0e6     #: B [Hz]
    beta0_db: float = -50.0         #: channel power gain at 1 m [dB]
    noise_dbm: float = -100.0       #: receiver noise power sigma^2 [dBm]
    tx_power_w: float = 0.1         #: UAV transmit power P [W]
    path_loss_exp: float = 2.2      #: alpha (ref27)
    snr_gap_db: float = 0.0         #: Lambda, SNR gap [dB] (assumed)
    chi1: float = -3.684            #: LoS curve offset (suburban preset)
    chi2: float = 0.43              #: LoS curve slope [1/deg]
    chi3: float = 0.0
    chi4: float = 1.0
    # --- computing, eqs. 4-6 ---
    cycles_per_bit: float = 1000.0  #: C_U [cycles/bit]
    f_uav_max_hz: float = 0.8e9     #: UAV CPU frequency cap f_U [Hz]
    f_gbs_max_hz: float = 8.0e9     #: GBS CPU frequency cap f_g [Hz]
    kappa_uav: float = 1e-27        #: effective capacitance of the UAV CPU
    # --- propulsion, eq. 7 (Zeng 2019) ---
    p0_w: float = 79.8              #: blade profile power in hover P0 [W]
    pi_w: float = 88.6              #: induced power in hover Pi [W]
    v0_mps: float = 4.0             #: mean rotor induced velocity in hover [m/s]
    d0: float = 0.6                 #: fuselage drag ratio
    rho_kgm3: float = 1.2           #: air density [kg/m^3]
    solidity: float = 0.05          #: rotor solidity s
    rotor_area_m2: float = 0.5      #: rotor disc area A [m^2]
    u_tip_mps: float = 120.0        #: blade tip speed [m/s]
    v_max_mps: float = 20.0         #: speed limit V_max [m/s] (ArduCopter's WPNAV_SPEED maximum)
    uav_weight_newtons: float = 20.0  #: aircraft weight W [N] (Zeng 2019); climb power W*v_z of the mock vehicle
    # --- fleet objective P0 ---
    phi_time_weight: float = 0.0    #: phi, weight of T_i in P0 [J/s]
    lambda_balance: float = 1.0     #: lambda, weight of |T_i - T_avg| in P0 [J/s]
    # --- task assignment (Algorithm 1) ---
    weight_psi: float = 1.0         #: psi, weight of the D difference in P1
    weight_v: float = 1.0           #: v, weight of the Q difference in P1
    weight_w: float = 1.0           #: w, weight of the R difference in P1
    weight_m: float = 1.0           #: m, weight of the volume variance in the modified distance (eq. 17)
    weight_n: float = 1.0           #: n, weight of the rate variance in the modified distance (eq. 17)
    neighbour_d_factor: float = 2.0  #: D feature: half side of the search square d = factor * L / sqrt(K)
    # --- trajectory discretisation ---
    delta_max_m: float = 20.0       #: largest slot length Delta_max [m]
    gbs_per_slot: int = 3           #: GBSs considered per slot (nearest ones)

    # ---------------------------------------------------------------- derived quantities
    @property
    def gamma(self) -> float:
        """``gamma = beta0 / (sigma^2 * Lambda)`` as a linear ratio [1/W] (eq. 3)."""
        beta0 = 10 ** (self.beta0_db / 10)
        sigma2_w = 10 ** ((self.noise_dbm - 30) / 10)
        gap = 10 ** (self.snr_gap_db / 10)
        return beta0 / (sigma2_w * gap)

    @property
    def uav_bits_per_s_max(self) -> float:
        """Largest on-board processing rate ``f_U / C_U`` [bit/s]."""
        return self.f_uav_max_hz / self.cycles_per_bit

    @property
    def gbs_bits_per_s_max(self) -> float:
        """Largest processing rate of one GBS ``f_g / C_U`` [bit/s]."""
        return self.f_gbs_max_hz / self.cycles_per_bit

    @property
    def dh_m(self) -> float:
        """Height difference ``H_U - H_G`` [m]."""
        return self.h_uav_m - self.h_gbs_m

    # ---------------------------------------------------------------- construction
    @classmethod
    def with_channel(cls, preset: str, **overrides: Any) -> "SystemParams":
        """Parameters with the line-of-sight curve of a named preset (``suburban``, ``urban``, ``dense-urban``)."""
        if preset not in CHANNEL_PRESETS:
            raise ScenarioError(f"unknown channel preset {preset!r}; choose one of {', '.join(CHANNEL_PRESETS)}")
        chi1, chi2 = CHANNEL_PRESETS[preset]
        return cls(chi1=chi1, chi2=chi2, **overrides)

    @classmethod
    def from_overrides(cls, overrides: Mapping[str, Any], where: str = "params") -> "SystemParams":
        """Build from a mapping of field overrides, validating names, types and finiteness.

        ``channel_preset`` may name a preset; explicit ``chi1``/``chi2`` still win over it.
        """
        data = dict(overrides)
        base: dict[str, Any] = {}
        preset = data.pop("channel_preset", None)
        if preset is not None:
            if preset not in CHANNEL_PRESETS:
                raise ScenarioError(f"{where}.channel_preset: unknown preset {preset!r} "
                                    f"(choose {', '.join(CHANNEL_PRESETS)})")
            base["chi1"], base["chi2"] = CHANNEL_PRESETS[preset]
        known = {f.name: f for f in fields(cls)}
        for key, value in data.items():
            if key not in known:
                raise ScenarioError(f"{where}.{key}: unknown parameter (value {value!r})")
            want_int = known[key].type in ("int", int)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ScenarioError(f"{where}.{key}: expected a number, got {value!r}")
            if not math.isfinite(float(value)):
                raise ScenarioError(f"{where}.{key}: must be finite, got {value!r}")
            if want_int:
                if float(value) != int(value) or int(value) < 1:
                    raise ScenarioError(f"{where}.{key}: expected a positive integer, got {value!r}")
                value = int(value)
            base[key] = value
        params = cls(**base)
        params.validate(where)
        return params

    def validate(self, where: str = "params") -> None:
        """Reject physically meaningless values with a message naming the field."""
        positive = ["h_uav_m", "bandwidth_hz", "tx_power_w", "path_loss_exp", "cycles_per_bit", "f_uav_max_hz",
                    "f_gbs_max_hz", "kappa_uav", "p0_w", "pi_w", "v0_mps", "rho_kgm3", "u_tip_mps", "v_max_mps",
                    "delta_max_m", "uav_weight_newtons"]
        non_negative = ["h_gbs_m", "d0", "solidity", "rotor_area_m2", "phi_time_weight", "lambda_balance",
                        "weight_psi", "weight_v", "weight_w", "weight_m", "weight_n", "chi3", "chi4"]
        for name in positive:
            if not getattr(self, name) > 0:
                raise ScenarioError(f"{where}.{name}: must be > 0, got {getattr(self, name)!r}")
        for name in non_negative:
            if not getattr(self, name) >= 0:
                raise ScenarioError(f"{where}.{name}: must be >= 0, got {getattr(self, name)!r}")
        if self.h_uav_m <= self.h_gbs_m:
            raise ScenarioError(f"{where}.h_uav_m: the UAV must fly above the GBS antennas "
                                f"(h_uav_m={self.h_uav_m}, h_gbs_m={self.h_gbs_m})")

    def overrides(self) -> dict[str, Any]:
        """The fields that differ from the defaults (what a scenario file needs to store)."""
        default = SystemParams()
        return {f.name: getattr(self, f.name) for f in fields(self)
                if getattr(self, f.name) != getattr(default, f.name)}

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> "SystemParams":
        return replace(self, **changes)


DEFAULT_PARAMS = SystemParams()
