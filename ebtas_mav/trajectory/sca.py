"""Leg trajectory optimisation, problem (P3): SCA iterations (joint blocks, or the paper's BCD) for Clarabel.

MODEL.md, "Trajectory per segment" (ref27 Section IV; Zeng 2019 for the propulsion).  Over the slots of
:mod:`.discretise`, minimise flight + transmission + computing energy (+ ``phi * T``) subject to

* speed and slot length: ``||q[n+1]-q[n]|| <= min(V_max delta[n], Delta_max)``;
* TDMA: ``sum_g phi_g[n] <= delta[n]``;
* link: ``L_g[n] <= phi_g[n] * min(R_g(q[n]), R_g(q[n+1]))`` — the rate along a straight slot is smallest at an
  end (the distance to a point is convex along a line and the rate falls with distance), so the bound holds at
  every instant of the slot;
* GBS computing: ``O_g[n] <= f_g/C_U delta[n]``; information causality (eq. 4): ``cumsum O_g <= cumsum L_g``
  (with constant-rate reception and processing inside a slot this holds at every instant);
* on-board computing: ``I[n] <= f_U/C_U delta[n]``, energy ``kappa_U C_U^3 I^3 / delta^2`` (convex in (I, delta));
* latency: ``sum I + sum O >= Q``, and no more bits handled than captured: ``sum I + sum L <= Q``.

Iterations (``TrajectoryOptions.blocks``).  ``"joint"`` (the default) solves one block over all variables per
iteration, ``{q, delta, phi, L, O, I, slacks}``: the link row ``L <= phi * rho`` (airtime times the slot's rate
bound, a product of two variables) is replaced by its SCA restriction :func:`joint_bound`, concave and tight at
the iterate.  The joint block keeps to the GBSs the iterate already uses (all three would cost 2.4x per solve),
so block (a), which gives airtime to any GBS, runs where that can pay: first in a level that starts from the
straight line (no airtime yet), and on the finest level when the duals of its first joint block price airtime to
an unused GBS below its cost (``level_schedule="priced"``, :meth:`_LegSolver.unused_gbs_would_pay`; without it a
plan's legs cost 0.2 % more).  ``"bcd"`` is the paper's block coordinate descent (ref27): block (a) then block
(b) in every iteration.  On the trajectory benchmark's 40 legs the joint iterations needed 281 block solves
against BCD's 1362, about 3x less CPU time per leg in median, and 0.4 % less energy in total: BCD advances in
small steps where the airtime fills the slot, as the path block may not shorten a slot below its fixed airtime
and the schedule block may not move the path (table in ``docs/DECISIONS.md``).

Block (a) optimises ``{delta, phi, L, O, I, slacks}`` with the path fixed, block (b) ``{q, delta, L, O, I,
slacks}`` with the airtime ``phi`` fixed.  (MODEL.md fixes ``delta`` in (b) too; then the path block has no
reason to approach a GBS — a better rate only pays once the time it saves can be cut — and it was measured to
move the path by < 1 m.  With ``phi`` fixed, ``L <= phi R(q)`` stays convex after SCA, so ``delta`` can be free.)
Each block is convexified by SCA at the current iterate — the induced-power slack and the rate lower bound of
:mod:`.bounds` — so every block solve is feasible at the current iterate and its optimum is no worse: the true
objective never increases.  Each block is stated directly as a Clarabel program (:func:`build_conic_block`,
:mod:`.conic`; the default ``backend="conic"``; a leg's iterations of one block update one Clarabel solver in
place, :class:`~.conic.ClarabelSession`; on-board bits as one total, exactly, see the function), or as a cvxpy problem built once per shape (slots, GBSs, units)
with ``cp.Parameter``s and cached per thread (:func:`build_block`, ``backend="cvxpy"``, the reference the conic
one is tested against; iterations only update values (DPP) — up to ``dpp_max_slots`` slots, beyond which
re-canonicalising each solve is cheaper than DPP's one-off compile).  Only second-order cones are
used (the cubic terms ``l^3/delta^2`` and ``I^3/delta^2`` as two hyperbolic constraints each): Clarabel stalled
on power-cone versions of the path block.  Variables are scaled (length unit ``Delta_max``, time unit
``Delta_max / V_ref``, rate unit ``f_g / C_U``, energy unit hover power times the time unit) so that Clarabel
solves accurately.  The final iterate is cleaned of solver-tolerance violations (:func:`repair_schedule`) and
its energies are recomputed from the physics.

Coarse to fine (:func:`_coarse_to_fine`): a leg of at least ``coarse_min_slots`` slots is first solved on slots
``coarse_factor`` times longer (recursively, ``coarse_levels`` deep), and its solution, cut into slots of at most
``slot_fill * Delta_max`` (:func:`refined_iterate`: airtime and bits shared in proportion), starts the iterations
on the fine slots.  A coarse slot is a run of fine slots flown at one
speed, so the coarse problem is a restriction of the fine one and its solution a feasible fine start; BCD from
the straight line on the fine slots alone was slower and ended in worse local optima (slots left bunched where
the straight line had them).

No-fly zones (``no_fly``, a :class:`~ebtas_mav.nofly.NoFlyMap`): a leg whose straight line touches a zone starts
on the shortest path around the zones (:func:`~.discretise.discretise`), and in a scenario with zones the path
block of every leg keeps a convex safe corridor: for each slot and each convex piece of the zones, a half-plane
through the piece's point nearest the current slot (moved out by ``min(clearance, distance)``) must hold both
ends of the slot, so the whole slot stays out of the piece (:meth:`~ebtas_mav.nofly.NoFlyMap.separating_halfplanes`).
The half-planes are re-linearised at each iterate; the current path always satisfies them, so the block stays
feasible and the objective still never increases.  Without zones the blocks are exactly those above.
"""
from __future__ import annotations

import threading
from collections import OrderedDict
import time
import warnings
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..errors import SegmentInfeasibleError
from ..params import SystemParams
from ..physics.channel import rate_per_gbs
from ..physics.computing import computing_energy, transmission_energy
from ..physics.propulsion import hover_power, propulsion_power, reference_speed
from .conic import Affine, ClarabelSession, ConicProgram
from .bounds import induced_slack, rate_bound_slopes, rate_is_convex_in_squared_distance
from .discretise import Discretisation, discretise, polyline_path
from .options import TrajectoryOptions
from .result import SegmentTrajectory

#: Smallest slot duration in time units (keeps ``1/delta`` terms finite for slots of zero length).
_MIN_DURATION_UNITS = 1e-4
#: Smallest unit scale (a power of two) for legs of very short slots.
_MIN_UNIT_EXPONENT = -12
#: Airtime below this (in time units) is solver noise; the path block treats it as zero.
_AIRTIME_FLOOR_UNITS = 1e-6
#: Solver settings tried in turn until one solves to optimality.  Clarabel's own equilibration sometimes stalls
#: on the path block ("InsufficientProgress"); our variables are already scaled, so without it is the fallback.
_RETRY_SETTINGS: dict[str, tuple[dict[str, Any], ...]] = {
    "CLARABEL": ({}, {"direct_solve_method": "faer"}, {"equilibrate_enable": False})}
#: The conic backend tries without iterative refinement first: on these scaled blocks it changes the optimum by
#: about 1e-6 (relative) and costs 40 % of Clarabel's time (measured on 80-slot blocks); the settings above follow.
_CONIC_SETTINGS = ({"iterative_refinement_enable": False},) + _RETRY_SETTINGS["CLARABEL"]
#: Statuses accepted from the solver.
_OK = ("optimal",)
_OK_INACCURATE = ("optimal_inaccurate",)


class _Cvxpy:
    """cvxpy, imported on first use: only the reference backend (``backend="cvxpy"``, :func:`build_block`) needs
    it, and importing it took half a second of every planning worker's start."""

    def __getattr__(self, name: str) -> Any:
        import cvxpy

        return getattr(cvxpy, name)


cp = _Cvxpy()


# ---------------------------------------------------------------------------------------------- units
@dataclass(frozen=True)
class ScaledUnits:
    """Units of the scaled problem and the objective's coefficients in them (see the module docstring)."""

    length_m: float
    time_s: float
    rate_bps: float
    bits: float
    energy_j: float
    blade_time: float       #: P0 * delta
    blade_speed: float      #: 3 P0 / Utip^2 * l^2 / delta
    induced: float          #: Pi * w
    parasite: float         #: 1/2 d0 rho s A * l^3 / delta^2
    transmit: float         #: P * phi
    computing: float        #: kappa C^3 I^3 / delta^2
    time_weight: float      #: phi_T * delta
    speed_ratio_sq: float   #: (V_ref / v0)^2, the l^2/v0^2 term of the slack constraint
    v_max: float            #: V_max in length/time units
    uav_rate: float         #: f_U / C_U in rate units
    gbs_rate: float         #: f_g / C_U in rate units
    max_step: float         #: Delta_max in length units

    @classmethod
    def of(cls, params: SystemParams, delta_max_m: float, scale: float = 1.0) -> "ScaledUnits":
        """Units for slots of up to ``delta_max_m``; ``scale`` < 1 shrinks length and time together (same
        speed unit) for legs whose slots last a small fraction of ``Delta_max / V_ref``."""
        p = params
        length = delta_max_m * scale
        v_ref = reference_speed(params)
        t = length / v_ref
        rate = p.gbs_bits_per_s_max
        energy = hover_power(params) * t
        return cls(
            length_m=length, time_s=t, rate_bps=rate, bits=rate * t, energy_j=energy,
            blade_time=p.p0_w * t / energy,
            blade_speed=3.0 * p.p0_w * length ** 2 / (p.u_tip_mps ** 2 * t) / energy,
            induced=p.pi_w * t / energy,
            parasite=0.5 * p.d0 * p.rho_kgm3 * p.solidity * p.rotor_area_m2 * length ** 3 / t ** 2 / energy,
            transmit=p.tx_power_w * t / energy,
            computing=p.kappa_uav * p.cycles_per_bit ** 3 * (rate * t) ** 3 / t ** 2 / energy,
            time_weight=p.phi_time_weight * t / energy,
            speed_ratio_sq=(v_ref / p.v0_mps) ** 2,
            v_max=p.v_max_mps / v_ref,
            uav_rate=p.uav_bits_per_s_max / rate,
            gbs_rate=p.gbs_bits_per_s_max / rate,
            max_step=1.0 / scale,
        )


