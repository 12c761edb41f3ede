"""Strict-priority hierarchical QP (HQP) on joint velocities, Section 3.3 of the paper.

Math (Eq. (8)-(10)). A hierarchy is an ordered list of levels, highest priority first; level ``i``
holds the rows ``lower_i <= A_i qd <= upper_i`` (``lower == upper`` is an equality row, ``±inf`` a
missing side). Level ``i`` is the QP

    min_{qd, w_i}  1/2 qd^T Q_i qd + w_i^T Q_wi w_i
    s.t.           lower_k <= A_k qd + w_k* <= upper_k      for every k < i
                   lower_i <= A_i qd + w_i  <= upper_i

where ``w_k*`` is the optimal slack of level ``k``, fixed once level ``k`` is solved. Here
``Q_i = damping * I + diag(cost_i)`` (``Level.cost``, zero by default: a level's own joint-velocity
regularisation, which binds no level below, since only its slack is fixed) and
``Q_wi = diag(slack_weight_i)`` (identity by default).
For a given ``qd`` the best slack is ``w_i = clip(A_i qd, lower_i, upper_i) - A_i qd``, so each
level minimises its weighted squared distance to its feasible band while every level above keeps
exactly the violation it was left with. The command is the ``qd`` of the last level.

Units: ``qd`` is in whatever the rows are written in (rad/s and m/s for the velocity controller of
the paper); a row's slack has that row's units. ``violations`` are Euclidean norms of the slacks.

Robustness measures, and why:

* Fixed rows are relaxed. Eq. (10) taken literally fixes every higher row at its optimum; the
  active fixed inequalities plus the fixed equalities of a partially met level then outnumber the
  free degrees of freedom and are inconsistent at round-off level, which makes the lower QPs
  degenerate or falsely infeasible. So each fixed inequality row is widened by ``tolerance`` on
  both sides, and the equality rows of a level that was not met become a ``±tolerance`` band. The
  equality rows of a met level stay exact equalities (they are consistent by construction). A
  lower level may therefore spend up to ``tolerance`` of a higher level's rows.
* A level whose rows have no finite bound at all (``Level.unbounded``: a speed cap on tools
  nobody guides) is met by any ``qd``: it is skipped, and nothing of it reaches the levels below.
* Box rows (:meth:`Level.box`, or any rows that each select one joint) are fixed as simple
  bounds on ``qd``, always widened by ``tolerance`` so that bounds merged from several rows
  cannot cross by round-off. A box level under simple bounds only (the joint limits at the top)
  has a closed-form solution, used instead of a QP.
* The fixed slack ``w_k*`` is recomputed from the returned ``qd`` rather than read from a solver,
  so ``qd_k*`` satisfies the rows fixed from it exactly; daqp's primal tolerance is kept 10x
  below ``tolerance``, and a level whose fixed rows come out (just) infeasible has them widened to
  contain the solution of the level above before it is retried.
* Crossed bounds (``lower > upper`` in one row, e.g. a joint already past its limit, where the CBF
  bound of Eq. (14) demands a faster recovery than the velocity limit of Eq. (15) allows) leave no
  feasible slack at all. Both bounds of such a row are clamped to one value before solving:
  ``crossed_bounds="nearest_zero"`` (default) takes the value of the crossed interval
  ``[upper, lower]`` closest to zero, i.e. the least motion along that row; in the CBF-vs-velocity
  case this is the velocity limit, the bound the hardware enforces anyway. ``"midpoint"`` takes
  ``(lower + upper) / 2``. Clamped rows are reported in ``HQPSolution.clamped_rows``.
* The damping keeps every level's Hessian positive definite (daqp needs it) and selects the
  minimum-norm ``qd`` in whatever freedom all the levels leave, as null-space projection does.
* No backend output is used unchecked: it must be finite and lie within the simple bounds and
  fixed rows it was solved under (and, with slack variables, its own rows up to the slack it
  reports), allowing ``10 tolerance``, times the row's norm where that exceeds 1 (the same
  distance in ``qd`` for a row of any scale). A result that fails, a failed solve and an
  exception raised by daqp or Drake all send the level down the fallback chain of
  ``_DaqpBackend`` (hard rows warm, then cold; slack variables; slack variables with a proximal
  term; Clarabel), with the reasons in ``HQPSolution.message``; rejected outputs are counted in
  ``solver_rejections``. daqp (an active-set method) now and then calls a degenerate but
  feasible level infeasible: on random, deliberately degenerate hierarchies (4000 cascades, and
  300 adversarial ones with rows of norm up to 1000) ~1 level solve in 90 needed a fallback and
  none reached Clarabel (~ms). Only if all of them fail is the command zero with
  ``HQPStatus.SOLVER_FAILURE``: stopping is the safe fallback, a NaN command never is.

Backends: ``"daqp"`` (dual active set; persistent ``daqp.Model`` per level position, updated and
warm-started from the previous tick) and ``"drake_clarabel"`` (Drake ``MathematicalProgram`` +
Clarabel interior point, rebuilt every call, ~ms; for cross-checks). The daqp backend solves a
level over ``qd`` alone first: its equality rows are folded into the cost (their slack is exactly
``b - A qd``) and its inequality rows are hard, so a met level leaves them zero slack (Eq. (10)
with the damping would trade a damping-sized slack for a smaller ``|qd|``). If daqp calls that
infeasible, the level's rows cannot all be met, and it is solved as Eq. (10) states it: a slack
variable per row, ``x = [qd; w]``, every row hard, a diagonal Hessian. A level with both kinds
of rows keeps the hard solution only if its multipliers show that Eq. (10) would give no
inequality row more than ``tolerance`` of slack. The Clarabel backend states Eq. (10) literally,
so the two are independent formulations of the same QP.

daqp's soft-constraint mode (sense 8 with per-row weights) is never used: in daqp 0.11.0 it
returned ``x`` up to 21 rad/s outside its own hard simple bounds with an exit flag >= 1, called
feasible problems infeasible, and on one input corrupted the heap and aborted the process
(``tests/hqp/data/daqp_soft_call_abort.npz``, which the tests replay in a subprocess). An abort
cannot be caught, so that mode is avoided, not wrapped.
"""

from __future__ import annotations

import enum
import functools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import daqp
import numba
import numpy as np

__all__ = ["HQPSolution", "HQPStatus", "HierarchicalQP", "Level", "LevelStatus"]

# daqp's sense flags: 0 a plain inequality, 5 an equality.
#: Default ``damping`` of :class:`HierarchicalQP` (Q_i = damping I on every level).
DEFAULT_DAMPING = 1e-6
_EQUALITY = 5
_INFEASIBLE = -1  # daqp exit flag


@functools.lru_cache(maxsize=8)
def _identity(n: int) -> np.ndarray:
    """A shared, read-only identity: Level.box's default rows, built once per size."""
    eye = np.eye(n)
    eye.setflags(write=False)
    return eye


