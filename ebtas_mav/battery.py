"""Batteries: does every UAV of a plan fit its battery, and if not, which points move where.

What a UAV needs is its planned energy ``E_i`` from the start to the end point — by default the plan's flyable
figure (the exported mission as the vehicle's navigation model flies it, ``FleetPlan.figures("flyable")``;
on short legs about 20 % above the idealised optimum), else the idealised ``energy_j`` (every leg's flight,
transmission, computing and hover energy) — plus the take-off climb and the landing, which the plan leaves out
(it is flat at ``h_uav_m``) but every flight pays (:func:`vertical_energy_j`: 22.2 kJ for the default 100 m and
the calibration vehicle's climb and descent rates, 6 % of the default 100 Wh battery).  It
must not exceed the vehicle profile's budget ``battery_wh * 3600 * (1 - reserve_fraction)``
(:attr:`ebtas_mav.vehicle.VehicleProfile.energy_budget_j`).  The reserve is left for what the plan does not
model (the autopilot's corners and accelerations, wind); the flight report shows what was left at touchdown.

:func:`check_battery` refuses a plan that does not fit, naming each UAV and the figures.
:func:`rebalance` moves cruise points away from the UAVs over their budget, one at a time, through the planner's
public pieces (:class:`~ebtas_mav.planner.LegSolver`, :class:`~ebtas_mav.planner.LegEstimator`,
:func:`~ebtas_mav.planner.uav_plan`):

1. every move of one point from an over-budget UAV to another UAV with room (``c_max``), and every swap of one
   point each between them, is scored with the planner's straight-leg estimate, anchored on the planned
   figures (planned ``E``/``T`` of the route plus the estimated change), both changed routes re-ordered (P2);
2. of the moves that lower the fleet's estimated energy over budget (the sum of every UAV's excess), the one
   that pays the least estimated P0 per joule of excess removed is taken (a move that makes everything fit
   counts only the excess there was: two cheap moves can beat one dear one); when none does by the estimate,
   the one that leaves the least estimated excess (the estimate errs by a few per cent, which can be more than
   the excess);
3. the two changed routes are planned in full (every new leg optimised), their figures recomputed
   (``refigure``: the command line passes ``mission_export.flyable``), and the loop goes on until every UAV
   fits; assignments already seen are not revisited, so the loop ends; when no move is left the plan cannot be
   made to fit and :class:`BatteryError` says by how much.

What it costs (``delta_p0``, ``delta_energy_j``: the rebalanced plan's P0 and total energy minus the original's)
is reported by :class:`Rebalance`.
"""
from __future__ import annotations

import math
from concurrent.futures import Executor
from dataclasses import dataclass, replace
from typing import Callable, Mapping, Sequence

from .errors import EbtasError
from .plan import FleetPlan, UavPlan, p0_objective


class BatteryError(EbtasError):
    """A plan whose UAV needs more energy than its battery allows (less the reserve); names the UAV and figures."""

    exit_code = 2


def vertical_energy_j(scenario) -> float:
    """Energy of the take-off climb to ``h_uav_m`` and the landing from it [J], as the vehicle profile flies
    them (ArduCopter: climb at WPNAV_SPEED_UP, descend at WPNAV_SPEED_DN to 10 m and at LAND_SPEED below):
    eq. 7 at zero horizontal speed plus ``W v_up`` while climbing (the mock's meter), nothing recovered
    descending.  Acceleration phases are neglected (a second or two at each end)."""
    from .physics.propulsion import hover_power
    from .vehicle.navigation import LAND_ALT_LOW_M

    p, v = scenario.params, scenario.vehicle
    h = float(p.h_uav_m)
    hover = hover_power(p)
    low = min(h, LAND_ALT_LOW_M)
    climb = (hover + p.uav_weight_newtons * v.climb_mps) * h / v.climb_mps
    descent = hover * ((h - low) / v.descent_mps + low / v.land_mps)
    return float(climb + descent)