# ---------------------------------------------------------------------------------------------- problems
class _Block:
    """A DPP-compiled cvxpy problem with named parameters and variables."""

    def __init__(self, problem: cp.Problem, params: dict[str, cp.Parameter], variables: dict[str, Any],
                 use_dpp: bool = True):
        if not problem.is_dcp(dpp=True):  # pragma: no cover - a construction bug
            raise AssertionError("trajectory block is not DPP")
        self.problem = problem
        self.use_dpp = use_dpp
        self.params = params
        self.vars = variables
        self.solves = 0

    def solve(self, values: dict[str, Any], solver: str) -> tuple[str, float, float]:
        """Set parameter values and solve; returns ``(status, wall time, solver time)``."""
        for name, value in values.items():
            self.params[name].value = value
        t0 = time.perf_counter()
        status = "not solved"
        for settings in _RETRY_SETTINGS.get(solver, ({},)):
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)   # "solution may be inaccurate": we check
                    # warm_start=False: a fresh Clarabel solver per solve, so that a leg's answer is bit-for-bit
                    # the same whatever this thread solved before (plans must not depend on the executor)
                    self.problem.solve(solver=solver, ignore_dpp=not self.use_dpp, warm_start=False, **settings)
                status = self.problem.status
            except cp.SolverError as exc:
                status = f"solver_error: {exc}"
            if status in _OK:
                break
        wall = time.perf_counter() - t0
        stats = self.problem.solver_stats
        solver_time = float(stats.solve_time) if stats is not None and stats.solve_time is not None else 0.0
        self.solves += 1
        return status, wall, solver_time

    def value(self, name: str) -> np.ndarray:
        """A variable's value after :meth:`solve` (scaled units)."""
        return self.vars[name].value

    def dual(self, tag: str) -> np.ndarray:
        """The duals (>= 0) of the rows :data:`PRICED_ROWS` names, after :meth:`solve` (scaled units)."""
        return np.atleast_1d(np.asarray(self.tags[tag].dual_value, dtype=float))

    @property
    def objective_value(self) -> float:
        return self.problem.value


#: Rows whose duals price airtime to a GBS a joint block leaves out (:meth:`_LegSolver.unused_gbs_would_pay`):
#: TDMA per slot, the latency rule, the captured-bits rule.
PRICED_ROWS = ("tdma", "latency", "captured")
#: The values :func:`joint_bound` gives the joint block, each (n, g).
JOINT_BOUND_PARAMS = ("alpha", "inv_alpha", "s_alpha2", "s_inv_alpha2", "s2")
#: Smallest rate (in rate units) at which the joint bound is expanded (a GBS out of range has rate 0).
_JOINT_RATE_FLOOR = 1e-9


def airtime_reduced_cost(block: Any, rates_bps: np.ndarray, u: "ScaledUnits") -> tuple[np.ndarray, np.ndarray]:
    """``(reduced cost, cost)`` per slot and GBS, (n, G), of airtime to GBSs with waypoint rates ``rates_bps``
    ((n+1, G)) that ``block`` did not have, from the duals of its last solve (scaled units;
    :meth:`_LegSolver.unused_gbs_would_pay`): cost ``P + mu[k]``, reduced cost ``cost - r[k] (lam - nu)``."""
    mu = np.maximum(block.dual("tdma").reshape(-1), 0.0)
    worth = float(block.dual("latency")[0] - block.dual("captured")[0])
    slot_rate = np.minimum(rates_bps[:-1], rates_bps[1:]) / u.rate_bps
    cost = u.transmit + mu[:, None]
    return cost - slot_rate * worth, np.broadcast_to(cost, slot_rate.shape)


def joint_bound(phi_k: np.ndarray, rho_k: np.ndarray, d_k: np.ndarray) -> dict[str, np.ndarray]:
    """Coefficients of the joint block's concave lower bound of the offloaded bits ``phi rho`` (airtime times the
    slot's rate), expanded at the iterate ``(phi_k, rho_k)`` (scaled units, (n, g); ``d_k`` (n,) durations).

    ``phi rho = ((a phi + rho/a)^2 - (a phi - rho/a)^2) / 4`` for any ``a > 0``; replacing the convex square
    ``(a phi + rho/a)^2`` by its tangent at the iterate, ``s (2 (a phi + rho/a) - s)`` with ``s = a phi_k +
    rho_k / a``, gives a concave function ``<= phi rho`` everywhere and equal to it at the iterate, so
    ``L <= (2 s a phi + 2 s/a rho - s^2 - (a phi - rho/a)^2) / 4`` is a convex restriction of ``L <= phi rho``
    that the iterate meets (the SCA step of eq. 3's product).  ``a = sqrt(rho_k / phi_k)`` balances the two
    factors (the bound is then exact along ``phi/phi_k = rho/rho_k``); where a GBS has no airtime yet, ``phi_k``
    is taken as the slot's duration.  Returned: ``alpha``, ``inv_alpha``, ``s_alpha2 = 2 s a``,
    ``s_inv_alpha2 = 2 s / a`` and ``s2 = s^2`` (:data:`JOINT_BOUND_PARAMS`)."""
    rho = np.maximum(rho_k, _JOINT_RATE_FLOOR)
    ref = np.where(phi_k > 0, phi_k, np.broadcast_to(d_k[:, None], phi_k.shape))
    alpha = np.sqrt(rho / ref)
    s = alpha * phi_k + rho / alpha
    return {"alpha": alpha, "inv_alpha": 1.0 / alpha, "s_alpha2": 2.0 * s * alpha, "s_inv_alpha2": 2.0 * s / alpha,
            "s2": s ** 2}


def _hyperbolic(x: cp.Expression, y: cp.Expression, z: cp.Expression) -> cp.Constraint:
    """``x^2 <= y z`` with ``y, z >= 0``, elementwise, as a second-order cone ``||(2x, y - z)|| <= y + z``."""
    return cp.SOC(y + z, cp.vstack([2 * x, y - z]), axis=0)


def _cube_over_square(x: cp.Expression, y: cp.Expression, t: cp.Expression, r: cp.Variable) -> list:
    """``x^3 / y^2 <= t`` elementwise (x, y >= 0) with an auxiliary ``r``: ``x^2 <= r y`` and ``r^2 <= t x``.

    (Given the pair, ``x^4 <= r^2 y^2 <= t x y^2``; conversely ``r = x^2/y`` works.)  Two second-order cones
    instead of a power cone: Clarabel is faster and more robust on symmetric cones.
    """
    return [_hyperbolic(x, r, y), _hyperbolic(r, t, x)]


def _column(vec: cp.Expression, n: int, g: int) -> cp.Expression:
    """Repeat a length-``n`` expression as ``g`` columns, shape (n, g)."""
    return cp.reshape(vec, (n, 1), order="C") @ np.ones((1, g))