# Box structure of read-only row matrices (Level.box's identity, a task's constant selection
# rows), keyed by id with the array kept alive so the id cannot be reused.
_BOX_CACHE: dict[int, tuple] = {}
# Read-only per-row slack weights already checked (a task's constant weights), by id.
_CHECKED_WEIGHTS: dict[int, np.ndarray] = {}


def _box_structure(A: np.ndarray, checked: bool = False) -> tuple | None:
    """(box_index, box_identity, box_unique) when every row of A selects one joint with
    coefficient 1 (joint limits written as identity rows), else (None, False, False).

    Cached for read-only matrices. Returns None when A is not cached and not yet ``checked``
    (finite), so the caller checks it first and a cached A never needs the check again.
    """
    cached = _BOX_CACHE.get(id(A))
    if cached is not None and cached[0] is A:
        return cached[1:]
    if not checked:
        return None
    m, n = A.shape
    result = (None, False, False)
    if m == n and A is _identity(m):
        result = (np.arange(m), True, True)
    elif m:
        index = np.empty(m, dtype=np.intp)
        kind = _selection_rows(A, index)
        if kind:
            result = (index, kind == 3, kind >= 2)
    if not A.flags.writeable and len(_BOX_CACHE) < 64:
        _BOX_CACHE[id(A)] = (A, *result)
    return result


@numba.njit(cache=True)
def _selection_rows(A, index):
    """0 unless every row of A has exactly one nonzero entry and it is 1 (its column goes to
    ``index``); then 1, 2 if no column repeats, 3 if A is the identity."""
    m, n = A.shape
    for r in range(m):
        index[r] = -1
        for c in range(n):
            a = A[r, c]
            if a != 0.0:
                if a != 1.0 or index[r] >= 0:
                    return 0
                index[r] = c
        if index[r] < 0:
            return 0
    seen = np.zeros(n, dtype=np.bool_)
    identity = m == n
    for r in range(m):
        if seen[index[r]]:
            return 1
        seen[index[r]] = True
        identity = identity and index[r] == r
    return 3 if identity else 2


@numba.njit(cache=True)
def _bounds_summary(lower, upper):
    """(smallest gap upper − lower, equality rows): the gap is NaN if a bound is NaN or a row
    has the same infinity on both sides, −inf if a row has lower = +inf or upper = −inf, as
    numpy's min of the gaps would be (0.0 for no rows)."""
    smallest, equalities = math.inf, 0
    for r in range(len(lower)):
        gap = upper[r] - lower[r]
        if gap != gap:
            return math.nan, 0
        if gap < smallest:
            smallest = gap
        if gap == 0.0:
            equalities += 1
    return (smallest if len(lower) else 0.0), equalities


@numba.njit(cache=True)
def _any_finite(a):
    """Whether some entry of the 1-D array a is finite."""
    for x in a:
        if math.isfinite(x):
            return True
    return False


@numba.njit(cache=True)
def _all_finite(a):
    """Whether every entry of the 1-D array a is finite."""
    for x in a:
        if not math.isfinite(x):
            return False
    return True


@numba.njit(cache=True)
def _all_finite_2d(A):
    """Whether every entry of the 2-D array A (any layout) is finite."""
    for r in range(A.shape[0]):
        for c in range(A.shape[1]):
            if not math.isfinite(A[r, c]):
                return False
    return True


def _rows(bound, m: int) -> np.ndarray:
    """A bound as one value per row; a scalar is repeated (np.broadcast_to is slower)."""
    bound = np.asarray(bound, dtype=float)
    return np.full(m, bound) if bound.ndim == 0 else bound