@dataclass(frozen=True)
class BatteryUse:
    """One UAV's planned energy against its battery."""

    uav_id: str
    energy_j: float     #: planned E_i [J]
    vertical_j: float   #: take-off and landing [J]
    budget_j: float     #: battery less reserve [J]
    battery_j: float    #: usable battery [J]
    figures: str = "idealised"  #: what energy_j is (plan_figures)

    @property
    def need_j(self) -> float:
        """What the flight needs: E_i + take-off and landing [J]."""
        return self.energy_j + self.vertical_j

    @property
    def fits(self) -> bool:
        return self.need_j <= self.budget_j * (1 + 1e-12)

    @property
    def excess_j(self) -> float:
        return max(0.0, self.need_j - self.budget_j)

    @property
    def fraction(self) -> float:
        """Share of the usable battery the flight needs."""
        return self.need_j / self.battery_j

    def describe(self) -> str:
        return (f"UAV {self.uav_id} needs {self.need_j / 1e3:.1f} kJ (planned E_i {self.energy_j / 1e3:.1f} kJ "
                f"{self.figures} + "
                f"take-off and landing {self.vertical_j / 1e3:.1f} kJ), {self.excess_j / 1e3:.1f} kJ "
                f"({100 * self.excess_j / self.budget_j:.1f} %) more than its battery allows "
                f"({self.budget_j / 1e3:.1f} kJ: {self.battery_j / 3600:g} Wh less the "
                f"{100 * (1 - self.budget_j / self.battery_j):g} % reserve)")


def plan_figures(plan: FleetPlan, kind: str = "flyable") -> tuple[dict[str, tuple[float, float]], str]:
    """UAV id -> (T_i [s], E_i [J]) and what they are: ``"flyable"`` — as the vehicle flies the exported mission
    (``FleetPlan.figures``), where the plan has them — else the planner's idealised optimum."""
    if kind == "flyable" and getattr(plan, "flyable", None) and hasattr(plan, "figures"):
        return plan.figures("flyable"), "as flown by the vehicle"
    return {u.id: (float(u.time_s), float(u.energy_j)) for u in plan.uavs}, "idealised"


def _objective(plan: FleetPlan, kind: str) -> float:
    figures, _ = plan_figures(plan, kind)
    ids = [u.id for u in plan.uavs]
    return p0_objective([figures[i][0] for i in ids], [figures[i][1] for i in ids], plan.params)


def battery_use(plan: FleetPlan, kind: str = "flyable") -> list[BatteryUse]:
    """Every UAV's planned energy (of :func:`plan_figures` ``kind``) against the scenario's vehicle battery."""
    vehicle = plan.scenario.vehicle
    vertical = vertical_energy_j(plan.scenario)
    figures, label = plan_figures(plan, kind)
    return [BatteryUse(u.id, float(figures[u.id][1]), vertical, vehicle.energy_budget_j, vehicle.battery_j, label)
            for u in plan.uavs]


def over_budget(plan: FleetPlan, kind: str = "flyable") -> list[BatteryUse]:
    """The UAVs of ``plan`` that need more than their battery allows, most over first."""
    return sorted((b for b in battery_use(plan, kind) if not b.fits), key=lambda b: -b.excess_j)


#: ``scenario new`` screens a scenario first with the planner's straight-leg estimate of each UAV's route (EBTAS
#: assignment, seed 0, P2 order) times this, plus take-off and landing: where that fits the vehicle's battery the
#: battery stays and nothing is planned.  The flyable energy of the planned routes came out 0.84-1.13 x that
#: estimate on the scenarios measured (docs/DECISIONS.md, "Batteries a generated scenario gets"); the outer
#: loop may load one UAV more than the first assignment does.
SCREEN_FACTOR = 1.25
#: Where the screen does not settle it the scenario is planned as ``ebtas plan`` plans it by default, and the
#: battery must carry the largest need (flyable E_i + take-off and landing) with this share to spare, for what
#: that plan does not cover (another ``--autopilot``, strategy or ``--data-margin``, a later flight model) ...
SIZING_MARGIN = 0.05
#: ... rounded up to a multiple of this [Wh].
SIZING_STEP_WH = 5.0