def build_block(n: int, g: int, u: ScaledUnits, kind: str, pieces: int = 1, with_budget: bool = False,
                corridor: int = 0) -> _Block:
    """One block (schedule, path or joint) as a DPP problem over ``n`` slots and ``g`` GBSs.

    ``kind == "schedule"`` (block a): the path is fixed (slot lengths are parameters); variables are durations,
    airtime, bits and slacks, and the link bound uses the exact rates at the slot ends (parameters).
    ``kind == "path"`` (block b): the airtime is fixed (a parameter); variables are the waypoints, durations,
    bits and slacks.  The durations stay free in (b) because the path's gain — better rates near a GBS — is only
    worth anything if the time it saves can be cut in the same solve; with durations fixed the path block has no
    reason to leave the straight line (measured: it moved < 1 m).  The link bound is the concave surrogate of
    :mod:`.bounds` with ``pieces`` affine pieces (1 where it is the tangent).  ``corridor`` > 0 (path and joint
    blocks) adds that many half-planes per slot, ``a_c[k] . q[k] >= b_c[k]`` and ``a_c[k] . q[k+1] >= b_c[k]``
    (parameters ``cA_c`` (n, 2), ``cB_c`` (n,)): the no-fly corridor.
    ``kind == "joint"``: the path block with the airtime a variable too, and ``L`` bounded by :func:`joint_bound`
    (parameters :data:`JOINT_BOUND_PARAMS`, (n, g)).  The TDMA, latency and captured-bits constraints are kept
    in ``block.tags`` for their duals (:data:`PRICED_ROWS`).
    """
    d = cp.Variable(n, pos=True, name="delta")
    w = cp.Variable(n, nonneg=True, name="w")             # induced-power slack, w = delta * y
    z = cp.Variable(n, nonneg=True, name="z")             # >= delta^2 / w
    t_blade = cp.Variable(n, nonneg=True, name="t_blade")  # >= l^2 / delta
    t_drag = cp.Variable(n, nonneg=True, name="t_drag")    # >= l^3 / delta^2
    t_cpu = cp.Variable(n, nonneg=True, name="t_cpu")      # >= I^3 / delta^2
    O = cp.Variable((n, g), nonneg=True, name="O")
    I = cp.Variable(n, nonneg=True, name="I")
    backlog = cp.Variable((n, g), nonneg=True, name="backlog")   # received minus processed at slot ends
    P: dict[str, cp.Parameter] = {"q": cp.Parameter(nonneg=True, name="q"),
                                  "w_k": cp.Parameter(n, nonneg=True, name="w_k")}
    V: dict[str, Any] = {"d": d, "w": w, "O": O, "I": I}
    if kind == "schedule":
        cons, L, ell, phi, slack_rhs = _schedule_rows(n, g, u, P, V, d, t_drag)
    elif kind in ("path", "joint"):
        cons, L, ell, phi, slack_rhs = _path_rows(n, g, u, P, V, d, t_drag, kind, pieces, corridor)
    else:  # pragma: no cover
        raise ValueError(kind)
    objective = ((u.blade_time + u.time_weight) * cp.sum(d) + u.blade_speed * cp.sum(t_blade)
                 + u.induced * cp.sum(w) + u.parasite * cp.sum(t_drag)
                 + u.transmit * cp.sum(phi) + u.computing * cp.sum(t_cpu))
    cons += [
        d >= _MIN_DURATION_UNITS,
        _hyperbolic(ell, d, t_blade),                                      # l^2 / delta <= t_blade
        _hyperbolic(d, w, z),                                              # delta^2 / w <= z
        cp.square(z) <= slack_rhs,                                         # delta^4/w^2 <= lin(w^2 + l^2/v0^2)
        tdma := cp.sum(phi, axis=1) <= d,                                  # TDMA
        O <= u.gbs_rate * _column(d, n, g),
        I <= u.uav_rate * d,
        *_cube_over_square(I, d, t_cpu, cp.Variable(n, nonneg=True, name="r_cpu")),   # I^3/delta^2 <= t_cpu
        # causality, eq. 4 (cumsum O <= cumsum L) as a non-negative backlog with a sparse recursion
        backlog[0] == L[0] - O[0], backlog[1:] == backlog[:-1] + L[1:] - O[1:],
        latency := cp.sum(I) + cp.sum(O) >= P["q"],                        # latency rule
        captured := cp.sum(I) + cp.sum(L) <= P["q"],                       # no more than captured
    ]
    if with_budget:
        P["budget"] = cp.Parameter(nonneg=True, name="budget")
        cons.append(cp.sum(d) <= P["budget"])
    block = _Block(cp.Problem(cp.Minimize(objective), cons), P, V)
    block.tags = {"tdma": tdma, "latency": latency, "captured": captured}
    return block


def _schedule_rows(n: int, g: int, u: ScaledUnits, P: dict, V: dict, d: Any, t_drag: Any) -> tuple:
    """Block (a)'s own rows: the path fixed (slot lengths, the exact rates at the slot ends are parameters),
    the airtime a variable; returns (rows, L, slot lengths, airtime, the induced-power slack's right side)."""
    cons = []
    L = V["L"] = cp.Variable((n, g), nonneg=True, name="L")
    ell = P["ell"] = cp.Parameter(n, nonneg=True, name="ell")
    phi = V["phi"] = cp.Variable((n, g), nonneg=True, name="phi")
    P["rhs_const"] = cp.Parameter(n, name="rhs_const")     # -w_k^2 + (V/v0)^2 l^2
    P["rate"] = cp.Parameter((n, g), nonneg=True, name="rate")
    P["ell3"] = cp.Parameter(n, nonneg=True, name="ell3")
    slack_rhs = 2 * cp.multiply(P["w_k"], V["w"]) + P["rhs_const"]
    cons += [d >= ell / u.v_max, L <= cp.multiply(P["rate"], phi),
             cp.multiply(P["ell3"], cp.power(d, -2)) <= t_drag]              # l^3 / delta^2 <= t_drag
    return cons, L, ell, phi, slack_rhs


def _path_rows(n: int, g: int, u: ScaledUnits, P: dict, V: dict, d: Any, t_drag: Any, kind: str, pieces: int,
               corridor: int) -> tuple:
    """The path and joint blocks' own rows: waypoints, slot lengths, the link's concave surrogate, the offload
    ``L = phi rho`` (path: airtime fixed) or its SCA bound (joint), the no-fly corridor; returns as
    :func:`_schedule_rows`."""
    cons = []
    q = V["q"] = cp.Variable((n + 1, 2), name="q")
    ell = cp.Variable(n, nonneg=True, name="ell")          # >= ||q[n+1] - q[n]||
    if kind == "path":
        phi = P["phi"] = cp.Parameter((n, g), nonneg=True, name="phi")
    else:
        phi = V["phi"] = cp.Variable((n, g), nonneg=True, name="phi")
    for name, shape in (("start", 2), ("end", 2), ("D_k", (n, 2))):
        P[name] = cp.Parameter(shape, name=name)
    P["w_k2"] = cp.Parameter(n, nonneg=True, name="w_k2")
    P["D_k2"] = cp.Parameter(n, nonneg=True, name="D_k2")
    D = q[1:] - q[:-1]
    lin_l2 = 2 * cp.sum(cp.multiply(P["D_k"], D), axis=1) - P["D_k2"]   # first-order lower bound of l^2
    slack_rhs = 2 * cp.multiply(P["w_k"], V["w"]) - P["w_k2"] + u.speed_ratio_sq * lin_l2
    cons += [q[0] == P["start"], q[n] == P["end"], cp.SOC(ell, D, axis=1), ell <= u.max_step, ell <= u.v_max * d,
             *_cube_over_square(ell, d, t_drag, cp.Variable(n, nonneg=True, name="r_drag"))]
    # The offload goes through an effective rate rho <= the concave surrogate a - c s of R at both slot
    # ends, s = ||q - w_g||^2 (epigraph variable per waypoint and GBS, so no large terms cancel), and
    # L = phi * rho with phi fixed: slots without airtime carry no degenerate "0 <= L <= 0" rows.
    P["gbs"] = cp.Parameter((g, 2), name="gbs")
    S = cp.Variable((n + 1, g), nonneg=True, name="S")
    ones = np.ones((n + 1, 1))
    for j in range(g):
        cons.append(cp.sum(cp.square(q - ones @ P["gbs"][j:j + 1, :]), axis=1) <= S[:, j])
    rate_lb = cp.Variable((n + 1, g), name="rate_lb")     # surrogate rate at each waypoint
    for piece in range(pieces):
        P[f"pa_{piece}"] = cp.Parameter((n + 1, g), name=f"pa_{piece}")
        P[f"pc_{piece}"] = cp.Parameter((n + 1, g), nonneg=True, name=f"pc_{piece}")
        cons.append(rate_lb <= P[f"pa_{piece}"] - cp.multiply(P[f"pc_{piece}"], S))
    rho = cp.Variable((n, g), nonneg=True, name="rho")
    cons += [rho <= rate_lb[:-1], rho <= rate_lb[1:]]     # the slot's worse end
    if kind == "path":
        L = V["L"] = cp.multiply(phi, rho)
    else:                                                  # L <= phi rho by its SCA bound (joint_bound)
        L = V["L"] = cp.Variable((n, g), nonneg=True, name="L")
        for name in JOINT_BOUND_PARAMS:
            P[name] = cp.Parameter((n, g), nonneg=True, name=name)
        cons.append(4 * L + cp.square(cp.multiply(P["alpha"], phi) - cp.multiply(P["inv_alpha"], rho))
                    <= cp.multiply(P["s_alpha2"], phi) + cp.multiply(P["s_inv_alpha2"], rho) - P["s2"])
    for c in range(corridor):                              # no-fly corridor: both slot ends in a half-plane
        P[f"cA_{c}"] = cp.Parameter((n, 2), name=f"cA_{c}")
        P[f"cB_{c}"] = cp.Parameter(n, name=f"cB_{c}")
        cons += [cp.sum(cp.multiply(P[f"cA_{c}"], q[:-1]), axis=1) >= P[f"cB_{c}"],
                 cp.sum(cp.multiply(P[f"cA_{c}"], q[1:]), axis=1) >= P[f"cB_{c}"]]
    return cons, L, ell, phi, slack_rhs