class Level:
    """One priority level: the rows ``lower <= A @ qd <= upper``.

    ``A`` is ``(m, n)``, ``lower``/``upper`` are ``(m,)``; ``±inf`` marks a missing side and
    ``lower[j] == upper[j]`` an equality row. ``lower > upper`` is accepted and clamped by the
    solver (module docstring). ``slack_weight`` is ``Q_w`` of Eq. (10): a positive scalar or one
    weight per row. ``cost`` (None or ``(n,)``, >= 0) adds ``diag(cost)`` to the level's ``Q_i``
    (e.g. damped least squares on some joints). Treat a Level as immutable once built; build a
    new one every tick.

    Raises ``ValueError`` naming the level on bad shapes, NaN, a non-finite ``A``, a row whose
    lower bound is ``+inf`` or whose upper bound is ``-inf``, a non-positive weight or a negative
    or non-finite cost.
    """

    __slots__ = (
        "A",
        "lower",
        "upper",
        "name",
        "slack_weight",
        "n_equalities",
        "has_crossed_bounds",
        "box_index",
        "box_unique",
        "box_identity",
        "cost",
        "unbounded",
    )

    def __init__(
        self,
        A,
        lower,
        upper,
        name: str = "",
        slack_weight: float | np.ndarray = 1.0,
        cost: np.ndarray | None = None,
    ):
        # A plain slotted class: this runs for every level of every tick, where a frozen
        # dataclass's per-field __setattr__ cost more than the checks themselves.
        A = np.asarray(A, dtype=float)
        lower = np.asarray(lower, dtype=float)
        upper = np.asarray(upper, dtype=float)
        self.name = name
        if A.ndim != 2:
            raise ValueError(f"level {name!r}: A must be 2-D (m, n), got shape {A.shape}")
        m = A.shape[0]
        if lower.shape != (m,) or upper.shape != (m,):
            raise ValueError(
                f"level {name!r}: lower and upper must have shape ({m},) to match A "
                f"{A.shape}, got {lower.shape} and {upper.shape}"
            )
        if lower is upper:  # an equality task's b: no gaps to inspect
            if not _all_finite(lower):
                raise ValueError(f"level {name!r}: lower or upper contains NaN or inf")
            n_equalities, smallest_gap = m, 0.0
        else:
            # One pass over the bounds (a numba kernel: on rows this short, numpy's reductions
            # cost more in call overhead than in arithmetic).
            smallest_gap, n_equalities = _bounds_summary(lower, upper)
            if not smallest_gap > -math.inf:
                self._raise_bad_bounds(lower, upper)
        box = _box_structure(A)  # a cached (constant, read-only) A was checked when first seen
        if box is None:
            if not _all_finite_2d(A):
                raise ValueError(f"level {name!r}: A contains NaN or inf")
            box = _box_structure(A, checked=True)
        if slack_weight.__class__ is float or isinstance(slack_weight, (int, float)):
            if not 0.0 < slack_weight < math.inf:
                raise ValueError(f"level {name!r}: slack_weight must be positive and finite")
            slack_weight = float(slack_weight)
        elif (
            id(slack_weight) in _CHECKED_WEIGHTS
            and _CHECKED_WEIGHTS[id(slack_weight)] is slack_weight
        ):
            pass  # a constant, read-only weight vector already checked
        else:
            slack_weight = np.asarray(slack_weight, dtype=float)
            if slack_weight.shape != (m,):
                raise ValueError(f"level {name!r}: slack_weight must be a scalar or ({m},)")
            if not (np.isfinite(slack_weight).all() and (slack_weight > 0).all()):
                raise ValueError(f"level {name!r}: slack_weight must be positive and finite")
            if not slack_weight.flags.writeable and len(_CHECKED_WEIGHTS) < 64:
                _CHECKED_WEIGHTS[id(slack_weight)] = slack_weight
        if cost is not None:
            cost = np.asarray(cost, dtype=float)
            if cost.shape != (A.shape[1],) or not (_all_finite(cost) and (cost >= 0).all()):
                raise ValueError(
                    f"level {name!r}: cost must be None or ({A.shape[1]},) finite and >= 0"
                )
        self.A, self.lower, self.upper, self.slack_weight = A, lower, upper, slack_weight
        self.cost = cost
        self.n_equalities = n_equalities
        self.has_crossed_bounds = bool(smallest_gap < 0.0)
        # Rows without a finite bound (e.g. a speed cap on tools nobody guides) bind nothing.
        self.unbounded = bool(
            m and smallest_gap == math.inf and not (_any_finite(lower) or _any_finite(upper))
        )
        self.box_index, self.box_identity, self.box_unique = box

    def __repr__(self) -> str:
        return f"Level(name={self.name!r}, rows={self.m}, n={self.n})"

    def _raise_bad_bounds(self, lower: np.ndarray, upper: np.ndarray) -> None:
        if np.isnan(lower).any() or np.isnan(upper).any():
            raise ValueError(f"level {self.name!r}: lower or upper contains NaN")
        raise ValueError(
            f"level {self.name!r}: a row has lower = +inf or upper = -inf "
            f"(rows {np.flatnonzero((lower == np.inf) | (upper == -np.inf)).tolist()})"
        )

    @property
    def m(self) -> int:
        """Number of rows."""
        return self.A.shape[0]

    @property
    def n(self) -> int:
        """Number of decision variables (joint velocities)."""
        return self.A.shape[1]

    @classmethod
    def equality(cls, A, b, name: str = "", *, slack_weight: float | np.ndarray = 1.0) -> Level:
        """Equality task ``A @ qd = b`` (``lower = upper = b``)."""
        b = np.asarray(b, dtype=float)
        return cls(A, b, b, name, slack_weight)

    @classmethod
    def box(
        cls,
        n: int,
        lower,
        upper,
        name: str = "",
        *,
        index: np.ndarray | None = None,
        slack_weight: float | np.ndarray = 1.0,
    ) -> Level:
        """Box rows ``lower[j] <= qd[index[j]] <= upper[j]``; ``index`` defaults to ``0..n-1``.

        ``lower``/``upper`` are scalars or one value per row. ``index`` may repeat a joint, e.g. to
        keep the joint-position CBF rows (Eq. (14)) and the velocity-limit rows (Eq. (15)) as
        separate rows of one level. Once solved, box rows reach the levels below as simple bounds
        on ``qd``, which daqp handles without constraint rows.
        """
        if index is None:
            A = _identity(n)
        else:
            index = np.asarray(index)
            if index.ndim != 1 or not np.issubdtype(index.dtype, np.integer):
                raise ValueError(f"level {name!r}: index must be a 1-D integer array")
            if index.size and (index.min() < 0 or index.max() >= n):
                raise ValueError(f"level {name!r}: index out of range [0, {n})")
            A = np.zeros((index.size, n))
            A[np.arange(index.size), index] = 1.0
        m = A.shape[0]
        # The constructor recognises the selection rows as a box.
        return cls(A, _rows(lower, m), _rows(upper, m), name, slack_weight)


class HQPStatus(enum.StrEnum):
    """Outcome of a whole cascade; the most severe condition wins.

    ``OPTIMAL``: every level met. ``RELAXED``: some level is not fully met (its slack absorbs the
    rest; the levels above are unaffected). ``CLAMPED_BOUNDS``: some row had crossed bounds that
    were clamped (levels may also be relaxed, see ``HQPSolution.relaxed``). ``SOLVER_FAILURE``: a
    level QP failed or gave a non-finite result; the command is zero.
    """

    OPTIMAL = "optimal"
    RELAXED = "relaxed"
    CLAMPED_BOUNDS = "clamped_bounds"
    SOLVER_FAILURE = "solver_failure"


class LevelStatus(enum.StrEnum):
    """Outcome of one level: met (``||w|| <= slack_tolerance``), relaxed, failed, not solved."""

    MET = "met"
    RELAXED = "relaxed"
    FAILED = "failed"
    NOT_SOLVED = "not_solved"


@dataclass(eq=False, slots=True)
class HQPSolution:
    """Result of :meth:`HierarchicalQP.solve`.

    ``qdot`` (n,) is the command. ``slacks[i]`` is ``w_i* = clip(A_i qdot, lower_i, upper_i) -
    A_i qdot`` for the returned command and the clamped bounds; ``violations[i] = ||w_i*||_2``.
    ``clamped_rows[i]`` lists the rows of level ``i`` whose crossed bounds were clamped;
    ``level_times_s[i]`` is the wall time spent on level ``i`` (assembly, QP, slack) in seconds.
    On ``SOLVER_FAILURE`` the command is zero and the slacks describe that zero command, i.e.
    what stopping costs each level. ``message`` names the failing level and why, or lists the
    levels that needed a fallback formulation (empty in the normal case).
    """

    qdot: np.ndarray
    slacks: list[np.ndarray]
    violations: list[float]
    status: HQPStatus
    level_status: list[LevelStatus]
    level_names: list[str]
    level_times_s: list[float]
    clamped_rows: list[np.ndarray]
    message: str = ""

    @property
    def ok(self) -> bool:
        """False only on solver failure; otherwise ``qdot`` is the (possibly relaxed) optimum."""
        return self.status is not HQPStatus.SOLVER_FAILURE

    @property
    def relaxed(self) -> bool:
        """True if some solved level was not fully met."""
        return LevelStatus.RELAXED in self.level_status

    @property
    def clamped(self) -> bool:
        """True if some row had crossed bounds that were clamped."""
        return any(rows.size for rows in self.clamped_rows)


