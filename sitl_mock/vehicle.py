"""The mock vehicle: one MAVLink link, the mission and command services, a point-mass autopilot, telemetry,
energy and data accounting (DESIGN.md, "sitl_mock").

One thread per vehicle runs :meth:`MockVehicle.run`.  Each pass answers what arrived first (mission, parameter
and command services never wait for the simulation), fires protocol timeouts and the wall-clocked heartbeat,
then advances the simulation in fixed steps of simulated time towards the :class:`~sitl_mock.clock.LockstepClock`'s
target for at most :data:`STEP_BUDGET_WALL_S` of wall time, sending the telemetry due on the way, and waits for
input until the next step falls due.  A vehicle that cannot keep the asked speed-up runs slower, as a lockstep
simulator does (:attr:`MockVehicle.achieved_speedup` says how fast it ran), instead of falling silent while it
catches up.  All state belongs to that thread; other threads only call :meth:`start`, :meth:`stop`,
:meth:`stall` and read properties.

Mission execution (``AUTO``), flavour-independent except that the ArduPilot flavour treats item 0 as home and
starts at item 1:

* ``NAV_TAKEOFF`` (22): climb vertically to its altitude (relative to home); reached at the altitude.  This opens
  the *mission window* of the energy meter (``E_mission``, ``T_mission``).
* ``DO_CHANGE_SPEED`` (178): the cruise speed becomes P2 (m/s, capped at ``params.v_max_mps``); reached at once.
* ``NAV_WAYPOINT`` (16): a straight leg at the cruise speed.  A waypoint with hold time P1 > 0, or followed by
  anything but another waypoint, is a stop (brake to 0 at the point, hold P1 s); otherwise it is passed through
  at ``min(this speed, next speed)`` once within the acceptance radius (P2, default the profile's ``WPNAV_RADIUS``).
  Reaching the last NAV_WAYPOINT of the mission closes the mission window.
* ``NAV_LOITER_TIME`` (19): fly there, stop, hold P1 s.  ``NAV_DELAY`` (93): hold P1 s where it is.
* ``NAV_RETURN_TO_LAUNCH`` (20): fly home at the current altitude, land.  ``NAV_LAND`` (21): fly to its
  position if it has one, descend, disarm on touch-down.
Each completed item is announced with ``MISSION_ITEM_REACHED``; ``MISSION_CURRENT`` follows every change.
"""
from __future__ import annotations

import math
import threading
from dataclasses import replace
import time

import numpy as np

from ebtas_mav.geodesy import enu_to_geodetic, geodetic_to_horizontal, horizontal_to_geodetic
from ebtas_mav.scenario import Origin
from ebtas_mav.vehicle.commands import (DO_CHANGE_SPEED, GLOBAL_FRAMES, NAV_DELAY, NAV_LAND, NAV_RETURN_TO_LAUNCH,
                                       NAV_SPLINE_WAYPOINT, NAV_TAKEOFF, NAV_WAYPOINT, RELATIVE_ALT_FRAMES,
                                       WAYPOINT_COMMANDS)

from ._mavlink import mavlink
from .commands import CommandService, ModeEncoding
from .config import DEFAULT_HOME, VehicleConfig
from .data_model import DataModel
from .energy import LEG_EVENT_VALUES, EnergyMeter, profile_battery
from .faults import FaultConfig
from .kinematics import Limits, PointMass
from .clock import LockstepClock
from .link import Link
from .mission_service import StoredItem, MissionService, ProtocolTimeouts
from .param_service import ParamService
from .telemetry import Telemetry

from ebtas_mav.vehicle import VehicleProfile
from ebtas_mav.vehicle.items import (NavItem, acceptance_radius_m, commanded_speed, hold_time_s, is_stop, is_waypoint,
                                     nav_items)
from ebtas_mav.vehicle.models import navigator

M = mavlink
#: Longest wall-clock wait of the loop between two looks at the socket [s].
MAX_WAIT_S = 0.02
#: Wall seconds of stepping in one loop pass before the vehicle looks at its socket again.
STEP_BUDGET_WALL_S = 0.01
#: Vertical tolerance of a pass-through waypoint [m] (at least this, or the acceptance radius).
ALT_TOLERANCE_M = 1.0



