"""The ground-station client: one module per MAVLink microservice over one connection (as MAVSDK has one plugin
per microservice over one ``System``).

* :mod:`.connection` — addresses, the socket, reader and heartbeat threads, the vehicle's identity;
* :mod:`.mission` — mission upload, download, verification by the autopilot's stored-field rules;
* :mod:`.fence` — the no-fly zones as the vehicle's fence list;
* :mod:`.params` — parameters: read, set, the pre-flight check against the plan's vehicle profile;
* :mod:`.commands` — arm, mission mode and start, stream rates;
* :mod:`.tlog` — every message of the vehicle to a ``.tlog``, and the recording relay MAVSDK talks through;
* :mod:`.patience` — how every exchange waits and resends;
* :mod:`.vehicle` — :class:`~mission_export.gcs.vehicle.VehicleLink`, the connection with its services;
* :mod:`.mavsdk_client` — the second, independent client on MAVSDK, with the same surface;
* :mod:`.flight` — flying a fleet at once with either client.
"""