class _Stack:
    """Constraint rows in daqp's layout, grown level by level.

    ``lower``/``upper``/``sense`` hold ``n`` simple bounds on ``qd`` (the fixed box rows, merged)
    followed by one entry per general row, whose coefficients are the rows of ``A``. The first
    ``rows`` general rows are fixed by solved levels (``sense`` ``_EQUALITY`` for an exact
    equality, else 0); the space after them is scratch a backend may use for the level it solves.
    """

    def __init__(self, n: int, capacity: int) -> None:
        self.capacity = capacity
        self.A = np.zeros((capacity, n))
        self.lower = np.empty(n + capacity)
        self.upper = np.empty(n + capacity)
        self.sense = np.zeros(n + capacity, dtype=np.intc)
        self.rows = 0
        # The A a backend already copied into the scratch rows, so that fixing it needs no copy.
        self.scratch_A: np.ndarray | None = None

    def contain(self, qd: np.ndarray) -> None:
        """Widen the fixed rows and simple bounds just enough to contain ``qd``."""
        n, rows = qd.shape[0], self.rows
        np.minimum(self.lower[:n], qd, out=self.lower[:n])
        np.maximum(self.upper[:n], qd, out=self.upper[:n])
        if rows:
            value = self.A[:rows] @ qd
            lower, upper = self.lower[n : n + rows], self.upper[n : n + rows]
            missed = (value < lower) | (value > upper)
            np.minimum(lower, value, out=lower)
            np.maximum(upper, value, out=upper)
            # An exact equality that qd misses becomes the narrow band between the two values.
            self.sense[n : n + rows][missed] = 0


@numba.njit(cache=True)
def _slack(A, qd, lower, upper, identity, equalities, Aq, w):
    """Aq = A qd (qd itself if ``identity``) and the slack w = clip(A qd, lower, upper) − A qd
    (lower − A qd if every row is an equality); returns w·w."""
    w_sq = 0.0
    for r in range(len(lower)):
        if identity:
            v = qd[r]
        else:
            v = 0.0
            for c in range(len(qd)):
                v += A[r, c] * qd[c]
        Aq[r] = v
        if equalities:
            s = lower[r] - v
        else:
            s = min(max(v, lower[r]), upper[r]) - v
        w[r] = s
        w_sq += s * s
    return w_sq


@numba.njit(cache=True)
def _fix_box(lower, upper, w, tol, index, L, U):
    """Merge solved box rows into the simple bounds: ``L[j] = max(L[j], lower - w* - tol)``,
    ``U[j] = min(U[j], upper - w* + tol)`` for each row's joint ``j = index[r]`` (may repeat)."""
    for r in range(len(lower)):
        j = index[r]
        L[j] = max(L[j], lower[r] - w[r] - tol)
        U[j] = min(U[j], upper[r] - w[r] + tol)


@numba.njit(cache=True)
def _fix_rows(lower, upper, w, Aq, tol, met, start, lo, up, sense):
    """``lower - w* - tol <= A qd <= upper - w* + tol`` into ``lo``/``up`` from ``start`` on,
    sense 0, except an equality row (for which ``lower - w*`` is ``A qd*`` itself): exact if
    the level was ``met``, else the band ``A qd* ± tol``."""
    for r in range(len(lower)):
        k = start + r
        if lower[r] == upper[r]:
            if met:
                lo[k] = Aq[r]
                up[k] = Aq[r]
                sense[k] = _EQUALITY
                continue
            lo[k] = Aq[r] - tol
            up[k] = Aq[r] + tol
        else:
            lo[k] = lower[r] - w[r] - tol
            up[k] = upper[r] - w[r] + tol
        sense[k] = 0


_NO_WEIGHTS = np.empty(0)
_ALL_ROWS = np.empty(0, dtype=np.bool_)


@numba.njit(cache=True)
def _fold_equalities(A, b, weight, weights, eq, diagonal, H, f):
    """H = diag(diagonal) + 2 Aᵀ W A and f = −2 Aᵀ W b over the rows of ``eq`` (every row when
    it is empty), W = ``weights`` per row or the scalar ``weight`` when ``weights`` is empty."""
    m, n = A.shape
    for i in range(n):
        f[i] = 0.0
        for j in range(n):
            H[i, j] = 0.0
        H[i, i] = diagonal[i]
    for r in range(m):
        if len(eq) and not eq[r]:
            continue
        w2 = 2.0 * (weights[r] if len(weights) else weight)
        for i in range(n):
            a = w2 * A[r, i]
            if a == 0.0:
                continue
            f[i] -= a * b[r]
            for j in range(n):
                H[i, j] += a * A[r, j]


@numba.njit(cache=True)
def _excess(x, n_bounds, A, rows, lower, upper, allowance):
    """How far ``x`` lies outside the rows it was solved under beyond ``allowance``: 0 inside,
    inf if anything is not finite. daqp's layout: ``lower``/``upper[:n_bounds]`` bound
    ``x[:n_bounds]``, the next ``rows`` entries bound ``A[:rows] x``, whose allowance is scaled by
    ``max(1, |A_r|)`` (the same distance in ``x`` for a row of any scale)."""
    for v in x:
        if not math.isfinite(v):
            return math.inf
    worst = 0.0
    for i in range(n_bounds):
        miss = max(lower[i] - x[i], x[i] - upper[i]) - allowance
        if not miss <= worst:  # NaN included
            worst = miss
    for r in range(rows):
        v = 0.0
        for c in range(A.shape[1]):
            v += A[r, c] * x[c]
        miss = max(lower[n_bounds + r] - v, v - upper[n_bounds + r])
        if not miss <= allowance:  # only then is the row's norm needed
            norm_sq = 0.0
            for c in range(A.shape[1]):
                norm_sq += A[r, c] * A[r, c]
            miss -= allowance * max(1.0, math.sqrt(norm_sq))
            if not miss <= worst:
                worst = miss
    return math.inf if worst != worst else worst


class _Checked:
    """The output check of the backends: a result that is not finite or lies outside the rows
    it was solved under is rejected (and counted); the level goes on down its fallback chain."""

    def __init__(self, tolerance: float) -> None:
        # 10x the fixed-row relaxation: well above daqp's primal tolerance (0.1 tolerance, in
        # its own scaled units) and Clarabel's, far below any broken output worth catching.
        self.allowance = 10.0 * tolerance
        self.rejections = 0

    def check(self, x, n_bounds: int, A, rows: int, lower, upper) -> str:
        """Why ``x`` is rejected (``_excess``), or "" if it is not."""
        excess = _excess(x, n_bounds, A, rows, lower, upper, self.allowance)
        if excess == 0.0:
            return ""
        self.rejections += 1
        what = "not finite" if excess == math.inf else f"{excess:.3g} outside its rows"
        return f"output rejected: {what}"


