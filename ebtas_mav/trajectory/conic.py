"""A small builder of conic programs for Clarabel: affine rows in zero, non-negative and second-order cones.

The leg blocks of :mod:`.sca` are linear objectives over second-order cones.  cvxpy builds them generally
(canonicalisation, then a parameter tensor per shape for DPP) and, per solve, maps the parameters, formats the
cones and unpacks the solution — measured at about half of a leg's time, and a DPP compile that grows faster than
the slot count (1.9 s at 128 slots).  Here each block states its rows directly with numpy index arrays, so a solve is: collect the coefficients from
the current values (vectorised), place them by the block's :class:`Layout` (its sparsity, computed once per
structure), and hand them to Clarabel, read the variables back by index.  A :class:`ClarabelSession` solves one
block's programs of a leg in turn and updates its Clarabel solver in place after the first (Clarabel then skips
its setup); a leg starts with new sessions, so its answer is the same whatever a worker solved before.

Conventions (Clarabel's standard form ``min c'x  s.t.  A x + s = b, s in K``): an affine expression
``e(x) = C x + e0`` constrained to a cone ``K`` becomes rows ``A = -C``, ``b = e0`` (then ``s = e(x)``).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import numpy as np
import scipy.sparse as sp


class Affine:
    """``m`` affine rows over the program's variables: ``sum_t coef_t[i, :] . x[idx_t[i, :]] + const[i]``.

    Terms are pairs of ``(m, k)`` index and coefficient arrays (``k`` variables per row and term), so sums over
    slots and elementwise products with parameter arrays stay vectorised.
    """

    __slots__ = ("terms", "const", "_flat")
    __array_ufunc__ = None      # ``array - Affine`` must come here, not become an object array

    def __init__(self, terms: list[tuple[np.ndarray, np.ndarray]], const: np.ndarray):
        self.terms = terms
        self.const = const
        self._flat: np.ndarray | None = None

    def flat_coefficients(self) -> np.ndarray:
        """All terms' coefficients in one array (an expression is never changed once built, so it is kept)."""
        if self._flat is None:
            self._flat = np.concatenate([c.reshape(-1) for _, c in self.terms]) if self.terms else np.zeros(0)
        return self._flat

    @property
    def rows(self) -> int:
        return len(self.const)

    @classmethod
    def of(cls, idx: np.ndarray, coef: Any = 1.0) -> "Affine":
        """The variables ``idx`` (any shape, flattened to rows) times ``coef`` (scalar or broadcastable)."""
        idx = np.asarray(idx).reshape(-1, 1)
        if np.ndim(coef):
            coef = np.array(coef, dtype=float).reshape(-1, 1)
            if len(coef) != len(idx):
                raise ValueError(f"{len(coef)} coefficients for {len(idx)} variables")
        else:
            coef = np.full((len(idx), 1), float(coef))
        return cls([(idx, coef)], np.zeros(len(idx)))

    @classmethod
    def constant(cls, values: Any, rows: int | None = None) -> "Affine":
        values = np.asarray(values, dtype=float).reshape(-1)
        if rows is not None:
            values = np.broadcast_to(values, (rows,)).astype(float)
        return cls([], values.copy())

    def _lift(self, other: Any) -> "Affine":
        if isinstance(other, Affine):
            return other
        return Affine.constant(other, self.rows)

    def __add__(self, other: Any) -> "Affine":
        other = self._lift(other)
        if other.rows != self.rows:
            raise ValueError(f"adding {other.rows} rows to {self.rows}")
        return Affine(self.terms + other.terms, self.const + other.const)

    __radd__ = __add__

    def __neg__(self) -> "Affine":
        return self * -1.0

    def __sub__(self, other: Any) -> "Affine":
        return self + (-self._lift(other))

    def __rsub__(self, other: Any) -> "Affine":
        return self._lift(other) + (-self)

    def __mul__(self, factor: Any) -> "Affine":
        """Scale by a scalar or by one factor per row."""
        f = np.asarray(factor, dtype=float)
        col = f.reshape(-1, 1) if f.ndim else f
        return Affine([(i, c * col) for i, c in self.terms], self.const * f.reshape(-1) if f.ndim else
                      self.const * f)

    __rmul__ = __mul__

    def sum(self) -> "Affine":
        """One row: the sum of all rows."""
        return Affine([(i.reshape(1, -1), c.reshape(1, -1)) for i, c in self.terms],
                      np.array([self.const.sum()]))

    def take(self, rows: Any) -> "Affine":
        """A subset (or reordering) of the rows."""
        return Affine([(i[rows], c[rows]) for i, c in self.terms], self.const[rows])