def build_conic_block(n: int, g: int, u: ScaledUnits, kind: str, values: dict[str, Any], pieces: int = 1,
                      with_budget: bool = False, corridor: int = 0,
                      template: "tuple[ConicProgram, dict[str, np.ndarray]] | None" = None,
                      ) -> tuple[ConicProgram, dict[str, np.ndarray]]:
    """The same block as :func:`build_block`, stated directly as a Clarabel program at ``values``.

    Row for row the constraints of :func:`build_block` (the parameters are numbers here), so both give the same
    optimum, with two differences of form.  ``l^3 / delta^2 <= t_drag`` of the schedule block is a
    :func:`_cube_over_square` with the constant ``l`` (cvxpy writes it through ``power(delta, -2)``).  And the
    on-board bits enter as one total ``I_tot`` over the leg's time ``T = sum delta``, with the computing energy
    ``kappa C^3 I_tot^3 / T^2`` and the cap ``I_tot <= f_U/C_U T``: on board the bits are all there from the
    start (no causality), only their sum enters the latency rules, and by Hoelder's inequality
    ``sum I^3/delta^2 >= (sum I)^3 / (sum delta)^2`` with equality at ``I[n] = I_tot delta[n] / T`` — the one
    optimum of the per-slot form, which meets every per-slot cap when the total meets its cap.  It saves two
    cones and two variables per slot; ``I`` per slot is returned as that share.  Returns the program and the
    variables' index arrays (``L`` of the path block is ``phi * rho`` and is read from ``rho``; ``I`` is
    ``I_tot`` there, spread over the slots by :class:`_ConicBlock`).
    """
    base, v = template or conic_block_template(n, g, u, kind, pieces, with_budget, corridor)
    prog = base.copy()
    A = Affine.of
    d, w, z, t_blade, t_drag, I, O, backlog = (v[k] for k in ("d", "w", "z", "t_blade", "t_drag", "I", "O",
                                                              "backlog"))
    idx: dict[str, np.ndarray] = {"d": d, "w": w, "O": O, "I": I}
    d_aff = A(d)
    if kind == "schedule":
        L = idx["L"] = v["L"]
        phi = idx["phi"] = v["phi"]
        r_drag = v["r_drag"]
        ell = Affine.constant(values["ell"])
        L_expr = A(L)
        slack_rhs = 2.0 * A(w, values["w_k"]) + values["rhs_const"]
        prog.leq(ell * (1.0 / u.v_max), d_aff)
        prog.leq(L_expr, A(phi, values["rate"]))
        prog.hyperbolic(ell, A(r_drag), d_aff)                       # l^3 / delta^2 <= t_drag with l fixed
        prog.hyperbolic(A(r_drag), A(t_drag), ell)
        prog.hyperbolic(ell, d_aff, A(t_blade))                      # l^2 / delta <= t_blade
    elif kind in ("path", "joint"):
        q = idx["q"] = v["q"]
        rho = idx["rho"] = v["rho"]
        S, rate_lb = v["S"], v["rate_lb"]
        if kind == "path":
            phi_val = np.asarray(values["phi"], dtype=float)
            L_expr = A(rho, phi_val)
        else:
            L = idx["L"] = v["L"]
            phi = idx["phi"] = v["phi"]
            L_expr = A(L)
            c = {name: np.asarray(values[name], dtype=float).reshape(-1) for name in JOINT_BOUND_PARAMS}
            # (a phi - rho/a)^2 <= 2 s a phi + 2 s/a rho - s^2 - 4 L  (joint_bound)
            prog.hyperbolic(A(phi, c["alpha"]) - A(rho, c["inv_alpha"]),
                            A(phi, c["s_alpha2"]) + A(rho, c["s_inv_alpha2"]) - 4.0 * A(L) - c["s2"],
                            Affine.constant(1.0, n * g))
        dx = A(q[1:, 0]) - A(q[:-1, 0])
        dy = A(q[1:, 1]) - A(q[:-1, 1])
        D_k = np.asarray(values["D_k"], dtype=float)
        lin_l2 = 2.0 * (dx * D_k[:, 0] + dy * D_k[:, 1]) - values["D_k2"]
        slack_rhs = 2.0 * A(w, values["w_k"]) - values["w_k2"] + u.speed_ratio_sq * lin_l2
        prog.zero(A(q[0]) - np.asarray(values["start"], dtype=float))
        prog.zero(A(q[n]) - np.asarray(values["end"], dtype=float))
        gbs = np.asarray(values["gbs"], dtype=float)
        for j in range(g):                                           # ||q - w_j||^2 <= S_j
            s_j = A(S[:, j])
            prog.soc(s_j + 1.0, [2.0 * (A(q[:, 0]) - gbs[j, 0]), 2.0 * (A(q[:, 1]) - gbs[j, 1]), s_j - 1.0])
        for piece in range(pieces):                                  # rate_lb <= a - c S
            prog.leq(A(rate_lb), np.asarray(values[f"pa_{piece}"], float).reshape(-1) -
                     A(S, np.asarray(values[f"pc_{piece}"], float)))
        for c in range(corridor):                                    # both slot ends in the half-plane
            normal = np.asarray(values[f"cA_{c}"], dtype=float)
            offset = np.asarray(values[f"cB_{c}"], dtype=float)
            for ends in (q[:-1], q[1:]):
                prog.leq(Affine.constant(offset), A(ends[:, 0], normal[:, 0]) + A(ends[:, 1], normal[:, 1]))
        if kind == "path":
            prog.leq(Affine.constant(phi_val.sum(axis=1)), d_aff, tag="tdma")
            prog.minimise(Affine.constant([phi_val.sum() * u.transmit]))
    else:  # pragma: no cover
        raise ValueError(kind)
    prog.hyperbolic(A(z), slack_rhs, Affine.constant(1.0, n))        # z^2 <= lin(w^2 + l^2/v0^2)
    # causality, eq. 4, as the non-negative backlog recursion
    prog.zero(A(backlog[0]) - L_expr.take(np.arange(g)) + A(O[0]))
    if n > 1:
        rest = np.arange(g, n * g)
        prog.zero(A(backlog[1:]) - A(backlog[:-1]) - L_expr.take(rest) + A(O[1:]))
    prog.leq(float(values["q"]), A(I) + A(O).sum(), tag="latency")   # latency rule
    prog.leq(A(I) + L_expr.sum(), float(values["q"]), tag="captured")   # no more than captured
    if with_budget:
        prog.leq(d_aff.sum(), float(values["budget"]))
    return prog, idx


def conic_block_template(n: int, g: int, u: ScaledUnits, kind: str, pieces: int = 1, with_budget: bool = False,
                         corridor: int = 0) -> tuple[ConicProgram, dict[str, np.ndarray]]:
    """The part of :func:`build_conic_block` that does not depend on the values: the variables (returned by
    name) and the rows without parameters.  A block builds it once per leg and copies it for every solve."""
    prog = ConicProgram()
    var = prog.var
    A = Affine.of
    # Variables that a hyperbolic or second-order cone below already keeps >= 0 (w, z, t_blade, t_drag, r_drag,
    # the on-board triple, ell, S) get no rows of their own: 15 % fewer rows, the same feasible set.
    v: dict[str, np.ndarray] = {"d": var(n)}
    for name in ("w", "z", "t_blade", "t_drag"):
        v[name] = var(n)
    for name in ("I", "t_cpu", "r_cpu"):                            # on-board bits in total (build_conic_block)
        v[name] = var(1)
    v["O"] = var(n, g, nonneg=True)
    v["backlog"] = var(n, g, nonneg=True)
    d, w, z, t_blade, t_drag, I, t_cpu, r_cpu, O = (v[k] for k in ("d", "w", "z", "t_blade", "t_drag", "I",
                                                                   "t_cpu", "r_cpu", "O"))
    d_aff = A(d)
    if kind == "schedule":
        _free_airtime(prog, v, n, g, d_aff, u)
        v["r_drag"] = var(n)
    elif kind in ("path", "joint"):
        q = v["q"] = var(n + 1, 2)
        ell_idx = var(n)
        r_drag = var(n)
        rho = v["rho"] = var(n, g, nonneg=True)
        ell = A(ell_idx)
        prog.soc(ell, [A(q[1:, 0]) - A(q[:-1, 0]), A(q[1:, 1]) - A(q[:-1, 1])])
        prog.leq(ell, u.max_step)
        prog.leq(ell, A(d, u.v_max))
        prog.hyperbolic(ell, A(r_drag), d_aff)                       # l^3 / delta^2 <= t_drag
        prog.hyperbolic(A(r_drag), A(t_drag), ell)
        prog.hyperbolic(ell, d_aff, A(t_blade))                      # l^2 / delta <= t_blade
        v["S"] = var(n + 1, g)
        rate_lb = v["rate_lb"] = var(n + 1, g)
        prog.leq(A(rho), A(rate_lb[:-1]))                            # the slot's worse end
        prog.leq(A(rho), A(rate_lb[1:]))
        if kind == "joint":
            _free_airtime(prog, v, n, g, d_aff, u)
    else:  # pragma: no cover
        raise ValueError(kind)
    prog.minimise(A(d, u.blade_time + u.time_weight) + A(t_blade, u.blade_speed) + A(w, u.induced)
                  + A(t_drag, u.parasite))
    prog.minimise(A(t_cpu, u.computing))
    prog.leq(_MIN_DURATION_UNITS, d_aff)
    prog.hyperbolic(d_aff, A(w), A(z))                               # delta^2 / w <= z
    prog.leq(A(O), A(np.repeat(d[:, None], g, axis=1)) * u.gbs_rate)   # delta[k] for each (k, j), row-major
    total_time = d_aff.sum()
    prog.leq(A(I), total_time * u.uav_rate)
    prog.hyperbolic(A(I), A(r_cpu), total_time)                      # I_tot^3 / T^2 <= t_cpu
    prog.hyperbolic(A(r_cpu), A(t_cpu), A(I))
    return prog, v