def least_battery_wh(need_j: float, reserve_fraction: float, step_wh: float = 1.0) -> float:
    """The smallest battery, a multiple of ``step_wh`` [Wh], whose budget (less ``reserve_fraction``) covers
    ``need_j``: a plan needing ``need_j`` passes :func:`check_battery` with it."""
    per_wh = 3600.0 * (1.0 - reserve_fraction)
    k = max(1, math.ceil(need_j / per_wh / step_wh))
    while k > 1 and (k - 1) * step_wh * per_wh >= need_j:
        k -= 1
    while k * step_wh * per_wh < need_j:
        k += 1
    return float(k * step_wh)


def check_battery(plan: FleetPlan, hint: str | None = None, kind: str = "flyable") -> None:
    """Raise :class:`BatteryError` (one line: each UAV over budget with its figures, then the two ways out: the
    battery that would fit, ``--battery-wh``, or ``--rebalance``) unless every UAV fits."""
    over = over_budget(plan, kind)
    if over:
        if hint is None:
            wh = least_battery_wh(over[0].need_j, plan.scenario.vehicle.reserve_fraction)
            hint = (f"plan with --battery-wh {wh:g} (the least battery that fits; or battery_wh in the scenario's "
                    f"[vehicle] table), or with --rebalance to move points to other UAVs")
        raise BatteryError("battery: " + "; ".join(b.describe() for b in over) + (f"; {hint}" if hint else ""))


def estimated_needs(scenario) -> dict[str, float]:
    """UAV id -> the screen's need [J]: the straight-leg estimate of the UAV's route (the EBTAS assignment, seed
    0, in its P2 order) times :data:`SCREEN_FACTOR`, plus take-off and landing.  Raises :class:`BatteryError`
    where an estimate is not finite (a leg whose data no flight can process): no battery makes such a scenario
    plan."""
    from .assignment import get_strategy
    from .planner import LegEstimator

    est = LegEstimator(scenario)
    groups = get_strategy("ebtas", seed=0).assign(scenario).groups
    vertical = vertical_energy_j(scenario)
    needs = {}
    for uav in scenario.uavs:
        energy, _ = est.route(uav, est.order(uav, groups[uav.id]))
        if not math.isfinite(energy):
            raise BatteryError(f"battery: UAV {uav.id}: a leg of its route cannot process its data at any speed "
                               f"(estimate {energy!r} J), so no battery makes the scenario plan")
        needs[uav.id] = energy * SCREEN_FACTOR + vertical
    return needs


