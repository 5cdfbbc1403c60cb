"""The vehicle: how a real multirotor under a real autopilot flies a mission (DESIGN.md, "The vehicle").

``profile``: the limits (autopilot parameters, the speed the airframe holds).  ``navigation``: from a mission item
list and a profile, the track and timing the vehicle flies, fitted to ArduCopter 4.5.6 (``ardupilot-sitl/``).
Pure numpy; no MAVLink, no cvxpy (the mock imports it).
"""
from .profile import CALIBRATION_VEHICLE, STOCK_ARDUCOPTER, ProfileError, VehicleProfile, hold_speed_for_angle

__all__ = ["CALIBRATION_VEHICLE", "STOCK_ARDUCOPTER", "ProfileError", "VehicleProfile", "hold_speed_for_angle"]