def _free_airtime(prog: ConicProgram, v: dict[str, np.ndarray], n: int, g: int, d_aff: Affine,
                  u: ScaledUnits) -> None:
    """The airtime ``phi`` and offloaded bits ``L`` as variables (schedule and joint blocks, into ``v``), with the
    TDMA rows ``sum_j phi[k, j] <= delta[k]`` (tagged for their duals) and the transmission energy ``P phi``."""
    v["L"] = prog.var(n, g, nonneg=True)
    phi = v["phi"] = prog.var(n, g, nonneg=True)
    prog.leq(Affine([(phi, np.ones((n, g)))], np.zeros(n)), d_aff, tag="tdma")
    prog.minimise(Affine.of(phi).sum() * u.transmit)


class _ConicBlock:
    """One leg's solves of one block shape through :func:`build_conic_block` (same interface as
    :class:`_Block`).  A :class:`_LegSolver` keeps one per shape, so its iterations share one Clarabel solver,
    updated in place (:class:`~.conic.ClarabelSession`); a new leg, or a new level, starts afresh."""

    use_dpp = False

    def __init__(self, n: int, g: int, u: ScaledUnits, kind: str, pieces: int, with_budget: bool, corridor: int):
        self.shape = (n, g, u, kind, pieces, with_budget, corridor)
        self.solves = 0
        self._values: dict[str, np.ndarray] = {}
        self.objective_value = np.nan
        self.session = ClarabelSession(_CONIC_SETTINGS)
        self._template = conic_block_template(n, g, u, kind, pieces, with_budget, corridor)
        self._rows: dict[str, np.ndarray] = {}
        self._duals: dict[str, np.ndarray] = {}

    def solve(self, values: dict[str, Any], solver: str) -> tuple[str, float, float]:
        n, g, u, kind, pieces, with_budget, corridor = self.shape
        t0 = time.perf_counter()
        prog, idx = build_conic_block(n, g, u, kind, values, pieces, with_budget, corridor, self._template)
        result = self.session.solve(prog)
        self.solves += 1
        self._values = {}
        self.objective_value = result.objective
        if result.x is not None:
            self._values = {name: result.x[i] for name, i in idx.items()}
            d = np.maximum(self._values["d"], 0.0)
            self._values["I"] = self._values["I"][0] * d / d.sum()          # the optimal share per slot
            if kind == "path":
                self._values["L"] = np.asarray(values["phi"], dtype=float) * self._values["rho"]
        self._duals = {}
        if result.z is not None:
            if not self._rows:                               # the rows of one shape are the same every solve
                self._rows = {tag: prog.rows(tag) for tag in PRICED_ROWS}
            self._duals = {tag: result.z[rows] for tag, rows in self._rows.items()}
        return result.status, time.perf_counter() - t0, result.solve_time_s

    def value(self, name: str) -> np.ndarray:
        return self._values[name]

    def dual(self, tag: str) -> np.ndarray:
        return self._duals[tag]


#: Compiled blocks, per thread: a cvxpy problem (and the Clarabel solver object cvxpy keeps in it) must not be
#: solved by two threads at once, so a thread pool gets one cache per worker thread, as a process pool does.
_LOCAL = threading.local()


#: Most compiled cvxpy blocks a thread keeps (least recently used dropped first).  A compiled 128-slot path block
#: holds tens of MB; uncapped, a K = 500 plan grew a worker to 880 MB.  (The default conic backend keeps none.)
CACHE_MAX_BLOCKS = 24


def compiled_blocks() -> "OrderedDict[tuple, _Block]":
    """This thread's cache of built blocks, keyed by (kind, slots, GBSs, units, pieces, budget, DPP)."""
    cache = getattr(_LOCAL, "blocks", None)
    if cache is None:
        cache = _LOCAL.blocks = OrderedDict()
    return cache


def cached_block(kind: str, n: int, g: int, units: ScaledUnits, pieces: int = 1,
                 with_budget: bool = False, use_dpp: bool = True, corridor: int = 0) -> tuple[_Block, bool]:
    """The block of this shape, built on first use; returns ``(block, newly_built)``.

    With ``use_dpp`` cvxpy compiles it once (on the first solve) and later solves only substitute parameter
    values; without, every solve re-canonicalises it (cheaper for large shapes, see ``dpp_max_slots``)."""
    geometric = kind in ("path", "joint")
    corridor = corridor if geometric else 0
    key = (kind, n, g, units, pieces if geometric else 0, with_budget, use_dpp) + ((corridor,) if corridor else ())
    cache = compiled_blocks()
    block = cache.get(key)
    if block is not None:
        cache.move_to_end(key)
        return block, False
    block = build_block(n, g, units, kind, pieces, with_budget, corridor)
    block.use_dpp = use_dpp
    cache[key] = block
    while len(cache) > CACHE_MAX_BLOCKS:
        cache.popitem(last=False)
    return block, True


def clear_cache() -> None:
    """Forget this thread's compiled problems (benchmarks use it to measure compile time)."""
    compiled_blocks().clear()


# ---------------------------------------------------------------------------------------------- objective
def leg_energy(waypoints: np.ndarray, durations: np.ndarray, airtime: np.ndarray, bits_onboard: np.ndarray,
               params: SystemParams) -> dict[str, float]:
    """True energy split of an iterate [J] from the physics (eq. 7 per slot at constant speed, ``P*phi``, DVFS)."""
    lengths = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.where(durations > 0, lengths / durations, 0.0)
    flight = float(np.sum(durations * propulsion_power(speed, params)))
    transmission = float(np.sum(transmission_energy(airtime, params)))
    computing = float(np.sum(computing_energy(bits_onboard, durations, params)))
    time_s = float(np.sum(durations))
    return {"flight": flight, "transmission": transmission, "computing": computing,
            "energy": flight + transmission + computing, "time": time_s,
            "objective": flight + transmission + computing + params.phi_time_weight * time_s}


# ---------------------------------------------------------------------------------------------- iterations
@dataclass
class _Iterate:
    q: np.ndarray          # (n+1, 2) [m]
    d: np.ndarray          # (n,) [s]
    phi: np.ndarray        # (n, G) [s]
    L: np.ndarray          # (n, G) [bit]
    O: np.ndarray          # (n, G) [bit]
    I: np.ndarray          # (n,) [bit]