@dataclass(frozen=True)
class BatterySizing:
    """What :func:`size_battery` found: the battery [Wh] to write and why."""

    battery_wh: float        #: the scenario's battery: the vehicle's, or the least that carries the need
    vehicle_wh: float        #: the vehicle profile's battery
    reserve_fraction: float  #: the vehicle profile's reserve
    need_j: float            #: the largest need of a UAV [J] (the screen's estimate, or the plan's)
    uav_id: str              #: that UAV
    planned: bool            #: need_j is the plan's (else the screen's estimate)
    figures: str = ""        #: what the plan's E_i are (plan_figures' label)
    seconds: float | None = None  #: how long the planning took [s] (not in :meth:`describe`: the file's note)

    @property
    def margin(self) -> float:
        """The share of the need kept to spare: :data:`SIZING_MARGIN` on a plan's need (the screen's factor
        is its own)."""
        return SIZING_MARGIN if self.planned else 0.0

    @property
    def raised(self) -> bool:
        """Whether the battery is more than the vehicle profile's."""
        return self.battery_wh > self.vehicle_wh

    @property
    def exact_wh(self) -> float:
        """The battery that carries the need with the margin exactly, before rounding [Wh]."""
        return self.need_j * (1.0 + self.margin) / (1.0 - self.reserve_fraction) / 3600.0

    def describe(self) -> str:
        budget_kj = self.vehicle_wh * 3.6 * (1.0 - self.reserve_fraction)
        reserve = f"{100 * self.reserve_fraction:g} %"
        if not self.planned:
            what = (f"UAV {self.uav_id}'s {self.need_j / 1e3:.1f} kJ (the straight-leg estimate of its route x "
                    f"{SCREEN_FACTOR:g} + take-off and landing)")
            if not self.raised:
                return (f"battery {self.battery_wh:g} Wh: the largest estimated need, {what}, fits its "
                        f"{budget_kj:.1f} kJ budget; not planned")
            return (f"battery_wh = {self.battery_wh:g}: the largest estimated need, {what}, with the {reserve} "
                    f"reserve is {self.exact_wh:.1f} Wh, rounded up to {SIZING_STEP_WH:g} Wh (not planned; the "
                    f"vehicle's {self.vehicle_wh:g} Wh is too small)")
        what = (f"UAV {self.uav_id} needs {self.need_j / 1e3:.1f} kJ (E_i {self.figures} + take-off and landing, "
                f"planned as `ebtas plan` plans it)")
        margin = f"{100 * SIZING_MARGIN:g} %"
        if not self.raised:
            return (f"battery {self.battery_wh:g} Wh: {what}, which fits its {budget_kj:.1f} kJ budget with {margin} "
                    "to spare")
        spare = budget_kj * 1e3 / self.need_j - 1.0
        vehicle = (f"the vehicle's {self.vehicle_wh:g} Wh is too small" if spare < 0 else
                   f"the vehicle's {self.vehicle_wh:g} Wh would leave {100 * spare:.1f} % to spare")
        return (f"battery_wh = {self.battery_wh:g}: {what}; with {margin} to spare and the {reserve} reserve that "
                f"is {self.exact_wh:.1f} Wh, rounded up to {SIZING_STEP_WH:g} Wh ({vehicle})")


def size_battery(scenario, needs: Mapping[str, float] | None = None, figures: str = "",
                 seconds: float | None = None) -> BatterySizing:
    """The battery a scenario's UAVs need so that it plans as written.  ``needs`` (UAV id -> J) are those of a
    plan of the scenario (:attr:`BatteryUse.need_j`; ``figures``: what its E_i are, ``seconds``: how long it took):
    the battery must carry the largest with :data:`SIZING_MARGIN` to spare; without them the screen's
    :func:`estimated_needs`, which must fit as they are (:data:`SCREEN_FACTOR` is their margin).  The vehicle
    profile's battery where that holds, else the least multiple of :data:`SIZING_STEP_WH` for which it does."""
    planned = needs is not None
    needs = dict(needs) if planned else estimated_needs(scenario)
    if not needs:
        raise BatteryError("battery: the scenario has no UAVs to size a battery for")
    uav_id = max(needs, key=needs.get)
    vehicle = scenario.vehicle
    need = float(needs[uav_id])
    want = need * (1.0 + (SIZING_MARGIN if planned else 0.0))
    wh = float(vehicle.battery_wh)
    if want > vehicle.energy_budget_j:
        wh = max(wh, least_battery_wh(want, vehicle.reserve_fraction, SIZING_STEP_WH))
    return BatterySizing(wh, float(vehicle.battery_wh), float(vehicle.reserve_fraction), need, uav_id, planned,
                         figures, seconds)


def battery_summary(plan: FleetPlan, kind: str = "flyable") -> str:
    """One line: each UAV's planned energy as a share of its battery, and the budget."""
    uses = battery_use(plan, kind)
    if not uses:
        return "battery: no UAVs"
    b = uses[0]
    return (f"battery {b.battery_j / 3600:g} Wh ({b.battery_j / 1e3:.1f} kJ), budget {b.budget_j / 1e3:.1f} kJ per "
            f"UAV; needs (E_i {b.figures} + {b.vertical_j / 1e3:.1f} kJ take-off and landing): "
            + ", ".join(f"{u.uav_id} {u.need_j / 1e3:.1f} kJ ({100 * u.fraction:.0f} %)" + ("" if u.fits else " OVER")
                        for u in uses))