class _Model:
    """One persistent daqp model: updated in place and warm-started from its previous solve,
    set up from scratch when there is none or the warm solve fails; every output checked."""

    def __init__(self, settings: dict, checker: _Checked) -> None:
        self._settings = settings
        self._checker = checker
        self._model: daqp.Model | None = None
        # Passing sense drops daqp's warm start, so it is passed only when it changed.
        self._sense_bytes = b""
        self.setups = 0

    def solve(self, H, H_changed: bool, f, A, lower, upper, sense, before_cold=None):
        """``min 1/2 x^T H x + f^T x`` over daqp's rows, warm, else cold (``before_cold()``
        first), but not after a warm solve that reports the rows infeasible: a cold one would
        repeat the verdict, and the model stays to warm-start the next tick. Returns ``(x, lam,
        error, infeasible)``: ``x`` None on failure, ``lam`` daqp's multipliers, ``infeasible``
        whether daqp's last word was that the rows are infeasible."""
        error = ""
        if self._model is not None:
            model, sense_bytes = self._model, sense.tobytes()
            update = {
                "H": H if H_changed else None,
                "f": f,
                # daqp cannot update an empty A; a model without rows keeps its empty one.
                "A": A if A.shape[0] else None,
                "bupper": upper,
                "blower": lower,
                "sense": sense if sense_bytes != self._sense_bytes else None,
            }
            self._sense_bytes = sense_bytes
            x, lam, error, exitflag = self._attempt(
                lambda: model.update(**update), model, A, lower, upper
            )
            if x is not None:
                return x, lam, "", False
            if exitflag == _INFEASIBLE:
                return None, None, f"{error} (warm)", True
            error += "; "
        self._model = None
        if before_cold is not None:
            before_cold()
        self.setups += 1
        try:
            model = daqp.Model()
            model.settings = self._settings
        except Exception as exc:
            return None, None, f"{error}daqp raised {exc!r}", False
        x, lam, cold_error, exitflag = self._attempt(
            lambda: model.setup(H, f, A, upper, lower, sense)[0], model, A, lower, upper
        )
        if x is not None or exitflag == _INFEASIBLE:  # a clean verdict warm-starts next tick
            self._model, self._sense_bytes = model, sense.tobytes()
        return x, lam, error + cold_error, x is None and exitflag == _INFEASIBLE

    def _attempt(self, prepare, model, A, lower, upper):
        """``prepare()`` (an update or setup: its exit flag), a solve and the output check.
        Returns ``(x, lam, error, exitflag)``; any daqp error is a failed attempt."""
        try:
            flag = prepare()
            if flag < 0:
                return None, None, f"daqp setup or update failed (exit flag {flag})", flag
            x, _, exitflag, info = model.solve()
        except Exception as exc:
            return None, None, f"daqp raised {exc!r}", None
        if exitflag == _INFEASIBLE:
            return None, None, "infeasible (daqp exit flag -1)", exitflag
        if exitflag < 1:
            return None, None, f"daqp exit flag {exitflag}", exitflag
        n_bounds, rows, allowance = lower.shape[0] - A.shape[0], A.shape[0], self._checker.allowance
        if _excess(x, n_bounds, A, rows, lower, upper, allowance):
            return None, None, self._checker.check(x, n_bounds, A, rows, lower, upper), exitflag
        return x, info["lam"], "", exitflag


class _SlackQP:
    """Eq. (10) as written for one level: ``x = [qd; w]``, a slack per row, every row hard.

    Cost ``curvature/2 |qd|^2 + f^T x + w^T W w`` (``f`` is zero but for proximal terms) under
    the stack's simple bounds on ``qd``, its fixed rows and ``lower <= A qd + w <= upper``. The
    Hessian is diagonal and constant, which daqp applies at no cost (equality rows folded into
    it would make it dense: ~10x slower updates at 70 rows). Arrays and model are kept, so a
    level that stays unmeetable is solved warm.
    """

    def __init__(self, n, n_fixed, m, curvature, settings, checker: _Checked) -> None:
        self.shape = (n_fixed, m)
        self.H = np.zeros((n + m, n + m))
        self.curvature = curvature
        self.H[range(n), range(n)] = curvature
        self.f = np.zeros(n + m)
        self.A = np.zeros((n_fixed + m, n + m))
        self.A[range(n_fixed, n_fixed + m), range(n, n + m)] = 1.0
        self.lower = np.empty(n + n_fixed + m)
        self.upper = np.empty(n + n_fixed + m)
        self.sense = np.zeros(n + n_fixed + m, dtype=np.intc)
        self.model = _Model(settings, checker)
        self._weight_key: object = None

    def solve(self, stack: _Stack, A, lower, upper, weight, cost=None):
        """Copy this tick's rows in and solve (``_Model.solve``'s return); ``cost`` adds to
        the curvature of ``qd``."""
        (n_fixed, m), n = self.shape, self.H.shape[0] - self.shape[1]
        self.A[:n_fixed, :n] = stack.A[:n_fixed]
        self.A[n_fixed:, :n] = A
        self.lower[: n + n_fixed] = stack.lower[: n + n_fixed]
        self.lower[n + n_fixed :] = lower
        self.upper[: n + n_fixed] = stack.upper[: n + n_fixed]
        self.upper[n + n_fixed :] = upper
        self.sense[: n + n_fixed] = stack.sense[: n + n_fixed]
        key = (
            weight if isinstance(weight, float) else weight.tobytes(),
            None if cost is None else cost.tobytes(),
        )
        H_changed = key != self._weight_key
        if H_changed:
            self.H[range(n, n + m), range(n, n + m)] = 2.0 * np.broadcast_to(weight, (m,))
            self.H[range(n), range(n)] = self.curvature + (0.0 if cost is None else cost)
            self._weight_key = key
        return self.model.solve(
            self.H, H_changed, self.f, self.A, self.lower, self.upper, self.sense
        )


class _DaqpLevel:
    """The persistent daqp models of one level position of the cascade.

    ``hard`` solves over ``qd`` alone. The level's equality rows enter its cost: their slack
    is exactly ``b - A qd``, so ``H = damping I + 2 A_e^T W A_e`` and ``f = -2 A_e^T W b_e``;
    this costs nothing per row in the active-set iterations. Its inequality rows follow the
    fixed rows as hard rows: a solution meets them, with zero slack. ``slack`` (made on first
    need) is the level as a :class:`_SlackQP`, for when those rows cannot all be met.
    """

    def __init__(
        self, n: int, n_fixed: int, n_ineq: int, damping: float, settings: dict, checker: _Checked
    ):
        self.shape = (n_fixed, n_ineq)
        self.H = damping * np.eye(n)
        self.f = np.zeros(n)
        self._damping = damping
        self._damping_diagonal = np.full(n, damping)
        self._folded = False
        self._cost_key: bytes | None = None
        self._settings = settings
        self._checker = checker
        self.hard = _Model(settings, checker)
        self.slack: _SlackQP | None = None

    @property
    def setups(self) -> int:
        return self.hard.setups + (self.slack.model.setups if self.slack is not None else 0)

    def set_cost(self, A, b, weight, eq, cost=None) -> bool:
        """Fold the equality rows (``eq`` mask, or None for all of them) and the level's joint
        cost (None: none) into H and f; return whether H changed. ``A`` is None for a level
        without equality rows."""
        diagonal = self._damping_diagonal if cost is None else self._damping + cost
        if A is None:
            key = None if cost is None else cost.tobytes()
            changed = self._folded or key != self._cost_key
            if changed:
                self.H[...] = np.diag(diagonal)
                self.f[...] = 0.0
                self._folded, self._cost_key = False, key
            return changed
        scalar = isinstance(weight, float)
        _fold_equalities(
            A,
            b,
            weight if scalar else 1.0,
            _NO_WEIGHTS if scalar else weight,
            _ALL_ROWS if eq is None else eq,
            diagonal,
            self.H,
            self.f,
        )
        self._folded, self._cost_key = True, None
        return True

    def solve_slack(self, stack: _Stack, level: Level, lower, upper):
        """The level with a slack variable per row (``_SlackQP``), warm from the last time."""
        shape = (self.shape[0], level.A.shape[0])
        if self.slack is None or self.slack.shape != shape:
            n = self.H.shape[0]
            self.slack = _SlackQP(n, *shape, self._damping, self._settings, self._checker)
        return self.slack.solve(stack, level.A, lower, upper, level.slack_weight, level.cost)