class _LegSolver:
    """One leg's iterations on one level (holds the leg's data and units; fetches the blocks)."""

    def __init__(self, disc: Discretisation, q_bits: float, gbs_xy: np.ndarray, params: SystemParams,
                 options: TrajectoryOptions, leg: str, no_fly=None):
        self.disc, self.q_bits, self.params, self.options, self.leg = disc, float(q_bits), params, options, leg
        self.no_fly = no_fly if no_fly else None
        self.corridor = len(no_fly.convex_parts()) if self.no_fly is not None else 0
        self.n = disc.n_slots
        self.gbs = np.asarray(gbs_xy, dtype=float).reshape(-1, 2)[disc.gbs_indices]
        self.g_real = len(self.gbs)
        self.g = max(self.g_real, 1)                       # a GBS-less leg keeps one column with zero rate
        base = ScaledUnits.of(params, disc.delta_max_m)
        self.d_est = self.estimated_durations(base)
        # legs whose slots last far less than the base time unit (a hover of a fraction of a second) get
        # smaller units, in powers of two so that few shapes are compiled; otherwise squares of the scaled
        # durations fall to the solver's tolerance
        ratio = max(float(self.d_est.mean()), 1e-12) / base.time_s
        scale = float(2.0 ** np.clip(np.round(np.log2(ratio)), _MIN_UNIT_EXPONENT, 0))
        self.u = base if scale == 1.0 else ScaledUnits.of(params, disc.delta_max_m, scale)
        self.origin = disc.start_xy
        self.with_budget = options.time_budget_s is not None
        self.pieces = 1 if rate_is_convex_in_squared_distance(params) else 2
        self.compile_time = 0.0
        self.solver_time = 0.0
        self.wall_solve_time = 0.0
        self.use_dpp = self.n <= options.dpp_max_slots
        self._conic_blocks: dict[tuple[str, int], _ConicBlock] = {}
        self.last_joint: tuple[Any, np.ndarray] | None = None     # (block, its GBS columns) of the last joint solve

    def block(self, kind: str, g: int) -> _Block:
        """The cached block for this leg's shape with ``g`` GBS columns (construction counted as compile)."""
        t0 = time.perf_counter()
        corridor = self.corridor if kind in ("path", "joint") else 0
        if self.options.backend == "conic":
            block = self._conic_blocks.get((kind, g))
            if block is None:
                block = self._conic_blocks[(kind, g)] = _ConicBlock(self.n, g, self.u, kind, self.pieces,
                                                                    self.with_budget, corridor)
            return block
        block, new = cached_block(kind, self.n, g, self.u, self.pieces, self.with_budget, use_dpp=self.use_dpp,
                                  corridor=corridor)
        if new:
            self.compile_time += time.perf_counter() - t0
        return block

    # ---- helpers in SI
    def rates(self, q: np.ndarray) -> np.ndarray:
        """(n+1, G) true rates at the waypoints [bit/s] (zeros for a GBS-less leg)."""
        if self.g_real == 0:
            return np.zeros((len(q), 1))
        return rate_per_gbs(q, self.gbs, self.params)

    def _run(self, block: _Block, values: dict[str, Any]) -> str:
        status, wall, solver_time = block.solve(values, self.options.solver)
        if block.solves == 1 and block.use_dpp:   # first solve of a fresh problem: cvxpy's DPP compile
            self.compile_time += max(wall - solver_time, 0.0)
        self.wall_solve_time += wall
        self.solver_time += solver_time
        return status

    def schedule_step(self, it: _Iterate, d_lin: np.ndarray) -> tuple[str, _Iterate | None, float]:
        """Block (a) at path ``it.q``, slack linearised at durations ``d_lin``."""
        u = self.u
        lengths = np.linalg.norm(np.diff(it.q, axis=0), axis=1)
        ls = lengths / u.length_m
        w_k = induced_slack(lengths, d_lin, self.params) / u.time_s
        r = self.rates(it.q)
        values = {
            "ell": ls, "ell3": ls ** 3, "w_k": w_k, "rhs_const": -w_k ** 2 + u.speed_ratio_sq * ls ** 2,
            "rate": np.minimum(r[:-1], r[1:]) / u.rate_bps, "q": self.q_bits / u.bits,
        }
        if self.with_budget:
            values["budget"] = self.options.time_budget_s / u.time_s
        block = self.block("schedule", self.g)
        status = self._run(block, values)
        if status not in _OK + _OK_INACCURATE:
            return status, None, np.nan
        v = block.value
        new = _Iterate(q=it.q, d=np.maximum(v("d"), 0) * u.time_s,
                       phi=np.maximum(v("phi"), 0) * u.time_s,
                       L=np.maximum(v("L"), 0) * u.bits, O=np.maximum(v("O"), 0) * u.bits,
                       I=np.maximum(v("I"), 0) * u.bits)
        surrogate = block.objective_value * u.energy_j
        return status, new, surrogate

    def path_step(self, it: _Iterate, joint: bool = False) -> tuple[str, _Iterate | None, float]:
        """Block (b) at durations and airtime of ``it``, convexified at its path; with ``joint``, the joint
        block: the airtime free too, the offload bounded by :func:`joint_bound` at ``it``.

        Only the GBSs that got airtime enter (the others carry no bits with the airtime fixed; the joint block
        keeps them at none), so the block is built for that many columns — usually one or two of the leg's
        three.  Without airtime anywhere the joint step is a path step.
        """
        u, n, p = self.u, self.n, self.params
        qs = (it.q - self.origin) / u.length_m
        D_k = np.diff(qs, axis=0)
        lengths = np.linalg.norm(np.diff(it.q, axis=0), axis=1)
        w_k = induced_slack(lengths, it.d, p) / u.time_s
        # solver noise in unused airtime (1e-9 of a slot) only makes the block badly scaled: drop it
        phis = np.where(it.phi / u.time_s > _AIRTIME_FLOOR_UNITS, it.phi / u.time_s, 0.0)
        active = np.flatnonzero(phis.sum(axis=0) > 0) if self.g_real else np.zeros(0, dtype=int)
        joint = joint and len(active) > 0
        g = max(len(active), 1)
        values: dict[str, Any] = {
            "start": qs[0], "end": qs[-1], "w_k": w_k, "w_k2": w_k ** 2,
            "D_k": D_k, "D_k2": np.sum(D_k ** 2, axis=1), "q": self.q_bits / u.bits,
        }
        if self.with_budget:
            values["budget"] = self.options.time_budget_s / u.time_s
        if self.corridor:
            normal, offset = self.no_fly.separating_halfplanes(it.q)                 # (n, P, 2), (n, P) in m
            for c in range(self.corridor):
                values[f"cA_{c}"] = normal[:, c]
                values[f"cB_{c}"] = (offset[:, c] - normal[:, c] @ self.origin) / u.length_m
        if len(active):
            gbs = self.gbs[active]
            if not joint:
                values["phi"] = phis[:, active]
            values["gbs"] = (gbs - self.origin) / u.length_m                           # (g, 2) scaled
            s_k = np.sum((it.q[:, None, :] - gbs[None, :, :]) ** 2, axis=-1)          # (n+1, g) [m^2]
            r_k, c_left, c_right = rate_bound_slopes(s_k, p)
            slopes = [c_right] if self.pieces == 1 else [c_left, c_right]
            for piece, c in enumerate(slopes):                                          # R_lb = a - c s
                values[f"pa_{piece}"] = (r_k + c * s_k) / u.rate_bps
                values[f"pc_{piece}"] = c * u.length_m ** 2 / u.rate_bps
            if joint:
                values.update(joint_bound(phis[:, active], np.minimum(r_k[:-1], r_k[1:]) / u.rate_bps,
                                          np.maximum(it.d / u.time_s, _MIN_DURATION_UNITS)))
        else:                                   # no airtime anywhere: one dummy column that carries nothing
            values["phi"] = np.zeros((n, 1))
            values["gbs"] = np.zeros((1, 2))
            for piece in range(self.pieces):
                values[f"pa_{piece}"] = np.zeros((n + 1, 1))
                values[f"pc_{piece}"] = np.zeros((n + 1, 1))
        block = self.block("joint" if joint else "path", g)
        status = self._run(block, values)
        self.last_joint = (block, active) if joint and status in _OK else None
        if status not in _OK + _OK_INACCURATE:
            return status, None, np.nan
        v = block.value
        q = v("q") * u.length_m + self.origin
        q[0], q[-1] = self.disc.start_xy, self.disc.end_xy
        L = np.zeros((n, self.g))
        O = np.zeros((n, self.g))
        if len(active):
            L[:, active] = np.maximum(v("L"), 0) * u.bits
            O[:, active] = np.maximum(v("O"), 0) * u.bits
        phi = it.phi
        if joint:
            phi = np.zeros((n, self.g))
            phi[:, active] = np.maximum(v("phi"), 0) * u.time_s
        new = _Iterate(q=q, d=np.maximum(v("d"), 0) * u.time_s, phi=phi, L=L, O=O,
                       I=np.maximum(v("I"), 0) * u.bits)
        surrogate = block.objective_value * u.energy_j
        return status, new, surrogate

    def unused_gbs_would_pay(self, it: _Iterate) -> bool:
        """Whether, by the duals of the last joint block, airtime to a GBS that block left out would lower the
        objective at the path of ``it`` (the pricing step of column generation).

        Each unit of airtime to GBS ``j`` in slot ``k`` costs ``P + mu[k]`` (transmit power and the TDMA row's
        dual) and carries ``r_j[k]`` bits (the rate at the slot's worse end), each worth ``lam - nu``
        (the latency rule's dual, less the captured-bits rule's): the GBS's CPU is idle, so it processes them
        within the slot.  A negative reduced cost ``P + mu[k] - r_j[k] (lam - nu)`` anywhere (beyond 1e-3 of the
        cost) says a schedule block, which gives airtime to any GBS, would improve."""
        if self.last_joint is None:
            return False
        block, active = self.last_joint
        unused = np.setdiff1d(np.arange(self.g_real), active)
        if not len(unused):
            return False
        # last_joint holds only a block solved to optimality, so its duals are there
        reduced, cost = airtime_reduced_cost(block, self.rates(it.q)[:, unused], self.u)
        return bool(np.any(reduced < -1e-3 * cost))

    def objective(self, it: _Iterate) -> float:
        return leg_energy(it.q, it.d, it.phi, it.I, self.params)["objective"]

    def estimated_durations(self, units: ScaledUnits) -> np.ndarray:
        """Slot durations of the straight flight, or longer if the data needs it (Q over the best processing
        rate on the straight line), floored at the smallest duration the blocks allow."""
        d0 = self.disc.durations
        r = self.rates(self.disc.waypoints)
        best = float(np.minimum(r[:-1], r[1:]).max(initial=0.0))
        rate = self.params.uav_bits_per_s_max + min(best, self.params.gbs_bits_per_s_max)
        t_need = self.q_bits / rate
        floor = _MIN_DURATION_UNITS * units.time_s * 2.0 ** _MIN_UNIT_EXPONENT
        return np.maximum(np.maximum(d0, t_need / self.n), floor)

    def initial_linearisation(self) -> np.ndarray:
        """Durations at which block (a) first linearises the slack (:meth:`estimated_durations`)."""
        return np.maximum(self.d_est, _MIN_DURATION_UNITS * self.u.time_s)

    def infeasible(self, status: str) -> SegmentInfeasibleError:
        p = self.params
        straight_t = self.disc.length_m / reference_speed(p)
        onboard_t = self.q_bits / p.uav_bits_per_s_max
        r = self.rates(self.disc.waypoints)
        best = float(r.max(initial=0.0))
        if self.with_budget:
            bound = (f"time budget {self.options.time_budget_s:.1f} s (straight flight at V_max needs "
                     f"{self.disc.length_m / p.v_max_mps:.1f} s; on board alone needs {onboard_t:.1f} s at "
                     f"f_U/C_U = {p.uav_bits_per_s_max / 1e6:.2f} Mbit/s; best GBS rate on the straight line "
                     f"{best / 1e6:.2f} Mbit/s)")
        else:
            bound = (f"solver status {status!r} (straight flight {straight_t:.1f} s, on board alone "
                     f"{onboard_t:.1f} s, best GBS rate {best / 1e6:.2f} Mbit/s)")
        return SegmentInfeasibleError(f"leg {self.leg}: Q = {self.q_bits / 1e6:.3f} Mbit cannot be processed "
                                      f"under the limits: {bound}")

    def solve(self, prior_objective: float | None = None,
              start: "_Iterate | None" = None) -> tuple[_Iterate, dict[str, Any]]:
        """Iterations (joint or BCD, ``options.blocks``) from the discretisation's path and durations.

        ``prior_objective``: the true objective of the iterate this start was made from (the coarse solution,
        :func:`refined_discretisation`); the first iteration is then judged against it by the stopping rule, and
        the slack is first linearised at the start's own durations.  ``start``: that iterate on this leg's slots
        (:func:`refined_iterate`), from which the joint iterations start without a schedule solve."""
        n, g = self.n, self.g
        if start is not None:
            it = start
        else:
            it = _Iterate(q=self.disc.waypoints.copy(), d=self.disc.durations.copy(), phi=np.zeros((n, g)),
                          L=np.zeros((n, g)), O=np.zeros((n, g)), I=np.zeros(n))
        seeded = prior_objective is not None
        history: list[float] = [prior_objective] if seeded else []   # true objective after each iteration
        surrogate: list[float] = []
        statuses: list[str] = []
        d_lin = np.maximum(it.d, _MIN_DURATION_UNITS * self.u.time_s) if seeded else self.initial_linearisation()
        converged = False
        tol = self.options.rel_tol
        noise = 1e-6 * self.u.energy_j      # solver tolerance in absolute terms (matters only on tiny legs)
        current = self.objective(it) if start is not None else None   # true objective of the iterate

        def no_worse(value: float) -> bool:
            return current is None or value <= current * (1 + 1e-6) + noise

        joint = self.options.blocks == "joint" and self.g_real > 0
        geometric = self.options.stop_rule == "geometric"
        schedule_first = self.options.level_schedule in ("all", "final")
        price = joint and self.options.level_schedule == "priced"
        schedule_next = False
        for k in range(self.options.max_iterations):
            if not joint or not it.phi.any() or (k == 0 and schedule_first) or schedule_next:
                schedule_next = False
                status, after_a, s_a = self.schedule_step(it, d_lin)
                statuses.append(status)
                if after_a is None:
                    if k == 0 and current is None:
                        raise self.infeasible(status)
                    break
                value = self.objective(after_a)
                if not no_worse(value):
                    break          # an inaccurate solve that made things worse: keep the previous iterate
                it, current = after_a, value
                surrogate.append(s_a)
            status, after_b, s_b = self.path_step(it, joint=joint)
            statuses.append(status)
            value = self.objective(after_b) if after_b is not None else np.inf
            if after_b is not None and no_worse(value):
                it, current = after_b, value
                surrogate.append(s_b)
            history.append(current)
            d_lin = it.d
            if price:                       # after the level's first joint block, once: price the unused GBSs
                price = False
                if self.unused_gbs_would_pay(it):
                    schedule_next = True    # a schedule block next, and at least one more iteration
                    continue
            if changed_little(history, tol, geometric):
                converged = True
                break
        model_energy = (surrogate[-1] if surrogate else current) - self.params.phi_time_weight * float(it.d.sum())
        if seeded:
            history = history[1:]
        stats = {"iterations": len(history), "objective_history_j": history, "surrogate_history_j": surrogate,
                 "block_solves": len(statuses),
                 "model_energy_j": model_energy, "statuses": statuses,
                 "status": "converged" if converged else "iteration_cap" if len(history) ==
                 self.options.max_iterations else "stopped", "n_slots": n}
        return it, stats