@dataclass
class ConicSolution:
    status: str               #: "optimal", "optimal_inaccurate" or Clarabel's status otherwise
    x: np.ndarray | None
    objective: float          #: ``c'x + constant``
    solve_time_s: float       #: Clarabel's own solve time
    iterations: int
    z: np.ndarray | None = None   #: the dual, one entry per row (>= 0 on non-negative rows, :meth:`ConicProgram.rows`)


@dataclass
class ConicProgram:
    """``min c'x + c0`` over variables declared with :meth:`var`, constraints added by cone."""

    n_vars: int = 0
    objective_terms: list[Affine] = field(default_factory=list)
    objective_const: float = 0.0
    _zero: list[Affine] = field(default_factory=list)
    _nonneg: list[Affine] = field(default_factory=list)
    _soc: list[tuple[int, list[Affine]]] = field(default_factory=list)
    tags: dict[str, Affine] = field(default_factory=dict)   #: named rows (:meth:`leq`), to read their duals

    def var(self, *shape: int, nonneg: bool = False) -> np.ndarray:
        """Indices of a new variable of ``shape``; ``nonneg`` adds ``x >= 0``."""
        size = int(np.prod(shape)) if shape else 1
        idx = np.arange(self.n_vars, self.n_vars + size).reshape(shape)
        self.n_vars += size
        if nonneg:
            self.nonneg(Affine.of(idx))
        return idx

    def minimise(self, expr: Affine) -> None:
        """Add ``sum`` of ``expr``'s rows to the objective."""
        self.objective_terms.append(expr)

    def zero(self, expr: Affine) -> None:
        """``expr == 0`` row by row."""
        self._zero.append(expr)

    def nonneg(self, expr: Affine) -> None:
        """``expr >= 0`` row by row."""
        self._nonneg.append(expr)

    def leq(self, lhs: Any, rhs: Any, tag: str | None = None) -> None:
        """``lhs <= rhs`` row by row (either side may be a constant); ``tag`` names the rows for :meth:`rows`."""
        if not isinstance(lhs, Affine):
            lhs = rhs._lift(lhs)
        elif not isinstance(rhs, Affine):
            rhs = lhs._lift(rhs)
        expr = rhs - lhs
        self.nonneg(expr)
        if tag is not None:
            self.tags[tag] = expr

    def rows(self, tag: str) -> np.ndarray:
        """The rows of Clarabel's data (and of a solution's dual ``z``) that the rows tagged ``tag`` became; their
        duals are the objective's decrease per unit of slack added to them."""
        expr = self.tags[tag]
        for placed, first, stride in self._placed():
            if placed is expr:
                return first + stride * np.arange(expr.rows)
        raise KeyError(tag)   # pragma: no cover - tags are only made by leq

    def soc(self, head: Affine, tail: Sequence[Affine]) -> None:
        """``||(tail_1[i], ..., tail_k[i])|| <= head[i]`` for every row ``i`` (one cone of dimension k+1 each)."""
        self._soc.append((1 + len(tail), [head, *tail]))

    def hyperbolic(self, x: Affine, y: Affine, z: Affine) -> None:
        """``x^2 <= y z`` with ``y, z >= 0``, as ``||(2x, y - z)|| <= y + z``."""
        self.soc(y + z, [2.0 * x, y - z])

    # ---- assembly
    def _placed(self):
        """Every constrained expression with its first row and row stride in Clarabel's ``A``, in cone order
        (zero rows, non-negative rows, then each second-order cone block, its parts interleaved)."""
        offset = 0
        for group in (self._zero, self._nonneg):
            for expr in group:
                yield expr, offset, 1
                offset += expr.rows
        for dim, parts in self._soc:
            for j, expr in enumerate(parts):
                yield expr, offset + j, dim
            offset += parts[0].rows * dim

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """The values of ``A``'s entries (before duplicates are summed) and of ``b``, in :meth:`_placed` order:
        all a program of a known :class:`Layout` needs to be handed to Clarabel."""
        vals, consts = [], []
        for expr, _, _ in self._placed():
            vals.append(expr.flat_coefficients())
            consts.append(expr.const)
        return -np.concatenate(vals), np.concatenate(consts)

    def copy(self) -> "ConicProgram":
        """A program with the same variables and rows, to which more rows can be added (the rows are shared)."""
        return ConicProgram(self.n_vars, list(self.objective_terms), self.objective_const, list(self._zero),
                            list(self._nonneg), list(self._soc), dict(self.tags))

    def objective_vector(self) -> tuple[np.ndarray, float]:
        """``(c, c0)`` of the objective ``c'x + c0``."""
        c = np.zeros(self.n_vars)
        c0 = self.objective_const
        for expr in self.objective_terms:
            for i, coef in expr.terms:
                np.add.at(c, i.reshape(-1), coef.reshape(-1))
            c0 += float(expr.const.sum())
        return c, c0

    def layout(self) -> "Layout":
        """Where this program's coefficients go in Clarabel's data (:class:`Layout`)."""
        import clarabel

        rows, cols, b_pos = [], [], []
        for expr, first, stride in self._placed():
            row_of = first + stride * np.arange(expr.rows)
            for i, _ in expr.terms:
                rows.append(np.repeat(row_of, i.shape[1]) if i.shape[1] > 1 else row_of)
                cols.append(i.reshape(-1))
            b_pos.append(row_of)
        n_rows = sum(e.rows for e in self._zero + self._nonneg) + sum(p[0].rows * d for d, p in self._soc)
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        # CSC order: by column, then row; duplicate (row, column) pairs share one stored entry
        keys, entry_slot = np.unique(cols.astype(np.int64) * n_rows + rows, return_inverse=True)
        indptr = np.searchsorted(keys // n_rows, np.arange(self.n_vars + 1)).astype(np.int64)
        cones: list = []
        n_zero = sum(e.rows for e in self._zero)
        n_nonneg = sum(e.rows for e in self._nonneg)
        if n_zero:
            cones.append(clarabel.ZeroConeT(n_zero))
        if n_nonneg:
            cones.append(clarabel.NonnegativeConeT(n_nonneg))
        for dim, parts in self._soc:
            cones.extend(clarabel.SecondOrderConeT(dim) for _ in range(parts[0].rows))
        return Layout(n_vars=self.n_vars, n_rows=n_rows, entry_slot=entry_slot.reshape(-1),
                      indices=(keys % n_rows).astype(np.int64), indptr=indptr, b_pos=np.concatenate(b_pos),
                      cones=cones)

    def assemble(self, layout: "Layout | None" = None):
        """``(c, c0, A, b, cones)`` for Clarabel (``layout``: this program's, if already known)."""
        layout = layout or self.layout()
        vals, consts = self.coefficients()
        c, c0 = self.objective_vector()
        return c, c0, layout.matrix(vals), layout.rhs(consts), layout.cones

    def solve(self, settings: Iterable[dict[str, Any]] = ({},)) -> ConicSolution:
        """Solve with a fresh Clarabel solver, trying ``settings`` in turn until one reaches "Solved"."""
        return ClarabelSession(settings, reuse=False).solve(self)


@dataclass
class Layout:
    """The structure of a program's Clarabel data — the sparsity of ``A``, where each coefficient and constant
    goes, the cones — which programs built by the same code for the same shape share.  Given it, a program is
    handed to Clarabel from :meth:`ConicProgram.coefficients` alone."""

    n_vars: int
    n_rows: int
    entry_slot: np.ndarray     #: stored entry of ``A`` (CSC order) each coefficient is added to
    indices: np.ndarray        #: CSC row indices
    indptr: np.ndarray         #: CSC column pointers
    b_pos: np.ndarray          #: row of ``b`` each constant goes to
    cones: list

    def fits(self, prog: ConicProgram, vals: np.ndarray, consts: np.ndarray) -> bool:
        """Whether ``prog`` has this layout's sizes.  Only the sizes are compared: programs of one layout are
        built by the same code for the same shape (the :class:`ClarabelSession` contract)."""
        return prog.n_vars == self.n_vars and len(vals) == len(self.entry_slot) and len(consts) == len(self.b_pos)

    def data(self, vals: np.ndarray) -> np.ndarray:
        """The stored entries of ``A`` (duplicates summed)."""
        return np.bincount(self.entry_slot, weights=vals, minlength=len(self.indices))

    def matrix(self, vals: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((self.data(vals), self.indices, self.indptr), shape=(self.n_rows, self.n_vars))

    def rhs(self, consts: np.ndarray) -> np.ndarray:
        b = np.empty(self.n_rows)
        b[self.b_pos] = consts
        return b


def _settings(extra: dict[str, Any]):
    import clarabel

    s = clarabel.DefaultSettings()
    s.verbose = False
    s.presolve_enable = False       # presolve drops rows with infinite bounds (these programs have none); data
    for key, value in extra.items():  # updates need the rows as given
        setattr(s, key, value)
    return s


class ClarabelSession:
    """Solves programs of one structure one after another (a block's iterations on one leg): programs built
    by the same code for the same shape, so that they differ in their coefficients only.

    The first program gets a fresh ``clarabel.DefaultSolver`` with ``settings[0]``; with ``reuse`` the later ones
    update that solver's data in place (``solver.update``: same sparsity, so Clarabel keeps its symbolic
    factorisation and equilibration and skips its setup, which took a quarter to a third of its time on the leg
    blocks).  A program the update does not solve to "Solved", or that the first settings do not, is solved
    again by fresh solvers with ``settings`` in turn.  The answers depend only on the programs this session has
    solved, so a leg solved with its own sessions gives the same answer bit for bit on any worker.
    """

    def __init__(self, settings: Iterable[dict[str, Any]] = ({},), reuse: bool = True):
        self.settings = tuple(settings)
        self.reuse = reuse
        self.layout: Layout | None = None
        self._solver = None
        self.updates = 0

    def solve(self, prog: ConicProgram) -> ConicSolution:
        import clarabel

        vals, consts = prog.coefficients()
        if self.layout is None or not self.layout.fits(prog, vals, consts):
            self.layout = prog.layout()
            self._solver = None
        layout = self.layout
        c, c0 = prog.objective_vector()
        b = layout.rhs(consts)
        if self._solver is not None:
            solver, self._solver = self._solver, None
            try:
                solver.update(q=c, A=layout.data(vals), b=b)
                result = solver.solve()
            except BaseException as exc:  # Clarabel raises PanicException (a BaseException) on some failures
                if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                    raise
                result = None
            if result is not None:
                solution = _solution(result, c, c0)
                if solution.status == "optimal":
                    self._solver = solver
                    self.updates += 1
                    return solution
        A = layout.matrix(vals)
        P = sp.csc_matrix((layout.n_vars, layout.n_vars))
        best = ConicSolution("not solved", None, np.nan, 0.0, 0)
        for k, extra in enumerate(self.settings):
            t0 = time.perf_counter()
            try:
                solver = clarabel.DefaultSolver(P, c, A, b, layout.cones, _settings(extra))
                result = solver.solve()
            except BaseException as exc:
                if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                    raise
                best = ConicSolution(f"solver_error: {exc}", None, np.nan, time.perf_counter() - t0, 0)
                continue
            best = _solution(result, c, c0)
            if best.status == "optimal":
                if self.reuse and k == 0:
                    self._solver = solver
                break
        return best


def _solution(result, c: np.ndarray, c0: float) -> ConicSolution:
    status = str(result.status)
    status = {"Solved": "optimal", "AlmostSolved": "optimal_inaccurate"}.get(status, status)
    x = np.asarray(result.x, dtype=float)
    return ConicSolution(status, x, float(c @ x) + c0, float(result.solve_time), int(result.iterations),
                         np.asarray(result.z, dtype=float))
