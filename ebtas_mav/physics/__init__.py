"""Pure, vectorised physical models (numpy in, numpy out), each citing its equation.

Import these submodules directly; they depend only on numpy, scipy and :mod:`ebtas_mav.params`, so the mock
vehicle can use them without loading the optimiser.
"""
from .channel import best_gbs_rate, distance_to_gbs, elevation_deg, los_probability, rate_per_gbs
from .computing import computing_energy, computing_power, transmission_energy
from .propulsion import (hover_power, max_endurance_speed, max_range_speed, min_energy_per_metre,
                         propulsion_power, straight_flight_energy)

__all__ = [
    "best_gbs_rate", "distance_to_gbs", "elevation_deg", "los_probability", "rate_per_gbs",
    "computing_energy", "computing_power", "transmission_energy",
    "hover_power", "max_endurance_speed", "max_range_speed", "min_energy_per_metre", "propulsion_power",
    "straight_flight_energy",
]