@dataclass(frozen=True)
class Move:
    point_id: str
    from_uav: str
    to_uav: str

    def __str__(self) -> str:
        return f"{self.point_id} {self.from_uav}->{self.to_uav}"


@dataclass(frozen=True)
class Rebalance:
    """A rebalanced plan and what it cost against the original."""

    plan: FleetPlan
    original: FleetPlan
    moves: tuple[Move, ...] = ()
    legs_solved: int = 0
    kind: str = "flyable"   #: the figures compared (plan_figures)

    @property
    def net_moves(self) -> tuple[Move, ...]:
        """The points whose UAV differs between the original plan and the rebalanced one (in point order)."""
        before = {p: u.id for u in self.original.uavs for p in u.points}
        after = {p: u.id for u in self.plan.uavs for p in u.points}
        return tuple(Move(p, before[p], after[p]) for p in self.plan.scenario.point_ids
                     if p in before and p in after and before[p] != after[p])

    @property
    def delta_p0(self) -> float:
        """P0 of the rebalanced plan minus the original's (of the figures compared) [J]."""
        return _objective(self.plan, self.kind) - _objective(self.original, self.kind)

    @property
    def delta_energy_j(self) -> float:
        """Total energy of the rebalanced plan minus the original's (of the figures compared) [J]."""
        return _total(self.plan, self.kind) - _total(self.original, self.kind)

    def describe(self) -> str:
        if not self.moves:
            return "rebalance: every UAV already fits its battery; nothing moved"
        p0 = _objective(self.original, self.kind)
        e0 = _total(self.original, self.kind)
        net = self.net_moves
        steps = "" if len(net) == len(self.moves) else f" in {len(self.moves)} moves"
        return (f"rebalance: moved {len(net)} point(s) ({', '.join(map(str, net))}){steps}; cost "
                f"dP0 {self.delta_p0:+.1f} J ({100 * self.delta_p0 / p0:+.2f} %), dE {self.delta_energy_j:+.1f} J "
                f"({100 * self.delta_energy_j / e0:+.2f} %); " + battery_summary(self.plan, self.kind))

    def to_dict(self) -> dict:
        return {"moves": [{"point": m.point_id, "from": m.from_uav, "to": m.to_uav} for m in self.net_moves],
                "steps": [{"point": m.point_id, "from": m.from_uav, "to": m.to_uav} for m in self.moves],
                "delta_p0": self.delta_p0, "delta_energy_j": self.delta_energy_j,
                "figures": plan_figures(self.plan, self.kind)[1],
                "original_p0": _objective(self.original, self.kind),
                "original_total_energy_j": _total(self.original, self.kind),
                "original_routes": {u.id: list(u.route) for u in self.original.uavs}}