class _DaqpBackend(_Checked):
    """daqp with persistent models per level position, and fallbacks for its breakdowns.

    A level is solved with its inequality rows hard (warm; cold if that fails). If daqp calls
    that infeasible, the level's rows cannot all be met, and its ``_SlackQP`` solves it (warm
    too). On degenerate stacks (more active fixed rows than joints) daqp sometimes calls a
    feasible level infeasible, or breaks down; the chain then goes on to the slack QP with a
    proximal term (``_solve_proximal``), then Clarabel. Each output is checked before use.
    """

    def __init__(self, n: int, damping: float, tolerance: float) -> None:
        super().__init__(tolerance)
        self._n = n
        self._damping = damping
        self._tolerance = tolerance
        # The primal tolerance stays below the fixed-row relaxation, so that a level's solution
        # lies inside the relaxed rows handed to the next level. refactor_tol below daqp's 1e-9
        # default sent fewer degenerate levels down the fallback chain.
        self._settings = {"primal_tol": 0.1 * tolerance, "iter_limit": 2000, "refactor_tol": 1e-12}
        self._levels: list[_DaqpLevel | None] = []
        # Built up front: importing pydrake takes ~1 s, far too long for a control tick.
        self._last_resort = _ClarabelBackend(n, damping, tolerance, checker=self)
        self.fallbacks = 0

    @property
    def setups(self) -> int:
        return sum(ws.setups for ws in self._levels if ws is not None)

    def solve_level(self, i, stack, level, lower, upper, n_eq, qd_above):
        n, n_fixed, m = self._n, stack.rows, level.A.shape[0]
        errors = []
        if level.box_unique and not n_fixed and level.cost is None:
            qd = self._solve_box(stack, level, lower, upper)
            if not _excess(qd, n, stack.A, 0, stack.lower, stack.upper, self.allowance):
                return qd, ""
            errors.append(f"closed form: {self.check(qd, n, stack.A, 0, stack.lower, stack.upper)}")
        n_ineq = m - n_eq
        if i >= len(self._levels):
            self._levels.extend([None] * (i + 1 - len(self._levels)))
        ws = self._levels[i]
        if ws is None or ws.shape != (n_fixed, n_ineq):
            ws = self._levels[i] = _DaqpLevel(
                n, n_fixed, n_ineq, self._damping, self._settings, self
            )
        weight, A_in, lower_in, upper_in, eq = level.slack_weight, level.A, lower, upper, None
        if n_eq and n_ineq:
            eq = lower == upper
            A_in, lower_in, upper_in = level.A[~eq], lower[~eq], upper[~eq]
            weight = weight if isinstance(weight, float) else weight[~eq]
        H_changed = ws.set_cost(
            level.A if n_eq else None, lower, level.slack_weight, eq, level.cost
        )
        rows = n_fixed + n_ineq
        if n_ineq:  # the inequality rows, hard, into the stack's scratch rows
            stack.A[n_fixed:rows] = A_in
            stack.lower[n + n_fixed : n + rows] = lower_in
            stack.upper[n + n_fixed : n + rows] = upper_in
            stack.sense[n + n_fixed : n + rows] = 0
            if n_ineq == m:
                stack.scratch_A = level.A
        # daqp measures its primal tolerance in its own scaled units, so qd_above may miss a
        # fixed row by a few 1e-7 in row units and leave the rows (just) infeasible: a cold
        # start widens them to contain it first.
        qd, lam, error, infeasible = ws.hard.solve(
            ws.H,
            H_changed,
            ws.f,
            stack.A[:rows],
            stack.lower[: n + rows],
            stack.upper[: n + rows],
            stack.sense[: n + rows],
            lambda: stack.contain(qd_above),
        )
        if qd is not None:
            # With equality rows too, the hard solution is the Eq. (10) optimum only if they do
            # not pull on the inequality rows: slack s_r on row r would lower the cost at the
            # rate |lam_r| - 2 W_r s_r, so Eq. (10) gives it about |lam_r| / (2 W_r).
            if (
                not (n_eq and n_ineq)
                or (np.abs(lam[n + n_fixed :]) <= 2.0 * self._tolerance * weight).all()
            ):
                return qd, "; ".join([*errors, "solved by daqp"]) if errors else ""
            error, infeasible = "equality rows pull on the hard rows", True
        errors.append(error)
        stack.contain(qd_above)  # fixed rows qd_above just misses leave no formulation feasible
        x, _, error, _ = ws.solve_slack(stack, level, lower, upper)
        if x is not None:
            if infeasible and n_ineq and len(errors) == 1:  # an unmeetable level's own path
                return x[:n], ""
            self.fallbacks += 1
            return x[:n], f"{'; '.join(errors)}; solved with slack variables"
        errors.append(f"slack variables: {error}")
        self.fallbacks += 1
        qd, error = self._solve_proximal(stack, level, lower, upper)
        if qd is not None:
            return qd, f"{'; '.join(errors)}; solved with slack variables and a proximal term"
        errors.append(f"slack variables and a proximal term: {error}")
        # Rare (module docstring); an interior-point solve of the same QP costs milliseconds
        # but does not break down on degenerate stacks.
        qd, error = self._last_resort.solve_level(i, stack, level, lower, upper, n_eq, qd_above)
        if qd is not None:
            return qd, f"{'; '.join(errors)}; solved by Clarabel"
        errors.append(error)
        return None, "; ".join(errors)

    def _solve_proximal(self, stack: _Stack, level: Level, lower, upper, steps: int = 10):
        """The level's ``_SlackQP`` as proximal-point iterations.

        In daqp's normalised rows a slack's coefficient is about ``sqrt(damping / 2W) / |A_r|``,
        and on degenerate stacks daqp then calls feasible levels infeasible. Each iteration adds
        ``eps/2 |qd - qd_k|^2``, ``eps = 100 damping max(1, max_r |A_r|^2)``, centred on the last
        iterate (the first on zero), and converges to the damped optimum; it stops when ``qd``
        moves less than ``tolerance / 10``. Every iterate is feasible, so a failure after the
        first returns the last (checked) one.
        """
        n = self._n
        eps = (
            100.0 * self._damping * max(1.0, float(np.max(np.einsum("ij,ij->i", level.A, level.A))))
        )
        qp = _SlackQP(n, stack.rows, level.A.shape[0], self._damping + eps, self._settings, self)
        qd, error = None, ""
        for _ in range(steps):
            x, _, error, _ = qp.solve(stack, level.A, lower, upper, level.slack_weight, level.cost)
            if x is None:
                break
            step = math.inf if qd is None else float(np.abs(x[:n] - qd).max())
            qd = x[:n]
            if step < 0.1 * self._tolerance:
                break
            qp.f[:n] = -eps * qd
        return qd, error

    def _solve_box(self, stack: _Stack, level: Level, lower, upper) -> np.ndarray:
        """Closed form of a box level without repeated joints under simple bounds only.

        The QP then separates per joint: ``min damping/2 x^2 + w dist(x, [l, u])^2`` over
        ``L <= x <= U``. Its unconstrained minimiser is ``c * 2w / (damping + 2w)`` with ``c`` the
        point of ``[l, u]`` nearest zero, and in 1-D the bounded minimiser is that value clipped.
        """
        n = self._n
        L, U = stack.lower[:n], stack.upper[:n]
        weight = level.slack_weight
        target = np.maximum(lower, np.minimum(0.0, upper))
        target *= 2.0 * weight / (self._damping + 2.0 * weight)
        if level.box_identity:
            np.minimum(target, U, out=target)
            return np.maximum(target, L, out=target)
        # Joints without a row minimise damping/2 x^2 alone: the point of [L, U] nearest zero.
        qd = np.maximum(L, np.minimum(0.0, U))
        index = level.box_index
        qd[index] = np.maximum(L[index], np.minimum(target, U[index]))
        return qd


