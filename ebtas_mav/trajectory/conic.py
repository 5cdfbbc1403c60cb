"""A small builder of conic programs for Clarabel: affine rows in zero, non-negative and second-order cones.

The leg blocks of :mod:`.sca` are linear objectives over second-order cones.  cvxpy builds them generally
(canonicalisation, then a parameter tensor per shape for DPP) and, per solve, maps the parameters, formats the
cones and unpacks the solution — measured at about half of a leg's time, and a DPP compile that grows faster than
the slot count (1.9 s at 128 slots).  Here each block states its rows directly with numpy index arrays, so a
solve is: assemble the sparse matrix from the current values (vectorised, well under a millisecond), hand it to
a fresh ``clarabel.DefaultSolver``, read the variables back by index.  Nothing depends on earlier solves, so a
leg's answer is the same whatever a worker solved before.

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

    __slots__ = ("terms", "const")
    __array_ufunc__ = None      # ``array - Affine`` must come here, not become an object array

    def __init__(self, terms: list[tuple[np.ndarray, np.ndarray]], const: np.ndarray):
        self.terms = terms
        self.const = const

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


@dataclass
class ConicProgram:
    """``min c'x + c0`` over variables declared with :meth:`var`, constraints added by cone."""

    n_vars: int = 0
    objective_terms: list[Affine] = field(default_factory=list)
    objective_const: float = 0.0
    _zero: list[Affine] = field(default_factory=list)
    _nonneg: list[Affine] = field(default_factory=list)
    _soc: list[tuple[int, list[Affine]]] = field(default_factory=list)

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

    def leq(self, lhs: Any, rhs: Any) -> None:
        """``lhs <= rhs`` row by row (either side may be a constant)."""
        if not isinstance(lhs, Affine):
            lhs = rhs._lift(lhs)
        elif not isinstance(rhs, Affine):
            rhs = lhs._lift(rhs)
        self.nonneg(rhs - lhs)

    def soc(self, head: Affine, tail: Sequence[Affine]) -> None:
        """``||(tail_1[i], ..., tail_k[i])|| <= head[i]`` for every row ``i`` (one cone of dimension k+1 each)."""
        self._soc.append((1 + len(tail), [head, *tail]))

    def hyperbolic(self, x: Affine, y: Affine, z: Affine) -> None:
        """``x^2 <= y z`` with ``y, z >= 0``, as ``||(2x, y - z)|| <= y + z``."""
        self.soc(y + z, [2.0 * x, y - z])

    # ---- assembly
    def _triplets(self, expr: Affine, row_of: np.ndarray):
        rows, cols, vals = [], [], []
        for i, c in expr.terms:
            rows.append(np.repeat(row_of, i.shape[1]) if i.shape[1] > 1 else row_of)
            cols.append(i.reshape(-1))
            vals.append(-c.reshape(-1))
        return rows, cols, vals

    def assemble(self):
        """``(c, c0, A, b, cones)`` for Clarabel."""
        import clarabel

        rows, cols, vals, b = [], [], [], []
        cones: list = []
        offset = 0

        def put(expr: Affine, row_of: np.ndarray) -> None:
            r, c, v = self._triplets(expr, row_of)
            rows.extend(r)
            cols.extend(c)
            vals.extend(v)

        for group, cone in ((self._zero, clarabel.ZeroConeT), (self._nonneg, clarabel.NonnegativeConeT)):
            count = 0
            for expr in group:
                row_of = offset + count + np.arange(expr.rows)
                put(expr, row_of)
                bb = np.empty(expr.rows)
                bb[:] = expr.const
                b.append(bb)
                count += expr.rows
            if count:
                cones.append(cone(count))
                offset += count
        for dim, parts in self._soc:
            m = parts[0].rows
            bb = np.empty(m * dim)
            for j, expr in enumerate(parts):
                row_of = offset + j + dim * np.arange(m)
                put(expr, row_of)
                bb[j::dim] = expr.const
            b.append(bb)
            cones.extend(clarabel.SecondOrderConeT(dim) for _ in range(m))
            offset += m * dim
        A = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(offset, self.n_vars))
        A.sum_duplicates()
        c = np.zeros(self.n_vars)
        c0 = self.objective_const
        for expr in self.objective_terms:
            for i, coef in expr.terms:
                np.add.at(c, i.reshape(-1), coef.reshape(-1))
            c0 += float(expr.const.sum())
        return c, c0, A, np.concatenate(b), cones

    def solve(self, settings: Iterable[dict[str, Any]] = ({},)) -> ConicSolution:
        """Solve with a fresh Clarabel solver, trying ``settings`` in turn until one reaches "Solved"."""
        import clarabel

        c, c0, A, b, cones = self.assemble()
        P = sp.csc_matrix((self.n_vars, self.n_vars))
        best = ConicSolution("not solved", None, np.nan, 0.0, 0)
        for extra in settings:
            s = clarabel.DefaultSettings()
            s.verbose = False
            for key, value in extra.items():
                setattr(s, key, value)
            t0 = time.perf_counter()
            try:
                result = clarabel.DefaultSolver(P, c, A, b, cones, s).solve()
            except BaseException as exc:  # Clarabel raises PanicException (a BaseException) on some failures
                if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                    raise
                best = ConicSolution(f"solver_error: {exc}", None, np.nan, time.perf_counter() - t0, 0)
                continue
            status = str(result.status)
            status = {"Solved": "optimal", "AlmostSolved": "optimal_inaccurate"}.get(status, status)
            x = np.asarray(result.x, dtype=float)
            best = ConicSolution(status, x, float(c @ x) + c0, float(result.solve_time), int(result.iterations))
            if status == "optimal":
                break
        return best