def changed_little(history: "list[float]", tol: float, geometric: bool = False) -> bool:
    """Whether iterations with true objectives ``history`` (one per iteration, the start's first if known) have
    converged: the last one lowered the objective by at most ``tol`` of it (relative).  (A criterion over any two
    consecutive block solves stops too early: a path block that barely moves is often followed, one iteration
    later, by a large step once the slack is re-linearised.)

    ``geometric`` also stops when the last two steps shrink so fast that, continuing at their ratio ``r < 1``,
    all further steps together, ``step r / (1 - r)``, stay within ``tol`` — the joint iterations' typical
    pattern, a large step and then a small one, where the step rule needs one more iteration to confirm."""
    if len(history) < 2:
        return False
    step = history[-2] - history[-1]
    limit = tol * abs(history[-1])
    if step <= limit:
        return True
    if geometric and len(history) >= 3:
        before = history[-3] - history[-2]
        if 0 < step < before:
            ratio = step / before
            return step * ratio / (1.0 - ratio) <= limit
    return False


def repair_schedule(it: _Iterate, rates: np.ndarray, q_bits: float, params: SystemParams) -> _Iterate:
    """Remove the solver's tolerance-level violations (1e-8 relative) so the schedule is exactly feasible.

    In order: durations up to ``l / V_max``; airtime rows scaled into their slot (TDMA); offloaded bits clipped to
    ``airtime x`` the true rate at the slot's worse end; bits scaled so that no more than Q is handled; on-board
    and GBS bits clipped to their CPU caps and, slot by slot, to what each GBS has received (causality); received
    bits that are never processed trimmed, airtime cut to what the remaining bits need; and a shortfall against
    Q (the solver's tolerance, a few bits) made up on board where the CPU has room.
    """
    lengths = np.linalg.norm(np.diff(it.q, axis=0), axis=1)
    d = np.maximum(it.d, lengths / params.v_max_mps)
    phi = np.maximum(it.phi, 0.0)
    row = phi.sum(axis=1)
    over = row > d
    phi[over] *= (d[over] / row[over])[:, None]
    slot_rate = np.minimum(rates[:-1], rates[1:])
    L = np.minimum(np.maximum(it.L, 0.0), phi * slot_rate)
    I = np.minimum(np.maximum(it.I, 0.0), params.uav_bits_per_s_max * d)
    handled = I.sum() + L.sum()
    if handled > q_bits:
        scale = q_bits / handled if handled > 0 else 0.0
        L, I = L * scale, I * scale
    O = np.minimum(np.maximum(it.O, 0.0), params.gbs_bits_per_s_max * d[:, None])
    received = np.cumsum(L, axis=0)
    done = np.zeros(O.shape[1])
    for k in range(len(d)):
        O[k] = np.clip(np.minimum(O[k], received[k] - done), 0.0, None)
        done = done + O[k]
    # bits received but never processed serve nothing: trim them from the latest slots the backlog allows
    backlog = np.cumsum(L, axis=0) - np.cumsum(O, axis=0)          # >= 0 by construction
    excess = backlog[-1].copy() if len(d) else np.zeros(L.shape[1])
    for k in range(len(d) - 1, -1, -1):
        cut = np.clip(np.minimum(np.minimum(L[k], backlog[k:].min(axis=0)), excess), 0.0, None)
        L[k] -= cut
        backlog[k:] -= cut
        excess -= cut
    with np.errstate(divide="ignore", invalid="ignore"):            # airtime carrying no bits is pure cost
        phi = np.minimum(phi, np.where(slot_rate > 0, L / slot_rate, 0.0))
    # a shortfall of the solver's tolerance (bits) is made up on board where the CPU has room, stretching the
    # slots by the little time that takes if it has none (hover-short legs of a fraction of a second)
    deficit = q_bits - (I.sum() + O.sum())
    if deficit > 0:
        spare = params.uav_bits_per_s_max * d - I
        if spare.sum() < deficit:
            d = d + (deficit - spare.sum()) / params.uav_bits_per_s_max / len(d)
            spare = params.uav_bits_per_s_max * d - I
        I = I + spare * min(deficit / spare.sum(), 1.0)
    return _Iterate(q=it.q, d=d, phi=phi, L=L, O=O, I=I)


def refined_discretisation(coarse: Discretisation, q: np.ndarray, d: np.ndarray, delta_max_m: float,
                           slot_fill: float) -> Discretisation:
    """The fine slots of a coarse solution: each coarse slot of length ``l`` cut into ``ceil(l / (slot_fill
    Delta_max))`` equal slots (at least one) of the same speed, so the fine start flies exactly the coarse path
    and schedule, and every slot may still lengthen by ``1/slot_fill``.  (Giving slow slots more cuts, up to the
    straight-line discretisation's count, was measured: no lower energy.)"""
    cuts = slot_cuts(q, delta_max_m, slot_fill)
    path = polyline_path(q, cuts)
    durations = np.repeat(d / cuts, cuts)
    return Discretisation(start_xy=coarse.start_xy, end_xy=coarse.end_xy, n_slots=int(cuts.sum()),
                          delta_max_m=delta_max_m, gbs_indices=coarse.gbs_indices, waypoints=path,
                          durations=durations, speed_mps=coarse.speed_mps, detour=coarse.detour)


def slot_cuts(q: np.ndarray, delta_max_m: float, slot_fill: float) -> np.ndarray:
    """Fine slots per coarse slot in :func:`refined_discretisation`: ``ceil(l / (slot_fill Delta_max))``, >= 1."""
    lengths = np.linalg.norm(np.diff(q, axis=0), axis=1)
    return np.maximum(1, np.ceil(lengths / (slot_fill * delta_max_m) - 1e-9)).astype(int)