class _ClarabelBackend(_Checked):
    """Eq. (10) literally, one slack variable per row, via Drake MathematicalProgram + Clarabel."""

    setups = 0
    fallbacks = 0

    def __init__(self, n: int, damping: float, tolerance: float, checker=None) -> None:
        super().__init__(tolerance)
        self._checker = checker or self  # whose counter a rejection goes to
        # Imported here so that merely importing this module does not load pydrake.
        from pydrake.solvers import ClarabelSolver, MathematicalProgram

        self._n = n
        self._damping = damping
        self._program = MathematicalProgram
        self._solver = ClarabelSolver()

    def solve_level(self, i, stack, level, lower, upper, n_eq, qd_above):
        if not _all_finite_2d(level.A):  # smuggled in after validation; Drake would abort
            return None, "Clarabel: the level's A is not finite"
        try:
            prog, qd = self._program_for(stack, level, lower, upper)
            result = self._solver.Solve(prog)
            if not result.is_success():
                return None, f"Clarabel: {result.get_solution_result()}"
            x = result.GetSolution(qd)
        # Drake raises RuntimeError or ValueError on bad data, and pydrake turns a failed
        # internal assertion into SystemExit: each is a failed attempt, not the caller's exit.
        except (Exception, SystemExit) as exc:
            return None, f"Clarabel raised: {exc}"
        error = self._checker.check(x, self._n, stack.A, stack.rows, stack.lower, stack.upper)
        if error:
            return None, f"Clarabel: {error}"
        return x, ""

    def _program_for(self, stack: _Stack, level: Level, lower, upper):
        n, m, rows = self._n, level.A.shape[0], stack.rows
        prog = self._program()
        qd = prog.NewContinuousVariables(n, "qd")
        w = prog.NewContinuousVariables(m, "w")
        weight = np.broadcast_to(level.slack_weight, (m,))
        joint = np.full(n, self._damping) + (0.0 if level.cost is None else level.cost)
        hessian = np.diag(np.concatenate([joint, 2.0 * weight]))
        qd_w = np.concatenate([qd, w])
        prog.AddQuadraticCost(hessian, np.zeros(n + m), qd_w, is_convex=True)
        prog.AddBoundingBoxConstraint(stack.lower[:n], stack.upper[:n], qd)
        A, fixed_lower = stack.A[:rows], stack.lower[n : n + rows]
        fixed_upper = stack.upper[n : n + rows]
        exact = stack.sense[n : n + rows] == _EQUALITY
        if exact.any():
            prog.AddLinearEqualityConstraint(A[exact], fixed_lower[exact], qd)
        if not exact.all():
            prog.AddLinearConstraint(A[~exact], fixed_lower[~exact], fixed_upper[~exact], qd)
        prog.AddLinearConstraint(np.hstack([level.A, np.eye(m)]), lower, upper, qd_w)
        return prog, qd


_NO_ROWS = np.empty(0, dtype=np.intp)
_NO_ROWS.setflags(write=False)


