"""The MAVLink numbers a mission is written in (MAVLink common.xml; MAVLINK.md): ``MAV_CMD`` ids of the commands
the exporter writes and the navigation model, the timing and the mock fly, and the ``MAV_FRAME`` ids of their
positions.  One table for the whole project; the model layer keeps it so that none of its users needs pymavlink.
"""

# MAV_CMD ids
NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TURNS = 18
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_SPLINE_WAYPOINT = 82
NAV_DELAY = 93
CONDITION_DELAY = 112
DO_JUMP = 177
DO_CHANGE_SPEED = 178

# MAV_FRAME ids
FRAME_GLOBAL = 0
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
FRAME_GLOBAL_TERRAIN_ALT = 10
FRAME_GLOBAL_TERRAIN_ALT_INT = 11

#: Frames whose x/y are latitude/longitude.
GLOBAL_FRAMES = frozenset({FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT,
                           FRAME_GLOBAL_TERRAIN_ALT, FRAME_GLOBAL_TERRAIN_ALT_INT})
#: Global frames whose altitude is above home (the others, 0 and 5, are above mean sea level; terrain is flat here).
RELATIVE_ALT_FRAMES = frozenset({FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL_TERRAIN_ALT,
                                 FRAME_GLOBAL_TERRAIN_ALT_INT})
#: Waypoints the vehicle passes through or stops at (the legs of a mission).
WAYPOINT_COMMANDS = frozenset({NAV_WAYPOINT, NAV_SPLINE_WAYPOINT})