def refined_iterate(coarse: _Iterate, fine: Discretisation, cuts: np.ndarray) -> _Iterate:
    """The coarse iterate on the fine slots of :func:`refined_discretisation`: each coarse slot's airtime and
    bits shared among its fine slots in proportion to their durations (equal: one speed per coarse slot).

    It is feasible for the fine problem and has the coarse iterate's objective: within a coarse slot the rates
    are no worse than at its worse end, the backlog is linear between the coarse slot's two non-negative ends,
    and the energies are sums over time at one speed and one rate."""
    share = 1.0 / np.repeat(cuts, cuts)
    spread = lambda x: np.repeat(x, cuts, axis=0) * (share[:, None] if x.ndim == 2 else share)   # noqa: E731
    return _Iterate(q=fine.waypoints.copy(), d=fine.durations.copy(), phi=spread(coarse.phi),
                    L=spread(coarse.L), O=spread(coarse.O), I=spread(coarse.I))


def _coarse_to_fine(disc: Discretisation, q_bits: float, gbs_xy, params: SystemParams, options: TrajectoryOptions,
                    leg: str, no_fly) -> tuple["_LegSolver", _Iterate, dict[str, Any]]:
    """The iterations on ``disc``, or — for a leg of at least ``options.coarse_min_slots`` slots — first on slots
    ``options.coarse_factor`` times longer (itself solved coarse-to-fine, ``options.coarse_levels`` levels
    down), then on the refined coarse solution (:func:`refined_discretisation`) until an iteration improves it
    by less than ``rel_tol``.

    The coarse problem is a restriction of the fine one (a coarse slot is a run of fine slots at one speed; its
    rate bound, the worse end, is below every fine slot's), so its solution is a feasible fine start as good as
    the coarse optimum, and the fine iterations only improve on it — with ``1/coarse_factor`` of the slots for most
    iterations, and only as many fine slots as the path it found needs.  ``stats["levels"]`` lists the slots and
    iterations of every level, coarsest first."""
    factor = options.coarse_factor
    if factor <= 1 or options.coarse_levels < 1 or disc.n_slots < options.coarse_min_slots:
        solver = _LegSolver(disc, q_bits, gbs_xy, params, options, leg, no_fly=no_fly)
        it, stats = solver.solve()
        stats["levels"] = [{"slots": disc.n_slots, "iterations": stats["iterations"]}]
        return solver, it, stats
    t0 = time.perf_counter()
    coarse_options = replace(options, delta_max_m=disc.delta_max_m * factor, quantise_slots=False,
                             coarse_levels=options.coarse_levels - 1,
                             level_schedule="none" if options.level_schedule in ("final", "priced") else
                             options.level_schedule,
                             rel_tol=options.coarse_rel_tol or options.rel_tol,
                             max_iterations=options.coarse_max_iterations or options.max_iterations)
    coarse_disc = discretise(disc.start_xy, disc.end_xy, q_bits, gbs_xy, params, coarse_options, no_fly=no_fly)
    coarse, it_c, stats_c = _coarse_to_fine(coarse_disc, q_bits, gbs_xy, params, coarse_options, leg, no_fly)
    it_c = repair_schedule(it_c, coarse.rates(it_c.q), q_bits, params)
    fine_disc = refined_discretisation(coarse_disc, it_c.q, it_c.d, disc.delta_max_m, options.slot_fill)
    coarse_time = time.perf_counter() - t0
    solver = _LegSolver(fine_disc, q_bits, gbs_xy, params, options, leg, no_fly=no_fly)
    start = None
    if options.blocks == "joint":
        start = refined_iterate(it_c, fine_disc, slot_cuts(it_c.q, disc.delta_max_m, options.slot_fill))
    it, stats = solver.solve(prior_objective=coarse.objective(it_c), start=start)
    for key in ("compile_time", "solver_time", "wall_solve_time"):
        setattr(solver, key, getattr(solver, key) + getattr(coarse, key))
    levels = stats_c["levels"] + [{"slots": fine_disc.n_slots, "iterations": stats["iterations"]}]
    stats.update({"levels": levels, "coarse_iterations": sum(lv["iterations"] for lv in levels[:-1]),
                  "coarse_slots": coarse_disc.n_slots, "coarse_time_s": coarse_time,
                  "block_solves": stats["block_solves"] + stats_c["block_solves"],
                  "statuses": stats_c["statuses"] + stats["statuses"]})
    return solver, it, stats


def _straight_result(disc: Discretisation, q_bits: float, params: SystemParams, from_id: str, to_id: str,
                     g: int, elapsed: float) -> SegmentTrajectory:
    n = disc.n_slots
    zeros_g = np.zeros((n, g))
    e = leg_energy(disc.waypoints, disc.durations, zeros_g, np.zeros(n), params)
    stats = {"iterations": 0, "objective_history_j": [e["objective"]], "surrogate_history_j": [],
             "model_energy_j": e["energy"], "statuses": [], "status": "shortcut", "shortcut": True,
             "n_slots": n, "solve_time_s": elapsed, "compile_time_s": 0.0, "solver_time_s": 0.0}
    return SegmentTrajectory(from_id=from_id, to_id=to_id, q_bits=float(q_bits), waypoints=disc.waypoints,
                             durations=disc.durations, gbs_indices=disc.gbs_indices, airtime=zeros_g,
                             bits_onboard=np.zeros(n), bits_offloaded=zeros_g, bits_gbs_processed=zeros_g.copy(),
                             processed_bits=0.0, energy_flight_j=e["flight"], energy_transmission_j=0.0,
                             energy_computing_j=0.0, energy_j=e["energy"], time_s=e["time"], stats=stats)


def optimise_segment(start_xy, end_xy, q_bits: float, gbs_xy, params: SystemParams, *, from_id: str = "start",
                     to_id: str = "end", options: TrajectoryOptions | None = None,
                     no_fly=None) -> SegmentTrajectory:
    """Solve one leg (P3) from ``start_xy`` to ``end_xy`` carrying ``q_bits`` bits (MODEL.md).

    ``gbs_xy`` is the scenario's full (M, 2) GBS array; the ``options.max_gbs`` (default
    ``params.gbs_per_slot``) nearest to the leg are used.  A leg with ``q_bits == 0`` is the straight line at
    ``min(V_mr, V_max)`` without a solve (unless ``options.shortcut_zero_data`` is off).  ``no_fly`` (a
    :class:`~ebtas_mav.nofly.NoFlyMap`): the path keeps out of its zones (module docstring); a zero-data leg
    then follows the shortest path around them.

    Raises :class:`~ebtas_mav.errors.SegmentInfeasibleError` naming the leg, Q and the bound if the data cannot
    be processed (only possible with a time budget) or the solver fails on the first block.
    """
    options = options or TrajectoryOptions()
    leg = f"{from_id} -> {to_id}"
    q_bits = float(q_bits)
    if not np.isfinite(q_bits) or q_bits < 0:
        raise SegmentInfeasibleError(f"leg {leg}: Q must be a finite number >= 0 bits, got {q_bits!r}")
    start = np.asarray(start_xy, dtype=float).reshape(2)
    end = np.asarray(end_xy, dtype=float).reshape(2)
    if not (np.all(np.isfinite(start)) and np.all(np.isfinite(end))):
        raise SegmentInfeasibleError(f"leg {leg}: non-finite end points {start.tolist()} -> {end.tolist()}")
    t0 = time.perf_counter()
    disc = discretise(start, end, q_bits, gbs_xy, params, options, no_fly=no_fly)
    g_real = len(disc.gbs_indices)
    budget_ok = options.time_budget_s is None or float(disc.durations.sum()) <= options.time_budget_s
    nothing_to_do = q_bits == 0 and disc.length_m == 0.0         # no flight, no data: zero slots' worth of time
    if q_bits == 0 and (options.shortcut_zero_data or nothing_to_do) and budget_ok:
        return _straight_result(disc, q_bits, params, from_id, to_id, g_real, time.perf_counter() - t0)
    solver, it, stats = _coarse_to_fine(disc, q_bits, gbs_xy, params, options, leg, no_fly)
    it = repair_schedule(it, solver.rates(it.q), q_bits, params)
    stats.update({"shortcut": False, "solve_time_s": time.perf_counter() - t0,
                  "compile_time_s": solver.compile_time, "solver_time_s": solver.solver_time,
                  "cvxpy_time_s": solver.wall_solve_time - solver.solver_time})
    return segment_of(it, disc.gbs_indices, q_bits, params, from_id, to_id, stats)


def segment_of(it: _Iterate, gbs_indices: np.ndarray, q_bits: float, params: SystemParams, from_id: str,
               to_id: str, stats: dict[str, Any]) -> SegmentTrajectory:
    """An iterate in SI as the leg's :class:`SegmentTrajectory`, its energies from the physics (:func:`leg_energy`);
    the GBS columns beyond ``gbs_indices`` (a GBS-less leg's dummy one) are dropped."""
    cols = slice(0, len(gbs_indices))
    e = leg_energy(it.q, it.d, it.phi[:, cols], it.I, params)
    processed = float(it.I.sum() + it.O[:, cols].sum())
    return SegmentTrajectory(
        from_id=from_id, to_id=to_id, q_bits=float(q_bits), waypoints=it.q, durations=it.d,
        gbs_indices=gbs_indices, airtime=it.phi[:, cols].copy(), bits_onboard=it.I,
        bits_offloaded=it.L[:, cols].copy(), bits_gbs_processed=it.O[:, cols].copy(), processed_bits=processed,
        energy_flight_j=e["flight"], energy_transmission_j=e["transmission"], energy_computing_j=e["computing"],
        energy_j=e["energy"], time_s=e["time"], stats=stats)