class HierarchicalQP:
    """Strict-priority cascade of Eq. (10) over ``n`` joint velocities.

    Parameters:
        n: number of decision variables (joint velocities).
        damping: ``Q_i = damping * I``. With ``Q_w = I`` every level is damped least squares with
            ``lambda^2 = damping / 2``: a met equality task keeps a residual of about
            ``damping / (2 sigma_min^2)`` relative. The default 1e-6 keeps each level's violation
            within 1e-4 (relative) of the exact lexicographic optimum in the tests (worst seen
            8e-5; 1e-5 gives 8e-4); smaller values send more degenerate levels down the fallback
            chain.
        tolerance: relaxation of the fixed rows handed to the levels below, in row units; a
            lower level may spend up to this much of a higher level's rows.
        backend: ``"daqp"`` (fast, persistent; default) or ``"drake_clarabel"`` (cross-check).
        slack_tolerance: a level counts as met when ``||w_i*||_2 <= slack_tolerance``; it must sit
            above the residual the damping leaves on a feasible level (about
            ``damping |b| / (2 sigma_min^2)`` for an equality task ``J qd = b``).
        crossed_bounds: ``"nearest_zero"`` or ``"midpoint"``: how rows with ``lower > upper`` are
            clamped (module docstring).

    Keep one instance per controller and call :meth:`solve` every tick: the daqp backend keeps
    one model per level position, updates it in place and warm-starts it from the previous
    tick's active set. Constructing it loads pydrake (~1 s, once) for the Clarabel fallback.
    Not thread-safe.
    """

    def __init__(
        self,
        n: int,
        damping: float = DEFAULT_DAMPING,
        tolerance: float = 1e-6,
        backend: Literal["daqp", "drake_clarabel"] = "daqp",
        *,
        slack_tolerance: float = 1e-5,
        crossed_bounds: Literal["nearest_zero", "midpoint"] = "nearest_zero",
    ) -> None:
        if n <= 0:
            raise ValueError(f"n must be positive, got {n}")
        if not damping > 0:
            raise ValueError(f"damping must be positive (daqp needs H > 0), got {damping}")
        if not (tolerance > 0 and slack_tolerance > 0):
            raise ValueError("tolerance and slack_tolerance must be positive")
        if crossed_bounds not in ("nearest_zero", "midpoint"):
            raise ValueError(
                f"crossed_bounds must be 'nearest_zero' or 'midpoint', got {crossed_bounds!r}"
            )
        self.n = n
        self.damping = float(damping)
        self.tolerance = float(tolerance)
        self.slack_tolerance = float(slack_tolerance)
        self.crossed_bounds = crossed_bounds
        self.backend = backend
        if backend == "daqp":
            self._backend = _DaqpBackend(n, self.damping, self.tolerance)
        elif backend == "drake_clarabel":
            self._backend = _ClarabelBackend(n, self.damping, self.tolerance)
        else:
            raise ValueError(f"backend must be 'daqp' or 'drake_clarabel', got {backend!r}")
        self._stack = _Stack(n, 0)

    @property
    def solver_setups(self) -> int:
        """daqp model setups so far: first use of a level position (and of its slack model), a
        change of its row counts, and each cold restart after a failed warm solve (0 for the
        Clarabel backend)."""
        return self._backend.setups

    @property
    def solver_fallbacks(self) -> int:
        """Level solves that needed a fallback formulation: every one that went past the hard
        rows (warm or cold), except to the slack model of a level whose own rows cannot all be
        met, that level's normal formulation (0 for the Clarabel backend)."""
        return self._backend.fallbacks

    @property
    def solver_rejections(self) -> int:
        """Backend outputs rejected by the output check (not finite, or outside the simple
        bounds, fixed rows or own rows they were solved under); each sent its level on to the
        next fallback."""
        return self._backend.rejections

    def solve(self, levels: Sequence[Level]) -> HQPSolution:
        """Solve the cascade, highest priority first; raises ValueError if a level's n differs."""
        n = self.n
        capacity = 0
        for level in levels:
            if level.A.shape[1] != n:
                raise ValueError(f"level {level.name!r}: A has {level.n} columns, expected {n}")
            capacity += level.A.shape[0]
        stack = self._stack
        if stack.capacity < capacity:
            stack = self._stack = _Stack(n, capacity)
        stack.lower[:n] = -np.inf
        stack.upper[:n] = np.inf
        stack.rows = 0
        stack.scratch_A = None
        slack_tolerance_sq = self.slack_tolerance**2
        last = len(levels) - 1
        qd = np.zeros(n)
        slacks, violations, statuses, times, clamped_rows, notes = [], [], [], [], [], []
        for i, level in enumerate(levels):
            start = time.perf_counter()
            m = level.A.shape[0]
            if level.has_crossed_bounds:
                lower, upper, clamped, n_eq = self._clamp(level)
            else:
                lower, upper, clamped, n_eq = level.lower, level.upper, _NO_ROWS, level.n_equalities
            clamped_rows.append(clamped)
            if level.unbounded:  # met by any qd; nothing to solve or to hand down
                statuses.append(LevelStatus.MET)
                slacks.append(np.zeros(m))
                violations.append(0.0)
                times.append(time.perf_counter() - start)
                continue
            if m:
                x, note = self._backend.solve_level(i, stack, level, lower, upper, n_eq, qd)
                if x is None:
                    times.append(time.perf_counter() - start)
                    return self._failure(levels, i, statuses, times, note)
                if note:
                    notes.append(f"level {i} ({level.name!r}): {note}")
                qd = x
            Aq, w = np.empty(m), np.empty(m)
            # A NaN or inf in qd reaches every entry of A qd (0 * inf is NaN), hence w_sq.
            w_sq = _slack(level.A, qd, lower, upper, level.box_identity, n_eq == m, Aq, w)
            if not math.isfinite(w_sq) or (not m and not math.isfinite(qd @ qd)):
                times.append(time.perf_counter() - start)
                return self._failure(levels, i, statuses, times, "non-finite result")
            met = w_sq <= slack_tolerance_sq
            statuses.append(LevelStatus.MET if met else LevelStatus.RELAXED)
            slacks.append(w)
            violations.append(math.sqrt(w_sq))
            if i < last and m:
                self._fix(stack, level, lower, upper, w, Aq, met)
            times.append(time.perf_counter() - start)

        if any(rows.size for rows in clamped_rows):
            status = HQPStatus.CLAMPED_BOUNDS
        elif LevelStatus.RELAXED in statuses:
            status = HQPStatus.RELAXED
        else:
            status = HQPStatus.OPTIMAL
        return HQPSolution(
            qdot=qd,
            slacks=slacks,
            violations=violations,
            status=status,
            level_status=statuses,
            level_names=[level.name for level in levels],
            level_times_s=times,
            clamped_rows=clamped_rows,
            message="; ".join(notes),
        )

    def _clamp(self, level: Level) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        lower, upper = level.lower.copy(), level.upper.copy()
        crossed = lower > upper
        lo, up = lower[crossed], upper[crossed]
        if self.crossed_bounds == "midpoint":
            value = 0.5 * (lo + up)
        else:
            value = np.clip(0.0, up, lo)  # the crossed interval is [upper, lower]
        lower[crossed] = value
        upper[crossed] = value
        return lower, upper, np.flatnonzero(crossed), int(np.count_nonzero(lower == upper))

    def _fix(self, stack: _Stack, level: Level, lower, upper, w, Aq, met: bool):
        """Append a solved level to the stack as ``lower - w* <= A qd <= upper - w*``, with the
        relaxation of the module docstring."""
        if level.box_index is not None:
            _fix_box(lower, upper, w, self.tolerance, level.box_index, stack.lower, stack.upper)
            return
        n, m, first = self.n, level.A.shape[0], stack.rows
        if stack.scratch_A is not level.A:
            stack.A[first : first + m] = level.A
        _fix_rows(
            lower,
            upper,
            w,
            Aq,
            self.tolerance,
            met,
            n + first,
            stack.lower,
            stack.upper,
            stack.sense,
        )
        stack.rows = first + m
        stack.scratch_A = None

    def _failure(self, levels, failed: int, statuses, times, message: str) -> HQPSolution:
        slacks, clamped_rows = [], []
        for level in levels:
            if level.has_crossed_bounds:
                lower, upper, clamped, _ = self._clamp(level)
            else:
                lower, upper, clamped = level.lower, level.upper, _NO_ROWS
            # The slack of the zero command is clip(0, lower, upper); NaN data reads as 0.
            slacks.append(np.nan_to_num(np.clip(0.0, lower, upper), nan=0.0))
            clamped_rows.append(clamped)
        unsolved = len(levels) - failed - 1
        return HQPSolution(
            qdot=np.zeros(self.n),
            slacks=slacks,
            violations=[math.sqrt(w @ w) for w in slacks],
            status=HQPStatus.SOLVER_FAILURE,
            level_status=statuses + [LevelStatus.FAILED] + [LevelStatus.NOT_SOLVED] * unsolved,
            level_names=[level.name for level in levels],
            level_times_s=times + [0.0] * unsolved,
            clamped_rows=clamped_rows,
            message=f"level {failed} ({levels[failed].name!r}): {message}",
        )