def rebalance(plan: FleetPlan, workers: int | None = None, executor: Executor | None = None,
              trajectory_options=None, progress: Callable[[str, int, int], None] | None = None,
              max_moves: int | None = None, kind: str = "flyable",
              refigure: Callable[[FleetPlan], FleetPlan] | None = None) -> Rebalance:
    """Move cruise points from the UAVs over their battery budget to others until every UAV fits (module
    docstring); the legs of changed routes are optimised in full with the plan's data margin.  ``kind``: the
    figures compared with the battery (:func:`plan_figures`); ``refigure`` recomputes a changed plan's figures
    (``mission_export.flyable.attach_flyable``, which the planner cannot import); without it the flyable figures
    of changed routes are unknown and the idealised ones are used.  Raises :class:`BatteryError` when no
    sequence of moves makes every UAV fit."""
    from .planner import LegEstimator, LegSolver, default_executor, uav_plan

    if not over_budget(plan, kind):
        return Rebalance(plan, plan, kind=kind)
    if refigure is None:
        kind = "ideal"
    scenario = plan.scenario
    params = scenario.params
    budget = _mission_budget_j(scenario)
    margin = float(plan.info.get("data_margin", 0.0)) if isinstance(plan.info, dict) else 0.0
    # figures derived from the old routes (the flyable figures of mission_export.flyable) no longer hold
    stale = {"flyable": None}
    own = executor is None
    if own:
        executor = default_executor(workers)
    try:
        legs = LegSolver(scenario, executor, trajectory_options, progress, margin)
        est = LegEstimator(scenario, None)
        plans: dict[str, UavPlan] = {u.id: u for u in plan.uavs}
        order = [u.id for u in plan.uavs]
        uavs = {u.id: scenario.uav(u.id) for u in scenario.uavs}
        seen = {_key(plans)}
        moves: list[Move] = []
        current = plan
        limit = max_moves if max_moves is not None else scenario.n_points * max(1, scenario.n_uavs)
        while True:
            figures, _ = plan_figures(current, kind)   # (T, E) per UAV
            over = [uid for uid in order if figures[uid][1] > budget * (1 + 1e-12)]
            if not over:
                break
            if len(moves) >= limit:
                raise _cannot_fit(figures, budget, moves, "move limit reached")
            best = _best_move(plans, over, order, uavs, scenario, est, figures, budget, seen)
            if best is None:
                raise _cannot_fit(figures, budget, moves, "every move and swap of points has been tried")
            _, step, routes, key, changed = best
            seen.add(key)
            legs.solve(legs.task(uavs[uid], a, b) for uid in changed
                       for a, b in zip(routes[uid][:-1], routes[uid][1:]))
            for uid in changed:
                plans[uid] = uav_plan(scenario, uavs[uid], routes[uid], legs)
            moves.extend(step)
            new_uavs = tuple(plans[uid] for uid in order)
            current = replace(plan, uavs=new_uavs, objective=p0_objective(
                [u.time_s for u in new_uavs], [u.energy_j for u in new_uavs], params), **stale)
            if refigure is not None:
                current = refigure(current)
    finally:
        if own and executor is not None:
            executor.shutdown()
    result = Rebalance(current, plan, tuple(moves), len(legs.cache), kind)
    info = dict(current.info) if isinstance(current.info, dict) else {}
    info["rebalance"] = result.to_dict()
    return replace(result, plan=replace(current, info=info))


def _mission_budget_j(scenario) -> float:
    """What a UAV's planned E_i may be: the battery less its reserve, less take-off and landing; a
    :class:`BatteryError` when take-off and landing alone do not fit."""
    budget = scenario.vehicle.energy_budget_j - vertical_energy_j(scenario)
    if budget <= 0:
        raise BatteryError(f"battery: take-off and landing alone need {vertical_energy_j(scenario) / 1e3:.1f} kJ, more "
                           f"than the {scenario.vehicle.energy_budget_j / 1e3:.1f} kJ the battery allows "
                           f"({scenario.vehicle.battery_wh:g} Wh less the {100 * scenario.vehicle.reserve_fraction:g} "
                           "% reserve); no assignment can fit; raise --battery-wh")
    return budget


