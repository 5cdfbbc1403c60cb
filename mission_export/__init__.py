"""Mission export: a fleet plan (``plan.json``) becomes MAVLink missions and map files.

Pipeline (DESIGN.md): :mod:`.timing` turns each UAV's optimised path into a timed, simplified path;
:mod:`.items` turns that into MAVLink mission items; :mod:`.qgc_wpl` and :mod:`.qgc_plan` write and read the
QGroundControl file formats; :mod:`.track_files` writes the timed path as CSV / GeoJSON; :mod:`.export` composes
them (``build_missions``, ``export_plan``).

Kept light on purpose: importing this package loads neither pymavlink nor mavsdk.
"""