class MockVehicle:
    """A MAVLink vehicle on 127.0.0.1 that flies missions on a point-mass model.

    Usage::

        v = MockVehicle(VehicleConfig(system_id=1, port=14550, speedup=50)); v.start()
        ...  # a GCS connects with udpout:127.0.0.1:14550
        v.stop()

    or ``with MockVehicle(cfg) as v: ...``.  :attr:`address` is what a GCS connects to.
    """

    def __init__(self, config: VehicleConfig):
        self.config = config
        self.params = config.system_params
        self.modes = ModeEncoding(config.autopilot)
        self.initial_profile = (config.profile or getattr(config.scenario, "vehicle", None)
                                or VehicleProfile.for_autopilot(config.autopilot))
        profile = self.initial_profile
        self.limits = Limits(max_speed_mps=self.params.v_max_mps, accel_mps2=profile.accel_mps2,
                             climb_mps=profile.climb_mps, descent_mps=profile.descent_mps, dt_s=config.dt_s)
        self._setup_world(config)
        self.body = PointMass(self.limits, *self.home_en, 0.0)
        faults = FaultConfig(loss=config.loss, latency_s=config.latency_s, duplicate=config.duplicate,
                             link_cut=config.link_cut, seed=config.seed)
        self.link = Link(config.system_id, config.host, config.port, config.transport, config.gcs,
                         config.signing_key, faults)
        self.missions = MissionService(self.send, ProtocolTimeouts(config.mission_first_timeout_s,
                                                                config.mission_item_timeout_s,
                                                                config.mission_retries),
                                       on_change=self._mission_changed, on_set_current=self.set_current,
                                       flavour=config.autopilot, refuse_until_s=config.mission_refuse_until_s,
                                       home=lambda: self.home, clock=lambda: self.sim_time)
        self.energy = EnergyMeter(self.params, profile_battery(self.initial_profile, config.battery_capacity_j,
                                                               config.battery_voltage_v))
        named = self.initial_profile if self.initial_profile.autopilot == config.autopilot \
            else replace(self.initial_profile, autopilot=config.autopilot)  # PX4 answers with PX4's names
        self.params_service = ParamService(self.send, named,
                                           extra={"SYSID_THISMAV": float(config.system_id)})
        self.commands = CommandService(self)
        self.telemetry = Telemetry(self)
        # autopilot state
        self.sim_time = 0.0
        self.armed = False
        self.landed = True
        self.mode = "LOITER" if config.autopilot == "ardupilot" else "GUIDED"
        self.cruise_speed = self.initial_profile.default_speed_mps  # WPNAV_SPEED until a DO_CHANGE_SPEED
        if config.nav_model == "point-mass":
            self.cruise_speed = min(self.cruise_speed, self.limits.max_speed_mps)
        self.current_seq = 0
        self.mission_running = False
        self.mission_finished = False
        self.reached: list[int] = []          #: every MISSION_ITEM_REACHED seq sent, in order
        self.status_log: list[tuple[int, str]] = []  #: every STATUSTEXT sent (severity, text)
        self.leg_reports: list = []           #: data-model LegReports, in order
        self._phase: dict | None = None       #: state of the item being executed
        self._navigator = None  #: the flight of the mission by the navigation model
        self._hold_up = 0.0
        self._takeoff_target: float | None = None
        self._rtl_phase: str | None = None
        self._land_phase_xy: tuple[float, float] | None = None
        # threading
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.clock = LockstepClock(config.speedup)
        self._stall_s = 0.0  #: wall seconds the loop is to stand still at its next pass (:meth:`stall`)
        self.error: BaseException | None = None
        self.handler_errors: list[tuple[str, str]] = []  #: (message type, exception) a handler raised

    # ------------------------------------------------------------------ world and geodesy
    def _setup_world(self, config: VehicleConfig) -> None:
        scenario = config.scenario
        if scenario is not None:
            uav = scenario.uav(config.uav_id) if config.uav_id is not None else \
                scenario.uavs[(config.system_id - 1) % len(scenario.uavs)]
            self.uav = uav
            self.origin = scenario.origin
            self.home_en = (float(uav.start[0]), float(uav.start[1]))
            lat, lon = horizontal_to_geodetic(np.array([self.home_en]), self.origin)
            self.home = (float(lat[0]), float(lon[0]), self.origin.alt_m)
            self.data: DataModel | None = DataModel(scenario.point_xy, scenario.q_bits, scenario.gbs_xy,
                                                    self.params, scenario.point_ids)
        else:
            self.uav = None
            self.origin = Origin(*(config.home or DEFAULT_HOME))
            self.home_en = (0.0, 0.0)
            self.home = (self.origin.lat, self.origin.lon, self.origin.alt_m)
            self.data = None

    @property
    def home_amsl(self) -> float:
        return self.home[2]

    def lat_lon(self) -> tuple[float, float]:
        lat, lon, _ = enu_to_geodetic(self.body.east, self.body.north, 0.0, self.origin)
        return float(lat), float(lon)

    @property
    def alt_amsl(self) -> float:
        return self.home_amsl + self.body.up

    def item_en(self, item: StoredItem) -> tuple[float, float]:
        """East/north [m] of a global-frame item on the ground plane of the vehicle's frame (ebtas_mav.geodesy)."""
        (e, n), = geodetic_to_horizontal(item.lat_deg, item.lon_deg, self.origin)
        return float(e), float(n)

    def item_up(self, item: StoredItem) -> float:
        """Item altitude above home [m]: relative frames as they are, AMSL frames minus home."""
        return float(item.z) if item.frame in RELATIVE_ALT_FRAMES else float(item.z) - self.home_amsl

    @property
    def address(self) -> str:
        return self.link.address

    @property
    def battery_voltage_mv(self) -> float:
        return 1000.0 * self.config.battery_voltage_v * (0.85 + 0.15 * self.energy.remaining_fraction)

    # ------------------------------------------------------------------ thread
    def start(self) -> "MockVehicle":
        if self._thread is not None:
            raise RuntimeError(f"vehicle {self.config.system_id} already started")
        self.clock.start(time.monotonic())
        self._thread = threading.Thread(target=self._run_guarded, name=f"mock-vehicle-{self.config.system_id}",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stop answering and close the socket (a vehicle lost mid-mission)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout)
        self.link.close()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def __enter__(self) -> "MockVehicle":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _run_guarded(self) -> None:
        try:
            self.run()
        except BaseException as exc:  # noqa: BLE001 - kept for the owner to inspect; the thread must not vanish
            self.error = exc
            raise
        finally:
            self.link.close()

    def stall(self, wall_s: float) -> None:
        """Stand still for ``wall_s`` wall seconds from the loop's next pass: no answers, no simulation, no
        telemetry — a simulator the machine does not schedule.  Input waits in the socket meanwhile; afterwards
        the lockstep clock slips by the stall instead of catching it up."""
        if not wall_s >= 0:
            raise ValueError(f"stall: wall seconds >= 0, got {wall_s!r}")
        self._stall_s = float(wall_s)

    @property
    def achieved_speedup(self) -> float:
        """Simulated seconds per wall second since :meth:`start` (the asked speed-up while the machine keeps up)."""
        return self.clock.achieved(time.monotonic(), self.sim_time)

    def run(self) -> None:
        """The vehicle loop (see the module docstring)."""
        dt = self.limits.dt_s
        clock = self.clock
        peer = None
        while not self._stop.is_set():
            if self._stall_s > 0:
                stall, self._stall_s = self._stall_s, 0.0
                if self._stop.wait(stall):
                    return
            now = time.monotonic()
            if self.link.peer != peer:  # a new GCS: introduce ourselves at once (MAVSDK reads the autopilot type)
                peer = self.link.peer
                self.send(self.heartbeat())
            self._serve(0.0)  # services first: what arrived is answered before the simulation moves on
            now = time.monotonic()
            self.missions.tick(now)
            self.telemetry.send_due(self._stream_clock(), now)
            target = clock.target(now, self.sim_time)
            budget_end = now + STEP_BUDGET_WALL_S
            while self.sim_time + dt <= target:
                self.step()
                # telemetry on the simulated clock: every sample the rates ask for, at its simulated spacing
                self.telemetry.send_due(self._stream_clock())
                if time.monotonic() >= budget_end:
                    break
            now = time.monotonic()
            self.link.flush_delayed(now)
            self._serve(min(MAX_WAIT_S, max(0.0, clock.wall_at(self.sim_time + dt) - now)))

    def _serve(self, wait_s: float) -> None:
        """Answer every message that arrives within ``wait_s`` wall seconds (0: only what is there already)."""
        for msg in self.link.receive(wait_s, time.monotonic(), self.sim_time):
            try:
                self.handle(msg, time.monotonic())
            except Exception as exc:  # noqa: BLE001 - one odd message must not take the vehicle down
                self.handler_errors.append((msg.get_type(), repr(exc)))

    def _stream_clock(self) -> float:
        """The clock telemetry is scheduled on: simulated time / asked speed-up (:mod:`sitl_mock.telemetry`)."""
        return self.sim_time / self.config.speedup

    # ------------------------------------------------------------------ messages
    def send(self, msg) -> None:
        self.link.send(msg, time.monotonic(), self.sim_time)

    def statustext(self, severity: int, text: str) -> None:
        self.status_log.append((severity, text))
        self.send(M.MAVLink_statustext_message(severity, text.encode()[:50]))

    def handle(self, msg, now: float) -> None:
        kind = msg.get_type()
        target = getattr(msg, "target_system", 0)
        if kind != "HEARTBEAT" and target not in (0, self.config.system_id):
            return
        if kind in MissionService.HANDLED:
            self.missions.handle(msg, now)
        elif kind in CommandService.HANDLED:
            self.commands.handle(msg)
        elif kind in ParamService.HANDLED:
            self.params_service.handle(msg)
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            self.send(M.MAVLink_timesync_message(int(time.monotonic() * 1e9), msg.ts1))

    def heartbeat(self):
        status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, self.modes.mav_autopilot,
                                           self.modes.base_mode(self.mode, self.armed),
                                           self.modes.encode(self.mode), status, 3)

    def mission_current(self):
        n = len(self.missions.mission)
        if n == 0:
            state = M.MISSION_STATE_NO_MISSION
        elif self.mission_finished:
            state = M.MISSION_STATE_COMPLETE
        elif self.mission_running:
            state = M.MISSION_STATE_ACTIVE
        elif self._phase is not None:
            state = M.MISSION_STATE_PAUSED
        else:
            state = M.MISSION_STATE_NOT_STARTED
        return M.MAVLink_mission_current_message(self.current_seq, n, state, int(self.mode == "AUTO"))

    def landed_state(self) -> int:
        if self.landed:
            return M.MAV_LANDED_STATE_ON_GROUND
        if self._takeoff_target is not None:
            return M.MAV_LANDED_STATE_TAKEOFF
        if self.mode == "LAND" or self._land_phase_xy is not None or self._rtl_phase == "land":
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR

    # ------------------------------------------------------------------ actions (commands service)
    def arm(self) -> bool:
        if self.armed:
            return True
        if not self.landed:
            return False
        self.armed = True
        return True

    def arm_refusal(self) -> str | None:
        """Why ARM is refused now, as ArduCopter words it right after boot (``arm_refuse_until_s``), or None."""
        if not self.armed and self.sim_time < self.config.arm_refuse_until_s:
            return "Arm: Accels inconsistent"
        return None

    def mode_refusal(self, mode: str) -> str | None:
        """Why a change to ``mode`` is refused now, as ArduCopter words it (``auto_refuse_until_s``), or None."""
        if mode == "AUTO" and mode != self.mode and self.sim_time < self.config.auto_refuse_until_s:
            return "Mode change to AUTO failed: requires position"
        return None

    def disarm(self, force: bool = False) -> bool:
        if not self.armed:
            return True
        if not self.landed and not force:
            return False
        if not self.landed:
            self.body.land_on_ground()
            self.landed = True
        self.armed = False
        self.mission_running = False
        self._navigator = None
        self._takeoff_target = None
        return True

    def set_mode(self, mode: str) -> bool:
        if mode == self.mode:
            if mode == "AUTO" and self.config.autopilot == "px4" and self.armed:
                return self.start_mission(None)
            return True
        previous = self.mode
        self.mode = mode
        self._hold_up = self.body.up
        self._rtl_phase = "home" if mode == "RTL" else None
        self._land_phase_xy = None
        if previous == "AUTO":
            self.mission_running = False
            self._navigator = None
        if mode == "AUTO":
            if self.config.autopilot == "px4" and self.armed:
                return self.start_mission(None)
            if not self.landed:  # ArduCopter resumes in the air; on the ground it waits for MISSION_START
                self._begin_or_resume()
        elif mode == "TAKEOFF":
            if self.armed and self.landed:
                self._takeoff_target = self.config.takeoff_alt_m
        if mode not in ("GUIDED", "TAKEOFF"):
            self._takeoff_target = None
        return True

    def start_mission(self, first: int | None) -> bool:
        n = len(self.missions.mission)
        if not self.armed or n == 0 or self._first_index() >= n:
            return False
        if first is not None:
            if not 0 <= first < n:
                return False
            self.current_seq = first
            self._phase = self._navigator = None
        self.mode = "AUTO"
        self._begin_or_resume()
        return True

    def _begin_or_resume(self) -> None:
        n = len(self.missions.mission)
        if n == 0:
            return
        if self.mission_finished or not self._first_index() <= self.current_seq < n:
            self.current_seq = self._first_index()
            self._phase = self._navigator = None
            self.mission_finished = False
        self.mission_running = True
        self._takeoff_target = None
        self.send(self.mission_current())

    def command_takeoff(self, altitude: float) -> bool:
        if not self.armed:
            return False
        alt = altitude if altitude and altitude > 0 else self.config.takeoff_alt_m
        self._takeoff_target = alt
        return True

    def set_current(self, seq: int) -> bool:
        n = len(self.missions.mission)
        if not 0 <= seq < n:
            self.statustext(M.MAV_SEVERITY_WARNING, f"mission set current {seq}: no such item (count {n})")
            return False
        self.current_seq = max(seq, self._first_index()) if n > 1 else seq
        self._phase = self._navigator = None
        self.mission_finished = False
        self.send(self.mission_current())
        return True

    def _first_index(self) -> int:
        n = len(self.missions.mission)
        return 1 if self.config.autopilot == "ardupilot" and n > 1 else 0

    def _mission_changed(self, mission_type: int) -> None:
        if mission_type != 0:
            return
        self.current_seq = self._first_index()
        self._phase = self._navigator = None
        self.mission_finished = False
        if not self.missions.mission:
            self.mission_running = False
        self.send(self.mission_current())

    # ------------------------------------------------------------------ simulation
    def step(self) -> None:
        """Advance the world by one fixed step ``dt``."""
        dt = self.limits.dt_s
        was_airborne = not self.landed
        if self.landed and not self.armed:
            h_mean, v_mean = 0.0, 0.0
        elif self.mode == "AUTO" and self.mission_running and self.config.nav_model == "ardupilot":
            h_mean, v_mean = self._model_auto_step()
        elif self.mode == "AUTO" and self.mission_running:
            h_mean, v_mean = self._auto_step()
        elif self.mode == "LAND":
            h_mean, v_mean = self._land_step(None)
        elif self.mode == "RTL":
            h_mean, v_mean = self._rtl_step()
        elif self._takeoff_target is not None:
            h_mean, v_mean = self._takeoff_step()
        else:
            h_mean, v_mean = self._hold_step()
        airborne = was_airborne or not self.landed  # the lift-off and the touch-down steps are flown
        e_tx = e_comp = 0.0
        if self.data is not None:
            result = self.data.step(dt, self.body.east, self.body.north)
            e_tx, e_comp = result.e_tx, result.e_comp
        self.energy.add_step(dt, airborne, h_mean, v_mean, e_tx, e_comp)
        self.sim_time += dt

    # --- elementary motions, each returning (mean horizontal speed, mean vertical speed) of the step
    def _hold_step(self) -> tuple[float, float]:
        if self.landed:
            return 0.0, 0.0
        h = self.body.brake_horizontal()
        _, vz = self.body.step_vertical(self._hold_up)
        return h, vz

    def _takeoff_step(self) -> tuple[float, float]:
        if not self.armed:
            self._takeoff_target = None
            return 0.0, 0.0
        self.landed = False
        h = self.body.brake_horizontal()
        arrived, vz = self.body.step_vertical(self._takeoff_target)
        if arrived:
            self._hold_up = self._takeoff_target
            self._takeoff_target = None
            if self.mode == "TAKEOFF":
                self.mode = "GUIDED" if self.config.autopilot == "px4" else "LOITER"
        return h, vz

    def _fly_to(self, east: float, north: float, up: float, speed: float, exit_speed: float,
                radius: float | None) -> tuple[bool, float, float]:
        """One step towards a 3-D point; ``radius`` None means stop exactly there. Returns (arrived, h, vz)."""
        self.landed = False
        body = self.body
        if radius is not None and body.horizontal_distance_to(east, north) <= radius and \
                abs(body.up - up) <= max(radius, ALT_TOLERANCE_M):
            return True, body.h_speed, body.v_up
        h_arrived, h = body.step_horizontal(east, north, speed, exit_speed if radius is not None else 0.0)
        v_arrived, vz = body.step_vertical(up)
        if radius is not None:
            arrived = body.horizontal_distance_to(east, north) <= radius and \
                abs(body.up - up) <= max(radius, ALT_TOLERANCE_M)
        else:
            arrived = h_arrived and v_arrived
        return arrived, h, vz

    def _land_step(self, target_xy: tuple[float, float] | None) -> tuple[float, float]:
        """Fly to ``target_xy`` (stop) if given, then descend; touch-down disarms."""
        if self.landed:
            return 0.0, 0.0
        body = self.body
        if target_xy is not None and body.horizontal_distance_to(*target_xy) > 0:
            _, h = body.step_horizontal(target_xy[0], target_xy[1], self.cruise_speed, 0.0)
            _, vz = body.step_vertical(body.up)
            return h, vz
        h = body.brake_horizontal()
        arrived, vz = body.step_vertical(0.0)
        if arrived:
            body.land_on_ground()
            self.landed = True
            self.armed = False
            self.mission_running = False
        return h, vz

    def _rtl_step(self) -> tuple[float, float]:
        if self._rtl_phase == "home":
            body = self.body
            arrived, h, vz = self._fly_to(self.home_en[0], self.home_en[1], max(body.up, 0.0), self.cruise_speed,
                                          0.0, None)
            if arrived:
                self._rtl_phase = "land"
            return h, vz
        return self._land_step(None)

    # --- the mission executive, ArduPilot navigation model (ebtas_mav.vehicle.navigation)
    @property
    def profile(self) -> VehicleProfile:
        """The vehicle profile flown: that of the parameter service's current values (a PARAM_SET changes it)."""
        return self.params_service.profile()

    def _nav_items(self) -> list[NavItem]:
        """The stored mission from the current item on, in the vehicle's frame (``ebtas_mav.vehicle.items``)."""
        return nav_items(self.missions.mission[self.current_seq:], self.origin,
                         latlon=lambda it: (it.lat_deg, it.lon_deg) if it.frame in GLOBAL_FRAMES else (0.0, 0.0))

    def _model_auto_step(self) -> tuple[float, float]:
        """One step of the mission flown by the navigation model; announces reached items as ArduCopter does."""
        mission = self.missions.mission
        if self.current_seq >= len(mission):
            self.mission_running = False
            return self._hold_step()
        body = self.body
        if self._navigator is None:
            self._navigator = navigator(self._nav_items(), self.profile, (body.east, body.north, body.up),
                                        vertical_speed=body.v_up, cruise_speed=self.cruise_speed,
                                        home=self.home_en)
            self.landed = False
        nav = self._navigator
        reached = nav.step(self.limits.dt_s)
        body.east, body.north, body.up = nav.east, nav.north, max(nav.up, 0.0)
        body.h_speed, body.v_up = nav.speed, nav.climb
        if nav.speed > 1e-6:
            body.heading = math.atan2(nav.v_east, nav.v_north)
        self.cruise_speed = nav.cruise
        for seq in reached:
            self._announce_reached(mission[seq])
        current = nav.current_seq
        if current is not None and current != self.current_seq:
            self.current_seq = current
            self.send(self.mission_current())
        if nav.landed:
            body.land_on_ground()
            self.landed = True
            self.armed = False
            self.mission_running = False
            self.mission_finished = True
            self.send(self.mission_current())
        elif nav.done:
            self.mission_running = False
            self.mission_finished = True
            self._hold_up = body.up
            self.send(self.mission_current())
        return nav.speed, nav.climb

    def _announce_reached(self, item: StoredItem) -> None:
        """ArduCopter 4.5.6: STATUSTEXT "Reached command #N", and MISSION_ITEM_REACHED naming the DO item that
        follows a waypoint instead of the waypoint (ardupilot-sitl/README.md); then the data model's leg check."""
        mission = self.missions.mission
        self.statustext(M.MAV_SEVERITY_INFO, f"Reached command #{item.seq}")
        reported = item.seq
        if self.config.autopilot == "ardupilot" and item.seq + 1 < len(mission) and \
                mission[item.seq + 1].command == DO_CHANGE_SPEED and item.command in (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT):
            reported = item.seq + 1
        self.reached.append(item.seq)
        self.send(M.MAVLink_mission_item_reached_message(reported))
        if item.command == NAV_TAKEOFF:
            self.energy.mission_open = True
        if is_waypoint(item):
            self._leg_check(item)

    def _leg_check(self, item: StoredItem) -> None:
        """At a waypoint: the data model's capture / leg check; the last waypoint closes the mission window."""
        last = item.seq == self._last_waypoint_seq()
        if self.data is not None:
            radius = acceptance_radius_m(item, self.initial_profile.radius_m)
            e, n = self.item_en(item)
            point = self.data.match_point(e, n, radius)
            if point is not None or last:
                label = self.data.point_ids[point] if point is not None else f"final waypoint {item.seq}"
                report = self.data.arrive(point, label)
                if report is not None:
                    self._leg_report(report)
        if last:
            self.energy.mission_open = False

    # --- the mission executive, point mass (nav_model "point-mass")
    def _auto_step(self) -> tuple[float, float]:
        mission = self.missions.mission
        if self.current_seq >= len(mission):
            self.mission_running = False
            return self._hold_step()
        item = mission[self.current_seq]
        while item.command == DO_CHANGE_SPEED:  # DO items take no time: apply, then fly the next item this step
            speed = commanded_speed(item)
            if speed is not None:
                self.cruise_speed = min(speed, self.limits.max_speed_mps)
            self._item_done(item)
            if not self.mission_running or self.current_seq >= len(mission):
                return self._hold_step()
            item = mission[self.current_seq]
        cmd = item.command
        if self._phase is None:
            self._phase = self._begin_item(item)
        ph = self._phase
        if cmd == NAV_TAKEOFF:
            target = ph["up"]
            if self.body.up >= target - 1e-9 and not self.landed:
                self._item_done(item)
                return self._hold_step()
            self.landed = False
            h = self.body.brake_horizontal()
            arrived, vz = self.body.step_vertical(target)
            if arrived:
                self._hold_up = target
                self._item_done(item)
            return h, vz
        if is_waypoint(item):
            if ph["stage"] == "fly":
                arrived, h, vz = self._fly_to(ph["e"], ph["n"], ph["up"], self.cruise_speed, ph["exit"],
                                              ph["radius"])
                if arrived:
                    self._reached_point(item, ph)
                    if ph["hold"] > 0:
                        ph["stage"], ph["until"] = "hold", self.sim_time + self.limits.dt_s + ph["hold"]
                        self._hold_up = ph["up"]
                    else:
                        self._advance()
                return h, vz
            if self.sim_time + self.limits.dt_s >= ph["until"]:
                self._advance()
            return self._hold_step()
        if cmd == NAV_DELAY:
            if self.sim_time + self.limits.dt_s >= ph["until"]:
                self._item_done(item)
            return self._hold_step()
        if cmd == NAV_LAND:
            h, vz = self._land_step(ph["xy"])
            if self.landed:
                self._item_done(item, advance=False)
                self.mission_finished = True
                self.send(self.mission_current())
            return h, vz
        if cmd == NAV_RETURN_TO_LAUNCH:
            if ph["stage"] == "home":
                arrived, h, vz = self._fly_to(self.home_en[0], self.home_en[1], max(self.body.up, 0.0),
                                              self.cruise_speed, 0.0, None)
                if arrived:
                    ph["stage"] = "land"
                return h, vz
            h, vz = self._land_step(None)
            if self.landed:
                self._item_done(item, advance=False)
                self.mission_finished = True
                self.send(self.mission_current())
            return h, vz
        self._item_done(item)  # cannot happen: uploads reject other commands
        return self._hold_step()

    def _begin_item(self, item: StoredItem) -> dict:
        cmd = item.command
        if cmd == NAV_TAKEOFF:
            up = self.item_up(item)
            return {"up": up if up > 0 else self.config.takeoff_alt_m}
        if is_waypoint(item):
            e, n = self.item_en(item)
            radius = acceptance_radius_m(item, self.initial_profile.radius_m)
            next_speed = None if is_stop(item) else self._pass_through_speed(self.current_seq)
            return {"stage": "fly", "e": e, "n": n, "up": self.item_up(item), "hold": hold_time_s(item),
                    "radius": radius if next_speed is not None else None, "accept_radius": radius,
                    "exit": min(next_speed, self.cruise_speed) if next_speed is not None else 0.0}
        if cmd == NAV_DELAY:
            self._hold_up = self.body.up
            return {"until": self.sim_time + hold_time_s(item)}
        if cmd == NAV_LAND:
            has_xy = item.frame in GLOBAL_FRAMES and (item.x != 0 or item.y != 0)
            return {"xy": self.item_en(item) if has_xy else None}
        if cmd == NAV_RETURN_TO_LAUNCH:
            return {"stage": "home"}
        return {}

    def _pass_through_speed(self, seq: int) -> float | None:
        """Speed of the next leg if waypoint ``seq`` is passed through, ``None`` if the vehicle stops there."""
        speed = self.cruise_speed
        for item in self.missions.mission[seq + 1:]:
            if item.command == DO_CHANGE_SPEED:
                commanded = commanded_speed(item)
                if commanded is not None:
                    speed = min(commanded, self.limits.max_speed_mps)
                continue
            if item.command in WAYPOINT_COMMANDS:
                return speed
            return None
        return None

    def _last_waypoint_seq(self) -> int | None:
        mission = self.missions.mission
        for item in reversed(mission[self._first_index():]):
            if is_waypoint(item):
                return item.seq
        return None

    def _item_done(self, item: StoredItem, advance: bool = True) -> None:
        if self.config.autopilot == "ardupilot" and item.command != DO_CHANGE_SPEED:
            self.statustext(M.MAV_SEVERITY_INFO, f"Reached command #{item.seq}")
        self.reached.append(item.seq)
        self.send(M.MAVLink_mission_item_reached_message(item.seq))
        if item.command == NAV_TAKEOFF:
            self.energy.mission_open = True
        if advance:
            self._advance()

    def _reached_point(self, item: StoredItem, ph: dict) -> None:
        """Arrival at a waypoint (point mass): announce it, run the data model's leg check, close the window."""
        if self.config.autopilot == "ardupilot":
            self.statustext(M.MAV_SEVERITY_INFO, f"Reached command #{item.seq}")
        self.reached.append(item.seq)
        self.send(M.MAVLink_mission_item_reached_message(item.seq))
        self._leg_check(item)

    def _leg_report(self, report) -> None:
        self.leg_reports.append(report)
        t = int(self.sim_time * 1000)
        values = {"leg_idx": float(report.point_index), "leg_proc": report.processed_bits / 1e6,
                  "leg_q": report.q_bits / 1e6}
        for name in LEG_EVENT_VALUES:
            self.send(M.MAVLink_named_value_float_message(t, name.encode(), values[name]))
        if report.complete:
            self.statustext(M.MAV_SEVERITY_INFO, f"leg {report.point_id} done by {report.arrived_at}: "
                                                 f"{report.q_bits / 1e6:.1f} Mbit")
        else:
            self.statustext(M.MAV_SEVERITY_WARNING,
                            f"leg {report.point_id}->{report.arrived_at}: {report.waiting_bits / 1e6:.2f} of "
                            f"{report.q_bits / 1e6:.1f} Mbit wait")

    def _advance(self) -> None:
        self.current_seq += 1
        self._phase = self._navigator = None
        if self.current_seq >= len(self.missions.mission):
            self.current_seq = len(self.missions.mission) - 1
            self.mission_running = False
            self.mission_finished = True
            self._hold_up = self.body.up
        self.send(self.mission_current())