def _best_move(plans: dict, over: list[str], order: list[str], uavs: dict, scenario, est, figures: dict,
               budget: float, seen: set) -> tuple | None:
    """The move or swap not tried yet with the least estimated P0 paid per joule of excess removed (else the one
    that leaves the least excess: the estimate can be wrong by more than the excess, so the search goes on);
    ``(score, moves, routes, key, changed UAVs)`` or None when every one has been tried."""
    params = scenario.params
    # anchored estimates: the figures of the current route plus the estimate's change, scaled by how
    # the figures compare with the idealised plan of that route
    base = {uid: est.route(uavs[uid], plans[uid].route) for uid in order}
    scale = {uid: (figures[uid][1] / plans[uid].energy_j if plans[uid].energy_j > 0 else 1.0,
                   figures[uid][0] / plans[uid].time_s if plans[uid].time_s > 0 else 1.0) for uid in order}
    excess_now = sum(max(0.0, figures[uid][1] - budget) for uid in order)
    p0_now = p0_objective([figures[u][0] for u in order], [figures[u][1] for u in order], params)
    best = fallback = None
    for src, dst, give, take in _candidates(plans, over, order, scenario.c_max):
        src_pts = [q for q in plans[src].points if q != give] + ([take] if take else [])
        dst_pts = [q for q in plans[dst].points if q != take] + [give]
        key = tuple(sorted((uid, tuple(sorted(src_pts if uid == src else dst_pts if uid == dst
                                               else plans[uid].points))) for uid in order))
        if key in seen:
            continue
        routes = {uid: plans[uid].route for uid in order}
        routes[src], routes[dst] = est.order(uavs[src], src_pts), est.order(uavs[dst], dst_pts)
        energies = {uid: figures[uid][1] for uid in order}
        times = {uid: figures[uid][0] for uid in order}
        for uid in (src, dst):
            e, t = est.route(uavs[uid], routes[uid])
            energies[uid] = figures[uid][1] + (e - base[uid][0]) * scale[uid][0]
            times[uid] = figures[uid][0] + (t - base[uid][1]) * scale[uid][1]
        excess = sum(max(0.0, e - budget) for e in energies.values())
        removed = excess_now - excess
        p0 = p0_objective([times[u] for u in order], [energies[u] for u in order], params)
        step = (Move(give, src, dst),) + ((Move(take, dst, src),) if take else ())
        candidate = (step, routes, key, (src, dst))
        if removed <= 0:  # not closer to fitting by the estimate: only if nothing else is
            if fallback is None or (excess, p0) < fallback[0]:
                fallback = ((excess, p0), *candidate)
            continue
        score = (p0 - p0_now) / removed  # P0 paid per joule of excess removed
        if best is None or score < best[0]:
            best = (score, *candidate)
    return best or fallback


def _total(plan: FleetPlan, kind: str) -> float:
    return float(sum(e for _, e in plan_figures(plan, kind)[0].values()))


def _candidates(plans: dict[str, UavPlan], over: Sequence[str], order: Sequence[str], c_max: int):
    """(source, destination, point given, point taken back or None): every single-point move from an over-budget
    UAV to one with room (``c_max``; a UAV keeps at least one point), and every swap of one point each."""
    for src in over:
        src_pts = plans[src].points
        for dst in order:
            if dst == src:
                continue
            for give in src_pts:
                if len(src_pts) > 1 and len(plans[dst].points) < c_max:
                    yield src, dst, give, None
                for take in plans[dst].points:
                    yield src, dst, give, take


def _key(plans: dict[str, UavPlan]) -> tuple:
    return tuple(sorted((uid, tuple(sorted(p.points))) for uid, p in plans.items()))


def _cannot_fit(figures: dict[str, tuple[float, float]], budget: float, moves: Sequence[Move],
                why: str) -> BatteryError:
    """``figures``: UAV id -> (T, E); ``budget``: what E_i may be (the battery budget less take-off and landing)."""
    over = [(uid, e) for uid, (_, e) in figures.items() if e > budget]
    total = sum(e for _, e in figures.values())
    return BatteryError(
        f"battery: cannot rebalance so that every UAV fits ({why} after {len(moves)} move(s)): "
        + ", ".join(f"UAV {uid} still plans E_i {e / 1e3:.1f} kJ where {budget / 1e3:.1f} kJ fit" for uid, e in over)
        + f"; the fleet plans {total / 1e3:.1f} kJ against {len(figures)} x {budget / 1e3:.1f} = "
          f"{len(figures) * budget / 1e3:.1f} kJ; add a UAV or raise --battery-wh")
